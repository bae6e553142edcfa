//! `sotbt solve`: one hierarchical solve of a task stack, printed.

use crate::common::*;
use crate::*;

/// The arguments of `sotbt solve`.
#[derive(clap::Args)]
pub(crate) struct SolveArgs {
    /// Joint configuration: one number per joint of the robot (7 for the Panda), as a JSON
    /// array or `q1;q2;...`.
    #[arg(long, allow_hyphen_values = true)]
    pub(crate) q: String,
    /// Task-stack JSON file (for example examples/stacks/panda-nominal.json; the format is
    /// in README, "sotbt solve"), or `-` for standard input.
    #[arg(long)]
    pub(crate) tasks: String,
    /// QP backend.
    #[arg(long, value_enum, default_value = "native")]
    pub(crate) backend: Backend,
    /// Robot model, as for `sotbt run`: `panda`, or `TYPE:ARG` (for example
    /// `urdf:arm.urdf;base_link;tool0`).
    #[arg(long, default_value = "panda")]
    pub(crate) robot: String,
    /// Load robot types from a plugin shared library (repeatable).
    #[arg(long = "plugin", value_name = "PATH")]
    pub(crate) plugins: Vec<std::path::PathBuf>,
}

/// `sotbt solve`.
pub(crate) fn command(a: SolveArgs) -> Result<u8, String> {
    solve(&a.q, &a.tasks, a.backend, &a.robot, &a.plugins).map(|()| code::SUCCESS)
}

pub(crate) fn solve(
    q: &str,
    tasks: &str,
    backend: Backend,
    robot_spec: &str,
    plugins: &[std::path::PathBuf],
) -> Result<(), String> {
    let mut registry = sot_core::registry::Registry::with_linked();
    for p in plugins {
        registry.load_plugin(p).map_err(|e| e.to_string())?;
    }
    let (robot, _) = robot_and_q0(&registry, robot_spec, None)?;
    let q = joint_list(q).map_err(|e| format!("--q {q}: {e}"))?;
    if q.len() != robot.dof() {
        return Err(format!(
            "--q: {} values, but {} has {} joints",
            q.len(),
            robot.name(),
            robot.dof()
        ));
    }
    let text = if tasks == "-" {
        let mut s = String::new();
        std::io::stdin()
            .take(sot_core::files::CONFIG_MAX_BYTES)
            .read_to_string(&mut s)
            .map_err(|e| format!("stdin: {e}"))?;
        s
    } else {
        sot_core::files::read_text(
            std::path::Path::new(tasks),
            sot_core::files::CONFIG_MAX_BYTES,
        )
        .map_err(|e| format!("{tasks}: {e}"))?
    };
    let source = if tasks == "-" { "<stdin>" } else { tasks };
    let spec = StackSpec::parse(&text).map_err(|e| format!("{source}: {e}"))?;
    let robot = &*robot;
    let json = match backend {
        Backend::Native => solve_with(spec.solver(robot, ActiveSetBackend::default()), robot, &q),
        Backend::Clarabel => solve_with(spec.solver(robot, ClarabelBackend::default()), robot, &q),
    }
    .map_err(|e| format!("{source}: {e}"))?;
    say!("{json}");
    Ok(())
}

pub(crate) fn solve_with<B: sot_core::qp::QpBackend>(
    solver: Result<HierarchicalSolver<B>, sot_core::spec::SpecError>,
    robot: &dyn RobotModel,
    q: &[f64],
) -> Result<serde_json::Value, String> {
    let mut solver = solver.map_err(|e| e.to_string())?;
    let qdot = solver
        .solve(robot, q, 0.0)
        .map_err(|e| e.to_string())?
        .to_vec();
    let residuals: Vec<f64> = solver.levels().map(|l| l.residual_norm).collect();
    let slacks: Vec<Vec<f64>> = solver.levels().map(|l| l.slacks.to_vec()).collect();
    Ok(serde_json::json!({
        "qdot": qdot,
        "residual_norms": residuals,
        "slacks": slacks,
    }))
}
