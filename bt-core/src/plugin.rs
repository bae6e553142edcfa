//! Node types from shared libraries loaded at run time, as BehaviorTree.CPP's
//! `registerFromPlugin` does (feature `plugins`).
//!
//! A plugin is a `cdylib` that exports one versioned `#[repr(C)]` declaration
//! ([`BtPluginDeclaration`], written by [`export_bt_plugin!`](crate::export_bt_plugin)) whose
//! register function hands its node types over: actions, conditions, decorators and controls,
//! with their ports, as a program registers them on a [`Factory`]. The host checks the
//! declaration first (ABI version, rustc version, bt-core version: node objects cross the
//! boundary as Rust trait objects) and refuses a mismatch with an error naming both sides.
//! Loading is [`plugin_host`]'s, the loader sot-core's task plugins share: the file is checked
//! before the system loader maps it, opened once, and probed in a child process first, so that
//! a corrupt file or a crashing register function kills the child and the load is an error
//! naming the file. A plugin node's builder, `tick`, `halt` and timer run under
//! `catch_unwind` in the plugin's own code (a plugin has its own copy of std, whose panics the
//! host could not catch): a panic becomes a create or tick error naming the node type, never a
//! crash.
//! The library is never unloaded.
//!
//! What no check can prevent: loading a library runs its code. Load only files you built or
//! trust.
//!
//! One library may export both this declaration and sot-core's (task and robot types);
//! `sotbt run --plugin` loads both from it.
//!
//! ```ignore
//! // In the plugin crate (crate-type = ["cdylib"]):
//! use bt_core::{NodeStatus, PortDecl, PortType};
//! fn register(r: &mut bt_core::plugin::NodeRegistrar) {
//!     r.add_simple_condition(
//!         "IsPositive",
//!         vec![PortDecl::input("x", PortType::Double, None, "the value")],
//!         |ctx| Ok(ctx.get::<f64>("x")?.unwrap_or(0.0) > 0.0),
//!     );
//! }
//! bt_core::export_bt_plugin!(register);
//! ```

use std::panic::{AssertUnwindSafe, catch_unwind};
use std::path::{Path, PathBuf};
use std::sync::Arc;

pub use plugin_host::LoadError;

use crate::api::StatefulAction;
use crate::nodes::NodeManifest;
use crate::status::NodeStatus;
use crate::tree::{Behavior, Ctx, NodeKind, PortDecl, TickError};
use crate::xml::Factory;

/// Version of [`BtPluginDeclaration`]'s layout and of the registration protocol.
pub const ABI_VERSION: u32 = 1;
/// The compiler that built this bt-core (and the plugin loader), NUL-terminated.
pub const RUSTC_VERSION: &str = plugin_host::RUSTC_VERSION;
/// This bt-core's version, NUL-terminated.
pub const BT_CORE_VERSION: &str = concat!(env!("CARGO_PKG_VERSION"), "\0");

/// bt-core's declaration as the loader looks for it: the symbol `BT_PLUGIN_DECLARATION`, with
/// the size and alignment of a [`BtPluginDeclaration`].
pub const DECLARED: plugin_host::Declared =
    plugin_host::Declared::of::<BtPluginDeclaration>("BT_PLUGIN_DECLARATION");

/// What a node plugin exports (`BT_PLUGIN_DECLARATION`): the loader's declaration with
/// bt-core's registrar; [`export_bt_plugin!`](crate::export_bt_plugin) writes it.
pub type BtPluginDeclaration = plugin_host::Declaration<NodeRegistrar>;

/// A node plugin's register function.
pub type BtRegisterFn = unsafe extern "C" fn(*mut NodeRegistrar) -> i32;

/// Collects the node types a plugin registers; the host puts them on its [`Factory`].
#[derive(Default)]
pub struct NodeRegistrar {
    nodes: Vec<NodeManifest>,
}

impl NodeRegistrar {
    /// Registers a node type from its manifest (any kind). Its builder and its nodes are
    /// guarded: a panic in the builder becomes a create error, one in `tick`, `halt` or a
    /// timer a tick error, naming the type.
    pub fn add(&mut self, m: NodeManifest) {
        // This runs in the plugin (its register function calls it), so the guard is the
        // plugin's code, with the plugin's copy of std: only that copy can catch the plugin's
        // panics. The host's `catch_unwind` sees them as foreign exceptions and aborts.
        self.nodes.push(guarded(m));
    }

    /// Registers a node type implementing [`Behavior`] (action, condition, decorator or
    /// control), one `B::default()` per instance.
    pub fn add_node<B: Behavior + Default + 'static>(
        &mut self,
        id: &str,
        kind: NodeKind,
        ports: Vec<PortDecl>,
    ) {
        self.add(NodeManifest::simple::<B>(id, kind, ports));
    }

    /// Registers a synchronous action from a closure, as
    /// [`Factory::register_simple_action`].
    pub fn add_simple_action<F>(&mut self, id: &str, ports: Vec<PortDecl>, f: F)
    where
        F: FnMut(&mut Ctx<'_>) -> Result<NodeStatus, TickError> + Clone + Send + Sync + 'static,
    {
        self.add(crate::api::closure_manifest(id, NodeKind::Action, ports, f));
    }

    /// Registers a condition from a closure returning true (SUCCESS) or false (FAILURE), as
    /// [`Factory::register_simple_condition`].
    pub fn add_simple_condition<F>(&mut self, id: &str, ports: Vec<PortDecl>, f: F)
    where
        F: Fn(&Ctx<'_>) -> Result<bool, TickError> + Clone + Send + Sync + 'static,
    {
        self.add(crate::api::condition_manifest(id, ports, f));
    }

    /// Registers a stateful action type, one `T::default()` per instance, as
    /// [`Factory::register_stateful_action`].
    pub fn add_stateful_action<T: StatefulAction + Default + 'static>(
        &mut self,
        id: &str,
        ports: Vec<PortDecl>,
    ) {
        self.add(crate::api::stateful_manifest::<T>(id, ports));
    }

    /// The node types registered so far.
    pub fn manifests(&self) -> &[NodeManifest] {
        &self.nodes
    }
}

/// Writes the node-plugin declaration for a `fn(&mut NodeRegistrar)`.
#[macro_export]
macro_rules! export_bt_plugin {
    ($register:path) => {
        #[doc(hidden)]
        #[allow(unsafe_code)]
        // SAFETY: the host passes a valid, exclusive pointer to its registrar for the duration
        // of the call; a panic is caught here and never unwinds into the host's C frame.
        pub unsafe extern "C" fn __bt_plugin_register(
            r: *mut $crate::plugin::NodeRegistrar,
        ) -> i32 {
            let r = unsafe { &mut *r };
            match ::std::panic::catch_unwind(::std::panic::AssertUnwindSafe(|| $register(r))) {
                Ok(()) => 0,
                Err(_) => 1,
            }
        }

        #[doc(hidden)]
        #[allow(unsafe_code)]
        #[unsafe(no_mangle)]
        pub static BT_PLUGIN_DECLARATION: $crate::plugin::BtPluginDeclaration =
            $crate::plugin::BtPluginDeclaration {
                abi_version: $crate::plugin::ABI_VERSION,
                rustc_version: $crate::plugin::RUSTC_VERSION.as_ptr().cast(),
                core_version: $crate::plugin::BT_CORE_VERSION.as_ptr().cast(),
                register: Some(__bt_plugin_register),
            };
    };
}

/// Why a node plugin was refused.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum PluginError {
    /// The loader refused the file, or its declaration.
    #[error(transparent)]
    Load(#[from] LoadError),
    /// A node type of the plugin could not be registered (its name is taken).
    #[error("plugin {path}: {message}")]
    Register {
        /// The file.
        path: PathBuf,
        /// The factory's message.
        message: String,
    },
}

/// What a loaded node plugin added.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct PluginInfo {
    /// The file.
    pub path: PathBuf,
    /// The node types it registered, with their kinds, in its order.
    pub nodes: Vec<(String, NodeKind)>,
}

/// What bt-core expects of its declaration.
const EXPECTED: plugin_host::Expected = plugin_host::Expected {
    declared: DECLARED,
    abi_version: ABI_VERSION,
    abi_what: "bt-core ABI version",
    core_version: BT_CORE_VERSION,
    core_what: "bt-core version",
    core_field: "bt_core_version",
    hint: "is it built with bt_core::export_bt_plugin!?",
};

/// Reads bt-core's declaration in `lib`, checks it, and runs its register function: the node
/// types a plugin registers, on no factory yet. For a host that loads a library for more than
/// one core (`plugin_host::load` with [`DECLARED`] among others); then
/// [`Factory::add_plugin`].
pub fn collect(lib: &libloading::Library, path: &Path) -> Result<NodeRegistrar, LoadError> {
    plugin_host::collect(lib, path, &EXPECTED)
}

impl Factory {
    /// Loads a node plugin and registers its node types, as BehaviorTree.CPP's
    /// `registerFromPlugin`. The library is never unloaded.
    ///
    /// The file is opened once, checked from that open file, and probed in a child process
    /// (Linux) before this process loads it; errors name the file and say why. A name taken
    /// already (a built-in or an earlier plugin's) is an error, and then none of the plugin's
    /// types is registered.
    pub fn load_plugin(&mut self, path: &Path) -> Result<PluginInfo, PluginError> {
        let registrar = plugin_host::load(path, &[DECLARED], &|lib, _| collect(lib, path))?;
        self.add_plugin(registrar, path)
    }

    /// Registers the node types a plugin's register function handed over ([`collect`]);
    /// `path` names the plugin in errors. The types come guarded ([`NodeRegistrar::add`]).
    /// All or nothing: a clash registers none of them.
    pub fn add_plugin(
        &mut self,
        registrar: NodeRegistrar,
        path: &Path,
    ) -> Result<PluginInfo, PluginError> {
        let clash = |message: String| PluginError::Register {
            path: path.to_owned(),
            message,
        };
        let mut seen = std::collections::HashSet::new();
        for m in &registrar.nodes {
            if self.is_registered(&m.id) {
                return Err(clash(format!(
                    "a node type named [{}] is already registered",
                    m.id
                )));
            }
            if !seen.insert(m.id.as_str()) {
                return Err(clash(format!(
                    "it registers the node type [{}] twice",
                    m.id
                )));
            }
        }
        let mut nodes = Vec::with_capacity(registrar.nodes.len());
        for m in registrar.nodes {
            nodes.push((m.id.clone(), m.kind));
            self.register(m).map_err(|e| clash(e.message))?;
        }
        Ok(PluginInfo {
            path: path.to_owned(),
            nodes,
        })
    }
}

/// Wraps a plugin's node type so that a panic in its builder or in its nodes becomes an
/// error.
fn guarded(m: NodeManifest) -> NodeManifest {
    let id: Arc<str> = Arc::from(m.id.as_str());
    let inner = m.builder;
    let name = id.clone();
    NodeManifest {
        id: m.id,
        kind: m.kind,
        ports: m.ports,
        builder: Box::new(
            move |info| match catch_unwind(AssertUnwindSafe(|| inner(info))) {
                Ok(Ok(node)) => Ok(Box::new(Guarded {
                    node,
                    id: name.clone(),
                }) as Box<dyn Behavior>),
                Ok(Err(e)) => Err(e),
                Err(_) => Err(format!("the builder of plugin node [{name}] panicked")),
            },
        ),
    }
}

struct Guarded {
    node: Box<dyn Behavior>,
    id: Arc<str>,
}

impl Guarded {
    fn panicked(&self, ctx: &Ctx<'_>, what: &str) -> TickError {
        ctx.error(&format!("plugin node [{}] panicked in {what}", self.id))
    }
}

impl Behavior for Guarded {
    fn tick(&mut self, ctx: &mut Ctx<'_>) -> Result<NodeStatus, TickError> {
        match catch_unwind(AssertUnwindSafe(|| self.node.tick(ctx))) {
            Ok(r) => r,
            Err(_) => Err(self.panicked(ctx, "tick")),
        }
    }
    fn halt(&mut self, ctx: &mut Ctx<'_>) -> Result<(), TickError> {
        match catch_unwind(AssertUnwindSafe(|| self.node.halt(ctx))) {
            Ok(r) => r,
            Err(_) => Err(self.panicked(ctx, "halt")),
        }
    }
    fn on_timer(&mut self, ctx: &mut Ctx<'_>) -> Result<(), TickError> {
        match catch_unwind(AssertUnwindSafe(|| self.node.on_timer(ctx))) {
            Ok(r) => r,
            Err(_) => Err(self.panicked(ctx, "a timer")),
        }
    }
}
