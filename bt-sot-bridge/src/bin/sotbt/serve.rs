//! `sotbt serve`: a simulated robot exposed over Zenoh.

use crate::*;
// Only the Zenoh build serves; without it, `serve` is an error naming the feature.
#[cfg_attr(not(feature = "zenoh"), allow(unused_imports))]
use crate::common::*;

/// The arguments of `sotbt serve`.
#[derive(clap::Args)]
pub(crate) struct ServeArgs {
    /// The simulated robot: `kinematic` or `physics`.
    #[arg(long, value_enum, default_value = "kinematic")]
    pub(crate) sim: SimKind,
    /// Link settings (JSON; see README, "Running across processes and machines").
    /// Default: Zenoh's peer defaults and the standard topics.
    #[arg(long)]
    pub(crate) config: Option<std::path::PathBuf>,
    /// Start configuration, as for `sotbt run`.
    #[arg(long)]
    q0: Option<String>,
    /// Scene file for `--sim physics`.
    #[arg(long)]
    pub(crate) scene: Option<std::path::PathBuf>,
    /// Seed of the physics world's camera noise.
    #[arg(long, default_value_t = 1)]
    pub(crate) seed: u64,
    /// Stop after this many seconds (default: until SIGINT or SIGTERM).
    #[arg(long)]
    pub(crate) duration: Option<f64>,
    /// Record the robot's side as MCAP (joint states and commands, /tf, the cube's truth and
    /// the camera's estimate, the scene) at 100 Hz, written as the serve goes.
    #[arg(long, value_name = "FILE")]
    pub(crate) mcap: Option<std::path::PathBuf>,
}

/// `sotbt serve`.
pub(crate) fn command(a: ServeArgs) -> Result<u8, String> {
    serve(
        a.sim,
        a.config.as_deref(),
        a.q0.as_deref(),
        a.scene.as_deref(),
        a.seed,
        a.duration,
        a.mcap.as_deref(),
    )
}

/// `sotbt serve`.
#[cfg(feature = "zenoh")]
pub(crate) fn serve(
    sim: SimKind,
    config: Option<&std::path::Path>,
    q0: Option<&str>,
    scene: Option<&std::path::Path>,
    seed: u64,
    duration: Option<f64>,
    mcap: Option<&std::path::Path>,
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
    let recording = match mcap {
        Some(path) => {
            let world = bt_sot_bridge::mcap_log::sim_world(&*robot);
            let mut setup =
                bt_sot_bridge::mcap_log::McapSetup::new(model.clone(), robot_urdf("panda")?, world)
                    .map_err(|e| format!("--mcap: {e}"))?;
            setup.metadata.insert("side".into(), "sotbt serve".into());
            setup.metadata.insert("seed".into(), seed.to_string());
            let every = (cfg.rate_hz / 100.0).round().max(1.0) as u64;
            let r = bt_sot_bridge::mcap_log::RecordingRobot::new(robot, path, setup, every)?;
            let outcome = r.outcome();
            robot = Box::new(r);
            Some(outcome)
        }
        None => None,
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
    if cfg.key_format == sot_zenoh::config::KeyFormat::RmwZenoh {
        say!(
            "in the ROS 2 graph (rmw_zenoh, domain {}) as the node {}/{}",
            cfg.domain_id,
            sot_zenoh::graph::normalize_namespace(&cfg.namespace)?.trim_end_matches('/'),
            cfg.node_name.as_deref().unwrap_or("sotbt_robot")
        );
    }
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
    // Dropping the recorder closes the file (as it does on every early return).
    drop(robot);
    if let Some(outcome) = recording {
        let done = outcome
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
            .take();
        match done {
            Some(Ok(p)) => say!("wrote {}", p.display()),
            Some(Err(e)) => warn!("sotbt serve: --mcap: {e}"),
            None => warn!("sotbt serve: --mcap: the recording was not closed"),
        }
    }
    say!(
        // `commands_{c}`: commands_accepted=… then the other counts.
        "serve end={} cycles={} time_s={:.3} commands_{c} watchdog_stops={} max_gap_ms={:.1} max_gap_at_s={:.3}",
        if interrupted {
            "interrupted"
        } else {
            "time_limit"
        },
        report.cycles,
        report.time_s,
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
pub(crate) fn serve(
    _: SimKind,
    _: Option<&std::path::Path>,
    _: Option<&str>,
    _: Option<&std::path::Path>,
    _: u64,
    _: Option<f64>,
    _: Option<&std::path::Path>,
) -> Result<u8, String> {
    Err("serve: this sotbt was built without the `zenoh` feature \
         (cargo build --release -p bt-sot-bridge --features zenoh)"
        .into())
}
