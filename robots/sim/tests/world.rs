//! The physics world: joint tracking, torque limits, the camera, determinism and bad input.
#![allow(clippy::unwrap_used)] // a failed unwrap is a failed test

mod common;
use common::{Reacher, down, pose};
use nalgebra::{Isometry3, Vector3};
use proptest::prelude::*;
use sot_core::RobotModel;
use sot_core::driver::{ObjectTracker, RobotInterface};
use sot_sim::{MarkerTracker, Scene, SimWorld};

fn sine(k: usize) -> [f64; 7] {
    let t = k as f64 * 1e-3;
    std::array::from_fn(|i| 0.5 * (2.0 * t + i as f64).sin())
}

#[test]
fn the_embedded_scene_is_the_default_and_the_robot_matches_the_dh_model() {
    let parsed = Scene::parse(sot_sim::DEFAULT_SCENE, "scene.json").unwrap();
    assert_eq!(
        parsed,
        Scene::default(),
        "scene.json and Scene::default agree"
    );
    let sim = SimWorld::new(parsed, 0).unwrap();
    // The simulated TCP (from rapier's link7 body) is the DH model's.
    let panda = sot_panda::Panda::new();
    let mut tcp = Isometry3::identity();
    panda
        .frame_kinematics(&sim.q(), panda.frame_id("tcp").unwrap(), &mut tcp, None)
        .unwrap();
    let d = (sim.tcp_pose().unwrap().translation.vector - tcp.translation.vector).norm();
    assert!(d < 1e-9, "TCP differs from the DH model by {d} m");
    assert_eq!(
        sim.effort_limits(),
        [87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0]
    );
}

#[test]
fn joint_velocities_within_the_limits_are_tracked() {
    let mut sim = SimWorld::new(Scene::embedded(), 0).unwrap();
    let mut q = [0.0; 7];
    let mut expected = sim.q();
    for k in 0..2000 {
        let v = sine(k);
        sim.command(&v, 1e-3);
        for i in 0..7 {
            expected[i] += v[i] * 1e-3;
        }
    }
    sim.read_q(&mut q);
    let tr = sim.tracking();
    println!("tracking over 2 s of sines: {tr:?}");
    assert!(tr.rms_rad < 1e-3, "RMS tracking error {} rad", tr.rms_rad);
    assert!(
        tr.max_rad < 5e-3,
        "largest tracking error {} rad",
        tr.max_rad
    );
    for i in 0..7 {
        assert!(
            (q[i] - expected[i]).abs() < 5e-3,
            "joint {i}: {} vs {}",
            q[i],
            expected[i]
        );
    }
}

#[test]
fn torque_limits_bind_and_nothing_goes_nan() {
    // At 3 % of Franka's torques the shoulder (2.6 N·m) cannot hold the arm against gravity:
    // the commanded hold is not kept, and the state stays finite.
    let mut scene = Scene::embedded();
    scene.robot.torque_scale = 0.03;
    let mut weak = SimWorld::new(scene, 0).unwrap();
    let mut strong = SimWorld::new(Scene::embedded(), 0).unwrap();
    for _ in 0..500 {
        weak.command(&[0.0; 7], 1e-3);
        strong.command(&[0.0; 7], 1e-3);
    }
    let sag = (weak.q()[1] - Scene::embedded().robot.q0[1]).abs();
    let hold = (strong.q()[1] - Scene::embedded().robot.q0[1]).abs();
    println!("shoulder after 0.5 s holding: weak moved {sag:.4} rad, strong {hold:.6} rad");
    assert!(hold < 1e-3, "full torque holds the pose");
    assert!(
        sag > 10.0 * hold.max(1e-4),
        "the torque cap does not bind: {sag}"
    );
    // Velocities far beyond the limits, and NaN: clamped or refused, never a NaN state.
    for k in 0..300 {
        let v = if k % 3 == 0 { [f64::NAN; 7] } else { [1e6; 7] };
        weak.command(&v, 1e-3);
        strong.command(&v, 1e-3);
    }
    for sim in [&weak, &strong] {
        assert!(sim.q().iter().chain(&sim.qdot()).all(|v| v.is_finite()));
        assert_eq!(sim.tracking().rejected_commands, 100);
    }
    // The integrated command never runs further ahead of the joint than the lag bound (plus
    // what the joint moves in one step).
    assert!(strong.tracking().max_rad <= Scene::embedded().robot.max_tracking_lag_rad + 0.01);
}

#[test]
fn pressing_into_the_table_saturates_without_going_through_it() {
    let mut sim = SimWorld::new(Scene::embedded(), 0).unwrap();
    let below = pose([0.45, 0.1, -0.05], down(0.0));
    let mut r = Reacher::new(&below, 5.0);
    assert!(
        !r.reach(&mut sim, &below, 0.001, 2.0),
        "the table stops the hand"
    );
    let tcp = sim.tcp_pose().unwrap().translation.vector;
    let contacts = sim.env_contacts();
    println!("TCP held at {tcp:?}; contacts {contacts:?}");
    assert!(tcp.z > -0.01, "the hand went {} m into the table", -tcp.z);
    assert!(contacts.iter().any(|c| c.other == "table" && c.force > 1.0));
    assert!(sim.q().iter().all(|v| v.is_finite()));
}

#[test]
fn camera_noise_has_the_configured_statistics() {
    let mut cfg = Scene::embedded().camera;
    cfg.model = sot_sim::scene::CameraModel::Ideal;
    cfg.position_sigma_m = 0.004;
    cfg.orientation_sigma_rad = 0.02;
    cfg.outlier_probability = 0.0;
    let mut cam = MarkerTracker::new(cfg.clone(), 42);
    let truth = Isometry3::translation(0.5, -0.2, 0.02);
    let (mut n, mut sum, mut sq, mut rot) = (0usize, Vector3::zeros(), Vector3::zeros(), 0.0);
    let mut last = f64::NEG_INFINITY;
    for k in 1..=200_000 {
        let t = k as f64 * 1e-3;
        cam.step(t, &truth, true);
        if let Some(e) = cam.latest(t)
            && e.stamp > last
        {
            last = e.stamp;
            let d = Vector3::from(e.position) - truth.translation.vector;
            sum += d;
            sq += d.component_mul(&d);
            let q = nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
                e.orientation[0],
                e.orientation[1],
                e.orientation[2],
                e.orientation[3],
            ));
            rot += q.angle().powi(2);
            n += 1;
        }
    }
    let frames = n as f64;
    assert!(
        (frames - 200.0 * cfg.rate_hz).abs() < 3.0,
        "{n} frames in 200 s at {} Hz",
        cfg.rate_hz
    );
    for i in 0..3 {
        let mean = sum[i] / frames;
        let sd = (sq[i] / frames - mean * mean).sqrt();
        println!(
            "axis {i}: mean {mean:.2e} m, σ {sd:.5} m (configured {})",
            cfg.position_sigma_m
        );
        // 6000 samples: the sample σ is within 2 % (1σ) of the true one; the mean within
        // σ/√n = 5e-5 m.
        assert!(
            (sd / cfg.position_sigma_m - 1.0).abs() < 0.08,
            "axis {i}: σ {sd}"
        );
        assert!(
            mean.abs() < 4.0 * cfg.position_sigma_m / frames.sqrt(),
            "axis {i}: mean {mean}"
        );
    }
    // The rotation angle of a 3-D Gaussian rotation vector has E[θ²] = 3σ².
    let rms = (rot / frames / 3.0).sqrt();
    println!(
        "orientation σ per axis {rms:.5} rad (configured {})",
        cfg.orientation_sigma_rad
    );
    assert!((rms / cfg.orientation_sigma_rad - 1.0).abs() < 0.08);
}

#[test]
fn camera_latency_is_what_is_configured_and_noise_zero_is_the_truth() {
    let mut cfg = Scene::embedded().camera;
    cfg.model = sot_sim::scene::CameraModel::Ideal;
    cfg.position_sigma_m = 0.0;
    cfg.orientation_sigma_rad = 0.0;
    cfg.outlier_probability = 0.0;
    cfg.latency_s = 0.08;
    let mut cam = MarkerTracker::new(cfg, 1);
    let at = |t: f64| Isometry3::translation(0.4 + 0.1 * t, 0.0, 0.02);
    assert!(cam.latest(0.0).is_none());
    for k in 1..=2000 {
        let t = k as f64 * 1e-3;
        cam.step(t, &at(t), true);
        if let Some(e) = cam.latest(t) {
            // What is published at t was seen at most one frame (1/30 s) plus the latency ago,
            // and at least the latency ago; its position is the truth at its stamp.
            let age = t - e.stamp;
            assert!(
                (0.08 - 1e-9..=0.08 + 1.0 / 30.0 + 1e-3).contains(&age),
                "age {age} at {t}"
            );
            assert!((e.position[0] - at(e.stamp).translation.x).abs() < 1e-12);
            assert_eq!(e.orientation, [1.0, 0.0, 0.0, 0.0]);
        } else {
            assert!(t < 0.08 + 1e-3 + 1.0 / 30.0, "nothing published at {t}");
        }
    }
}

#[test]
fn the_arm_blocks_the_cameras_view() {
    // A camera straight above the hand, and the cube on the table under it.
    let mut scene = Scene::embedded();
    let tcp0 = SimWorld::new(scene.clone(), 3)
        .unwrap()
        .tcp_pose()
        .unwrap()
        .translation
        .vector;
    scene.camera.position = [tcp0.x, tcp0.y, 1.5];
    scene.camera.look_at = [tcp0.x, tcp0.y, 0.0];
    let mut sim = SimWorld::new(scene, 3).unwrap();
    let behind = Vector3::new(tcp0.x, tcp0.y, 0.02);
    sim.set_cube_pose(&Isometry3::translation(behind.x, behind.y, 0.02))
        .unwrap();
    assert!(
        !sim.line_of_sight(&behind),
        "the arm is between the camera and {behind:?}"
    );
    sim.idle(0.3);
    let st = sim.camera().stats();
    assert!(st.frames >= 9 && st.occluded == st.frames, "{st:?}");
    assert!(sim.camera().latest(sim.time()).is_none());
    // In the open, the same camera sees it.
    sim.set_cube_pose(&Isometry3::translation(0.45, -0.3, 0.02))
        .unwrap();
    sim.idle(0.3);
    assert!(sim.camera().latest(sim.time()).is_some());
}

fn trajectory(seed: u64) -> (Vec<[f64; 7]>, Vec<[f64; 3]>) {
    let mut sim = SimWorld::new(Scene::embedded(), seed).unwrap();
    let (mut qs, mut seen) = (Vec::new(), Vec::new());
    for k in 0..600 {
        sim.command(&sine(k), 1e-3);
        qs.push(sim.q());
        if let Some(e) = sim.camera().latest(sim.time()) {
            seen.push(e.position);
        }
    }
    (qs, seen)
}

#[test]
fn one_seed_gives_one_run_bit_for_bit_and_another_seed_other_noise() {
    let (a, ca) = trajectory(11);
    let (b, cb) = trajectory(11);
    let (c, cc) = trajectory(12);
    let bits = |v: &[[f64; 7]]| v.iter().flatten().map(|x| x.to_bits()).collect::<Vec<_>>();
    assert_eq!(bits(&a), bits(&b), "same seed, same joints");
    assert_eq!(ca, cb, "same seed, same estimates");
    assert_eq!(bits(&a), bits(&c), "the seed only drives the camera");
    assert!(!ca.is_empty() && ca != cc, "another seed, other noise");
}

#[test]
fn bad_scenes_and_bad_cube_poses_are_errors_naming_the_field() {
    let cases = [
        (r#"{"ramp": {"angle_deg": "steep"}}"#, "ramp.angle_deg"),
        (r#"{"ramp": {"angle_deg": 60}}"#, "ramp.angle_deg"),
        (r#"{"cube": {"mass": -1}}"#, "cube.mass"),
        (r#"{"cube": {"colour": "red"}}"#, "cube"),
        (r#"{"camera": {"rate_hz": 0}}"#, "camera.rate_hz"),
        (r#"{"robot": {"q0": [0, 0, 0]}}"#, "robot.q0"),
        (
            r#"{"robot": {"q0": [0, -0.785, 0, 0.5, 0, 1.571, 0.785]}}"#,
            "robot.q0[3]",
        ),
        (
            r#"{"cube": {"start_positions": [[0.4, -0.3, 0], [0.62, 0.0, 0]]}}"#,
            "cube.start_positions[1]",
        ),
        (r#"{"cube": {"start": [3.0, 0.0, 0.0]}}"#, "cube.start"),
        (r#"{"gripper": {"force": 100}}"#, "gripper.force"),
        (r#"{"physics": {"dt": 0.5}}"#, "physics.dt"),
        // The audit's values, which the check used to pass and the world then panicked on
        // (a clamp on NaN) or hung in (1e300 steps a second).
        (r#"{"physics": {"gravity": 1e12}}"#, "physics.gravity"),
        (r#"{"physics": {"dt": 5e-324}}"#, "physics.dt"),
        (r#"{"physics": {"dt": 1e-300}}"#, "physics.dt"),
        (r#"{"cube": {"mass": 1e30}}"#, "cube.mass"),
        (r#"{"cube": {"size": 1e-9}}"#, "cube.size"),
        (r#"{"table": {"friction": 1e300}}"#, "table.friction"),
        (r#"{"table": {"size": [1.0, 1e300]}}"#, "table.size[1]"),
        (
            r#"{"robot": {"motor_stiffness": 1e300}}"#,
            "robot.motor_stiffness",
        ),
        (r#"{"gripper": {"speed": 1e6}}"#, "gripper.speed"),
        ("{\"physics\": ", ""),
    ];
    for (text, field) in cases {
        let e = Scene::parse(text, "my-scene.json").unwrap_err();
        let msg = e.to_string();
        println!("{msg}");
        assert!(msg.starts_with("my-scene.json: "), "{msg}");
        assert!(
            e.field.starts_with(field),
            "{text}: the error names `{}`, not `{field}`",
            e.field
        );
    }
    let mut sim = SimWorld::new(Scene::embedded(), 0).unwrap();
    let e = sim
        .set_cube_pose(&Isometry3::translation(0.45, -0.25, 0.0))
        .unwrap_err();
    assert!(e.to_string().contains("inside the table"), "{e}");
    let e = sim
        .set_cube_pose(&Isometry3::translation(0.7, 0.2, 0.05))
        .unwrap_err();
    assert!(e.to_string().contains("inside the ramp"), "{e}");
    let e = sim
        .set_cube_pose(&Isometry3::translation(f64::NAN, 0.0, 0.1))
        .unwrap_err();
    assert!(e.to_string().contains("not finite"), "{e}");
    let wrist = sim.link_pose("panda_link7").unwrap();
    assert!(
        sim.set_cube_pose(&wrist)
            .unwrap_err()
            .to_string()
            .contains("inside the robot")
    );
    // The cube where it was, and at rest.
    assert!((sim.cube_pose().translation.vector - Vector3::new(0.45, -0.25, 0.02)).norm() < 1e-9);
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(12))]
    /// Any constant joint velocity within the limits, held for 0.2 s, is followed: the
    /// joints end where the command integrates to, within a few milliradians, and the RMS
    /// tracking error stays below 1 mrad.
    #[test]
    fn any_velocity_within_the_limits_is_followed(v in prop::collection::vec(-0.6f64..0.6, 7)) {
        let mut sim = SimWorld::new(Scene::embedded(), 0).unwrap();
        let q0 = sim.q();
        for _ in 0..200 {
            sim.command(&v, 1e-3);
        }
        let q = sim.q();
        for i in 0..7 {
            prop_assert!((q[i] - (q0[i] + 0.2 * v[i])).abs() < 5e-3, "joint {}: {} vs {}", i, q[i], q0[i] + 0.2 * v[i]);
        }
        prop_assert!(sim.tracking().rms_rad < 1e-3, "{:?}", sim.tracking());
    }
}
