//! Each built-in task's rows are the derivative of its error (finite differences).
#![allow(clippy::unwrap_used)] // a failed unwrap is a failed test

use nalgebra::{Isometry3, UnitQuaternion};
use proptest::prelude::*;
use sot_core::tasks::{FrameOrientation, FramePlane, FramePosition, Posture};
use sot_core::{RobotModel, Task};
use sot_panda::Panda;

fn rows(task: &mut dyn Task, robot: &dyn RobotModel, q: &[f64]) -> (Vec<f64>, Vec<f64>) {
    let (a, _, ub) = sot_bt_tests::rows_of(task, robot, q);
    (a, ub)
}

fn pose(robot: &dyn RobotModel, q: &[f64], frame: usize) -> Isometry3<f64> {
    let mut t = Isometry3::identity();
    robot.frame_kinematics(q, frame, &mut t, None).expect("fk");
    t
}

const FRAMES: [&str; 4] = ["tcp", "flange", "link7", "link4"];

proptest! {
    /// Position: A = ∂p/∂q and b = −Kp·(p − p*).
    #[test]
    fn position_rows_are_the_error_derivative(
        q in prop::collection::vec(-2.0f64..2.0, 7), f in 0usize..4,
        target in prop::array::uniform3(-1.0f64..1.0), gain in 0.1f64..10.0,
    ) {
        let panda = Panda::new();
        let frame = panda.frame_id(FRAMES[f]).unwrap();
        let mut t = FramePosition::new(&panda, FRAMES[f], target, gain).unwrap();
        let (a, b) = rows(&mut t, &panda, &q);
        let p = pose(&panda, &q, frame).translation.vector;
        let h = 1e-6;
        for j in 0..7 {
            let (mut qp, mut qm) = (q.clone(), q.clone());
            qp[j] += h;
            qm[j] -= h;
            let d = (pose(&panda, &qp, frame).translation.vector - pose(&panda, &qm, frame).translation.vector) / (2.0 * h);
            for r in 0..3 {
                prop_assert!((a[r * 7 + j] - d[r]).abs() < 1e-7);
            }
        }
        for r in 0..3 {
            prop_assert!((b[r] + gain * (p[r] - target[r])).abs() < 1e-12);
        }
        prop_assert!((t.error_norm() - (p - nalgebra::Vector3::from(target)).norm()).abs() < 1e-12);
    }

    /// Plane: A = −n·∂p/∂q and ub = Kp·d, with d the signed distance.
    #[test]
    fn plane_rows_are_the_distance_derivative(
        q in prop::collection::vec(-2.0f64..2.0, 7),
        normal in prop::array::uniform3(0.1f64..1.0), offset in -0.5f64..0.5, gain in 0.1f64..10.0,
    ) {
        let panda = Panda::new();
        let mut t = FramePlane::new(&panda, "tcp", normal, offset, gain).unwrap();
        let (a, ub) = rows(&mut t, &panda, &q);
        let nrm = nalgebra::Vector3::from(normal).normalize();
        let dist = |q: &[f64]| nrm.dot(&pose(&panda, q, 8).translation.vector) - offset;
        let h = 1e-6;
        for j in 0..7 {
            let (mut qp, mut qm) = (q.clone(), q.clone());
            qp[j] += h;
            qm[j] -= h;
            let dd = (dist(&qp) - dist(&qm)) / (2.0 * h);
            prop_assert!((a[j] + dd).abs() < 1e-7);
        }
        prop_assert!((ub[0] - gain * dist(&q)).abs() < 1e-12);
    }

    /// Orientation: at R* = R(q), moving q by δ changes e = log(R*·R(q+δ)ᵀ) by −J_ω·δ, and the
    /// rows are A = J_ω.
    #[test]
    fn orientation_rows_are_the_error_derivative(q in prop::collection::vec(-2.0f64..2.0, 7)) {
        let panda = Panda::new();
        let r0: UnitQuaternion<f64> = pose(&panda, &q, 8).rotation;
        let c = r0.into_inner().coords;
        let mut t = FrameOrientation::new(&panda, "tcp", [c.w, c.x, c.y, c.z], 2.0).unwrap();
        let (a, b) = rows(&mut t, &panda, &q);
        prop_assert!(b.iter().all(|v| v.abs() < 1e-9));
        let h = 1e-6;
        for j in 0..7 {
            let (mut qp, mut qm) = (q.clone(), q.clone());
            qp[j] += h;
            qm[j] -= h;
            let ep = (r0 * pose(&panda, &qp, 8).rotation.inverse()).scaled_axis();
            let em = (r0 * pose(&panda, &qm, 8).rotation.inverse()).scaled_axis();
            let de = (ep - em) / (2.0 * h);
            for r in 0..3 {
                prop_assert!((a[r * 7 + j] + de[r]).abs() < 1e-6);
            }
        }
    }

    /// Posture: A = I and b = −Kp·(q − q_ref).
    #[test]
    fn posture_rows(q in prop::collection::vec(-2.0f64..2.0, 7), qr in prop::collection::vec(-2.0f64..2.0, 7)) {
        let panda = Panda::new();
        let mut t = Posture::new(qr.clone(), 3.0).unwrap();
        let (a, b) = rows(&mut t, &panda, &q);
        for i in 0..7 {
            for j in 0..7 {
                prop_assert_eq!(a[i * 7 + j], if i == j { 1.0 } else { 0.0 });
            }
            prop_assert!((b[i] + 3.0 * (q[i] - qr[i])).abs() < 1e-12);
        }
    }
}

proptest! {
    /// Pose: its six rows are the position rows stacked on the orientation rows, and
    /// ‖e‖² is the sum of theirs.
    #[test]
    fn pose_rows_stack_position_and_orientation(
        q in prop::collection::vec(-2.0f64..2.0, 7),
        p in prop::array::uniform3(-1.0f64..1.0),
        w in prop::array::uniform4(-1.0f64..1.0),
    ) {
        prop_assume!(w.iter().map(|v| v * v).sum::<f64>() > 0.01);
        let panda = Panda::new();
        let mut pose_task = sot_core::tasks::FramePose::new(&panda, "tcp", p, w, 2.0).unwrap();
        let mut pos = FramePosition::new(&panda, "tcp", p, 2.0).unwrap();
        let mut ori = FrameOrientation::new(&panda, "tcp", w, 2.0).unwrap();
        let (a, b) = rows(&mut pose_task, &panda, &q);
        let (ap, bp) = rows(&mut pos, &panda, &q);
        let (ao, bo) = rows(&mut ori, &panda, &q);
        prop_assert_eq!(&a[..21], &ap[..]);
        prop_assert_eq!(&a[21..], &ao[..]);
        prop_assert_eq!(&b[..3], &bp[..]);
        prop_assert_eq!(&b[3..], &bo[..]);
        let e2 = pos.error_norm().powi(2) + ori.error_norm().powi(2);
        prop_assert!((pose_task.error_norm() - e2.sqrt()).abs() < 1e-12);
    }
}

proptest! {
    /// Line: A = n_i·∂p/∂q for the two normals, and ‖e‖ is the distance to the line.
    #[test]
    fn line_rows_are_the_distance_derivative(
        q in prop::collection::vec(-2.0f64..2.0, 7),
        point in prop::array::uniform3(-0.5f64..0.5),
        dir in prop::array::uniform3(0.1f64..1.0),
    ) {
        let panda = Panda::new();
        let mut t = sot_core::tasks::FrameLine::new(&panda, "tcp", point, dir, 2.0).unwrap();
        let (a, b) = rows(&mut t, &panda, &q);
        let d = nalgebra::Vector3::from(dir).normalize();
        let dist = |q: &[f64]| {
            let r = pose(&panda, q, 8).translation.vector - nalgebra::Vector3::from(point);
            r - d * d.dot(&r)
        };
        prop_assert!((t.error_norm() - dist(&q).norm()).abs() < 1e-12);
        // Each row is a unit normal of the line times J_v: its dot product with d is zero and
        // A·δq predicts the change of the normal components.
        let h = 1e-6;
        for j in 0..7 {
            let (mut qp, mut qm) = (q.clone(), q.clone());
            qp[j] += h;
            qm[j] -= h;
            let dv = (dist(&qp) - dist(&qm)) / (2.0 * h);
            let pred = a[j].powi(2) + a[7 + j].powi(2);
            prop_assert!((pred.sqrt() - dv.norm()).abs() < 1e-6);
        }
        prop_assert!(b.iter().all(|v| v.is_finite()));
    }
}
