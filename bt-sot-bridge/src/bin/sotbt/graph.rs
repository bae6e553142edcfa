//! `sotbt ros-graph`: the ROS 2 graph as rmw_zenoh peers see it.

// Only the Zenoh build lists the graph; without it, the command is an error naming the feature.
#[cfg_attr(not(feature = "zenoh"), allow(unused_imports))]
use crate::*;

/// The arguments of `sotbt ros-graph`.
#[derive(clap::Args)]
pub(crate) struct GraphArgs {
    /// Link settings (JSON): the endpoints (a Zenoh router's, as rmw_zenoh deploys it) and
    /// `domain_id`. Default: Zenoh's peer defaults, domain 0.
    #[arg(long)]
    config: Option<std::path::PathBuf>,
    /// How long to wait for the graph's answers, ms.
    #[arg(long, default_value_t = 1000.0)]
    wait_ms: f64,
}

/// `sotbt ros-graph`.
#[cfg(feature = "zenoh")]
pub(crate) fn command(a: GraphArgs) -> Result<u8, String> {
    use sot_zenoh::config::LinkConfig;
    let cfg = match &a.config {
        Some(p) => LinkConfig::from_file(p).map_err(|e| e.to_string())?,
        None => LinkConfig::default(),
    };
    let wait = std::time::Duration::try_from_secs_f64(a.wait_ms * 1e-3)
        .ok()
        .filter(|d| !d.is_zero() && d.as_secs() < 3600)
        .ok_or_else(|| {
            format!(
                "--wait-ms {}: must be positive and under an hour",
                a.wait_ms
            )
        })?;
    let session = sot_zenoh::open(&cfg).map_err(|e| e.to_string())?;
    // A peer that has just opened its session has not met the others yet: give the
    // transport a moment before asking.
    std::thread::sleep(wait / 4);
    let tokens = sot_zenoh::ros_graph(&session, cfg.domain_id, wait).map_err(|e| e.to_string())?;
    let (nodes, topics) = sot_zenoh::graph::summarize(&tokens);
    for n in &nodes {
        say!("node {n}");
    }
    for t in &topics {
        say!(
            "topic {} [{}] publishers={} subscribers={}",
            t.name,
            t.types.join(", "),
            t.publishers,
            t.subscribers
        );
    }
    say!(
        "ros-graph domain={} nodes={} topics={} tokens={}",
        cfg.domain_id,
        nodes.len(),
        topics.len(),
        tokens.len()
    );
    Ok(code::SUCCESS)
}

#[cfg(not(feature = "zenoh"))]
pub(crate) fn command(_: GraphArgs) -> Result<u8, String> {
    Err(
        "ros-graph: this sotbt was built without the `zenoh` feature \
         (cargo build --release -p bt-sot-bridge --features zenoh)"
            .into(),
    )
}
