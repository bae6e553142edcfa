//! Task and robot types from shared libraries loaded at run time.
//!
//! `inventory` does not cross a cdylib boundary, so a plugin exports one versioned
//! `#[repr(C)]` declaration ([`PluginDeclaration`], written by [`export_plugin!`](crate::export_plugin)) whose
//! register function hands its types over. The host checks the declaration first (ABI
//! version, rustc version, sot-core version) and refuses a mismatch with an error naming both
//! sides. Loading is [`plugin_host`]'s, the loader bt-core's node plugins share: the file is
//! checked before the system loader maps it, opened once, and probed in a child process first,
//! so that a corrupt file or a crashing register function kills the child and the load is an
//! error naming the file ([`PluginError::Crashed`]). Panics stay inside the plugin:
//! registration, builders and task updates run under `catch_unwind` in the plugin's own code
//! (a plugin has its own copy of std, whose panics the host could not catch), and a panic
//! becomes an error. The library is never unloaded (its code stays referenced by the tasks it built).
//!
//! What no check can prevent: loading a library runs its code (its initialisers, then its
//! register function, in the probe and again in this process). Load only files you built or
//! trust.
//!
//! A plugin can register robot types too ([`PluginRegistrar::add_robot_type`]); `sotbt run
//! --plugin lib.so --robot TYPE:ARG` then drives a robot from the plugin. The same library
//! may also export bt-core node types (`bt_core::export_bt_plugin!`): `sotbt` loads both.
//!
//! ```ignore
//! // In the plugin crate (crate-type = ["cdylib"]):
//! fn register(r: &mut sot_core::plugin::PluginRegistrar) {
//!     r.add_task_type(my_task_type());
//! }
//! sot_core::export_plugin!(register);
//! ```

use std::panic::{AssertUnwindSafe, catch_unwind};
use std::path::{Path, PathBuf};

pub use plugin_host::LoadError;

use crate::error::TaskError;
use crate::registry::{Registry, RegistryError, RobotTypeDecl, TaskTypeDecl, builder};
use crate::task::{RowKind, Task, TaskContext, TaskKind, TaskRows};

/// Version of [`PluginDeclaration`]'s layout and of the registration protocol.
pub const ABI_VERSION: u32 = 2;
/// The compiler that built this sot-core (and the plugin loader), NUL-terminated.
pub const RUSTC_VERSION: &str = plugin_host::RUSTC_VERSION;
/// This sot-core's version.
pub const SOT_CORE_VERSION: &str = concat!(env!("CARGO_PKG_VERSION"), "\0");
/// The symbol a plugin exports.
pub const DECLARATION_SYMBOL: &[u8] = b"SOT_PLUGIN_DECLARATION\0";

/// What a plugin exports (`SOT_PLUGIN_DECLARATION`): the loader's declaration with sot-core's
/// registrar; [`export_plugin!`](crate::export_plugin) writes it.
pub type PluginDeclaration = plugin_host::Declaration<PluginRegistrar>;

/// A plugin's register function.
pub type RegisterFn = unsafe extern "C" fn(*mut PluginRegistrar) -> i32;

/// Collects what a plugin registers.
#[derive(Default)]
pub struct PluginRegistrar {
    task_types: Vec<TaskTypeDecl>,
    robot_types: Vec<RobotTypeDecl>,
}

impl PluginRegistrar {
    /// Registers a task type. Its builder and its tasks are guarded: a panic in either
    /// becomes an error.
    pub fn add_task_type(&mut self, t: TaskTypeDecl) {
        // This runs in the plugin (its register function calls it), so the guard is the
        // plugin's code, with the plugin's copy of std: only that copy can catch the plugin's
        // panics. The host's `catch_unwind` sees them as foreign exceptions and aborts.
        self.task_types.push(guarded(t));
    }
    /// Registers a robot type: `--robot NAME:ARG` builds it from `ARG`.
    pub fn add_robot_type(&mut self, r: RobotTypeDecl) {
        self.robot_types.push(r);
    }
}

/// Writes the plugin declaration for a `fn(&mut PluginRegistrar)`.
#[macro_export]
macro_rules! export_plugin {
    ($register:path) => {
        #[doc(hidden)]
        #[allow(unsafe_code)]
        // SAFETY: the host passes a valid, exclusive pointer to its registrar for the duration
        // of the call; a panic is caught here and never unwinds into the host's C frame.
        pub unsafe extern "C" fn __sot_plugin_register(
            r: *mut $crate::plugin::PluginRegistrar,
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
        pub static SOT_PLUGIN_DECLARATION: $crate::plugin::PluginDeclaration =
            $crate::plugin::PluginDeclaration {
                abi_version: $crate::plugin::ABI_VERSION,
                rustc_version: $crate::plugin::RUSTC_VERSION.as_ptr().cast(),
                core_version: $crate::plugin::SOT_CORE_VERSION.as_ptr().cast(),
                register: Some(__sot_plugin_register),
            };
    };
}

/// Why a plugin was refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum PluginError {
    /// The file could not be read or loaded, or is not a plugin for this machine.
    #[error("plugin {path}: cannot load: {message}")]
    Load {
        /// The file.
        path: PathBuf,
        /// What the loader said.
        message: String,
    },
    /// The file has no plugin declaration, or a broken one.
    #[error("plugin {path}: {message}")]
    Symbol {
        /// The file.
        path: PathBuf,
        /// Which symbol, and what is wrong.
        message: String,
    },
    /// Declaration and host disagree.
    #[error("plugin {path}: {what} mismatch: the plugin has {plugin}, the host has {host}")]
    Mismatch {
        /// The file.
        path: PathBuf,
        /// `ABI version`, `rustc version` or `sot-core version`.
        what: String,
        /// The plugin's.
        plugin: String,
        /// The host's.
        host: String,
    },
    /// The register function panicked.
    #[error("plugin {path}: its register function panicked")]
    Panicked {
        /// The file.
        path: PathBuf,
    },
    /// The declaration has a NULL or unreadable field.
    #[error("plugin {path}: its declaration is broken: {message}")]
    Declaration {
        /// The file.
        path: PathBuf,
        /// Which field, and what is wrong with it.
        message: String,
    },
    /// Loading the file in the probe process crashed it or did not finish: this process
    /// loaded nothing.
    #[error("plugin {path}: {message}; nothing was loaded into this process")]
    Crashed {
        /// The file.
        path: PathBuf,
        /// The signal, or the time it took.
        message: String,
    },
    /// A type name is taken.
    #[error("plugin {path}: {source}")]
    Registry {
        /// The file.
        path: PathBuf,
        /// The clash.
        source: RegistryError,
    },
}

impl From<LoadError> for PluginError {
    fn from(e: LoadError) -> Self {
        match e {
            LoadError::Load { path, message } => Self::Load { path, message },
            LoadError::Symbol { path, message } => Self::Symbol { path, message },
            LoadError::Mismatch {
                path,
                what,
                plugin,
                host,
            } => Self::Mismatch {
                path,
                what,
                plugin,
                host,
            },
            LoadError::Panicked { path } => Self::Panicked { path },
            LoadError::Declaration { path, message } => Self::Declaration { path, message },
            LoadError::Crashed { path, message } => Self::Crashed { path, message },
            // A variant added to the loader: its message says what happened.
            other => {
                let message = other.to_string();
                Self::Load {
                    path: PathBuf::new(),
                    message,
                }
            }
        }
    }
}

/// What a loaded plugin added.
#[derive(Debug, Clone, PartialEq)]
pub struct PluginInfo {
    /// The file.
    pub path: PathBuf,
    /// The task types it registered.
    pub task_types: Vec<&'static str>,
    /// The robot types it registered.
    pub robot_types: Vec<&'static str>,
}

/// sot-core's declaration as the loader looks for it: [`DECLARATION_SYMBOL`], with the size
/// and alignment of a [`PluginDeclaration`].
pub const DECLARED: plugin_host::Declared =
    plugin_host::Declared::of::<PluginDeclaration>("SOT_PLUGIN_DECLARATION");

/// What sot-core expects of its declaration.
const EXPECTED: plugin_host::Expected = plugin_host::Expected {
    declared: DECLARED,
    abi_version: ABI_VERSION,
    abi_what: "ABI version",
    core_version: SOT_CORE_VERSION,
    core_what: "sot-core version",
    core_field: "sot_core_version",
    hint: "is it built with sot_core::export_plugin!?",
};

/// Reads sot-core's declaration in `lib`, checks it, and runs its register function: what a
/// plugin registers, not registered anywhere yet. For a host that loads a library for more
/// than one core (`plugin_host::load` with [`DECLARED`] among others); then
/// [`Registry::add_plugin`].
pub fn collect(lib: &libloading::Library, path: &Path) -> Result<PluginRegistrar, LoadError> {
    plugin_host::collect(lib, path, &EXPECTED)
}

impl Registry {
    /// Loads a plugin and registers its task and robot types. The library is never unloaded.
    ///
    /// The file is opened once, checked from that open file, and probed in a child process
    /// (Linux: the loader, the declaration and the register function run there first, so that
    /// a corrupt file or a crashing plugin kills the child, not this process); this process
    /// then loads the same open file (`/proc/self/fd/N`), never the path again. Errors name
    /// the file and say why (the OS's reason when the loader refused it, the signal when the
    /// probe crashed).
    pub fn load_plugin(&mut self, path: &Path) -> Result<PluginInfo, PluginError> {
        let registrar = plugin_host::load(path, &[DECLARED], &|lib, _| collect(lib, path))?;
        self.add_plugin(registrar, path)
    }

    /// Registers what a plugin's register function handed over ([`collect`]); `path` names
    /// the plugin in errors. The task types come guarded ([`PluginRegistrar::add_task_type`]).
    pub fn add_plugin(
        &mut self,
        registrar: PluginRegistrar,
        path: &Path,
    ) -> Result<PluginInfo, PluginError> {
        let p = || path.to_owned();
        let mut names = Vec::new();
        for t in registrar.task_types {
            names.push(t.name);
            self.register_task_type(t)
                .map_err(|source| PluginError::Registry { path: p(), source })?;
        }
        let mut robots = Vec::new();
        for r in registrar.robot_types {
            robots.push(r.name);
            self.register_robot_type(r)
                .map_err(|source| PluginError::Registry { path: p(), source })?;
        }
        Ok(PluginInfo {
            path: p(),
            task_types: names,
            robot_types: robots,
        })
    }
}

/// Wraps a plugin's task type so that a panic in its builder or in its tasks becomes an error.
fn guarded(mut t: TaskTypeDecl) -> TaskTypeDecl {
    let inner = t.build.clone();
    let name = t.name;
    t.build = builder(move |p, robot, gain| {
        match catch_unwind(AssertUnwindSafe(|| inner(p, robot, gain))) {
            Ok(Ok(task)) => Ok(Box::new(Guarded { task, name }) as Box<dyn Task>),
            Ok(Err(e)) => Err(e),
            Err(_) => Err(TaskError::Invalid {
                param: "plugin",
                reason: format!("the builder of `{name}` panicked"),
            }),
        }
    });
    t
}

struct Guarded {
    task: Box<dyn Task>,
    name: &'static str,
}

impl Task for Guarded {
    fn name(&self) -> &str {
        self.task.name()
    }
    fn dim(&self) -> usize {
        self.task.dim()
    }
    fn row_kind(&self, row: usize) -> RowKind {
        self.task.row_kind(row)
    }
    fn kind(&self) -> TaskKind {
        self.task.kind()
    }
    fn update(
        &mut self,
        ctx: &mut TaskContext<'_>,
        rows: &mut TaskRows<'_>,
    ) -> Result<(), TaskError> {
        match catch_unwind(AssertUnwindSafe(|| self.task.update(ctx, rows))) {
            Ok(r) => r,
            Err(_) => Err(TaskError::Invalid {
                param: "plugin",
                reason: format!("a `{}` task panicked in update", self.name),
            }),
        }
    }
    fn error_norm(&self) -> f64 {
        self.task.error_norm()
    }
    fn margin(&self) -> Option<f64> {
        self.task.margin()
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    /// The loader's errors keep their kind and their text as sot-core's.
    #[test]
    fn loader_errors_become_plugin_errors_unchanged() {
        let e = LoadError::Mismatch {
            path: "a.so".into(),
            what: "ABI version".into(),
            plugin: "9".into(),
            host: "2".into(),
        };
        let text = e.to_string();
        let p = PluginError::from(e);
        assert!(matches!(p, PluginError::Mismatch { ref what, .. } if what == "ABI version"));
        assert_eq!(p.to_string(), text);
    }

    #[test]
    fn a_missing_file_is_named() {
        let e = Registry::empty()
            .load_plugin(Path::new("libnot-here-at-all.so"))
            .unwrap_err();
        assert!(e.to_string().contains("current directory"), "{e}");
    }
}
