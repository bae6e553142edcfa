//! The Panda written as URDF from the DH table agrees with `robots/panda` to 1e-9.
#![allow(clippy::unwrap_used)] // a failed unwrap is a failed test

use std::path::Path;

use nalgebra::{Isometry3, Matrix6xX};
use proptest::prelude::*;
use sot_core::RobotModel;
use sot_panda::Panda;
use sot_urdf::{UrdfError, UrdfRobot};

fn urdf() -> UrdfRobot {
    let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("../panda/panda.urdf");
    UrdfRobot::from_file(&p, "panda_link0", "panda_tcp").unwrap()
}

proptest! {
    #[test]
    fn fk_and_jacobians_match_the_dh_model(q in prop::collection::vec(-2.8f64..2.8, 7)) {
        let (u, p) = (urdf(), Panda::new());
        for (uf, pf) in [("panda_flange", "flange"), ("panda_tcp", "tcp"), ("panda_link4", "link4"), ("panda_link7", "link7")] {
            let (mut tu, mut tp) = (Isometry3::identity(), Isometry3::identity());
            let (mut ju, mut jp) = (Matrix6xX::zeros(7), Matrix6xX::zeros(7));
            u.frame_kinematics(&q, u.frame_id(uf).unwrap(), &mut tu, Some(&mut ju)).unwrap();
            p.frame_kinematics(&q, p.frame_id(pf).unwrap(), &mut tp, Some(&mut jp)).unwrap();
            let dt = (tu.to_homogeneous() - tp.to_homogeneous()).abs().max();
            let dj = (ju - jp).abs().max();
            prop_assert!(dt < 1e-9, "{}: pose differs by {:e}", uf, dt);
            prop_assert!(dj < 1e-9, "{}: Jacobian differs by {:e}", uf, dj);
        }
    }
}

#[test]
fn limits_and_frames_come_from_the_file() {
    let u = urdf();
    assert_eq!(u.dof(), 7);
    assert_eq!(u.limits(), Panda::new().limits());
    assert_eq!(u.frame_count(), 10, "link0..link7, flange, tcp");
    let u = u
        .with_frame(
            "camera",
            "panda_link7",
            Isometry3::translation(0.0, 0.05, 0.0),
        )
        .unwrap();
    assert!(u.frame_id("camera").is_some());
}

#[test]
fn bad_files_are_errors_naming_the_file() {
    let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("../panda/panda.urdf");
    let e = UrdfRobot::from_file(&p, "panda_link0", "gripper").unwrap_err();
    assert!(
        matches!(e, UrdfError::Chain { .. }) && e.to_string().contains("panda.urdf"),
        "{e}"
    );
    // A tip that is not in the file is called missing (not "not below the base"), and the
    // message lists the links that exist.
    let msg = e.to_string();
    assert!(
        msg.contains("no tip link named `gripper`") && msg.contains("panda_link7"),
        "{msg}"
    );
    // A tip that exists but hangs elsewhere is "not below".
    let e = UrdfRobot::from_file(&p, "panda_link4", "panda_link2").unwrap_err();
    assert!(e.to_string().contains("not below"), "{e}");
    let e = UrdfRobot::from_file(Path::new("/nonexistent.urdf"), "a", "b").unwrap_err();
    assert!(e.to_string().contains("/nonexistent.urdf"), "{e}");
    let e = UrdfRobot::from_str_at(
        "<robot name='x'><link name='a'/>",
        Path::new("x.urdf"),
        "a",
        "a",
    )
    .unwrap_err();
    assert!(e.to_string().contains("x.urdf"), "{e}");
    let floating = r#"<robot name="f"><link name="a"/><link name="b"/>
      <joint name="free" type="floating"><parent link="a"/><child link="b"/></joint></robot>"#;
    let e = UrdfRobot::from_str_at(floating, Path::new("f.urdf"), "a", "b").unwrap_err();
    assert!(e.to_string().contains("free"), "{e}");
}
