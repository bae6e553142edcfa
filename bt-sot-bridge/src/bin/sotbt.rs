//! `sotbt`: solve a task stack, or benchmark the control cycle.

use std::io::Read;
use std::process::ExitCode;

use clap::{Parser, Subcommand, ValueEnum};
use sot_core::qp::{ActiveSetBackend, ClarabelBackend};
use sot_core::spec::StackSpec;
use sot_core::{HierarchicalSolver, RobotModel};
use sot_panda::Panda;

#[derive(Parser)]
#[command(
    name = "sotbt",
    version,
    about = "Stack-of-Tasks control driven by behaviour trees"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Clone, Copy, ValueEnum)]
enum Backend {
    /// The native dense active-set solver (allocation-free; the default).
    Native,
    /// The Clarabel interior-point solver (a robust reference; slower).
    Clarabel,
}

#[derive(Subcommand)]
enum Command {
    /// Solve one hierarchical QP for the Panda and print {"qdot", "residual_norms", "slacks"}.
    ///
    /// Example: sotbt solve --q '[0,-0.785,0,-2.356,0,1.571,0.785]' --tasks stack.json
    Solve {
        /// Joint configuration as a JSON array of 7 numbers.
        #[arg(long, allow_hyphen_values = true)]
        q: String,
        /// Task-stack JSON file (see DESIGN.md §3), or `-` for standard input.
        #[arg(long)]
        tasks: String,
        /// QP backend.
        #[arg(long, value_enum, default_value = "native")]
        backend: Backend,
    },
    /// Time the full control cycle (FK, Jacobians, task rows, cascade) and print median and p99.
    Bench {
        /// Number of random states near the neutral pose.
        #[arg(long, default_value_t = 2000)]
        states: usize,
        /// Timed passes over the states for the native backend.
        #[arg(long, default_value_t = 5)]
        passes: usize,
        /// Skip the (slow) Clarabel run.
        #[arg(long)]
        no_clarabel: bool,
    },
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Solve { q, tasks, backend } => solve(&q, &tasks, backend),
        Command::Bench {
            states,
            passes,
            no_clarabel,
        } => {
            bt_sot_bridge::bench::run_report(states.max(1), passes.max(1), !no_clarabel, |l| {
                println!("{l}")
            });
            Ok(())
        }
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(msg) => {
            eprintln!("sotbt: {msg}");
            ExitCode::FAILURE
        }
    }
}

fn solve(q: &str, tasks: &str, backend: Backend) -> Result<(), String> {
    let q: Vec<f64> = serde_json::from_str(q).map_err(|e| format!("--q: {e}"))?;
    let text = if tasks == "-" {
        let mut s = String::new();
        std::io::stdin()
            .read_to_string(&mut s)
            .map_err(|e| format!("stdin: {e}"))?;
        s
    } else {
        std::fs::read_to_string(tasks).map_err(|e| format!("{tasks}: {e}"))?
    };
    let source = if tasks == "-" { "<stdin>" } else { tasks };
    let spec = StackSpec::parse(&text).map_err(|e| format!("{source}: {e}"))?;
    let panda = Panda::new();
    let json = match backend {
        Backend::Native => run(spec.solver(&panda, ActiveSetBackend::default()), &panda, &q),
        Backend::Clarabel => run(spec.solver(&panda, ClarabelBackend::default()), &panda, &q),
    }
    .map_err(|e| format!("{source}: {e}"))?;
    println!("{json}");
    Ok(())
}

fn run<B: sot_core::qp::QpBackend>(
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
