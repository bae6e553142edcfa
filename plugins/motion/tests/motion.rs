//! Gaze and JointTargets: rows against finite differences of their errors, convergence in
//! closed loop, and bad parameters.
#![allow(clippy::unwrap_used)] // a failed unwrap is a failed test

use nalgebra::Vector3;
use proptest::prelude::*;
use sot_core::tasks::{FramePosition, JointVelocityLimits};
use sot_core::{HierarchicalSolver, RobotModel, Task};
use sot_motion::gaze::Gaze;
use sot_motion::joint_targets::JointTargets;
use sot_panda::Panda;

/// (rows, targets) of a task at `q`.
fn update(task: &mut dyn Task, robot: &dyn RobotModel, q: &[f64]) -> (Vec<f64>, Vec<f64>) {
    let r = sot_core::rows_at(task, robot, q, 0.0).unwrap();
    (r.a, r.lb)
}

/// The gaze error `a − u`, computed here from the forward kinematics.
fn gaze_error(robot: &Panda, q: &[f64], axis: Vector3<f64>, target: Vector3<f64>) -> Vector3<f64> {
    let mut pose = nalgebra::Isometry3::identity();
    let tcp = robot.frame_id("tcp").unwrap();
    robot.frame_kinematics(q, tcp, &mut pose, None).unwrap();
    (pose.rotation * axis.normalize()) - (target - pose.translation.vector).normalize()
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    /// Gaze: the rows are ∂e/∂q and the targets −Kp·e, for e = a − u.
    #[test]
    fn gaze_rows_are_the_error_jacobian(
        dq in prop::collection::vec(-0.5f64..0.5, 7),
        axis in prop::array::uniform3(-1.0f64..1.0),
        target in prop::array::uniform3(-1.0f64..1.0),
    ) {
        prop_assume!(Vector3::from(axis).norm() > 0.1);
        let panda = Panda::new();
        let q: Vec<f64> = Panda::NEUTRAL.iter().zip(&dq).map(|(a, b)| a + b).collect();
        let (ax, tg) = (Vector3::from(axis), Vector3::from(target));
        let e0 = gaze_error(&panda, &q, ax, tg);
        let mut pose = nalgebra::Isometry3::identity();
        panda.frame_kinematics(&q, panda.frame_id("tcp").unwrap(), &mut pose, None).unwrap();
        prop_assume!((tg - pose.translation.vector).norm() > 0.1);
        let mut t = Gaze::new(&panda, "tcp", axis, target, 2.0).unwrap();
        let (a, b) = update(&mut t, &panda, &q);
        for i in 0..3 {
            prop_assert!((b[i] + 2.0 * e0[i]).abs() < 1e-12);
        }
        let h = 1e-6;
        for j in 0..7 {
            let (mut qp, mut qm) = (q.clone(), q.clone());
            qp[j] += h;
            qm[j] -= h;
            let de = (gaze_error(&panda, &qp, ax, tg) - gaze_error(&panda, &qm, ax, tg)) / (2.0 * h);
            for i in 0..3 {
                prop_assert!((a[i * 7 + j] - de[i]).abs() < 1e-6, "row {} joint {}: {} vs {}", i, j, a[i * 7 + j], de[i]);
            }
        }
    }

    /// JointTargets: row k selects joint k's velocity, its target is −Kp·(q − target).
    #[test]
    fn joint_target_rows_select_their_joints(
        picks in prop::sample::subsequence((0usize..7).collect::<Vec<_>>(), 1..7),
        q in prop::collection::vec(-2.0f64..2.0, 7),
        gain in 0.1f64..5.0,
    ) {
        let panda = Panda::new();
        let targets: Vec<f64> = picks.iter().map(|j| 0.1 * *j as f64).collect();
        let mut t = JointTargets::new(&panda, &picks, &targets, gain).unwrap();
        let (a, b) = update(&mut t, &panda, &q);
        for (k, &j) in picks.iter().enumerate() {
            for c in 0..7 {
                prop_assert_eq!(a[k * 7 + c], if c == j { 1.0 } else { 0.0 });
            }
            prop_assert!((b[k] + gain * (q[j] - targets[k])).abs() < 1e-12);
        }
    }
}

/// The TCP goes to a point (priority 2) while its approach axis turns to look at another
/// (priority 3): both converge, the gaze within what the position leaves free.
#[test]
fn gaze_converges_under_a_position_goal() {
    let panda = Panda::new();
    let mut s = HierarchicalSolver::new();
    s.add_hard_task(1, Box::new(JointVelocityLimits::new(&panda, 1.0).unwrap()));
    let at = s.add_task(
        2,
        Box::new(FramePosition::new(&panda, "tcp", [0.45, 0.0, 0.35], 3.0).unwrap()),
    );
    let look = s.add_task(
        3,
        Box::new(Gaze::new(&panda, "tcp", [0.0, 0.0, 1.0], [0.7, 0.25, 0.0], 3.0).unwrap()),
    );
    let mut q = Panda::NEUTRAL.to_vec();
    for k in 0..5000 {
        let qd = s.solve(&panda, &q, k as f64 * 1e-3).unwrap().to_vec();
        for (qi, v) in q.iter_mut().zip(&qd) {
            *qi += v * 1e-3;
        }
    }
    assert!(
        s.error_norm(at).unwrap() < 1e-4,
        "position {}",
        s.error_norm(at).unwrap()
    );
    let angle = s.task_as_mut::<Gaze>(look).unwrap().angle();
    assert!(angle < 1e-3, "gaze off by {:.4} rad", angle);
}

/// JointTargets alone moves only its joints to their targets.
#[test]
fn joint_targets_converge_and_leave_the_others_alone() {
    let panda = Panda::new();
    let mut s = HierarchicalSolver::new();
    let goal = s.add_task(
        1,
        Box::new(JointTargets::new(&panda, &[1, 3], &[-0.5, -1.8], 2.0).unwrap()),
    );
    let mut q = Panda::NEUTRAL.to_vec();
    for k in 0..4000 {
        let qd = s.solve(&panda, &q, k as f64 * 1e-3).unwrap().to_vec();
        for (qi, v) in q.iter_mut().zip(&qd) {
            *qi += v * 1e-3;
        }
    }
    assert!(s.error_norm(goal).unwrap() < 1e-3);
    for j in [0, 2, 4, 5, 6] {
        assert!((q[j] - Panda::NEUTRAL[j]).abs() < 1e-9, "joint {j} moved");
    }
}

#[test]
fn bad_parameters_name_themselves() {
    let panda = Panda::new();
    let e = Gaze::new(&panda, "tcp", [0.0; 3], [1.0, 0.0, 0.0], 1.0)
        .err()
        .unwrap();
    assert!(e.to_string().contains("axis"), "{e}");
    let e = Gaze::new(&panda, "tcp", [0.0, 0.0, 1.0], [f64::NAN, 0.0, 0.0], 1.0)
        .err()
        .unwrap();
    assert!(e.to_string().contains("target"), "{e}");
    let e = Gaze::new(&panda, "eye", [0.0, 0.0, 1.0], [1.0, 0.0, 0.0], 1.0)
        .err()
        .unwrap();
    assert!(e.to_string().contains("eye"), "{e}");
    for (joints, targets, name) in [
        (&[7usize][..], &[0.0][..], "joints"),
        (&[1, 1][..], &[0.0, 0.0][..], "joints"),
        (&[1][..], &[0.0, 1.0][..], "targets"),
        (&[][..], &[][..], "targets"),
        (&[2][..], &[f64::INFINITY][..], "targets"),
    ] {
        let e = JointTargets::new(&panda, joints, targets, 1.0)
            .err()
            .unwrap();
        assert!(e.to_string().contains(name), "{name}: {e}");
    }
    sot_motion::link();
    let reg = sot_core::registry::Registry::with_linked();
    let ty = reg.task_type("JointTargets").unwrap();
    let mut p = sot_core::registry::Params::default();
    p.set("joints", sot_core::registry::ParamValue::Vector(vec![1.5]));
    p.set("targets", sot_core::registry::ParamValue::Vector(vec![0.0]));
    let e = (ty.build)(&p, &panda, 1.0).err().unwrap();
    assert!(e.to_string().contains("joint index"), "{e}");
    assert!(reg.task_type("Gaze").is_some());
}
