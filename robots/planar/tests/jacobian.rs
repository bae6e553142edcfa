//! The planar chain's Jacobians agree with finite differences, and its geometry is planar.
#![allow(clippy::unwrap_used)] // a failed unwrap is a failed test

use nalgebra::{Isometry3, Matrix6xX};
use proptest::prelude::*;
use sot_core::RobotModel;
use sot_planar::Planar;

proptest! {
    #[test]
    fn jacobian_matches_central_differences(
        q in prop::collection::vec(-3.0f64..3.0, 1..12),
        pick in 0usize..100,
    ) {
        let arm = Planar::new(q.len(), 0.3);
        let frame = pick % arm.frame_count();
        let mut t = Isometry3::identity();
        let mut jac = Matrix6xX::zeros(q.len());
        arm.frame_kinematics(&q, frame, &mut t, Some(&mut jac)).expect("fk");
        prop_assert!(t.translation.z.abs() < 1e-15);
        let h = 1e-6;
        for i in 0..q.len() {
            let (mut qp, mut qm) = (q.clone(), q.clone());
            qp[i] += h;
            qm[i] -= h;
            let (mut tp, mut tm) = (Isometry3::identity(), Isometry3::identity());
            arm.frame_kinematics(&qp, frame, &mut tp, None).expect("fk");
            arm.frame_kinematics(&qm, frame, &mut tm, None).expect("fk");
            let dv = (tp.translation.vector - tm.translation.vector) / (2.0 * h);
            let dw = (tp.rotation * tm.rotation.inverse()).scaled_axis() / (2.0 * h);
            for r in 0..3 {
                prop_assert!((jac[(r, i)] - dv[r]).abs() < 1e-7);
                prop_assert!((jac[(3 + r, i)] - dw[r]).abs() < 1e-7);
            }
        }
    }
}

#[test]
fn tip_of_a_straight_chain_is_at_its_length() {
    let arm = Planar::new(4, 0.25);
    let mut t = Isometry3::identity();
    arm.frame_kinematics(&[0.0; 4], arm.frame_id("tip").unwrap(), &mut t, None)
        .unwrap();
    assert!((t.translation.x - 1.0).abs() < 1e-12);
    arm.frame_kinematics(&[0.0; 4], arm.frame_id("link1").unwrap(), &mut t, None)
        .unwrap();
    assert!(
        t.translation.vector.norm() < 1e-12,
        "joint 1 sits at the base"
    );
}
