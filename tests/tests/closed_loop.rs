//! Closed loop at dt = 1 ms on the kinematic Panda: q ← clamp(q + qdot·dt).
#![allow(clippy::unwrap_used)] // a failed unwrap is a failed test

use sot_core::tasks::{
    FramePlane, FramePosition, JointPositionLimits, JointVelocityLimits, Posture,
};
use sot_core::{HierarchicalSolver, RobotModel, TaskId};
use sot_panda::Panda;

const DT: f64 = 1e-3;

struct Loop {
    panda: Panda,
    solver: HierarchicalSolver,
    q: Vec<f64>,
    goal: TaskId,
}

impl Loop {
    fn new(goal: [f64; 3]) -> Self {
        let panda = Panda::new();
        let mut solver = HierarchicalSolver::new();
        solver.add_hard_task(1, Box::new(JointVelocityLimits::new(&panda, 1.0).unwrap()));
        solver.add_task(
            1,
            Box::new(JointPositionLimits::new(&panda, 0.05, 5.0).unwrap()),
        );
        solver.add_task(
            1,
            Box::new(FramePlane::z_min(&panda, "tcp", 0.0, 5.0).unwrap()),
        );
        let goal = solver.add_task(
            2,
            Box::new(FramePosition::new(&panda, "tcp", goal, 5.0).unwrap()),
        );
        solver.add_task(
            3,
            Box::new(Posture::new(Panda::NEUTRAL.to_vec(), 1.0).unwrap()),
        );
        Self {
            panda,
            solver,
            q: Panda::NEUTRAL.to_vec(),
            goal,
        }
    }

    fn tcp(&self) -> nalgebra::Vector3<f64> {
        let mut t = nalgebra::Isometry3::identity();
        self.panda
            .frame_kinematics(&self.q, 8, &mut t, None)
            .unwrap();
        t.translation.vector
    }

    /// One cycle; returns the TCP position after the step.
    fn step(&mut self, k: usize) -> nalgebra::Vector3<f64> {
        let qdot = self
            .solver
            .solve(&self.panda, &self.q, k as f64 * DT)
            .unwrap();
        let lim = self.panda.limits();
        for (i, (q, v)) in self.q.iter_mut().zip(qdot).enumerate() {
            *q = (*q + v * DT).clamp(lim.q_min[i], lim.q_max[i]);
        }
        self.tcp()
    }
}

#[test]
fn tcp_reaches_a_goal_in_front_to_one_millimetre() {
    let goal = nalgebra::Vector3::new(0.6, 0.1, 0.35);
    let mut l = Loop::new(goal.into());
    let start = (l.tcp() - goal).norm();
    assert!(start > 0.1, "the goal is {start} m away");
    let mut reached = None;
    for k in 0..4000 {
        let p = l.step(k);
        if reached.is_none() && (p - goal).norm() < 1e-3 {
            reached = Some(k);
        }
    }
    let end = (l.tcp() - goal).norm();
    assert!(reached.is_some(), "never within 1 mm; final error {end}");
    assert!(end < 1e-3, "final error {end}");
    assert!((l.solver.error_norm(l.goal).unwrap() - end).abs() < 1e-4);
}

#[test]
fn goal_under_the_table_settles_on_the_plane_without_crossing_it() {
    let goal = nalgebra::Vector3::new(0.5, 0.0, -0.1);
    let mut l = Loop::new(goal.into());
    let mut lowest = f64::INFINITY;
    for k in 0..5000 {
        lowest = lowest.min(l.step(k).z);
    }
    let p = l.tcp();
    assert!(lowest >= -1e-9, "the TCP went {lowest} m below the table");
    assert!(p.z < 1e-3, "settled at z = {}", p.z);
    assert!(
        (p.x - goal.x).abs() < 1e-3 && (p.y - goal.y).abs() < 1e-3,
        "settled at {p:?}"
    );
}
