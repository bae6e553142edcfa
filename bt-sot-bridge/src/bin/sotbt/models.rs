//! `sotbt models` (the TreeNodesModel for Groot2) and `sotbt scene` (a drawing of a scene).

use crate::*;

/// The arguments of `sotbt scene`.
#[derive(clap::Args)]
pub(crate) struct SceneArgs {
    /// Scene file (JSON; default: the embedded scene).
    #[arg(long)]
    pub(crate) scene: Option<std::path::PathBuf>,
    /// Where to write the SVG.
    #[arg(long, default_value = "out/scene.svg")]
    pub(crate) out: std::path::PathBuf,
}

/// The arguments of `sotbt models`.
#[derive(clap::Args)]
pub(crate) struct ModelsArgs {
    /// Load task and robot types, and node types, from a plugin shared library (repeatable).
    #[arg(long = "plugin", value_name = "PATH")]
    pub(crate) plugins: Vec<std::path::PathBuf>,
}

/// `sotbt scene`.
pub(crate) fn scene_command(a: SceneArgs) -> Result<u8, String> {
    draw_scene(a.scene.as_deref(), &a.out).map(|()| code::SUCCESS)
}

/// `sotbt models`.
pub(crate) fn models_command(a: ModelsArgs) -> Result<u8, String> {
    models(&a.plugins).map(|()| code::SUCCESS)
}

pub(crate) fn draw_scene(
    scene: Option<&std::path::Path>,
    out: &std::path::Path,
) -> Result<(), String> {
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

pub(crate) fn models(plugins: &[std::path::PathBuf]) -> Result<(), String> {
    let mut registry = sot_core::registry::Registry::with_linked();
    let mut nodes = Vec::new();
    for p in plugins {
        nodes.extend(bt_sot_bridge::plugins::load(p, &mut registry)?.nodes);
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
    for (path, n) in nodes {
        f.add_plugin(n, &path).map_err(|e| e.to_string())?;
    }
    say_raw!("{}", f.tree_nodes_model_document());
    Ok(())
}
