//! A Zenoh router that hosts zenoh-plugin-ros2dds, as zenohd hosts its plugins, with the
//! plugin linked in rather than loaded from a library: the DDS side of
//! `scripts/ros2-interop`. ROS 2 nodes on DDS (Cyclone DDS, Fast DDS) in domain `--domain`
//! on this host appear to Zenoh under their topic names (`rt/joint_states` is
//! `joint_states`), which is sot-bt's default key format.
//!
//!   sotbt-ros2dds-router --listen tcp/127.0.0.1:7447 [--domain 0] [--plugin-json '{…}']

use zenoh::internal::plugins::PluginsManager;
use zenoh::internal::runtime::RuntimeBuilder;

fn arg(args: &[String], name: &str) -> Option<String> {
    args.iter()
        .position(|a| a == name)
        .and_then(|i| args.get(i + 1).cloned())
}

#[tokio::main(flavor = "multi_thread", worker_threads = 2)]
async fn main() -> Result<(), String> {
    zenoh::init_log_from_env_or("error");
    let args: Vec<String> = std::env::args().collect();
    let listen = arg(&args, "--listen").unwrap_or_else(|| "tcp/127.0.0.1:7447".into());
    let domain: u32 = arg(&args, "--domain")
        .map(|d| d.parse().map_err(|e| format!("--domain {d}: {e}")))
        .transpose()?
        .unwrap_or(0);
    let mut plugin: serde_json::Value = match arg(&args, "--plugin-json") {
        Some(j) => serde_json::from_str(&j).map_err(|e| format!("--plugin-json: {e}"))?,
        None => serde_json::json!({}),
    };
    plugin["domain"] = domain.into();
    // DDS discovery stays on this host, as ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST does.
    if plugin.get("ros_automatic_discovery_range").is_none() {
        plugin["ros_automatic_discovery_range"] = "LOCALHOST".into();
    }
    let mut config = zenoh::Config::default();
    let set = |c: &mut zenoh::Config, k: &str, v: String| {
        c.insert_json5(k, &v).map_err(|e| format!("{k}: {e}"))
    };
    set(&mut config, "mode", "\"router\"".into())?;
    set(&mut config, "listen/endpoints", serde_json::json!([listen]).to_string())?;
    set(&mut config, "scouting/multicast/enabled", "false".into())?;
    set(&mut config, "plugins/ros2dds", plugin.to_string())?;
    let mut plugins = PluginsManager::static_plugins_only();
    plugins.declare_static_plugin::<zenoh_plugin_ros2dds::ROS2Plugin, &str>("ros2dds", true);
    let mut runtime = RuntimeBuilder::new(config)
        .plugins_manager(plugins)
        .build()
        .await
        .map_err(|e| format!("starting the router: {e}"))?;
    runtime
        .start()
        .await
        .map_err(|e| format!("opening {listen}: {e}"))?;
    println!("ros2dds-router: listening on {listen}, DDS domain {domain}");
    tokio::signal::ctrl_c()
        .await
        .map_err(|e| format!("waiting for a signal: {e}"))?;
    Ok(())
}
