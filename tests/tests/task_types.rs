//! Closed loop at 1 ms for the task types: motion tasks alone converge; constraints hold while
//! a lower-priority goal pulls across them.
#![allow(clippy::unwrap_used)] // a failed unwrap is a failed test

use nalgebra::Isometry3;
use sot_core::tasks::{
    FrameLine, FrameOrientation, FramePose, FramePosition, JointVelocityLimits, Posture,
};
use sot_core::{HierarchicalSolver, RobotModel, Task};
use sot_geometry::LinkShape;
use sot_geometry::link_plane::LinkPlane;
use sot_panda::Panda;

const Q_GOAL: [f64; 7] = [0.3, -0.5, 0.2, -2.0, 0.1, 1.8, 0.6];

fn pose_at(q: &[f64], frame: &str) -> Isometry3<f64> {
    let p = Panda::new();
    let mut t = Isometry3::identity();
    p.frame_kinematics(q, p.frame_id(frame).unwrap(), &mut t, None)
        .unwrap();
    t
}

/// Runs `secs` of closed loop; returns the final q and the worst value of `watch` over cycles.
fn run(
    tasks: Vec<(u32, Box<dyn Task>)>,
    secs: f64,
    mut watch: impl FnMut(&[f64]) -> f64,
) -> (Vec<f64>, f64) {
    let panda = Panda::new();
    let mut s = HierarchicalSolver::new();
    s.add_hard_task(1, Box::new(JointVelocityLimits::new(&panda, 1.0).unwrap()));
    for (p, t) in tasks {
        s.add_task(p, t);
    }
    let mut q = Panda::NEUTRAL.to_vec();
    let lim = panda.limits().clone();
    let mut worst = f64::NEG_INFINITY;
    for k in 0..(secs * 1000.0) as usize {
        let qd = s.solve(&panda, &q, k as f64 * 1e-3).unwrap().to_vec();
        for i in 0..7 {
            q[i] = (q[i] + qd[i] * 1e-3).clamp(lim.q_min[i], lim.q_max[i]);
        }
        worst = worst.max(watch(&q));
    }
    (q, worst)
}

#[test]
fn motion_tasks_alone_converge() {
    let panda = Panda::new();
    let goal = pose_at(&Q_GOAL, "tcp");
    let r = goal.rotation.into_inner().coords;
    let wxyz = [r.w, r.x, r.y, r.z];
    let p = goal.translation.vector;
    let cases: Vec<(&str, Box<dyn Task>)> = vec![
        (
            "position",
            Box::new(FramePosition::new(&panda, "tcp", [p.x, p.y, p.z], 5.0).unwrap()),
        ),
        (
            "orientation",
            Box::new(FrameOrientation::new(&panda, "tcp", wxyz, 5.0).unwrap()),
        ),
        (
            "pose",
            Box::new(FramePose::new(&panda, "tcp", [p.x, p.y, p.z], wxyz, 5.0).unwrap()),
        ),
        (
            "posture",
            Box::new(Posture::new(Q_GOAL.to_vec(), 5.0).unwrap()),
        ),
    ];
    for (name, task) in cases {
        let (q, _) = run(vec![(2, task)], 4.0, |_| 0.0);
        let t = pose_at(&q, "tcp");
        let err = match name {
            "position" => (t.translation.vector - p).norm(),
            "orientation" => (goal.rotation * t.rotation.inverse()).angle(),
            "pose" => {
                (t.translation.vector - p).norm() + (goal.rotation * t.rotation.inverse()).angle()
            }
            _ => q
                .iter()
                .zip(Q_GOAL)
                .map(|(a, b)| (a - b).abs())
                .fold(0.0, f64::max),
        };
        assert!(err < 1e-4, "{name} did not converge: error {err}");
    }
}

#[test]
fn line_holds_while_a_goal_pulls_off_it() {
    let panda = Panda::new();
    let start = pose_at(&Panda::NEUTRAL, "tcp").translation.vector;
    let line = FrameLine::new(&panda, "tcp", start.into(), [1.0, 0.0, 0.0], 5.0).unwrap();
    let goal =
        FramePosition::new(&panda, "tcp", [start.x + 0.15, start.y + 0.2, start.z], 3.0).unwrap();
    let (q, worst) = run(vec![(2, Box::new(line)), (3, Box::new(goal))], 3.0, |q| {
        let p = pose_at(q, "tcp").translation.vector;
        ((p.y - start.y).powi(2) + (p.z - start.z).powi(2)).sqrt()
    });
    // The task holds the line at the velocity level; integrating the joints with 1 ms Euler
    // steps bends the path by the second-order term, which the gain then pulls back.
    assert!(worst < 5e-5, "the TCP left the line by {worst} m");
    let p = pose_at(&q, "tcp").translation.vector;
    assert!(
        (p.x - (start.x + 0.15)).abs() < 1e-3,
        "it moved along the line to the goal's x: {}",
        p.x
    );
}

#[test]
fn link_plane_holds_while_a_goal_pulls_the_hand_down() {
    let panda = Panda::new();
    let sphere = LinkShape::new(0.06, 0.0, [0.0, 0.0, 0.0]).unwrap();
    let floor = 0.20;
    let keep = LinkPlane::new(&panda, "flange", sphere, [0.0, 0.0, 1.0], floor, 5.0).unwrap();
    let goal = FramePosition::new(&panda, "tcp", [0.5, 0.0, 0.05], 3.0).unwrap();
    let (q, worst) = run(vec![(1, Box::new(keep)), (2, Box::new(goal))], 4.0, |q| {
        floor + 0.06 - pose_at(q, "flange").translation.z
    });
    assert!(worst <= 1e-6, "the sphere went {worst} m through the plane");
    let z = pose_at(&q, "flange").translation.z;
    assert!(
        (z - (floor + 0.06)).abs() < 2e-3,
        "it settled on the plane: z = {z}"
    );
}
