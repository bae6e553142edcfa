//! The geometric task types: rows against finite differences, constraints in closed loop, the
//! registry, and bad parameters.
#![allow(clippy::unwrap_used)] // a failed unwrap is a failed test

use proptest::prelude::*;
use sot_core::tasks::{FramePosition, JointVelocityLimits};
use sot_core::{HierarchicalSolver, KinematicsCache, RobotModel, Task, TaskContext, TaskRows};
use sot_geometry::LinkShape;
use sot_geometry::distance::Distance;
use sot_geometry::link_plane::LinkPlane;
use sot_panda::Panda;

/// (row A, upper bound, signed distance) of a one-row task at q.
fn row(task: &mut dyn Task, robot: &dyn RobotModel, q: &[f64]) -> (Vec<f64>, f64) {
    let (mut a, mut lb, mut ub) = (vec![0.0; 7], vec![0.0], vec![0.0]);
    let mut kin = KinematicsCache::new(robot);
    kin.reset(q);
    let mut ctx = TaskContext {
        q,
        time: 0.0,
        robot,
        kinematics: &mut kin,
    };
    task.update(&mut ctx, &mut TaskRows::new(&mut a, &mut lb, &mut ub, 7))
        .unwrap();
    (a, ub[0])
}

fn capsule() -> LinkShape {
    LinkShape::new(0.04, 0.05, [0.0, 0.0, -0.05]).unwrap()
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    /// Distance: the row is −∂d/∂q, checked by central differences of the signed distance.
    #[test]
    fn distance_row_is_minus_the_distance_gradient(
        dq in prop::collection::vec(-0.4f64..0.4, 7),
        cx in 0.45f64..0.7,
    ) {
        let panda = Panda::new();
        let q: Vec<f64> = Panda::NEUTRAL.iter().zip(&dq).map(|(a, b)| a + b).collect();
        let mk = || Distance::new(&panda, "flange", capsule(), [cx, 0.1, 0.3], [0.05, 0.1, 0.1], 0.02, 2.0, 1.0).unwrap();
        let mut t = mk();
        let (a, _) = row(&mut t, &panda, &q);
        let d0 = t.distance();
        prop_assume!(d0.is_finite() && d0 > 0.01);
        // parry's box-capsule distance is iterative (GJK, about 1e-8 accurate): a wide step
        // keeps that noise out of the difference quotient, at an O(h²) curvature cost.
        let h = 1e-3;
        for j in 0..7 {
            let (mut qp, mut qm) = (q.clone(), q.clone());
            qp[j] += h;
            qm[j] -= h;
            let (mut tp, mut tm) = (mk(), mk());
            row(&mut tp, &panda, &qp);
            row(&mut tm, &panda, &qm);
            let grad = (tp.distance() - tm.distance()) / (2.0 * h);
            prop_assert!((a[j] + grad).abs() < 1e-4, "joint {}: row {} vs −∂d/∂q {}", j, a[j], -grad);
        }
    }

    /// LinkPlane: the row is −∂d/∂q and the bound is Kp·d.
    #[test]
    fn link_plane_row_is_minus_the_distance_gradient(dq in prop::collection::vec(-0.4f64..0.4, 7)) {
        let panda = Panda::new();
        let q: Vec<f64> = Panda::NEUTRAL.iter().zip(&dq).map(|(a, b)| a + b).collect();
        let mk = || LinkPlane::new(&panda, "flange", capsule(), [0.0, 0.3, 1.0], 0.05, 2.0).unwrap();
        let mut t = mk();
        let (a, ub) = row(&mut t, &panda, &q);
        prop_assert!((ub - 2.0 * t.distance()).abs() < 1e-12);
        let h = 1e-6;
        for j in 0..7 {
            let (mut qp, mut qm) = (q.clone(), q.clone());
            qp[j] += h;
            qm[j] -= h;
            let (mut tp, mut tm) = (mk(), mk());
            row(&mut tp, &panda, &qp);
            row(&mut tm, &panda, &qm);
            let grad = (tp.distance() - tm.distance()) / (2.0 * h);
            // The witness end may switch exactly at a tie; away from it the derivative matches.
            prop_assume!((tp.distance() - tm.distance()).abs() < 1e-3);
            prop_assert!((a[j] + grad).abs() < 1e-5);
        }
    }
}

/// A capsule on the hand keeps d_min from a box while a lower-priority goal pulls it into
/// the box.
#[test]
fn distance_constraint_holds_against_a_goal_inside_the_box() {
    let panda = Panda::new();
    let mut s = HierarchicalSolver::new();
    s.add_hard_task(1, Box::new(JointVelocityLimits::new(&panda, 1.0).unwrap()));
    let d_min = 0.03;
    let centre = [0.55, 0.0, 0.25];
    s.add_task(
        1,
        Box::new(
            Distance::new(
                &panda,
                "flange",
                capsule(),
                centre,
                [0.08, 0.08, 0.08],
                d_min,
                0.5,
                5.0,
            )
            .unwrap(),
        ),
    );
    s.add_task(
        2,
        Box::new(FramePosition::new(&panda, "tcp", centre, 3.0).unwrap()),
    );
    let mut q = Panda::NEUTRAL.to_vec();
    let lim = panda.limits().clone();
    let mut probe = Distance::new(
        &panda,
        "flange",
        capsule(),
        centre,
        [0.08, 0.08, 0.08],
        d_min,
        5.0,
        1.0,
    )
    .unwrap();
    let mut closest = f64::INFINITY;
    for k in 0..4000 {
        let qd = s.solve(&panda, &q, k as f64 * 1e-3).unwrap().to_vec();
        for i in 0..7 {
            q[i] = (q[i] + qd[i] * 1e-3).clamp(lim.q_min[i], lim.q_max[i]);
        }
        row(&mut probe, &panda, &q);
        closest = closest.min(probe.distance());
    }
    assert!(
        closest >= d_min - 1e-3,
        "the capsule came within {closest} m of the box"
    );
    assert!(
        closest <= d_min + 5e-3,
        "the goal did pull it close: {closest}"
    );
}

#[test]
fn linking_registers_the_geometry_types() {
    sot_geometry::link();
    let reg = sot_core::registry::Registry::with_linked();
    for name in ["LinkPlane", "Distance"] {
        let t = reg
            .task_type(name)
            .unwrap_or_else(|| panic!("{name} is not registered"));
        assert_eq!(t.kind, sot_core::TaskKind::Constraint);
    }
}

#[test]
fn bad_parameters_name_the_parameter() {
    let panda = Panda::new();
    let e = LinkShape::new(-0.1, 0.0, [0.0; 3]).unwrap_err();
    assert!(e.to_string().contains("radius"), "{e}");
    let e = LinkPlane::new(&panda, "flange", capsule(), [0.0; 3], 0.0, 1.0).unwrap_err();
    assert!(e.to_string().contains("normal"), "{e}");
    let e = Distance::new(
        &panda,
        "wrist",
        capsule(),
        [0.5; 3],
        [0.1; 3],
        0.02,
        0.5,
        1.0,
    )
    .unwrap_err();
    assert!(e.to_string().contains("wrist"), "{e}");
    let e = Distance::new(
        &panda,
        "flange",
        capsule(),
        [0.5; 3],
        [0.1, 0.0, 0.1],
        0.02,
        0.5,
        1.0,
    )
    .unwrap_err();
    assert!(e.to_string().contains("half_extents"), "{e}");
}
