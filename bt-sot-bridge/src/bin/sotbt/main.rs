//! `sotbt`: run a behaviour tree on the Stack-of-Tasks controller, serve a simulated robot
//! over Zenoh, run the paper's experiment, solve a stack, benchmark.
//!
//! One module per subcommand, each with its arguments and their checks (`run`, `serve`,
//! `experiment`, `solve`, `bench`, `models` for `models` and `scene`); `common` holds what
//! several share. `main` only parses and dispatches. The crate root re-exports what every
//! module uses (and the output macros below), so a module starts with `use crate::*;`.

pub(crate) use std::io::{Read, Write};
pub(crate) use std::process::ExitCode;
pub(crate) use std::sync::Arc;
pub(crate) use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};

pub(crate) use clap::{Parser, Subcommand, ValueEnum};
pub(crate) use sot_core::qp::{ActiveSetBackend, ClarabelBackend};
pub(crate) use sot_core::spec::StackSpec;
pub(crate) use sot_core::{HierarchicalSolver, RobotModel};
pub(crate) use sot_panda::Panda;

/// Set by the commands that drive no robot (`bench`, `solve`, `models`, `scene`,
/// `experiment`): once stdout is closed, they have nothing left to do and exit 0.
pub(crate) static QUIT_ON_CLOSED_STDOUT: AtomicBool = AtomicBool::new(false);

/// What a failed write to stdout means: `sotbt run | head -1` must go on (the robot is still
/// stopped properly and the files are still written); the other commands just stop.
pub(crate) fn stdout_failed(e: &std::io::Error) {
    if e.kind() == std::io::ErrorKind::BrokenPipe && QUIT_ON_CLOSED_STDOUT.load(Ordering::Relaxed) {
        std::process::exit(0);
    }
}

/// Writes a line to stdout. A closed pipe is not a panic (see [`stdout_failed`]).
macro_rules! say {
    ($($arg:tt)*) => {{
        if let Err(e) = writeln!(std::io::stdout(), $($arg)*) {
            stdout_failed(&e);
        }
    }};
}

/// [`say!`] without the newline.
macro_rules! say_raw {
    ($($arg:tt)*) => {{
        if let Err(e) = write!(std::io::stdout(), $($arg)*) {
            stdout_failed(&e);
        }
    }};
}

/// A line on stderr, ignoring a closed stderr.
macro_rules! warn {
    ($($arg:tt)*) => {{
        let _ = writeln!(std::io::stderr(), $($arg)*);
    }};
}

/// Exit codes (also in `--help` and README).
pub(crate) mod code {
    /// The tree ended in SUCCESS, or a command other than `run` did its job.
    pub const SUCCESS: u8 = 0;
    /// The tree ended in FAILURE.
    pub const FAILURE: u8 = 1;
    /// Bad input (arguments, files, a tree that does not load) or an error during the run.
    pub const ERROR: u8 = 2;
    /// The time limit came while the tree was still RUNNING.
    pub const RUNNING: u8 = 3;
    /// Stopped by SIGINT (130) or SIGTERM (143), as 128 + the signal number.
    pub const SIGNAL_BASE: u8 = 128;
}

pub(crate) const EXIT_CODES: &str = "Exit codes:
  0    the tree ended in SUCCESS (run), or the command did its job
  1    the tree ended in FAILURE (the failing nodes and why are printed)
  2    bad input or an error (a file, an argument, a tree that does not load)
  3    the time limit (--duration) came while the tree was still RUNNING
  130  stopped by SIGINT (Ctrl-C); 143: by SIGTERM. The robot was commanded zero
       velocity, the tree halted, and every output file written. A second signal exits
       at once.";

#[derive(Parser)]
#[command(
    name = "sotbt",
    version,
    about = "Stack-of-Tasks control driven by behaviour trees",
    after_help = EXIT_CODES
)]
pub(crate) struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Clone, Copy, ValueEnum)]
pub(crate) enum Backend {
    /// The native dense active-set solver (allocation-free; the default).
    Native,
    /// The Clarabel interior-point solver (a robust reference; slower).
    Clarabel,
}

#[derive(Clone, Copy, PartialEq, ValueEnum)]
pub(crate) enum SimKind {
    /// A kinematic robot: integrates the commanded joint velocities within the limits.
    Kinematic,
    /// The physics world (sot-sim).
    Physics,
}

#[derive(Clone, Copy, PartialEq, ValueEnum)]
pub(crate) enum Which {
    /// Table I: 5 fixed positions × 10 trials.
    Robustness,
    /// Table II: the cube moved while the arm approaches.
    Local,
    /// Table II: the cube carried anywhere on the table during the grasp, transport or push.
    Global,
    /// All three.
    All,
    /// The robustness protocol on each of a set of generated scene variants (ramps from 10°
    /// to 25°, feet moved and turned, other platforms), a table per variant.
    Scenes,
}

/// The camera model on the command line.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub(crate) enum CameraArg {
    /// Depth-dependent, anisotropic, correlated noise, per-trial bias, bursts, dropouts.
    Realistic,
    /// Independent isotropic Gaussian noise per frame, single-frame outliers.
    Ideal,
}

#[derive(Subcommand)]
enum Command {
    /// Run a behaviour tree that drives the Stack-of-Tasks controller on a simulated robot.
    ///
    /// With no TREE, runs the paper's framework example (embedded): a Panda visits two
    /// points while avoiding the table and a wall. It prints every phase (the BT statuses and
    /// the table of active tasks), writes a .btlog for Groot2, a CSV and an SVG plot of ‖e‖
    /// per task, and ends with a one-line summary.
    ///
    /// Example: sotbt run examples/framework-example/tree.xml --out out/
    Run(run::RunArgs),
    /// Expose a simulated Panda over Zenoh, as a robot in another process or on another
    /// machine would be: joint states (sensor_msgs/JointState) out at the control rate,
    /// velocity commands (std_msgs/Float64MultiArray) in, and with `--sim physics` the
    /// camera's cube pose (geometry_msgs/PoseStamped) and the Franka Hand (gripper commands
    /// in, finger joints out). With no command for `command_timeout_ms` (50 ms) the robot
    /// stops. Ends on SIGINT/SIGTERM (exit 130/143) or after --duration (0), with a summary
    /// line (and, for the physics world, where the cube truly ended). Needs the `zenoh`
    /// feature.
    ///
    /// Example: sotbt serve --sim kinematic   (then, elsewhere: sotbt run --robot zenoh)
    Serve(serve::ServeArgs),
    /// List the ROS 2 graph as rmw_zenoh peers see it (`ros2 node list` and `ros2 topic
    /// list -t` with the publishers and subscribers of each topic), from the liveliness
    /// tokens on the link of --config: what to check first when nothing arrives. Needs the
    /// `zenoh` feature.
    ///
    /// Example: sotbt ros-graph --config examples/link/ros2-controller.json
    RosGraph(graph::GraphArgs),
    /// Solve one hierarchical QP (for the Panda, or --robot) and print {"qdot",
    /// "residual_norms", "slacks"}. A task may say `"hard": true` (no slack).
    ///
    /// Example: sotbt solve --q '[0,-0.785,0,-2.356,0,1.571,0.785]' --tasks stack.json
    Solve(solve::SolveArgs),
    /// Run the paper's experiment on the physics world: pick the cube, place it at the ramp's
    /// foot, push it onto the platform (examples/pick-place-push/tree.xml), under the
    /// robustness protocol (5 positions × 10 trials), the local disturbance (the cube moved
    /// while the arm reaches for it) or the global one (moved away during the push).
    ///
    /// Prints the paper's Tables I and II beside the measured ones, and writes trials.csv,
    /// summary.json and the .btlog of every failed trial to --out.
    ///
    /// trials.csv gets each trial's row as the trial ends. SIGINT or SIGTERM starts no new
    /// trial, lets those under way finish, prints and writes the tables and the summary of the
    /// finished ones, and exits 130 or 143 (a second signal exits at once).
    ///
    /// Example: sotbt experiment all --seed 1
    Experiment(experiment::ExperimentArgs),
    /// Draw the physics world (side, front and top views, from the scene and the robot's
    /// colliders) as SVG.
    ///
    /// Example: sotbt scene --out scene.svg
    Scene(models::SceneArgs),
    /// Print the TreeNodesModel XML of every node `sotbt run` knows (built-ins and SoT nodes,
    /// and those of the plugins given), for Groot2.
    Models(models::ModelsArgs),
    /// Time the full control cycle (FK, Jacobians, task rows, cascade) and print median and p99.
    Bench(bench::BenchArgs),
    /// Turn a recording (`sotbt run --mcap FILE`) into one self-contained HTML page: the arm,
    /// the scene, the cube's truth and estimate and the goals in 3D, a timeline with
    /// play/pause, the active tasks and BT nodes at the cursor, and the ‖e‖ plot. It opens
    /// from a file:// URL, with no server and no network.
    ///
    /// Example: sotbt replay out/run.mcap --html out/replay.html
    Replay(replay::ReplayArgs),
}

mod bench;
mod common;
mod experiment;
mod figures;
mod graph;
mod hqp_bench;
mod models;
mod replay;
mod run;
mod serve;
mod solve;

fn main() -> ExitCode {
    // Keep the linked task-type crates: their registrations are found through `inventory`.
    bt_sot_bridge::link_types();
    let cli = Cli::parse();
    QUIT_ON_CLOSED_STDOUT.store(!matches!(cli.command, Command::Run(_)), Ordering::Relaxed);
    let result = match cli.command {
        Command::Run(a) => run::command(a),
        Command::Serve(a) => serve::command(a),
        Command::RosGraph(a) => graph::command(a),
        Command::Solve(a) => solve::command(a),
        Command::Experiment(a) => experiment::command(a),
        Command::Scene(a) => models::scene_command(a),
        Command::Models(a) => models::models_command(a),
        Command::Bench(a) => bench::command(a),
        Command::Replay(a) => replay::command(a),
    };
    match result {
        Ok(c) => ExitCode::from(c),
        Err(msg) => {
            warn!("sotbt: {msg}");
            ExitCode::from(code::ERROR)
        }
    }
}
