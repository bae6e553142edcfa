//! sot-core on its own (`cargo run -p sot-only`): no behaviour tree and no XML. A Panda at
//! 1 kHz, with hard joint velocity limits and a table at priority 1, a TCP goal under the
//! table at priority 2 and a posture at priority 3. The TCP settles on the table, never below
//! it; halfway, the goal moves in place (no reallocation) and the TCP follows.

use sot_core::tasks::{
    FramePlane, FramePosition, JointPositionLimits, JointVelocityLimits, Posture,
};
use sot_core::{HierarchicalSolver, RobotModel};
use sot_panda::Panda;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let panda = Panda::new();
    let mut solver = HierarchicalSolver::new();
    solver.add_hard_task(1, Box::new(JointVelocityLimits::new(&panda, 1.0)?));
    solver.add_hard_task(1, Box::new(JointPositionLimits::new(&panda, 0.05, 5.0)?));
    let table = solver.add_task(1, Box::new(FramePlane::z_min(&panda, "tcp", 0.10, 5.0)?));
    let goal = solver.add_task(
        2,
        Box::new(FramePosition::new(&panda, "tcp", [0.5, 0.1, 0.0], 4.0)?),
    );
    solver.add_task(3, Box::new(Posture::new(Panda::NEUTRAL.to_vec(), 1.0)?));

    let tcp = panda.frame_id("tcp").ok_or("no tcp frame")?;
    let (mut pose, dt) = (nalgebra::Isometry3::identity(), 1e-3);
    let mut q = Panda::NEUTRAL.to_vec();
    let mut lowest = f64::INFINITY;
    for k in 0..4000 {
        let t = k as f64 * dt;
        if k == 2000 {
            solver
                .task_as_mut::<FramePosition>(goal)
                .ok_or("goal task")?
                .set_target([0.4, -0.2, 0.0])?;
        }
        let qdot = solver.solve(&panda, &q, t)?;
        for (qi, v) in q.iter_mut().zip(qdot) {
            *qi += v * dt;
        }
        panda.frame_kinematics(&q, tcp, &mut pose, None)?;
        lowest = lowest.min(pose.translation.z);
        if k % 500 == 0 {
            println!(
                "t = {t:.1} s  tcp = ({:.3}, {:.3}, {:.3})  ‖e‖ goal {:.4}  table {:.4}",
                pose.translation.x,
                pose.translation.y,
                pose.translation.z,
                solver.error_norm(goal).unwrap_or(f64::NAN),
                solver.error_norm(table).unwrap_or(f64::NAN),
            );
        }
    }
    let p = pose.translation.vector;
    println!(
        "final tcp ({:.4}, {:.4}, {:.4}), lowest z {lowest:.5}",
        p.x, p.y, p.z
    );
    // On the table (z = 0.10) under the moved goal, and never through it.
    let settled = (p.x - 0.4).abs() < 2e-3 && (p.y + 0.2).abs() < 2e-3 && (p.z - 0.10).abs() < 2e-3;
    if settled && lowest > 0.10 - 1e-6 {
        Ok(())
    } else {
        Err("the TCP did not settle on the table under the goal".into())
    }
}
