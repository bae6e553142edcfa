//! `sotbt run`: a tree driving the controller on a robot (simulated, or over Zenoh).

use crate::common::*;
use crate::*;

/// The arguments of `sotbt run`.
#[derive(clap::Args)]
pub(crate) struct RunArgs {
    /// The tree (BehaviorTree.CPP v4 XML). Default: the embedded framework example.
    pub(crate) tree: Option<std::path::PathBuf>,
    /// Robot model: `panda`, or `TYPE:ARG` for a registered robot type, for example
    /// `urdf:arm.urdf;base_link;tool0` (a serial chain from BASE to TIP; every link of the
    /// chain is a frame the tree can name). `zenoh` or `zenoh:CONFIG`: the robot is in
    /// another process, reached over Zenoh (the model is CONFIG's `model`, the Panda by
    /// default; runs threaded, on wall time; needs the `zenoh` feature).
    #[arg(long, default_value = "panda")]
    pub(crate) robot: String,
    /// Start configuration, `q1;q2;...` or a JSON array, within the joint limits (default: the Panda's neutral pose, or the middle
    /// of the joint limits for other robots).
    #[arg(long)]
    q0: Option<String>,
    /// BT tick rate in Hz (lockstep: must divide the SoT rate).
    #[arg(long, default_value_t = 100.0)]
    pub(crate) bt_hz: f64,
    /// SoT control rate in Hz.
    #[arg(long, default_value_t = 1000.0)]
    pub(crate) sot_hz: f64,
    /// Stop after this many seconds (simulated, or wall time with --threaded).
    #[arg(long, default_value_t = 30.0)]
    pub(crate) duration: f64,
    /// Folder for the outputs (run.btlog, errors.csv, errors.svg).
    #[arg(long, default_value = "out")]
    pub(crate) out: std::path::PathBuf,
    /// Run the BT and the SoT on two threads in real time instead of lockstep.
    #[arg(long)]
    pub(crate) threaded: bool,
    /// Load task and robot types, and behaviour-tree node types, from a plugin shared
    /// library (repeatable). A name without a slash is looked for in the current directory.
    /// Loading a library runs its code: load only files you trust.
    #[arg(long = "plugin", value_name = "PATH")]
    pub(crate) plugins: Vec<std::path::PathBuf>,
    /// Refuse a tree of more than N nodes (default: no count; the tree's nodes are bounded by
    /// the memory they take, 1 GiB).
    #[arg(long, value_name = "N")]
    pub(crate) max_nodes: Option<usize>,
    /// The robot driver: `kinematic` (integrates qdot; the default) or `physics` (the
    /// rapier3d-f64 world: the Panda with dynamics and torque limits, the Franka Hand,
    /// the table, ramp and cube, and the camera; Panda only).
    #[arg(long, value_enum, default_value = "kinematic")]
    pub(crate) sim: SimKind,
    /// Scene file for `--sim physics` (JSON; default: the embedded scene).
    #[arg(long)]
    pub(crate) scene: Option<std::path::PathBuf>,
    /// Seed of the physics world's camera noise.
    #[arg(long, default_value_t = 1)]
    pub(crate) seed: u64,
    /// Publish the tree to Groot2 while it runs (live view, blackboards, breakpoints):
    /// REP on PORT, PUB on PORT + 1, on every interface. Groot2's default port is 1667.
    #[arg(long, value_name = "PORT", num_args = 0..=1, default_missing_value = "1667")]
    groot2: Option<u16>,
    /// With --groot2: wait for Groot2 to connect before the first tick (a run can end
    /// before Groot2 has attached). Ctrl-C gives up.
    #[arg(long, requires = "groot2")]
    groot2_wait: bool,
    /// Lockstep runs paced to the wall clock (one simulated second per second), so that a
    /// person (or Groot2) can watch; threaded runs are in real time anyway.
    #[arg(long)]
    realtime: bool,
    /// Record the run as MCAP (ROS 2 messages as CDR, JSON for tasks, BT transitions and the
    /// scene), for Foxglove, Rerun, `ros2 bag` and `sotbt replay`. Written as the run goes:
    /// a killed run leaves a readable file.
    #[arg(long, value_name = "FILE")]
    pub(crate) mcap: Option<std::path::PathBuf>,
}

/// `sotbt run`.
pub(crate) fn command(a: RunArgs) -> Result<u8, String> {
    run_tree(RunSettings {
        tree: a.tree.as_deref(),
        robot: &a.robot,
        q0: a.q0.as_deref(),
        bt_hz: a.bt_hz,
        sot_hz: a.sot_hz,
        duration: a.duration,
        out: &a.out,
        threaded: a.threaded,
        plugins: &a.plugins,
        max_nodes: a.max_nodes,
        sim: a.sim,
        scene: a.scene.as_deref(),
        seed: a.seed,
        groot2: a.groot2,
        groot2_wait: a.groot2_wait,
        realtime: a.realtime,
        mcap: a.mcap.as_deref(),
    })
}

/// What `sotbt run` was asked to do.
pub(crate) struct RunSettings<'a> {
    pub(crate) tree: Option<&'a std::path::Path>,
    pub(crate) robot: &'a str,
    q0: Option<&'a str>,
    pub(crate) bt_hz: f64,
    pub(crate) sot_hz: f64,
    pub(crate) duration: f64,
    pub(crate) out: &'a std::path::Path,
    pub(crate) threaded: bool,
    pub(crate) plugins: &'a [std::path::PathBuf],
    pub(crate) max_nodes: Option<usize>,
    pub(crate) sim: SimKind,
    pub(crate) scene: Option<&'a std::path::Path>,
    pub(crate) seed: u64,
    groot2: Option<u16>,
    groot2_wait: bool,
    realtime: bool,
    pub(crate) mcap: Option<&'a std::path::Path>,
}

/// Checks the rates and the duration before anything is loaded.
pub(crate) fn check_rates(a: &RunSettings<'_>) -> Result<(), String> {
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

pub(crate) fn run_tree(mut a: RunSettings<'_>) -> Result<u8, String> {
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
    let mut options = example::SessionOptions {
        limits: a.max_nodes.map(|n| bt_core::Limits {
            max_nodes: n,
            ..bt_core::Limits::default()
        }),
        ..example::SessionOptions::default()
    };
    for p in a.plugins {
        let plugin = bt_sot_bridge::plugins::load(p, &mut registry)?;
        say!("plugin {}: {}", p.display(), plugin.describe());
        options.node_plugins.extend(plugin.nodes);
    }
    let model_spec = network_model(network.as_ref()).unwrap_or(a.robot);
    let (robot, q0): (Arc<dyn RobotModel>, Vec<f64>) = robot_and_q0(&registry, model_spec, a.q0)?;
    let robot_name = robot.name().to_owned();
    let (mut session, world) = if let Some(net) = &network {
        let driver = network_connect(net, robot.dof())?;
        (
            Session::with_options(&xml, &file, robot, driver, registry, options)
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
            Session::with_options(&xml, &file, robot, Box::new(world), registry, options)
                .map_err(|e| unknown_node_hint(e, a.plugins))?,
            "physics world",
        )
    } else {
        if a.scene.is_some() {
            return Err("--scene needs --sim physics".into());
        }
        let sim = Box::new(bt_sot_bridge::runner::SimulatedRobot::new(&*robot, &q0));
        (
            Session::with_options(&xml, &file, robot, sim, registry, options)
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
    if let Some(path) = a.mcap {
        let world = bt_sot_bridge::mcap_log::sim_world(&*session.robot);
        let mut setup = bt_sot_bridge::mcap_log::McapSetup::new(
            session.controller.robot_arc(),
            robot_urdf(model_spec)?,
            world,
        )
        .map_err(|e| format!("--mcap: {e}"))?;
        setup
            .metadata
            .insert("tree".into(), file.display().to_string());
        setup.metadata.insert(
            "driver".into(),
            world.map_or(world_name(&network, a.sim), |_| "physics".into()),
        );
        setup.metadata.insert("seed".into(), a.seed.to_string());
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
        }
        session.mcap = Some((path.to_owned(), setup));
    }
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
    #[cfg(feature = "groot2")]
    if a.groot2_wait
        && let Some(p) = &_groot2
    {
        say!(
            "Groot2: waiting for a client on port {} (Ctrl-C to give up)",
            p.port()
        );
        if !p.wait_for_client(|| stop.load(Ordering::Relaxed)) {
            return Ok(stopped_code(&stop, &which));
        }
        say!("Groot2: connected");
    }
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
            realtime: a.realtime,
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
    for phase in example::describe_phases(&report) {
        say_raw!("{phase}");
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
    if let Some(p) = a.mcap {
        say!(
            "wrote {} (sotbt replay {} --html replay.html)",
            p.display(),
            p.display()
        );
    }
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
    // "Reached" by the tree's own measure: each Blocking node's threshold, not one number
    // for every goal. Trees without Blocking nodes have no goals to count.
    let mut line_tail = String::new();
    if !report.goals.is_empty() {
        say!("goals (Blocking nodes; reached = the last ‖e‖ within the node's own threshold):");
        for (label, g) in &report.goals {
            say!(
                "  {label} ({}): ‖e‖ = {:.4} {} threshold {:.4}: {}",
                g.kind,
                g.error,
                if g.reached() { "≤" } else { ">" },
                g.threshold,
                if g.reached() {
                    "reached"
                } else {
                    "not reached"
                }
            );
        }
        let reached = report.goals.values().filter(|g| g.reached()).count();
        line_tail += &format!(" goals_reached={reached}/{}", report.goals.len());
    }
    for (label, d) in &report.plane_min {
        line_tail += &format!(" min_dist_{}_m={d:.4}", token(label));
    }
    for (label, d) in &report.violation_max {
        line_tail += &format!(" max_violation_{}={d:.4}", token(label));
    }
    // How close the run came to each bound that is not a plane (those are min_dist_*): the
    // violation is 0 whenever a constraint holds, the margin says by how much it held.
    let mut closest: std::collections::BTreeMap<&str, f64> = std::collections::BTreeMap::new();
    for (_, label, m) in &report.margins {
        if !report.plane_min.contains_key(label) {
            let c = closest.entry(label).or_insert(*m);
            *c = c.min(*m);
        }
    }
    for (label, m) in closest {
        line_tail += &format!(" min_margin_{}={m:.4}", token(label));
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
pub(crate) type NetworkSpec = sot_zenoh::config::LinkConfig;

#[cfg(not(feature = "zenoh"))]
pub(crate) type NetworkSpec = ();

pub(crate) fn is_network(spec: &str) -> bool {
    spec == "zenoh" || spec.starts_with("zenoh:")
}

#[cfg(feature = "zenoh")]
pub(crate) fn network_spec(spec: &str) -> Result<Option<NetworkSpec>, String> {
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
pub(crate) fn network_spec(spec: &str) -> Result<Option<NetworkSpec>, String> {
    if is_network(spec) {
        return Err(format!(
            "--robot {spec}: this sotbt was built without the `zenoh` feature \
             (cargo build --release -p bt-sot-bridge --features zenoh)"
        ));
    }
    Ok(None)
}

#[cfg(feature = "zenoh")]
pub(crate) fn network_model(net: Option<&NetworkSpec>) -> Option<&str> {
    net.map(|c| c.model.as_str())
}

#[cfg(not(feature = "zenoh"))]
pub(crate) fn network_model(_: Option<&NetworkSpec>) -> Option<&str> {
    None
}

#[cfg(feature = "zenoh")]
pub(crate) fn network_connect(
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
pub(crate) fn network_connect(
    _: &NetworkSpec,
    _: usize,
) -> Result<Box<dyn bt_sot_bridge::runner::RobotInterface>, String> {
    Err("the zenoh feature is off".into())
}

#[cfg(feature = "zenoh")]
pub(crate) fn network_report(robot: &dyn bt_sot_bridge::runner::RobotInterface) -> Option<String> {
    let z = robot.as_any()?.downcast_ref::<sot_zenoh::ZenohRobot>()?;
    let mut l = format!("zenoh link: joint states {}", z.counts());
    if let Some(e) = z.last_error() {
        l += &format!("; the last rejected: {e}");
    }
    match z.robot_status() {
        Some(s) => {
            l += &format!(
                "\nrobot's side (its report {}): watchdog_stops={} commands {} owner={}",
                s.report,
                s.watchdog_stops,
                s.commands,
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
pub(crate) fn network_report(_: &dyn bt_sot_bridge::runner::RobotInterface) -> Option<String> {
    None
}
