//! The Panda's Jacobians agree with finite differences of its forward kinematics.
#![allow(clippy::unwrap_used)] // a failed unwrap is a failed test

use nalgebra::{Isometry3, Matrix6xX, Vector3};
use proptest::prelude::*;
use sot_core::RobotModel;
use sot_panda::Panda;

fn pose(p: &Panda, q: &[f64], frame: usize) -> Isometry3<f64> {
    let mut t = Isometry3::identity();
    p.frame_kinematics(q, frame, &mut t, None).expect("fk");
    t
}

proptest! {
    /// Column i of J is (∂p/∂q_i; ω_i) where ω_i is the rotation vector of R(q+h·e_i)·R(q)ᵀ / h.
    #[test]
    fn jacobian_matches_central_differences(
        q in prop::collection::vec(-2.5f64..2.5, 7),
        frame in 0usize..9,
    ) {
        let panda = Panda::new();
        let mut t = Isometry3::identity();
        let mut jac = Matrix6xX::zeros(7);
        panda.frame_kinematics(&q, frame, &mut t, Some(&mut jac)).expect("fk");
        let h = 1e-6;
        for i in 0..7 {
            let mut qp = q.clone();
            let mut qm = q.clone();
            qp[i] += h;
            qm[i] -= h;
            let (tp, tm) = (pose(&panda, &qp, frame), pose(&panda, &qm, frame));
            let dv = (tp.translation.vector - tm.translation.vector) / (2.0 * h);
            let dw: Vector3<f64> = (tp.rotation * tm.rotation.inverse()).scaled_axis() / (2.0 * h);
            for r in 0..3 {
                prop_assert!((jac[(r, i)] - dv[r]).abs() < 1e-7, "frame {frame} v J[{r},{i}]");
                prop_assert!((jac[(3 + r, i)] - dw[r]).abs() < 1e-7, "frame {frame} w J[{r},{i}]");
            }
        }
    }
}

#[test]
fn frames_are_named_and_bad_input_is_an_error() {
    let panda = Panda::new();
    assert_eq!(panda.frame_count(), 9);
    assert_eq!(panda.frame_id("tcp"), Some(8));
    assert_eq!(panda.frame_id("flange"), Some(7));
    assert_eq!(panda.frame_id("nope"), None);
    let mut t = Isometry3::identity();
    assert!(panda.frame_kinematics(&[0.0; 6], 8, &mut t, None).is_err());
    assert!(panda.frame_kinematics(&[0.0; 7], 9, &mut t, None).is_err());
}
