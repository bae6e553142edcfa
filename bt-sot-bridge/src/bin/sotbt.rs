//! `sotbt`: solve a task stack, or benchmark the control cycle.

use std::io::{Read, Write};
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};

use clap::{Parser, Subcommand, ValueEnum};
use sot_core::qp::{ActiveSetBackend, ClarabelBackend};
use sot_core::spec::StackSpec;
use sot_core::{HierarchicalSolver, RobotModel};
use sot_panda::Panda;

/// Set by the commands that drive no robot (`bench`, `solve`, `models`, `scene`,
/// `experiment`): once stdout is closed, they have nothing left to do and exit 0.
static QUIT_ON_CLOSED_STDOUT: AtomicBool = AtomicBool::new(false);

/// What a failed write to stdout means: `sotbt run | head -1` must go on (the robot is still
/// stopped properly and the files are still written); the other commands just stop.
fn stdout_failed(e: &std::io::Error) {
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
mod code {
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

const EXIT_CODES: &str = "Exit codes:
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

#[derive(Clone, Copy, PartialEq, ValueEnum)]
enum SimKind {
    /// A kinematic robot: integrates the commanded joint velocities within the limits.
    Kinematic,
    /// The physics world (sot-sim).
    Physics,
}

#[derive(Clone, Copy, PartialEq, ValueEnum)]
enum Which {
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
enum CameraArg {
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
    Run {
        /// The tree (BehaviorTree.CPP v4 XML). Default: the embedded framework example.
        tree: Option<std::path::PathBuf>,
        /// Robot model: `panda`, or `TYPE:ARG` for a registered robot type, for example
        /// `urdf:arm.urdf;base_link;tool0` (a serial chain from BASE to TIP; every link of the
        /// chain is a frame the tree can name). `zenoh` or `zenoh:CONFIG`: the robot is in
        /// another process, reached over Zenoh (the model is CONFIG's `model`, the Panda by
        /// default; runs threaded, on wall time; needs the `zenoh` feature).
        #[arg(long, default_value = "panda")]
        robot: String,
        /// Start configuration, `q1;q2;...` or a JSON array, within the joint limits (default: the Panda's neutral pose, or the middle
        /// of the joint limits for other robots).
        #[arg(long)]
        q0: Option<String>,
        /// BT tick rate in Hz (lockstep: must divide the SoT rate).
        #[arg(long, default_value_t = 100.0)]
        bt_hz: f64,
        /// SoT control rate in Hz.
        #[arg(long, default_value_t = 1000.0)]
        sot_hz: f64,
        /// Stop after this many seconds (simulated, or wall time with --threaded).
        #[arg(long, default_value_t = 30.0)]
        duration: f64,
        /// Folder for the outputs (run.btlog, errors.csv, errors.svg).
        #[arg(long, default_value = "out")]
        out: std::path::PathBuf,
        /// Run the BT and the SoT on two threads in real time instead of lockstep.
        #[arg(long)]
        threaded: bool,
        /// Load task and robot types from a plugin shared library (repeatable). A name without
        /// a slash is looked for in the current directory. Loading a library runs its code:
        /// load only files you trust.
        #[arg(long = "plugin", value_name = "PATH")]
        plugins: Vec<std::path::PathBuf>,
        /// The robot driver: `kinematic` (integrates qdot; the default) or `physics` (the
        /// rapier3d-f64 world: the Panda with dynamics and torque limits, the Franka Hand,
        /// the table, ramp and cube, and the camera; Panda only).
        #[arg(long, value_enum, default_value = "kinematic")]
        sim: SimKind,
        /// Scene file for `--sim physics` (JSON; default: the embedded scene).
        #[arg(long)]
        scene: Option<std::path::PathBuf>,
        /// Seed of the physics world's camera noise.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Publish the tree to Groot2 while it runs (live view, blackboards, breakpoints):
        /// REP on PORT, PUB on PORT + 1, on every interface. Groot2's default port is 1667.
        #[arg(long, value_name = "PORT", num_args = 0..=1, default_missing_value = "1667")]
        groot2: Option<u16>,
    },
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
    Serve {
        /// The simulated robot: `kinematic` or `physics`.
        #[arg(long, value_enum, default_value = "kinematic")]
        sim: SimKind,
        /// Link settings (JSON; see README, "Running across processes and machines").
        /// Default: Zenoh's peer defaults and the standard topics.
        #[arg(long)]
        config: Option<std::path::PathBuf>,
        /// Start configuration, as for `sotbt run`.
        #[arg(long)]
        q0: Option<String>,
        /// Scene file for `--sim physics`.
        #[arg(long)]
        scene: Option<std::path::PathBuf>,
        /// Seed of the physics world's camera noise.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Stop after this many seconds (default: until SIGINT or SIGTERM).
        #[arg(long)]
        duration: Option<f64>,
    },
    /// Solve one hierarchical QP (for the Panda, or --robot) and print {"qdot",
    /// "residual_norms", "slacks"}. A task may say `"hard": true` (no slack).
    ///
    /// Example: sotbt solve --q '[0,-0.785,0,-2.356,0,1.571,0.785]' --tasks stack.json
    Solve {
        /// Joint configuration: 7 numbers, as a JSON array or `q1;q2;...`.
        #[arg(long, allow_hyphen_values = true)]
        q: String,
        /// Task-stack JSON file (for example examples/stacks/panda-nominal.json; the format is
        /// in README, "sotbt solve"), or `-` for standard input.
        #[arg(long)]
        tasks: String,
        /// QP backend.
        #[arg(long, value_enum, default_value = "native")]
        backend: Backend,
        /// Robot model, as for `sotbt run`: `panda`, or `TYPE:ARG` (for example
        /// `urdf:arm.urdf;base_link;tool0`).
        #[arg(long, default_value = "panda")]
        robot: String,
        /// Load robot types from a plugin shared library (repeatable).
        #[arg(long = "plugin", value_name = "PATH")]
        plugins: Vec<std::path::PathBuf>,
    },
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
    Experiment {
        /// robustness, local, global, all or scenes.
        #[arg(value_enum)]
        which: Which,
        /// Trials (default: 50 for robustness, 25 for local and global, 10 per scene variant).
        #[arg(long)]
        trials: Option<usize>,
        /// Seed of the whole experiment (each trial derives its own).
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Threads (default: the number of cores).
        #[arg(long)]
        jobs: Option<usize>,
        /// Scene file (JSON; default: the embedded scene). Its start positions are the
        /// robustness protocol's.
        #[arg(long)]
        scene: Option<std::path::PathBuf>,
        /// Camera model (default: the scene's, realistic in the embedded scene).
        #[arg(long, value_enum)]
        camera: Option<CameraArg>,
        /// Perception noise, mm: the realistic model's axial σ at 1.5 m (the scene's is
        /// 3.05 mm; the other σ's scale with it), or the ideal model's σ per axis. 0 is the
        /// true pose.
        #[arg(long)]
        noise_mm: Option<f64>,
        /// The realistic camera's per-trial bias: σ per axis, mm (the scene's: 1.5 lateral,
        /// 3 axial).
        #[arg(long)]
        bias_mm: Option<f64>,
        /// Feed the tree the camera's raw estimates (no filter).
        #[arg(long)]
        no_filter: bool,
        /// Where the global disturbance may put the cube: x_min,x_max,y_min,y_max (m;
        /// default: anywhere free on the table 0.30–0.72 m from the base).
        #[arg(long, value_delimiter = ',', num_args = 4)]
        disturbance_region: Option<Vec<f64>>,
        /// Run the robustness protocol at noise 0, 1, 2, …, 15 mm and print the success rate
        /// (overall and first attempt, with 95 % intervals) against the noise.
        #[arg(long)]
        sweep: bool,
        /// Re-run one trial from its seed (the `seed` column of trials.csv, or a failure
        /// line) with the protocol given and `--position`, and trace it: prints each change of
        /// the running leaves with where the cube, its estimate and the hand were, and writes
        /// the timeline every 0.1 s to `trace-…csv`, its .btlog and its storyboard.
        #[arg(long, value_name = "TRIAL_SEED")]
        trial: Option<u64>,
        /// Continue an interrupted run: the trials already in --out's trials.csv (the same
        /// command, seed and flags) are not run again, and the tables cover them all.
        #[arg(long, conflicts_with = "trial")]
        resume: bool,
        /// The start position (1–5) of the `--trial` to re-run.
        #[arg(long, default_value_t = 1, requires = "trial")]
        position: usize,
        /// BT rate, Hz.
        #[arg(long, default_value_t = 100.0)]
        bt_hz: f64,
        /// SoT rate, Hz (a multiple of 1 Hz dividing 1000: the physics step is 1 ms).
        #[arg(long, default_value_t = 1000.0)]
        sot_hz: f64,
        /// Output folder.
        #[arg(long, default_value = "out/experiment")]
        out: std::path::PathBuf,
    },
    /// Draw the physics world (side and top views, from the scene and the robot's colliders)
    /// as SVG.
    ///
    /// Example: sotbt scene --out scene.svg
    Scene {
        /// Scene file (JSON; default: the embedded scene).
        #[arg(long)]
        scene: Option<std::path::PathBuf>,
        /// Where to write the SVG.
        #[arg(long, default_value = "out/scene.svg")]
        out: std::path::PathBuf,
    },
    /// Print the TreeNodesModel XML of every node `sotbt run` knows (built-ins and SoT nodes,
    /// and those of the plugins given), for Groot2.
    Models {
        /// Load task types from a plugin shared library (repeatable).
        #[arg(long = "plugin", value_name = "PATH")]
        plugins: Vec<std::path::PathBuf>,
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
        /// Instead, time the whole loop on the physics world (the framework example in
        /// lockstep: BT, controller and a 1 ms physics step per cycle, single-threaded), and
        /// print `sim-step median_us=… p99_us=… rtf=… tracking_rms_rad=…`.
        #[arg(long)]
        sim: bool,
        /// Runs of the physics loop (with --sim).
        #[arg(long, default_value_t = 3)]
        runs: usize,
        /// Instead, time the Zenoh link over loopback TCP (a robot served in this process on
        /// its own session): command-to-state round trip and the control rate achieved, as
        /// `zenoh-loop rtt_p50_us=… rtt_p99_us=… rate_hz=… stale_stops=…`. Needs the `zenoh`
        /// feature.
        #[arg(long)]
        zenoh: bool,
    },
}

fn main() -> ExitCode {
    // Keep the linked task-type crates: their registrations are found through `inventory`.
    bt_sot_bridge::link_types();
    let cli = Cli::parse();
    QUIT_ON_CLOSED_STDOUT.store(
        !matches!(cli.command, Command::Run { .. }),
        Ordering::Relaxed,
    );
    let result = match cli.command {
        Command::Models { plugins } => models(&plugins).map(|()| code::SUCCESS),
        Command::Experiment {
            which,
            trials,
            seed,
            jobs,
            scene,
            camera,
            noise_mm,
            bias_mm,
            no_filter,
            disturbance_region,
            sweep,
            trial,
            position,
            resume,
            bt_hz,
            sot_hz,
            out,
        } => experiment(&ExperimentArgs {
            which,
            trials,
            seed,
            jobs,
            scene,
            camera,
            noise_mm,
            bias_mm,
            no_filter,
            disturbance_region,
            sweep,
            trial,
            position,
            resume,
            bt_hz,
            sot_hz,
            out,
        }),
        Command::Scene { scene, out } => draw_scene(scene.as_deref(), &out).map(|()| code::SUCCESS),
        Command::Run {
            tree,
            robot,
            q0,
            bt_hz,
            sot_hz,
            duration,
            out,
            threaded,
            plugins,
            sim,
            scene,
            seed,
            groot2,
        } => run_tree(RunArgs {
            tree: tree.as_deref(),
            robot: &robot,
            q0: q0.as_deref(),
            bt_hz,
            sot_hz,
            duration,
            out: &out,
            threaded,
            plugins: &plugins,
            sim,
            scene: scene.as_deref(),
            seed,
            groot2,
        }),
        Command::Solve {
            q,
            tasks,
            backend,
            robot,
            plugins,
        } => solve(&q, &tasks, backend, &robot, &plugins).map(|()| code::SUCCESS),
        Command::Serve {
            sim,
            config,
            q0,
            scene,
            seed,
            duration,
        } => serve(
            sim,
            config.as_deref(),
            q0.as_deref(),
            scene.as_deref(),
            seed,
            duration,
        ),
        Command::Bench { zenoh: true, .. } => bench_zenoh(),
        Command::Bench {
            sim: true, runs, ..
        } => bounded("--runs", runs, 1, 1000)
            .and_then(|()| bt_sot_bridge::bench::run_sim_report(runs, |l| say!("{l}")))
            .map(|()| code::SUCCESS),
        Command::Bench {
            states,
            passes,
            no_clarabel,
            ..
        } => bounded("--states", states, 1, 1_000_000)
            .and_then(|()| bounded("--passes", passes, 1, 10_000))
            .map(|()| {
                bt_sot_bridge::bench::run_report(states, passes, !no_clarabel, |l| say!("{l}"));
                code::SUCCESS
            }),
    };
    match result {
        Ok(c) => ExitCode::from(c),
        Err(msg) => {
            warn!("sotbt: {msg}");
            ExitCode::from(code::ERROR)
        }
    }
}

fn solve(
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
        Backend::Native => run(spec.solver(robot, ActiveSetBackend::default()), robot, &q),
        Backend::Clarabel => run(spec.solver(robot, ClarabelBackend::default()), robot, &q),
    }
    .map_err(|e| format!("{source}: {e}"))?;
    say!("{json}");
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

/// Joint values as a JSON array (`[0, -0.78, ...]`) or separated by `;` or `,`
/// (`0;-0.78;...`): `--q` and `--q0` take both.
fn joint_list(text: &str) -> Result<Vec<f64>, String> {
    let t = text.trim();
    let q: Vec<f64> = if t.starts_with('[') {
        serde_json::from_str(t).map_err(|e| format!("not a JSON array of numbers: {e}"))?
    } else {
        t.split([';', ','])
            .map(|v| {
                v.trim()
                    .parse::<f64>()
                    .map_err(|e| format!("`{}`: {e}", v.trim()))
            })
            .collect::<Result<_, _>>()?
    };
    if let Some(i) = q.iter().position(|v| !v.is_finite()) {
        return Err(format!("value {} is not finite", i + 1));
    }
    Ok(q)
}

/// The robot `spec` names (`panda`, or `TYPE:ARG` from the registry) and its start
/// configuration.
fn robot_and_q0(
    registry: &sot_core::registry::Registry,
    spec: &str,
    q0: Option<&str>,
) -> Result<(std::sync::Arc<dyn RobotModel>, Vec<f64>), String> {
    let (robot, default_q0): (std::sync::Arc<dyn RobotModel>, Option<Vec<f64>>) = if spec == "panda"
    {
        (
            std::sync::Arc::new(Panda::new()),
            Some(Panda::NEUTRAL.to_vec()),
        )
    } else {
        let (name, arg) = spec.split_once(':').unwrap_or((spec, ""));
        let ty = registry.robot_type(name).ok_or_else(|| {
            let known: Vec<&str> = registry.robot_types().iter().map(|r| r.name).collect();
            format!(
                "--robot {spec}: unknown robot type `{name}` (panda, or TYPE:ARG with TYPE one of: {})",
                known.join(", ")
            )
        })?;
        // A robot type may come from a plugin: its panic is an error, not the end.
        let built = std::panic::catch_unwind(|| (ty.build)(arg))
            .map_err(|_| format!("--robot {spec}: the builder of `{name}` panicked"))?;
        let robot = built.map_err(|e| format!("--robot {spec}: {e}"))?;
        (std::sync::Arc::from(robot), None)
    };
    let n = robot.dof();
    let q = match q0 {
        Some(text) => {
            let q = joint_list(text).map_err(|e| format!("--q0 {text}: {e}"))?;
            if q.len() != n {
                return Err(format!(
                    "--q0 {text}: {} values, but {} has {n} joints",
                    q.len(),
                    robot.name()
                ));
            }
            let l = robot.limits();
            for (i, v) in q.iter().enumerate() {
                if *v < l.q_min[i] || *v > l.q_max[i] {
                    return Err(format!(
                        "--q0 {text}: joint {} is {v}, outside its limits [{}, {}]",
                        i + 1,
                        l.q_min[i],
                        l.q_max[i]
                    ));
                }
            }
            q
        }
        None => default_q0.unwrap_or_else(|| {
            let l = robot.limits();
            l.q_min
                .iter()
                .zip(&l.q_max)
                .map(|(a, b)| {
                    if a.is_finite() && b.is_finite() {
                        0.5 * (a + b)
                    } else {
                        0.0
                    }
                })
                .collect()
        }),
    };
    Ok((robot, q))
}

/// What `sotbt run` was asked to do.
struct RunArgs<'a> {
    tree: Option<&'a std::path::Path>,
    robot: &'a str,
    q0: Option<&'a str>,
    bt_hz: f64,
    sot_hz: f64,
    duration: f64,
    out: &'a std::path::Path,
    threaded: bool,
    plugins: &'a [std::path::PathBuf],
    sim: SimKind,
    scene: Option<&'a std::path::Path>,
    seed: u64,
    groot2: Option<u16>,
}

/// A period of `1 / hz` seconds, or an error naming the flag.
fn period_of(flag: &str, hz: f64) -> Result<std::time::Duration, String> {
    std::time::Duration::try_from_secs_f64(1.0 / hz)
        .ok()
        .filter(|d| !d.is_zero())
        .ok_or_else(|| format!("{flag} {hz}: the period 1/{hz} s is not a usable duration"))
}

/// Checks the rates and the duration before anything is loaded.
fn check_rates(a: &RunArgs<'_>) -> Result<(), String> {
    for (flag, hz) in [("--bt-hz", a.bt_hz), ("--sot-hz", a.sot_hz)] {
        if !(hz.is_finite() && hz > 0.0) {
            return Err(format!("{flag} {hz}: must be a positive number of Hz"));
        }
        if hz > 100_000.0 {
            return Err(format!("{flag} {hz}: at most 100000 Hz"));
        }
        // Below these a "controller" moves the robot blind for seconds per command, and
        // a run could not end near its --duration.
        let min = if flag == "--sot-hz" { 1.0 } else { 0.01 };
        if hz < min {
            return Err(format!("{flag} {hz}: at least {min} Hz"));
        }
        period_of(flag, hz)?;
    }
    if a.duration.is_nan() || a.duration <= 0.0 {
        return Err(format!(
            "--duration {}: must be positive (inf: until the tree ends or a signal)",
            a.duration
        ));
    }
    if a.bt_hz > a.sot_hz {
        return Err(format!(
            "--bt-hz {} is above --sot-hz {}: the BT cannot tick faster than the controller",
            a.bt_hz, a.sot_hz
        ));
    }
    if !a.threaded {
        let ratio = a.sot_hz / a.bt_hz;
        if (ratio - ratio.round()).abs() > 1e-9 * ratio {
            let n = ratio.floor().max(1.0);
            return Err(format!(
                "--bt-hz {} does not divide --sot-hz {}: in lockstep the BT ticks every N-th \
                 control cycle (the nearest rates are {} and {} Hz)",
                a.bt_hz,
                a.sot_hz,
                a.sot_hz / (n + 1.0),
                a.sot_hz / n
            ));
        }
    }
    Ok(())
}

/// A count from the command line within `lo..=hi`: beyond it a run would exhaust memory or
/// never end, so it is refused before anything starts.
fn bounded(flag: &str, n: usize, lo: usize, hi: usize) -> Result<(), String> {
    if (lo..=hi).contains(&n) {
        Ok(())
    } else {
        Err(format!("{flag} {n}: must be between {lo} and {hi}"))
    }
}

/// The exit code of a command that a signal may have stopped: 128 + the signal, or success.
fn stopped_code(stop: &AtomicBool, which: &AtomicUsize) -> u8 {
    if stop.load(Ordering::Relaxed) {
        code::SIGNAL_BASE + which.load(Ordering::Relaxed) as u8
    } else {
        code::SUCCESS
    }
}

/// Sets `stop` on the first SIGINT or SIGTERM (and records which in `which`); a second one
/// exits at once with 128 + its number.
fn install_stop_handlers(stop: &Arc<AtomicBool>, which: &Arc<AtomicUsize>) -> Result<(), String> {
    use signal_hook::consts::{SIGINT, SIGTERM};
    for sig in [SIGINT, SIGTERM] {
        // Registered first, so it sees the flag as the previous signal left it.
        signal_hook::flag::register_conditional_shutdown(
            sig,
            i32::from(code::SIGNAL_BASE) + sig,
            stop.clone(),
        )
        .and_then(|_| signal_hook::flag::register_usize(sig, which.clone(), sig as usize))
        .and_then(|_| signal_hook::flag::register(sig, stop.clone()))
        .map_err(|e| format!("cannot install the signal handlers: {e}"))?;
    }
    Ok(())
}

/// A label as one `key=value` token: anything but letters, digits, `_`, `-` and `.` becomes `_`.
fn token(label: &str) -> String {
    label
        .chars()
        .map(|c| {
            if c.is_alphanumeric() || matches!(c, '_' | '-' | '.') {
                c
            } else {
                '_'
            }
        })
        .collect()
}

fn run_tree(mut a: RunArgs<'_>) -> Result<u8, String> {
    use bt_sot_bridge::example::{self, Session};
    use bt_sot_bridge::runner::{Lockstep, RunEnd, Threaded};

    let network = network_spec(a.robot)?;
    if network.is_some() {
        if a.sim != SimKind::Kinematic {
            return Err(
                "--robot zenoh drives the robot at the other end (`sotbt serve --sim …` chooses \
                 the simulation there): drop --sim (--scene then only names the scene the tree \
                 reads)"
                    .into(),
            );
        }
        if a.q0.is_some() {
            return Err("--q0 does not apply to --robot zenoh: the robot is where it is".into());
        }
        // A robot on wall time: there is no simulated clock to step in lockstep.
        a.threaded = true;
    }
    check_rates(&a)?;
    let (xml, file) = match a.tree {
        Some(p) => (
            sot_core::files::read_text(p, sot_core::files::DOCUMENT_MAX_BYTES)
                .map_err(|e| format!("{}: {e}", p.display()))?,
            p.to_owned(),
        ),
        None => (
            example::FRAMEWORK_EXAMPLE.to_owned(),
            std::path::PathBuf::from("examples/framework-example/tree.xml"),
        ),
    };
    if a.sim == SimKind::Physics && a.robot != "panda" {
        return Err(format!(
            "--sim physics simulates the Panda only, not --robot {}",
            a.robot
        ));
    }
    let mut registry = sot_core::registry::Registry::with_linked();
    for p in a.plugins {
        let info = registry.load_plugin(p).map_err(|e| e.to_string())?;
        let mut types: Vec<String> = info.task_types.iter().map(|t| (*t).to_owned()).collect();
        types.extend(info.robot_types.iter().map(|r| format!("robot {r}")));
        say!("plugin {}: {}", p.display(), types.join(", "));
    }
    let model_spec = network_model(network.as_ref()).unwrap_or(a.robot);
    let (robot, q0): (Arc<dyn RobotModel>, Vec<f64>) = robot_and_q0(&registry, model_spec, a.q0)?;
    let robot_name = robot.name().to_owned();
    let (mut session, world) = if let Some(net) = &network {
        let driver = network_connect(net, robot.dof())?;
        (
            Session::with_driver(&xml, &file, robot, driver, registry)
                .map_err(|e| unknown_node_hint(e, a.plugins))?,
            "networked (Zenoh)",
        )
    } else if a.sim == SimKind::Physics {
        let mut sc = match a.scene {
            Some(p) => sot_sim::Scene::from_file(p).map_err(|e| e.to_string())?,
            None => sot_sim::Scene::embedded(),
        };
        sc.robot.q0 = q0.clone();
        sc.check()
            .map_err(|(field, msg)| format!("--q0: {field}: {msg}"))?;
        let world = sot_sim::SimWorld::new(sc, a.seed).map_err(|e| e.to_string())?;
        (
            Session::with_driver(&xml, &file, robot, Box::new(world), registry)
                .map_err(|e| unknown_node_hint(e, a.plugins))?,
            "physics world",
        )
    } else {
        if a.scene.is_some() {
            return Err("--scene needs --sim physics".into());
        }
        (
            Session::with_registry(&xml, &file, robot, &q0, registry)
                .map_err(|e| unknown_node_hint(e, a.plugins))?,
            "simulated",
        )
    };
    // The scene's geometry on the blackboard, for trees that read it (pick-place-push): the
    // physics world's own scene, or the one the robot at the other end of the link runs.
    let tree_scene = match session
        .robot
        .as_any()
        .and_then(|x| x.downcast_ref::<sot_sim::SimWorld>())
    {
        Some(w) => w.scene().clone(),
        None => match a.scene {
            Some(p) => sot_sim::Scene::from_file(p).map_err(|e| e.to_string())?,
            None => sot_sim::Scene::embedded(),
        },
    };
    bt_sot_bridge::experiment::write_scene(&session.tree, &tree_scene);
    std::fs::create_dir_all(a.out).map_err(|e| format!("{}: {e}", a.out.display()))?;
    // Both written as the run goes: a killed run leaves them, truncated but readable.
    session.errors_csv = Some(a.out.join("errors.csv"));
    let btlog_path = a.out.join("run.btlog");
    let btlog = bt_core::log::FileLogger2::attach(&btlog_path, &mut session.tree, &session.factory)
        .map_err(|e| format!("{}: {e}", btlog_path.display()))?;
    // Lives as long as the run: Groot2 watches the tree (a breakpoint pauses the BT side
    // only; the controller keeps its last stack).
    #[cfg(feature = "groot2")]
    let _groot2 = match a.groot2 {
        Some(port) => {
            let p =
                bt_core::groot2::Groot2Publisher::attach(&mut session.tree, &session.factory, port)
                    .map_err(|e| e.to_string())?;
            say!(
                "Groot2: publishing on port {port} (and {})",
                port as u32 + 1
            );
            Some(p)
        }
        None => None,
    };
    #[cfg(not(feature = "groot2"))]
    if a.groot2.is_some() {
        return Err("--groot2: sotbt was built without the groot2 feature".into());
    }
    let stop = Arc::new(AtomicBool::new(false));
    let which = Arc::new(AtomicUsize::new(0));
    install_stop_handlers(&stop, &which)?;
    say!(
        "tree {} on the {world} {robot_name}, BT {} Hz, SoT {} Hz",
        file.display(),
        a.bt_hz,
        a.sot_hz
    );
    let sample_every = (a.sot_hz / 100.0).max(1.0) as u64;
    let (report, session) = if a.threaded {
        let cfg = Threaded {
            bt_period: Some(period_of("--bt-hz", a.bt_hz)?),
            control_period: period_of("--sot-hz", a.sot_hz)?,
            // inf, or more than a Duration holds: no limit (until the tree ends or a signal).
            max_time: std::time::Duration::try_from_secs_f64(a.duration)
                .unwrap_or(std::time::Duration::MAX),
            stop: Some(stop.clone()),
        };
        example::run_threaded_report(session, cfg, sample_every, |t, ticks| {
            // Progress on stderr every 5 s, so that stdout stays the report.
            if (t.round() as u64).is_multiple_of(5) {
                warn!("[sotbt] {t:.0} s, {ticks} BT ticks");
            }
        })?
    } else {
        let bt_every = (a.sot_hz / a.bt_hz).round().max(1.0) as usize;
        let cfg = Lockstep {
            dt: 1.0 / a.sot_hz,
            bt_every,
            max_time: a.duration,
            settle_time: 0.0,
            stop: Some(stop.clone()),
        };
        let report = example::run_with_progress(&mut session, cfg, sample_every, |t, ticks| {
            // Progress on stderr every 5 simulated seconds, so stdout stays the report.
            if (t.round() as u64).is_multiple_of(5) {
                warn!("[sotbt] {t:.0} s simulated, {ticks} BT ticks");
            }
        })?;
        (report, session)
    };
    let _ = btlog.flush();
    for (i, p) in report.phases.iter().enumerate() {
        say_raw!("{}", example::describe_phase(i, p));
    }
    let csv = a.out.join("errors.csv");
    let svg = a.out.join("errors.svg");
    std::fs::write(&svg, example::errors_svg(&report))
        .map_err(|e| format!("{}: {e}", svg.display()))?;
    say!(
        "wrote {}, {} and {}",
        btlog_path.display(),
        csv.display(),
        svg.display()
    );
    if let Some(e) = &session.controller.last_error {
        say!(
            "solve failures: {} control cycles commanded zero velocity; the last: {e}",
            report.solve_failures
        );
    }
    if network.is_some() {
        let c = &session.controller;
        if let Some(h) = c.last_health {
            say!(
                "robot link: {} stops at zero velocity ({} control cycles held); the first: {h}",
                c.stale_stops,
                c.held_cycles
            );
        }
        if let Some(l) = network_report(&*session.robot) {
            say!("{l}");
        }
    }
    let reached = report.goal_error.values().filter(|e| **e <= 0.005).count();
    let mut line_tail = format!(" points_reached={reached}/{}", report.goal_error.len());
    for (label, d) in &report.plane_min {
        line_tail += &format!(" min_dist_{}_m={d:.4}", token(label));
    }
    for (label, d) in &report.violation_max {
        line_tail += &format!(" max_violation_{}={d:.4}", token(label));
    }
    for (label, d) in &report.line_max {
        line_tail += &format!(" max_dev_{}_m={d:.4}", token(label));
    }
    line_tail += &format!(
        " sot_median_us={:.2} sot_p99_us={:.2} bt_tick_median_us={:.2} bt_tick_p99_us={:.2} bt_ticks={} {}={:.3} solve_failures={}",
        report.cycle_us.0,
        report.cycle_us.1,
        report.tick_us.0,
        report.tick_us.1,
        report.ticks,
        if a.threaded {
            "wall_time_s"
        } else {
            "sim_time_s"
        },
        report.time,
        report.solve_failures
    );
    if a.threaded {
        line_tail += &format!(
            " deadline_misses={} max_gap_us={:.0} report_samples_dropped={}",
            report.deadline_misses, report.max_gap_us, report.dropped_samples
        );
    }
    if network.is_some() {
        line_tail += &format!(
            " stale_stops={} held_cycles={}",
            session.controller.stale_stops, session.controller.held_cycles
        );
    }
    if let Some(w) = session
        .robot
        .as_any()
        .and_then(|a| a.downcast_ref::<sot_sim::SimWorld>())
    {
        let tr = w.tracking();
        line_tail += &format!(
            " tracking_rms_rad={:.2e} tracking_max_rad={:.2e}",
            tr.rms_rad, tr.max_rad
        );
        // Where the cube truly is (the physics world's state, not the camera's estimate).
        let c = w.cube_pose();
        let x = c.rotation * nalgebra::Vector3::x();
        line_tail += &format!(
            " cube_end={:.4},{:.4},{:.4} cube_end_yaw={:.3} cube_on_platform={}",
            c.translation.x,
            c.translation.y,
            c.translation.z,
            x.y.atan2(x.x),
            bt_sot_bridge::experiment::cube_on_platform(w)
        );
    }
    let status = report.status.unwrap_or(bt_core::NodeStatus::Idle);
    let end = report.end.unwrap_or(RunEnd::TimeLimit);
    let failed_nodes = {
        let g = session
            .failures
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner);
        for l in g.lines() {
            say!("{l}");
        }
        let mut paths: Vec<String> = g.failures.iter().map(|f| token(&f.path)).collect();
        paths.dedup();
        paths
    };
    let (end_word, exit) = match end {
        RunEnd::Interrupted => {
            let sig = which.load(Ordering::Relaxed) as u8;
            ("interrupted", code::SIGNAL_BASE + sig)
        }
        RunEnd::TimeLimit => ("time_limit", code::RUNNING),
        RunEnd::Completed if status == bt_core::NodeStatus::Success => ("success", code::SUCCESS),
        RunEnd::Completed => ("failure", code::FAILURE),
    };
    let mut line = format!("summary status={status} end={end_word}");
    if !failed_nodes.is_empty() {
        line += &format!(" failed_nodes={}", failed_nodes.join(","));
    }
    say!("{line}{line_tail}");
    Ok(exit)
}

/// `--robot zenoh` or `--robot zenoh:CONFIG`: the link's settings.
#[cfg(feature = "zenoh")]
type NetworkSpec = sot_zenoh::config::LinkConfig;
#[cfg(not(feature = "zenoh"))]
type NetworkSpec = ();

fn is_network(spec: &str) -> bool {
    spec == "zenoh" || spec.starts_with("zenoh:")
}

#[cfg(feature = "zenoh")]
fn network_spec(spec: &str) -> Result<Option<NetworkSpec>, String> {
    use sot_zenoh::config::LinkConfig;
    if !is_network(spec) {
        return Ok(None);
    }
    match spec.strip_prefix("zenoh:") {
        Some(path) => LinkConfig::from_file(std::path::Path::new(path))
            .map(Some)
            .map_err(|e| format!("--robot {spec}: {e}")),
        None => Ok(Some(LinkConfig::default())),
    }
}

#[cfg(not(feature = "zenoh"))]
fn network_spec(spec: &str) -> Result<Option<NetworkSpec>, String> {
    if is_network(spec) {
        return Err(format!(
            "--robot {spec}: this sotbt was built without the `zenoh` feature \
             (cargo build --release -p bt-sot-bridge --features zenoh)"
        ));
    }
    Ok(None)
}

#[cfg(feature = "zenoh")]
fn network_model(net: Option<&NetworkSpec>) -> Option<&str> {
    net.map(|c| c.model.as_str())
}
#[cfg(not(feature = "zenoh"))]
fn network_model(_: Option<&NetworkSpec>) -> Option<&str> {
    None
}

#[cfg(feature = "zenoh")]
fn network_connect(
    net: &NetworkSpec,
    dof: usize,
) -> Result<Box<dyn bt_sot_bridge::runner::RobotInterface>, String> {
    say!(
        "connecting: joint states on `{}` ({}), commands on `{}` ({}), {} ms stale limit",
        net.state_key(),
        net.ros_topic(&net.state_topic),
        net.command_key(),
        net.ros_topic(&net.command_topic),
        net.state_timeout_ms
    );
    let r = sot_zenoh::ZenohRobot::connect(net, dof).map_err(|e| format!("--robot zenoh: {e}"))?;
    Ok(Box::new(r))
}
#[cfg(not(feature = "zenoh"))]
fn network_connect(
    _: &NetworkSpec,
    _: usize,
) -> Result<Box<dyn bt_sot_bridge::runner::RobotInterface>, String> {
    Err("the zenoh feature is off".into())
}

#[cfg(feature = "zenoh")]
fn network_report(robot: &dyn bt_sot_bridge::runner::RobotInterface) -> Option<String> {
    let z = robot.as_any()?.downcast_ref::<sot_zenoh::ZenohRobot>()?;
    let c = z.counts();
    let mut l = format!(
        "zenoh link: joint states accepted={} out_of_order={} stale={} rejected={} future={} out_of_window={} foreign={} takeovers={}",
        c.accepted,
        c.out_of_order,
        c.stale,
        c.rejected,
        c.future,
        c.out_of_window,
        c.foreign,
        c.takeovers
    );
    if let Some(e) = z.last_error() {
        l += &format!("; the last rejected: {e}");
    }
    match z.robot_status() {
        Some(s) => {
            let r = s.commands;
            l += &format!(
                "\nrobot's side (its report {}): watchdog_stops={} commands accepted={} out_of_order={} out_of_window={} stale={} future={} rejected={} foreign={} takeovers={} owner={}",
                s.report,
                s.watchdog_stops,
                r.accepted,
                r.out_of_order,
                r.out_of_window,
                r.stale,
                r.future,
                r.rejected,
                r.foreign,
                r.takeovers,
                s.owner.as_deref().unwrap_or("none")
            );
        }
        None => {
            l += "\nrobot's side: no status report arrived (not a sotbt serve, or its status topic differs)"
        }
    }
    Some(l)
}
#[cfg(not(feature = "zenoh"))]
fn network_report(_: &dyn bt_sot_bridge::runner::RobotInterface) -> Option<String> {
    None
}

/// `sotbt serve`.
#[cfg(feature = "zenoh")]
fn serve(
    sim: SimKind,
    config: Option<&std::path::Path>,
    q0: Option<&str>,
    scene: Option<&std::path::Path>,
    seed: u64,
    duration: Option<f64>,
) -> Result<u8, String> {
    use sot_zenoh::{ServeEvent, config::LinkConfig};
    let cfg = match config {
        Some(p) => LinkConfig::from_file(p).map_err(|e| e.to_string())?,
        None => LinkConfig::default(),
    };
    let duration = match duration {
        Some(d) if d.is_nan() || d <= 0.0 => {
            return Err(format!("--duration {d}: must be positive"));
        }
        Some(d) => std::time::Duration::try_from_secs_f64(d).ok(),
        None => None,
    };
    if cfg.model != "panda" {
        return Err(format!(
            "{}: model `{}`: sotbt serve simulates the Panda only",
            config.map_or("the default configuration".into(), |p| p
                .display()
                .to_string()),
            cfg.model
        ));
    }
    let registry = sot_core::registry::Registry::with_linked();
    let (model, q0) = robot_and_q0(&registry, "panda", q0)?;
    let names = cfg.joint_names(model.dof())?;
    let mut robot: Box<dyn bt_sot_bridge::runner::RobotInterface> = match sim {
        SimKind::Kinematic => {
            if scene.is_some() {
                return Err("--scene needs --sim physics".into());
            }
            Box::new(bt_sot_bridge::runner::SimulatedRobot::new(&*model, &q0))
        }
        SimKind::Physics => {
            let mut sc = match scene {
                Some(p) => sot_sim::Scene::from_file(p).map_err(|e| e.to_string())?,
                None => sot_sim::Scene::embedded(),
            };
            sc.robot.q0 = q0.clone();
            sc.check()
                .map_err(|(field, msg)| format!("--q0: {field}: {msg}"))?;
            Box::new(sot_sim::SimWorld::new(sc, seed).map_err(|e| e.to_string())?)
        }
    };
    if let Some(w) = cfg.exposure_warning() {
        warn!("sotbt serve: warning: {w}");
    }
    let stop = Arc::new(AtomicBool::new(false));
    let which = Arc::new(AtomicUsize::new(0));
    install_stop_handlers(&stop, &which)?;
    say!(
        "serving the {} Panda at {} Hz: joint states on `{}` ({}), commands on `{}` ({}); \
         stops after {} ms without a command",
        if sim == SimKind::Physics {
            "physics-world"
        } else {
            "kinematic"
        },
        cfg.rate_hz,
        cfg.state_key(),
        cfg.ros_topic(&cfg.state_topic),
        cfg.command_key(),
        cfg.ros_topic(&cfg.command_topic),
        cfg.command_timeout_ms
    );
    let report = sot_zenoh::serve(&mut *robot, &names, &cfg, &stop, duration, |e| match e {
        ServeEvent::Commanded => warn!("sotbt serve: commands arriving"),
        ServeEvent::Watchdog { silent_ms } => warn!(
            "sotbt serve: watchdog: no command for {silent_ms:.0} ms: the robot is stopped (zero velocity)"
        ),
        ServeEvent::Rejected(m) => warn!("sotbt serve: rejected: {m}"),
        ServeEvent::Notice(m) => warn!("sotbt serve: {m}"),
        ServeEvent::Overrun { gap_ms, at_s } => warn!(
            "sotbt serve: t={at_s:.3} s: {gap_ms:.1} ms between two joint states: this process was late (a loaded machine?)"
        ),
    })
    .map_err(|e| e.to_string())?;
    let c = report.commands;
    let interrupted = stop.load(Ordering::Relaxed);
    // The physics world's truth, which the controller never sees: where the cube ended.
    if let Some(w) = robot
        .as_any()
        .and_then(|a| a.downcast_ref::<sot_sim::SimWorld>())
    {
        let p = w.cube_pose().translation.vector;
        // The experiment's verdict: at rest, flat, inside the platform's footprint.
        let on_platform = bt_sot_bridge::experiment::cube_on_platform(w);
        say!(
            "serve cube_x={:.4} cube_y={:.4} cube_z={:.4} cube_on_platform={on_platform}",
            p.x,
            p.y,
            p.z
        );
    }
    say!(
        "serve end={} cycles={} time_s={:.3} commands_accepted={} out_of_order={} stale={} rejected={} future={} out_of_window={} foreign={} takeovers={} watchdog_stops={} max_gap_ms={:.1} max_gap_at_s={:.3}",
        if interrupted {
            "interrupted"
        } else {
            "time_limit"
        },
        report.cycles,
        report.time_s,
        c.accepted,
        c.out_of_order,
        c.stale,
        c.rejected,
        c.future,
        c.out_of_window,
        c.foreign,
        c.takeovers,
        report.watchdog_stops,
        report.max_gap_ms,
        report.max_gap_at_s
    );
    Ok(if interrupted {
        code::SIGNAL_BASE + which.load(Ordering::Relaxed) as u8
    } else {
        code::SUCCESS
    })
}

#[cfg(not(feature = "zenoh"))]
fn serve(
    _: SimKind,
    _: Option<&std::path::Path>,
    _: Option<&str>,
    _: Option<&std::path::Path>,
    _: u64,
    _: Option<f64>,
) -> Result<u8, String> {
    Err("serve: this sotbt was built without the `zenoh` feature \
         (cargo build --release -p bt-sot-bridge --features zenoh)"
        .into())
}

/// `sotbt bench --zenoh`.
#[cfg(feature = "zenoh")]
fn bench_zenoh() -> Result<u8, String> {
    let b = sot_zenoh::bench_loop(2000, std::time::Duration::from_secs(3))
        .map_err(|e| e.to_string())?;
    say!(
        "zenoh-loop samples={} state_hz={:.1} state_p50_us={:.1} state_p99_us={:.1} rtt_p50_us={:.1} rtt_p99_us={:.1} rate_hz={:.1} stale_stops={}",
        b.samples,
        b.state_hz,
        b.state_p50_us,
        b.state_p99_us,
        b.rtt_p50_us,
        b.rtt_p99_us,
        b.rate_hz,
        b.stale_stops
    );
    Ok(code::SUCCESS)
}
#[cfg(not(feature = "zenoh"))]
fn bench_zenoh() -> Result<u8, String> {
    Err("bench --zenoh: this sotbt was built without the `zenoh` feature".into())
}

/// An unknown node type may come from a plugin that was not loaded: say so.
fn unknown_node_hint(e: String, plugins: &[std::path::PathBuf]) -> String {
    if e.contains("unknown node") || e.contains("is not registered") {
        let loaded = if plugins.is_empty() {
            "no plugin is loaded".to_owned()
        } else {
            format!(
                "loaded plugins: {}",
                plugins
                    .iter()
                    .map(|p| p.display().to_string())
                    .collect::<Vec<_>>()
                    .join(", ")
            )
        };
        format!(
            "{e}\n  hint: a node type from a plugin needs `--plugin PATH` ({loaded}); \
             `sotbt models` lists the known node types"
        )
    } else {
        e
    }
}

/// `sotbt experiment <protocol> --trial SEED --position N`: one trial, traced.
fn trace_trial(
    a: &ExperimentArgs,
    template: &bt_sot_bridge::experiment::TrialSpec,
    trial_seed: u64,
) -> Result<(), String> {
    use bt_sot_bridge::experiment::{self as ex, Protocol};
    let protocol = match a.which {
        Which::Robustness => Protocol::Robustness,
        Which::Local => Protocol::Local,
        Which::Global => Protocol::Global,
        Which::All | Which::Scenes => {
            return Err(
                "--trial re-runs one trial: give its protocol (robustness, local or global)".into(),
            );
        }
    };
    let positions = template.scene.cube.start_positions.len();
    if !(1..=positions).contains(&a.position) {
        return Err(format!(
            "--position {}: the scene has start positions 1–{positions}",
            a.position
        ));
    }
    let mut spec = template.clone();
    spec.protocol = protocol;
    spec.position = a.position - 1;
    spec.seed = trial_seed;
    spec.trace = true;
    let out = a.out.as_path();
    let stem = format!("{}-p{}-s{trial_seed}", protocol.name(), a.position);
    let btlog = out.join(format!("{stem}.btlog"));
    let r = ex::run_trial(&spec, Some(&btlog))?;
    let fmt3 = |v: &[f64; 3]| format!("({:.3}, {:.3}, {:.3})", v[0], v[1], v[2]);
    let mut last: Option<(&[String], &[String])> = None;
    for row in &r.timeline {
        let now = (row.running.as_slice(), row.tasks.as_slice());
        if last != Some(now) {
            say!(
                "{:6.2} s  attempt {}  cube {}{}  estimate {}  hand {}  width {:.0} mm  running: {}",
                row.t,
                row.attempt,
                fmt3(&row.cube),
                if row.carried { " (carried)" } else { "" },
                row.estimate.as_ref().map_or("none".to_owned(), fmt3),
                fmt3(&row.tcp),
                row.width * 1e3,
                if row.running.is_empty() {
                    "-".to_owned()
                } else {
                    row.running.join(", ")
                }
            );
            if last.is_none_or(|l| l.1 != now.1) {
                say!("          tasks: {}", row.tasks.join(", "));
            }
            last = Some(now);
        }
    }
    for l in ex::failure_lines(std::slice::from_ref(&r)) {
        say!("{l}");
    }
    let csv = out.join(format!("trace-{stem}.csv"));
    std::fs::write(&csv, ex::timeline_csv(&r.timeline))
        .map_err(|e| format!("{}: {e}", csv.display()))?;
    let svg = out.join(format!("storyboard-{stem}.svg"));
    std::fs::write(&svg, ex::storyboard_svg(&r)?).map_err(|e| format!("{}: {e}", svg.display()))?;
    say!(
        "trial {}: {}; wrote {}, {} and {}",
        trial_seed,
        if r.success { "success" } else { "failure" },
        csv.display(),
        btlog.display(),
        svg.display()
    );
    Ok(())
}

struct ExperimentArgs {
    which: Which,
    trials: Option<usize>,
    seed: u64,
    jobs: Option<usize>,
    scene: Option<std::path::PathBuf>,
    camera: Option<CameraArg>,
    noise_mm: Option<f64>,
    bias_mm: Option<f64>,
    no_filter: bool,
    disturbance_region: Option<Vec<f64>>,
    sweep: bool,
    trial: Option<u64>,
    position: usize,
    resume: bool,
    bt_hz: f64,
    sot_hz: f64,
    out: std::path::PathBuf,
}

fn experiment(a: &ExperimentArgs) -> Result<u8, String> {
    use bt_sot_bridge::experiment::{self as ex, Protocol};
    use sot_sim::scene::CameraModel;
    let (bt_hz, sot_hz, seed, out) = (a.bt_hz, a.sot_hz, a.seed, a.out.as_path());
    if !(bt_hz > 0.0 && sot_hz > 0.0 && sot_hz <= 1000.0 && bt_hz <= sot_hz) {
        return Err("--bt-hz and --sot-hz must be positive, with bt ≤ sot ≤ 1000".into());
    }
    for (flag, v) in [("--noise-mm", a.noise_mm), ("--bias-mm", a.bias_mm)] {
        if let Some(n) = v
            && !(n.is_finite() && n >= 0.0)
        {
            return Err(format!("{flag} {n}: must be ≥ 0"));
        }
    }
    if let Some(n) = a.trials {
        bounded("--trials", n, 1, 100_000)?;
    }
    if let Some(n) = a.jobs {
        bounded("--jobs", n, 1, 1024)?;
    }
    let jobs = a
        .jobs
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()))
        .max(1);
    let (scene, scene_name) = match &a.scene {
        Some(p) => (
            sot_sim::Scene::from_file(p).map_err(|e| e.to_string())?,
            p.display().to_string(),
        ),
        None => (sot_sim::Scene::embedded(), "embedded".to_owned()),
    };
    let mut template = ex::TrialSpec::on(
        std::sync::Arc::new(scene),
        &scene_name,
        Protocol::Robustness,
        0,
        0,
    );
    if let Some(c) = a.camera {
        template.camera = match c {
            CameraArg::Realistic => CameraModel::Realistic,
            CameraArg::Ideal => CameraModel::Ideal,
        };
    }
    template.noise_m = a.noise_mm.map(|n| n * 1e-3);
    template.bias_sigma_m = a.bias_mm.map(|n| n * 1e-3);
    if a.no_filter {
        template.filter = false;
    }
    if let Some(r) = &a.disturbance_region {
        let [x0, x1, y0, y1] = [r[0], r[1], r[2], r[3]];
        if !(x0 < x1 && y0 < y1 && r.iter().all(|v| v.is_finite())) {
            return Err(format!(
                "--disturbance-region {x0},{x1},{y0},{y1}: needs x_min < x_max and y_min < y_max"
            ));
        }
        template.disturbance_region = Some([x0, x1, y0, y1]);
    }
    template.bt_hz = bt_hz;
    template.sot_hz = sot_hz;
    // Checks the camera's settings before any trial runs.
    template.world_scene()?;
    std::fs::create_dir_all(out).map_err(|e| format!("{}: {e}", out.display()))?;
    if let Some(trial_seed) = a.trial {
        return trace_trial(a, &template, trial_seed).map(|()| code::SUCCESS);
    }
    // A signal stops the run between trials: those under way finish, and everything that
    // finished is written (trials.csv row by row as they end; the tables and the summary of
    // what finished at the end), then the exit code says which signal.
    let stop = Arc::new(AtomicBool::new(false));
    let which = Arc::new(AtomicUsize::new(0));
    install_stop_handlers(&stop, &which)?;
    let stream_path = out.join("trials.csv");
    let io_err = |e: std::io::Error| format!("{}: {e}", stream_path.display());
    // --resume: the rows already written (a row cut short by a kill is dropped and its trial
    // run again); the file keeps them and gets the new ones after.
    let previous = if a.resume {
        let text = std::fs::read_to_string(&stream_path).map_err(|e| {
            format!(
                "--resume: {}: {e} (resume needs the --out of the interrupted run)",
                stream_path.display()
            )
        })?;
        let whole = match text.rfind('\n') {
            Some(i) => text[..=i].to_owned(),
            None => String::new(),
        };
        Some(whole)
    } else {
        None
    };
    let stream = std::sync::Mutex::new({
        use std::io::Write as _;
        let mut f = std::fs::File::create(&stream_path).map_err(io_err)?;
        match &previous {
            Some(text) if !text.is_empty() => f.write_all(text.as_bytes()),
            _ => f.write_all(ex::CSV_HEADER.as_bytes()),
        }
        .map_err(io_err)?;
        f
    });
    let resumed = std::sync::atomic::AtomicUsize::new(0);
    let run = |specs: Vec<ex::TrialSpec>, label: &str| -> Result<Vec<ex::TrialResult>, String> {
        let done = match &previous {
            Some(text) if !text.is_empty() => {
                ex::resumed_results(text, &stream_path.display().to_string(), &specs)?
            }
            _ => vec![None; specs.len()],
        };
        let n_done = done.iter().filter(|d| d.is_some()).count();
        resumed.fetch_add(n_done, Ordering::Relaxed);
        let all_specs = specs;
        let specs: Vec<ex::TrialSpec> = all_specs
            .iter()
            .zip(&done)
            .filter(|(_, d)| d.is_none())
            .map(|(s, _)| s.clone())
            .collect();
        let bar = indicatif::ProgressBar::new(specs.len() as u64);
        bar.set_draw_target(indicatif::ProgressDrawTarget::stderr());
        if let Ok(style) = indicatif::ProgressStyle::with_template(
            "{prefix} [{bar:30}] {pos}/{len} trials, {elapsed} ({msg})",
        ) {
            bar.set_style(style.progress_chars("=> "));
        }
        bar.set_prefix(label.to_owned());
        let failures = std::sync::atomic::AtomicUsize::new(0);
        let r = ex::run_trials_until(&specs, jobs, Some(out), &stop, |r| {
            // Unbuffered: each finished trial is on disk before the next one ends, whatever
            // stops the process.
            if let Ok(mut f) = stream.lock() {
                use std::io::Write as _;
                let _ = f.write_all(ex::csv_row(r).as_bytes());
            }
            if !r.success {
                failures.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
            }
            bar.set_message(format!(
                "{} failed",
                failures.load(std::sync::atomic::Ordering::Relaxed)
            ));
            bar.inc(1);
        });
        bar.finish_and_clear();
        // In the order of the protocol: the resumed ones where they were, the new ones (a
        // prefix of those to run, if a signal came) in their places.
        let mut fresh = r?.into_iter().peekable();
        let mut merged = Vec::with_capacity(all_specs.len());
        for (spec, d) in all_specs.iter().zip(done) {
            if let Some(r) = d {
                merged.push(r);
            } else if let Some(r) = fresh.next_if(|r| &r.spec == spec) {
                merged.push(r);
            }
        }
        Ok(merged)
    };
    let t0 = std::time::Instant::now();
    let camera_line = |t: &ex::TrialSpec| -> Result<String, String> {
        let sc = t.world_scene()?;
        let c = &sc.camera;
        Ok(match t.camera {
            CameraModel::Realistic => format!(
                "camera=realistic: axial σ {:.2} mm at 1.5 m ({:.2} mm at 1 m, {:.2} mm at 2 m), lateral ×{}, AR(1) τ {} s ({:.0} % of the variance), per-trial bias σ {:.1}/{:.1} mm (lateral/axial), bursts {}/s of {}–{} s (σ {:.0} mm), edge dropouts {:.0} %, latency {:.0}+{:.0} ms; filter {}",
                c.realistic.axial_sigma(1.5) * 1e3,
                c.realistic.axial_sigma(1.0) * 1e3,
                c.realistic.axial_sigma(2.0) * 1e3,
                c.realistic.lateral_ratio,
                c.realistic.correlation_time_s,
                c.realistic.correlated_share * 100.0,
                c.realistic.bias_sigma_m[0] * 1e3,
                c.realistic.bias_sigma_m[1] * 1e3,
                c.realistic.burst_rate_hz,
                c.realistic.burst_duration_s[0],
                c.realistic.burst_duration_s[1],
                c.realistic.burst_sigma_m * 1e3,
                c.realistic.edge_dropout_probability * 100.0,
                c.latency_s * 1e3,
                c.realistic.latency_jitter_s * 1e3,
                if t.filter { "on" } else { "off" }
            ),
            CameraModel::Ideal => format!(
                "camera=ideal: σ {:.1} mm and {:.3} rad per axis, {:.0} % outliers of σ {:.0} mm; filter {}",
                c.position_sigma_m * 1e3,
                c.orientation_sigma_rad,
                c.outlier_probability * 100.0,
                c.outlier_sigma_m * 1e3,
                if t.filter { "on" } else { "off" }
            ),
        })
    };
    if a.sweep {
        let n = a.trials.unwrap_or(50);
        say!(
            "noise sweep (robustness protocol, {n} trials each, {})",
            template.camera.name()
        );
        say!("noise_mm  success  first_attempt");
        let mut csv =
            String::from("noise_mm,trials,success,success_pct,first_attempt,first_attempt_pct\n");
        let mut points = Vec::new();
        for sigma in 0..=15 {
            let sigma = f64::from(sigma);
            let mut t = template.clone();
            t.noise_m = Some(sigma * 1e-3);
            let specs = ex::protocol_trials(Protocol::Robustness, n, seed, &t);
            let rs = run(specs, &format!("{sigma} mm"))?;
            if rs.is_empty() {
                break;
            }
            let ok = rs.iter().filter(|r| r.success).count();
            let first = rs.iter().filter(|r| r.success && r.attempts == 1).count();
            let total = rs.len().max(1);
            let pct = 100.0 * ok as f64 / total as f64;
            say!(
                "{sigma:>8}  {pct:>6.0}%  {:>12.0}%  {}",
                100.0 * first as f64 / total as f64,
                "#".repeat((pct / 2.0).round() as usize)
            );
            csv += &format!(
                "{sigma},{total},{ok},{pct:.1},{first},{:.1}\n",
                100.0 * first as f64 / total as f64
            );
            points.push(ex::SweepPoint {
                noise_mm: sigma,
                trials: total,
                success: ok,
                first_attempt: first,
            });
        }
        let svg = out.join("sweep.svg");
        std::fs::write(&svg, ex::sweep_svg(&points, template.camera.name()))
            .map_err(|e| format!("{}: {e}", svg.display()))?;
        let path = out.join("sweep.csv");
        std::fs::write(&path, csv).map_err(|e| format!("{}: {e}", path.display()))?;
        say!(
            "wrote {}, {} and {}; sweep wall time {:.1} s",
            path.display(),
            svg.display(),
            stream_path.display(),
            t0.elapsed().as_secs_f64()
        );
        return Ok(stopped_code(&stop, &which));
    }
    let mut specs = Vec::new();
    if a.which == Which::Scenes {
        for (name, sc) in ex::scene_variants()? {
            let mut t = template.clone();
            t.scene = std::sync::Arc::new(sc);
            t.scene_name = name;
            specs.extend(ex::protocol_trials(
                Protocol::Robustness,
                a.trials.unwrap_or(10),
                seed,
                &t,
            ));
        }
    }
    for (p, n) in [
        (Protocol::Robustness, 50),
        (Protocol::Local, 25),
        (Protocol::Global, 25),
    ] {
        let wanted = match a.which {
            Which::All => true,
            Which::Robustness => p == Protocol::Robustness,
            Which::Local => p == Protocol::Local,
            Which::Global => p == Protocol::Global,
            Which::Scenes => false,
        };
        if wanted {
            specs.extend(ex::protocol_trials(
                p,
                a.trials.unwrap_or(n),
                seed,
                &template,
            ));
        }
    }
    let name = match a.which {
        Which::All => "all",
        Which::Robustness => "robustness",
        Which::Local => "local",
        Which::Global => "global",
        Which::Scenes => "scenes",
    };
    let planned = specs.len();
    let results = run(specs, name)?;
    let wall = t0.elapsed().as_secs_f64();
    if a.resume {
        say!(
            "resumed: {} of {planned} trials were already in {}",
            resumed.load(Ordering::Relaxed),
            stream_path.display()
        );
    }
    if stop.load(Ordering::Relaxed) {
        say!(
            "stopped by a signal: {} of {planned} trials finished; the tables below are theirs",
            results.len()
        );
    }
    say!("{}; seed {seed}", camera_line(&template)?);
    if a.which == Which::Scenes {
        say_raw!("{}", ex::table_scenes(&results));
    } else {
        if results
            .iter()
            .any(|r| r.spec.protocol == Protocol::Robustness)
        {
            say_raw!("{}", ex::table_one(&results));
        }
        if results
            .iter()
            .any(|r| r.spec.protocol != Protocol::Robustness)
        {
            say_raw!("{}", ex::table_two(&results));
        }
    }
    for l in ex::failure_lines(&results) {
        say!("{l}");
    }
    if let Some(r) = results.iter().find(|r| !r.success) {
        say!(
            "to trace a failed trial: sotbt experiment {} --trial {} --position {} (with the same camera flags)",
            r.spec.protocol.name(),
            r.spec.seed,
            r.spec.position + 1
        );
    }
    let csv = out.join("trials.csv");
    // In the protocol's order. A resumed file keeps what it had (rows of other commands too)
    // and the new rows after them, as streamed.
    if !a.resume {
        std::fs::write(&csv, ex::csv(&results)).map_err(|e| format!("{}: {e}", csv.display()))?;
    }
    let json = out.join("summary.json");
    let mut summary = ex::summary_json(&results, name, wall);
    if let Some(m) = summary.as_object_mut() {
        m.insert("planned_trials".into(), planned.into());
        m.insert(
            "stopped_by_signal".into(),
            stop.load(Ordering::Relaxed).into(),
        );
    }
    std::fs::write(&json, format!("{summary:#}\n"))
        .map_err(|e| format!("{}: {e}", json.display()))?;
    // One storyboard per protocol's first success, and one per failure (of the trials run
    // now: a resumed trial's row has no snapshots, and its storyboard was written before).
    for p in [Protocol::Robustness, Protocol::Local, Protocol::Global] {
        if let Some(r) = results
            .iter()
            .find(|r| r.success && r.spec.protocol == p && !r.snapshots.is_empty())
        {
            let svg = out.join(format!("storyboard-{}-success.svg", p.name()));
            std::fs::write(&svg, ex::storyboard_svg(r)?)
                .map_err(|e| format!("{}: {e}", svg.display()))?;
        }
    }
    for r in results
        .iter()
        .filter(|r| !r.success && !r.snapshots.is_empty())
    {
        let svg = out.join(format!(
            "storyboard-{}-p{}-s{}.svg",
            r.spec.protocol.name(),
            r.spec.position + 1,
            r.spec.seed
        ));
        std::fs::write(&svg, ex::storyboard_svg(r)?)
            .map_err(|e| format!("{}: {e}", svg.display()))?;
    }
    say!(
        "wrote {}, {} and storyboards in {}",
        csv.display(),
        json.display(),
        out.display()
    );
    let rate = |p: Protocol, first_only: bool| {
        let rs: Vec<_> = results.iter().filter(|r| r.spec.protocol == p).collect();
        (!rs.is_empty()).then(|| {
            100.0
                * rs.iter()
                    .filter(|r| r.success && (!first_only || r.attempts == 1))
                    .count() as f64
                / rs.len() as f64
        })
    };
    let mut line = format!(
        "experiment={name} trials={} camera={}",
        results.len(),
        template.camera.name()
    );
    if let Some(n) = template.noise_m {
        line += &format!(" noise_mm={:.1}", n * 1e3);
    }
    if let Some(v) = rate(Protocol::Robustness, false) {
        line += &format!(" overall_pct={v:.0}");
    }
    if let Some(v) = rate(Protocol::Robustness, true) {
        line += &format!(" attempt1_pct={v:.0}");
    }
    let retried: Vec<_> = results
        .iter()
        .filter(|r| r.spec.protocol == Protocol::Robustness && r.attempts >= 2)
        .collect();
    if !retried.is_empty() {
        let ok = retried
            .iter()
            .filter(|r| r.success && r.attempts == 2)
            .count();
        line += &format!(
            " attempt2_pct={:.0}",
            100.0 * ok as f64 / retried.len() as f64
        );
    }
    if let Some(v) = rate(Protocol::Local, false) {
        line += &format!(" local_pct={v:.0}");
    }
    if let Some(v) = rate(Protocol::Global, false) {
        line += &format!(" global_pct={v:.0}");
    }
    let n = results.len().max(1) as f64;
    let truth = results.iter().filter(|r| r.success).count() as f64;
    let tree = results.iter().filter(|r| r.tree_success).count() as f64;
    // The speed of what ran now (resumed trials took their time in another process).
    let sim: f64 = results
        .iter()
        .filter(|r| !r.snapshots.is_empty())
        .map(|r| r.duration)
        .sum();
    line += &format!(
        " true_success_pct={:.0} tree_success_pct={:.0} failures={} rtf={:.1} wall_s={wall:.1}",
        100.0 * truth / n,
        100.0 * tree / n,
        ex::failure_counts(&results),
        sim / wall
    );
    if stop.load(Ordering::Relaxed) {
        line += &format!(" stopped_after={} planned={planned}", results.len());
    }
    say!("{line}");
    Ok(stopped_code(&stop, &which))
}

fn draw_scene(scene: Option<&std::path::Path>, out: &std::path::Path) -> Result<(), String> {
    let (sc, name) = match scene {
        Some(p) => (
            sot_sim::Scene::from_file(p).map_err(|e| e.to_string())?,
            p.display().to_string(),
        ),
        None => (sot_sim::Scene::embedded(), "the embedded scene".to_owned()),
    };
    let world = sot_sim::SimWorld::new(sc, 0).map_err(|e| e.to_string())?;
    let title = format!(
        "sot-sim: {name}; ramp {:.0}° onto a {:.0} mm platform, {:.0} mm cube, Panda at q0",
        world.scene().ramp.angle_deg,
        world.scene().ramp.height() * 1e3,
        world.scene().cube.size * 1e3
    );
    if let Some(dir) = out.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    }
    std::fs::write(out, sot_sim::draw::scene_svg(&world, &title))
        .map_err(|e| format!("{}: {e}", out.display()))?;
    say!("wrote {}", out.display());
    Ok(())
}

fn models(plugins: &[std::path::PathBuf]) -> Result<(), String> {
    let mut registry = sot_core::registry::Registry::with_linked();
    for p in plugins {
        registry.load_plugin(p).map_err(|e| e.to_string())?;
    }
    let stack = bt_sot_bridge::stack::SharedStack::new();
    let bridge = bt_sot_bridge::nodes::Bridge {
        stack,
        robot: std::sync::Arc::new(Panda::new()),
        clock: bt_sot_bridge::nodes::BtClock::new(),
        registry: std::sync::Arc::new(registry),
    };
    let mut f = bt_core::Factory::new();
    bt_sot_bridge::nodes::register(&mut f, &bridge).map_err(|e| e.message)?;
    let hw = std::sync::Arc::new(bt_sot_bridge::hardware::Hardware::default());
    bt_sot_bridge::hardware::register(&mut f, &hw, &bridge.clock).map_err(|e| e.message)?;
    bt_sot_bridge::objects::register(&mut f, &bridge.robot, &hw, &bridge.clock)
        .map_err(|e| e.message)?;
    say_raw!("{}", f.tree_nodes_model_document());
    Ok(())
}
