//! Plugins for both cores from one file: a library may export sot-core's declaration (task
//! and robot types, `sot_core::export_plugin!`), bt-core's (node types,
//! `bt_core::export_bt_plugin!`), or both. [`load`] loads the file once, through the loader
//! both cores share ([`plugin_host`]: checked before the system loader maps it, probed in a
//! child process first), so that a library exporting both has one copy of its code and its
//! statics, as its author expects.
//!
//! ```no_run
//! let mut registry = sot_core::registry::Registry::with_linked();
//! let plugin = bt_sot_bridge::plugins::load(
//!     std::path::Path::new("./libmy_plugin.so"),
//!     &mut registry,
//! )?;
//! let mut options = bt_sot_bridge::example::SessionOptions::default();
//! options.node_plugins.extend(plugin.nodes);
//! # Ok::<(), String>(())
//! ```

use std::path::{Path, PathBuf};

use bt_core::plugin::NodeRegistrar;
use sot_core::plugin::PluginInfo;
use sot_core::registry::Registry;

/// What one plugin file added.
pub struct LoadedPlugin {
    /// The file.
    pub path: PathBuf,
    /// The task and robot types it registered on the registry (it exports sot-core's
    /// declaration).
    pub types: Option<PluginInfo>,
    /// Its node types, for the factory of the session that runs the tree (it exports
    /// bt-core's declaration): the file and what it registers.
    pub nodes: Option<(PathBuf, NodeRegistrar)>,
}

impl LoadedPlugin {
    /// What it added, for a line of output: `KeepInSphere, robot dh, node CountTo`.
    pub fn describe(&self) -> String {
        let mut parts: Vec<String> = Vec::new();
        if let Some(t) = &self.types {
            parts.extend(t.task_types.iter().map(|t| (*t).to_owned()));
            parts.extend(t.robot_types.iter().map(|r| format!("robot {r}")));
        }
        if let Some((_, r)) = &self.nodes {
            parts.extend(r.manifests().iter().map(|m| format!("node {}", m.id)));
        }
        if parts.is_empty() {
            "nothing".to_owned()
        } else {
            parts.join(", ")
        }
    }
}

/// Loads the plugin at `path`: its task and robot types go onto `registry`, its node types
/// are returned for the session's factory. A file with neither declaration is an error naming
/// both symbols; every other error names the file and says why.
pub fn load(path: &Path, registry: &mut Registry) -> Result<LoadedPlugin, String> {
    let wanted = [sot_core::plugin::DECLARED, bt_core::plugin::DECLARED];
    let (types, nodes) = plugin_host::load(path, &wanted, &|lib, found| {
        let types = match found[0] {
            true => Some(sot_core::plugin::collect(lib, path)?),
            false => None,
        };
        let nodes = match found[1] {
            true => Some(bt_core::plugin::collect(lib, path)?),
            false => None,
        };
        Ok((types, nodes))
    })
    .map_err(|e| e.to_string())?;
    let types = match types {
        Some(r) => Some(registry.add_plugin(r, path).map_err(|e| e.to_string())?),
        None => None,
    };
    Ok(LoadedPlugin {
        path: path.to_owned(),
        types,
        nodes: nodes.map(|n| (path.to_owned(), n)),
    })
}
