//! What several subcommands share: robots and start configurations, bounds on counts and
//! rates, stop signals, names for the summary line.

use crate::*;

/// Joint values as a JSON array (`[0, -0.78, ...]`) or separated by `;` or `,`
/// (`0;-0.78;...`): `--q` and `--q0` take both.
pub(crate) fn joint_list(text: &str) -> Result<Vec<f64>, String> {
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
pub(crate) fn robot_and_q0(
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

/// A period of `1 / hz` seconds, or an error naming the flag.
pub(crate) fn period_of(flag: &str, hz: f64) -> Result<std::time::Duration, String> {
    std::time::Duration::try_from_secs_f64(1.0 / hz)
        .ok()
        .filter(|d| !d.is_zero())
        .ok_or_else(|| format!("{flag} {hz}: the period 1/{hz} s is not a usable duration"))
}

/// A count from the command line within `lo..=hi`: beyond it a run would exhaust memory or
/// never end, so it is refused before anything starts.
pub(crate) fn bounded(flag: &str, n: usize, lo: usize, hi: usize) -> Result<(), String> {
    if (lo..=hi).contains(&n) {
        Ok(())
    } else {
        Err(format!("{flag} {n}: must be between {lo} and {hi}"))
    }
}

/// The exit code of a command that a signal may have stopped: 128 + the signal, or success.
pub(crate) fn stopped_code(stop: &AtomicBool, which: &AtomicUsize) -> u8 {
    if stop.load(Ordering::Relaxed) {
        code::SIGNAL_BASE + which.load(Ordering::Relaxed) as u8
    } else {
        code::SUCCESS
    }
}

/// Sets `stop` on the first SIGINT or SIGTERM (and records which in `which`); a second one
/// exits at once with 128 + its number.
pub(crate) fn install_stop_handlers(
    stop: &Arc<AtomicBool>,
    which: &Arc<AtomicUsize>,
) -> Result<(), String> {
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
pub(crate) fn token(label: &str) -> String {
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

/// An unknown node type may come from a plugin that was not loaded: say so.
pub(crate) fn unknown_node_hint(e: String, plugins: &[std::path::PathBuf]) -> String {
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

/// The URDF of `--robot SPEC` and the link its chain ends at, for recordings: the Panda's
/// own, or the file of `urdf:FILE;BASE;TIP`. Other robot types have none.
pub(crate) fn robot_urdf(spec: &str) -> Result<Option<(String, Option<String>)>, String> {
    if spec == "panda" {
        return Ok(bt_sot_bridge::mcap_log::panda_urdf());
    }
    let Some(arg) = spec.strip_prefix("urdf:") else {
        return Ok(None);
    };
    let mut parts = arg.split(';');
    let file = parts.next().unwrap_or("");
    let tip = parts.nth(1).map(str::to_owned);
    let text = sot_core::files::read_text(
        std::path::Path::new(file),
        sot_core::files::DOCUMENT_MAX_BYTES,
    )
    .map_err(|e| format!("--robot {spec}: {file}: {e}"))?;
    Ok(Some((text, tip)))
}

/// How a run's robot is driven, for a recording's metadata.
pub(crate) fn world_name<T>(network: &Option<T>, sim: SimKind) -> String {
    if network.is_some() {
        "zenoh".into()
    } else if sim == SimKind::Physics {
        "physics".into()
    } else {
        "kinematic".into()
    }
}
