//! AxisCone: its row against finite differences, the cone held in closed loop against an
//! orientation goal outside it, and bad parameters.
#![allow(clippy::unwrap_used)] // a failed unwrap is a failed test

use nalgebra::{UnitQuaternion, Vector3};
use proptest::prelude::*;
use sot_core::tasks::{FrameOrientation, JointVelocityLimits};
use sot_core::{HierarchicalSolver, RobotModel};
use sot_geometry::axis_cone::AxisCone;
use sot_panda::Panda;

/// (row, upper bound) of the task at `q`.
fn update(task: &mut AxisCone, robot: &dyn RobotModel, q: &[f64]) -> (Vec<f64>, f64) {
    let r = sot_core::rows_at(task, robot, q, 0.0).unwrap();
    (r.a, r.ub[0])
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    /// The row is −∂m/∂q for the margin m = cos θ − cos angle, and the bound is Kp·m.
    #[test]
    fn row_is_minus_the_margin_gradient(
        dq in prop::collection::vec(-0.6f64..0.6, 7),
        axis in prop::array::uniform3(-1.0f64..1.0),
        direction in prop::array::uniform3(-1.0f64..1.0),
        angle in 0.05f64..3.0,
    ) {
        prop_assume!(Vector3::from(axis).norm() > 0.1 && Vector3::from(direction).norm() > 0.1);
        let panda = Panda::new();
        let q: Vec<f64> = Panda::NEUTRAL.iter().zip(&dq).map(|(a, b)| a + b).collect();
        let mk = || AxisCone::new(&panda, "tcp", axis, direction, angle, 2.0).unwrap();
        let mut t = mk();
        let (a, ub) = update(&mut t, &panda, &q);
        prop_assert!((ub - 2.0 * t.cos_margin()).abs() < 1e-12);
        let h = 1e-6;
        for j in 0..7 {
            let (mut qp, mut qm) = (q.clone(), q.clone());
            qp[j] += h;
            qm[j] -= h;
            let (mut tp, mut tm) = (mk(), mk());
            update(&mut tp, &panda, &qp);
            update(&mut tm, &panda, &qm);
            let grad = (tp.cos_margin() - tm.cos_margin()) / (2.0 * h);
            prop_assert!((a[j] + grad).abs() < 1e-7, "joint {}: row {} vs −∂m/∂q {}", j, a[j], -grad);
        }
    }
}

/// An orientation goal 40° away from "gripper down" pulls the tool out of a 15° cone; the cone
/// (priority 1) holds in every cycle, and the tool settles on its boundary.
#[test]
fn the_cone_holds_against_an_orientation_goal_outside_it() {
    let panda = Panda::new();
    let cone_angle = 15f64.to_radians();
    let mut s = HierarchicalSolver::new();
    s.add_hard_task(1, Box::new(JointVelocityLimits::new(&panda, 1.0).unwrap()));
    let cone = s.add_task(
        1,
        Box::new(
            AxisCone::new(
                &panda,
                "tcp",
                [0.0, 0.0, 1.0],
                [0.0, 0.0, -1.0],
                cone_angle,
                5.0,
            )
            .unwrap(),
        ),
    );
    // The neutral TCP orientation, turned 40° about the world x axis.
    let tcp = panda.frame_id("tcp").unwrap();
    let mut pose = nalgebra::Isometry3::identity();
    panda
        .frame_kinematics(&Panda::NEUTRAL, tcp, &mut pose, None)
        .unwrap();
    let start =
        UnitQuaternion::from_axis_angle(&Vector3::x_axis(), 40f64.to_radians()) * pose.rotation;
    let q_goal = start.quaternion();
    s.add_task(
        2,
        Box::new(
            FrameOrientation::new(&panda, "tcp", [q_goal.w, q_goal.i, q_goal.j, q_goal.k], 3.0)
                .unwrap(),
        ),
    );
    let mut q = Panda::NEUTRAL.to_vec();
    let mut worst: f64 = 0.0;
    for k in 0..3000 {
        let qd = s.solve(&panda, &q, k as f64 * 1e-3).unwrap().to_vec();
        for (qi, v) in q.iter_mut().zip(&qd) {
            *qi += v * 1e-3;
        }
        panda.frame_kinematics(&q, tcp, &mut pose, None).unwrap();
        let down = (pose.rotation * Vector3::z())
            .dot(&-Vector3::z())
            .clamp(-1.0, 1.0)
            .acos();
        worst = worst.max(down);
    }
    let t = s.task_as_mut::<AxisCone>(cone).unwrap();
    let settled = t.angle_now();
    assert!(
        worst <= cone_angle + 1e-4,
        "left the cone: {:.4}° > 15°",
        worst.to_degrees()
    );
    assert!(
        (settled - cone_angle).abs() < 2e-3,
        "not on the boundary: {:.3}°",
        settled.to_degrees()
    );
}

#[test]
fn bad_parameters_name_themselves() {
    let panda = Panda::new();
    let z = [0.0, 0.0, 1.0];
    for (axis, direction, angle, name) in [
        ([0.0; 3], z, 0.3, "axis"),
        (z, [0.0; 3], 0.3, "direction"),
        (z, [f64::NAN, 0.0, 1.0], 0.3, "direction"),
        (z, z, 0.0, "angle"),
        (z, z, std::f64::consts::PI, "angle"),
    ] {
        let e = AxisCone::new(&panda, "tcp", axis, direction, angle, 1.0)
            .err()
            .unwrap();
        assert!(e.to_string().contains(name), "{name}: {e}");
    }
    sot_geometry::link();
    let reg = sot_core::registry::Registry::with_linked();
    let ty = reg.task_type("AxisCone").unwrap();
    let e = sot_core::registry::Params::default()
        .with_defaults(ty)
        .err()
        .unwrap();
    assert!(e.to_string().contains("angle"), "{e}");
}
