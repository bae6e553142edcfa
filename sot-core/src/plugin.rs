//! Task types from shared libraries loaded at run time.
//!
//! `inventory` does not cross a cdylib boundary, so a plugin exports one versioned
//! `#[repr(C)]` declaration ([`PluginDeclaration`], written by [`export_plugin!`](crate::export_plugin)) whose
//! register function hands its task types over. The host:
//! - checks the declaration first (ABI version, rustc version, sot-core version) and refuses a
//!   mismatch with an error naming both sides;
//! - never unloads a library (its code stays referenced by the tasks it built);
//! - keeps panics inside the plugin: registration, builders and task updates run under
//!   `catch_unwind`, and a panic becomes an error;
//! - reads the file before the system loader maps it: on ELF platforms it must be a shared
//!   object for this machine's architecture, every segment must lie within the file (a
//!   truncated file would otherwise crash the process with SIGBUS when its pages are touched),
//!   and the declaration symbol must exist with the size of a [`PluginDeclaration`];
//! - loads a name without a slash (`libfoo.so`) from the current directory when the file is
//!   there, rather than from the system's library path.
//!
//! What no check can prevent: loading a library runs its code (its initialisers, then its
//! register function). A corrupted or malicious library can still crash the process or do
//! anything the process may do. Load only files you built or trust.
//!
//! A plugin can register robot types too ([`PluginRegistrar::add_robot_type`]); `sotbt run
//! --plugin lib.so --robot TYPE:ARG` then drives a robot from the plugin.
//!
//! ```ignore
//! // In the plugin crate (crate-type = ["cdylib"]):
//! fn register(r: &mut sot_core::plugin::PluginRegistrar) {
//!     r.add_task_type(my_task_type());
//! }
//! sot_core::export_plugin!(register);
//! ```

use std::ffi::{CStr, c_char};
use std::panic::{AssertUnwindSafe, catch_unwind};
use std::path::{Path, PathBuf};

use crate::error::TaskError;
use crate::registry::{Registry, RegistryError, RobotTypeDecl, TaskTypeDecl, builder};
use crate::task::{RowKind, Task, TaskContext, TaskKind, TaskRows};

/// Version of [`PluginDeclaration`]'s layout and of the registration protocol.
pub const ABI_VERSION: u32 = 2;
/// The compiler that built this sot-core.
pub const RUSTC_VERSION: &str = concat!(env!("SOT_CORE_RUSTC_VERSION"), "\0");
/// This sot-core's version.
pub const SOT_CORE_VERSION: &str = concat!(env!("CARGO_PKG_VERSION"), "\0");
/// The symbol a plugin exports.
pub const DECLARATION_SYMBOL: &[u8] = b"SOT_PLUGIN_DECLARATION\0";

/// What a plugin exports. `abi_version` comes first and keeps its place in every ABI version,
/// so that the host can read it before trusting anything else.
#[repr(C)]
pub struct PluginDeclaration {
    /// [`ABI_VERSION`] of the plugin.
    pub abi_version: u32,
    /// NUL-terminated `rustc --version` of the plugin.
    pub rustc_version: *const c_char,
    /// NUL-terminated sot-core version the plugin was built against.
    pub sot_core_version: *const c_char,
    /// Registers the plugin's types; returns 0 on success, 1 if it panicked.
    pub register: unsafe extern "C" fn(*mut PluginRegistrar) -> i32,
}

// SAFETY: the declaration is immutable static data: two pointers to static strings and a
// function pointer.
#[allow(unsafe_code)]
unsafe impl Sync for PluginDeclaration {}

/// Collects what a plugin registers.
#[derive(Default)]
pub struct PluginRegistrar {
    task_types: Vec<TaskTypeDecl>,
    robot_types: Vec<RobotTypeDecl>,
}

impl PluginRegistrar {
    /// Registers a task type.
    pub fn add_task_type(&mut self, t: TaskTypeDecl) {
        self.task_types.push(t);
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
                sot_core_version: $crate::plugin::SOT_CORE_VERSION.as_ptr().cast(),
                register: __sot_plugin_register,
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
    /// The file has no plugin declaration.
    #[error(
        "plugin {path}: no symbol SOT_PLUGIN_DECLARATION ({message}); is it built with sot_core::export_plugin!?"
    )]
    Symbol {
        /// The file.
        path: PathBuf,
        /// What the loader said.
        message: String,
    },
    /// Declaration and host disagree.
    #[error("plugin {path}: {what} mismatch: the plugin has {plugin}, the host has {host}")]
    Mismatch {
        /// The file.
        path: PathBuf,
        /// `ABI version`, `rustc version` or `sot-core version`.
        what: &'static str,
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
    /// A type name is taken.
    #[error("plugin {path}: {source}")]
    Registry {
        /// The file.
        path: PathBuf,
        /// The clash.
        source: RegistryError,
    },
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

/// The file to open: a name without a slash is looked for in the current directory (dlopen
/// would search the system's library path instead, and not find `libfoo.so` beside the user).
fn resolve(path: &Path) -> Result<PathBuf, PluginError> {
    let bare = path.components().count() == 1 && !path.to_string_lossy().contains('/');
    if !bare {
        return Ok(path.to_owned());
    }
    let here = Path::new(".").join(path);
    if here.is_file() {
        Ok(here)
    } else {
        Err(PluginError::Load {
            path: path.to_owned(),
            message: format!(
                "no such file in the current directory (give its path, for example ./{0} or \
                 target/release/{0})",
                path.display()
            ),
        })
    }
}

/// An error and the causes it carries (libloading keeps the OS's reason in `source()`).
fn chain(e: &dyn std::error::Error) -> String {
    let mut s = e.to_string();
    let mut cur = e.source();
    while let Some(c) = cur {
        let m = c.to_string();
        if !s.contains(&m) {
            s.push_str(": ");
            s.push_str(&m);
        }
        cur = c.source();
    }
    s
}

/// Reads the file's headers before the system loader maps it (see the module docs).
#[cfg(target_os = "linux")]
fn check_file(path: &Path) -> Result<(), PluginError> {
    use object::{Object, ObjectSegment, ObjectSymbol};
    let load = |message: String| PluginError::Load {
        path: path.to_owned(),
        message,
    };
    let data = crate::files::read(path, crate::files::LIBRARY_MAX_BYTES).map_err(load)?;
    let file =
        object::File::parse(&*data).map_err(|e| load(format!("not a shared library ({e})")))?;
    // `object` reads the program and section header tables lazily: check here that the file
    // covers both, as the system loader assumes.
    let loads = match object::FileKind::parse(&*data) {
        Ok(object::FileKind::Elf64) => {
            elf_layout::<object::elf::FileHeader64<object::Endianness>>(&data)
        }
        Ok(object::FileKind::Elf32) => {
            elf_layout::<object::elf::FileHeader32<object::Endianness>>(&data)
        }
        _ => Err("not an ELF file".to_owned()),
    }
    .map_err(|e| load(format!("truncated or corrupt: {e}")))?;
    if file.format() != object::BinaryFormat::Elf || file.kind() != object::ObjectKind::Dynamic {
        return Err(load(format!(
            "not an ELF shared library (a {:?} {:?} file)",
            file.format(),
            file.kind()
        )));
    }
    let host = if cfg!(target_arch = "x86_64") {
        Some(object::Architecture::X86_64)
    } else if cfg!(target_arch = "aarch64") {
        Some(object::Architecture::Aarch64)
    } else {
        None
    };
    if let Some(host) = host
        && file.architecture() != host
    {
        return Err(load(format!(
            "built for {:?}, this machine is {host:?}",
            file.architecture()
        )));
    }
    for seg in file.segments() {
        let (offset, size) = seg.file_range();
        if offset
            .checked_add(size)
            .is_none_or(|end| end > data.len() as u64)
        {
            return Err(load(format!(
                "truncated or corrupt: a segment covers bytes {offset}..{} but the file has {} \
                 bytes",
                offset.saturating_add(size),
                data.len()
            )));
        }
    }
    let name = std::str::from_utf8(&DECLARATION_SYMBOL[..DECLARATION_SYMBOL.len() - 1])
        .unwrap_or("SOT_PLUGIN_DECLARATION");
    let sym = file
        .dynamic_symbols()
        .find(|s| s.name() == Ok(name))
        .ok_or_else(|| PluginError::Symbol {
            path: path.to_owned(),
            message: "not in the dynamic symbol table".into(),
        })?;
    let want = std::mem::size_of::<PluginDeclaration>() as u64;
    let align = std::mem::align_of::<PluginDeclaration>() as u64;
    if !mapped(&loads, sym.address(), want) || sym.address() % align != 0 {
        return Err(PluginError::Symbol {
            path: path.to_owned(),
            message: format!(
                "its address {:#x} is outside the loaded segments or not {align}-byte aligned",
                sym.address()
            ),
        });
    }
    if sym.size() != want {
        return Err(PluginError::Symbol {
            path: path.to_owned(),
            message: format!(
                "it is {} bytes, a declaration of this ABI is {want}",
                sym.size()
            ),
        });
    }
    Ok(())
}

/// A `PT_LOAD` segment: (virtual address, size in memory, file offset, size in the file,
/// `p_flags`).
#[cfg(target_os = "linux")]
type Load = (u64, u64, u64, u64, u32);

/// Whether `len` bytes from `addr` lie within one loaded segment.
#[cfg(target_os = "linux")]
fn mapped(loads: &[Load], addr: u64, len: u64) -> bool {
    loads.iter().any(|&(v, m, _, _, _)| {
        addr >= v
            && addr
                .checked_add(len)
                .is_some_and(|end| end <= v.saturating_add(m))
    })
}

/// Checks what the system loader trusts before it maps an ELF file and follows its pointers:
/// the program and section header tables lie in the file; the loaded segments are in order,
/// do not overlap, lie in the file and keep offset and address congruent; the segments the
/// loader reads through (dynamic table, TLS, RELRO, notes) and the addresses in the dynamic
/// table lie within the loaded segments. Returns the loaded segments.
#[cfg(target_os = "linux")]
fn elf_layout<H: object::read::elf::FileHeader<Endian = object::Endianness>>(
    data: &[u8],
) -> Result<Vec<Load>, String> {
    use object::elf;
    use object::read::elf::{Dyn, ProgramHeader, SectionHeader};
    let header = H::parse(data).map_err(|e| e.to_string())?;
    let endian = header.endian().map_err(|e| e.to_string())?;
    let phdrs = header
        .program_headers(endian, data)
        .map_err(|e| format!("program headers: {e}"))?;
    let sections = header
        .section_headers(endian, data)
        .map_err(|e| format!("section headers: {e}"))?;
    let mut loads: Vec<Load> = Vec::new();
    for ph in phdrs.iter().filter(|p| p.p_type(endian) == elf::PT_LOAD) {
        let (v, m, o, f): (u64, u64, u64, u64) = (
            ph.p_vaddr(endian).into(),
            ph.p_memsz(endian).into(),
            ph.p_offset(endian).into(),
            ph.p_filesz(endian).into(),
        );
        let align: u64 = ph.p_align(endian).into();
        if f > m {
            return Err(format!(
                "a segment at {v:#x} has {f} bytes in the file but {m} in memory"
            ));
        }
        if align > 1 && (!align.is_power_of_two() || v.wrapping_sub(o) % align != 0) {
            return Err(format!("a segment at {v:#x} is misaligned"));
        }
        if let Some(&(pv, pm, _, _, _)) = loads.last()
            && v < pv.saturating_add(pm)
        {
            return Err(format!(
                "the segments at {pv:#x} and {v:#x} overlap or are out of order"
            ));
        }
        loads.push((v, m, o, f, ph.p_flags(endian)));
    }
    if loads.is_empty() {
        return Err("no loadable segment".into());
    }
    for ph in phdrs.iter() {
        let t = ph.p_type(endian);
        let reads = matches!(
            t,
            elf::PT_PHDR
                | elf::PT_DYNAMIC
                | elf::PT_TLS
                | elf::PT_GNU_RELRO
                | elf::PT_NOTE
                | elf::PT_GNU_EH_FRAME
        );
        let (v, o): (u64, u64) = (ph.p_vaddr(endian).into(), ph.p_offset(endian).into());
        // A TLS segment's .tbss takes no room in the loaded segment: only its file part must
        // lie in one.
        let m: u64 = if t == elf::PT_TLS {
            ph.p_filesz(endian).into()
        } else {
            ph.p_memsz(endian).into()
        };
        if reads && m > 0 {
            let inside = loads.iter().any(|&(lv, lm, lo, _, _)| {
                v >= lv
                    && v.checked_add(m).is_some_and(|e| e <= lv.saturating_add(lm))
                    && v - lv == o.wrapping_sub(lo)
            });
            if !inside {
                return Err(format!(
                    "a segment of type {t:#x} at {v:#x} is outside the loaded segments"
                ));
            }
        }
    }
    // The loader follows the segments, and the code's addresses were laid out with the
    // sections: every allocated section must sit in a loaded segment at its place.
    for sh in sections {
        let flags: u64 = sh.sh_flags(endian).into();
        let size: u64 = sh.sh_size(endian).into();
        if flags & u64::from(elf::SHF_ALLOC) == 0 || flags & u64::from(elf::SHF_TLS) != 0 {
            continue;
        }
        let (addr, off): (u64, u64) = (sh.sh_addr(endian).into(), sh.sh_offset(endian).into());
        let nobits = sh.sh_type(endian) == elf::SHT_NOBITS;
        // Every allocated section is read; writable and executable ones need segments that
        // are so.
        let mut needs = elf::PF_R;
        if flags & u64::from(elf::SHF_WRITE) != 0 {
            needs |= elf::PF_W;
        }
        if flags & u64::from(elf::SHF_EXECINSTR) != 0 {
            needs |= elf::PF_X;
        }
        let placed = size == 0
            || loads.iter().any(|&(lv, lm, lo, lf, pf)| {
                // Sections with contents must come from the file, not the zero-filled tail.
                let room = if nobits { lm } else { lf };
                addr >= lv
                    && addr
                        .checked_add(size)
                        .is_some_and(|e| e <= lv.saturating_add(room))
                    && (nobits || addr - lv == off.wrapping_sub(lo))
                    && pf & needs == needs
            });
        if !placed {
            return Err(format!(
                "a section at {addr:#x} ({size} bytes) is not where the loaded segments put it"
            ));
        }
    }
    let dynamic = phdrs
        .iter()
        .find_map(|p| p.dynamic(endian, data).transpose())
        .ok_or("no dynamic table")?
        .map_err(|e| format!("dynamic table: {e}"))?;
    for d in dynamic {
        let tag: u64 = d.d_tag(endian).into();
        let val: u64 = d.d_val(endian).into();
        let address = [
            elf::DT_HASH,
            elf::DT_GNU_HASH,
            elf::DT_STRTAB,
            elf::DT_SYMTAB,
            elf::DT_RELA,
            elf::DT_REL,
            elf::DT_JMPREL,
            elf::DT_INIT,
            elf::DT_FINI,
            elf::DT_INIT_ARRAY,
            elf::DT_FINI_ARRAY,
            elf::DT_VERSYM,
            elf::DT_VERNEED,
            elf::DT_VERDEF,
        ]
        .iter()
        .any(|&t| u64::from(t) == tag);
        if address && !mapped(&loads, val, 1) {
            return Err(format!(
                "the dynamic entry {tag:#x} points at {val:#x}, outside the loaded segments"
            ));
        }
    }
    Ok(loads)
}

/// Other platforms: the loader's own checks only.
#[cfg(not(target_os = "linux"))]
fn check_file(_path: &Path) -> Result<(), PluginError> {
    Ok(())
}

fn host_str(s: &'static str) -> &'static str {
    s.trim_end_matches('\0')
}

impl Registry {
    /// Loads a plugin and registers its task and robot types. The library is never unloaded.
    ///
    /// Errors name the file and say why (the OS's reason when the loader refused it).
    pub fn load_plugin(&mut self, path: &Path) -> Result<PluginInfo, PluginError> {
        let p = || path.to_owned();
        let file = resolve(path)?;
        check_file(&file)?;
        // SAFETY: loading a library runs its initialisers. The user asked for this file by
        // name; it is the documented way to extend the framework (see the module docs for
        // what no check can prevent).
        #[allow(unsafe_code)]
        let lib = unsafe { libloading::Library::new(&file) }.map_err(|e| PluginError::Load {
            path: p(),
            message: chain(&e),
        })?;
        // SAFETY: the symbol is looked up as a pointer to the declaration; nothing is read
        // through it until the ABI version, which every version keeps first, is checked.
        #[allow(unsafe_code)]
        let decl: *const PluginDeclaration = unsafe {
            lib.get::<*const PluginDeclaration>(DECLARATION_SYMBOL)
                .map(|s| *s)
                .map_err(|e| PluginError::Symbol {
                    path: p(),
                    message: chain(&e),
                })?
        };
        // SAFETY: `decl` points at the plugin's static declaration, alive while `lib` is (and
        // `lib` is never unloaded). The first field is a u32 in every ABI version.
        #[allow(unsafe_code)]
        let abi = unsafe { (*decl).abi_version };
        if abi != ABI_VERSION {
            return Err(PluginError::Mismatch {
                path: p(),
                what: "ABI version",
                plugin: abi.to_string(),
                host: ABI_VERSION.to_string(),
            });
        }
        // SAFETY: the ABI version matches, so the layout is ours; the strings are the
        // plugin's static, NUL-terminated constants.
        #[allow(unsafe_code)]
        let (rustc, core) = unsafe {
            (
                CStr::from_ptr((*decl).rustc_version)
                    .to_string_lossy()
                    .into_owned(),
                CStr::from_ptr((*decl).sot_core_version)
                    .to_string_lossy()
                    .into_owned(),
            )
        };
        for (what, plugin, host) in [
            ("rustc version", rustc, host_str(RUSTC_VERSION)),
            ("sot-core version", core, host_str(SOT_CORE_VERSION)),
        ] {
            if plugin != host {
                return Err(PluginError::Mismatch {
                    path: p(),
                    what,
                    plugin,
                    host: host.to_owned(),
                });
            }
        }
        let mut registrar = PluginRegistrar::default();
        // SAFETY: the declaration was checked; the register function takes an exclusive
        // pointer to a live registrar and catches its own panics.
        #[allow(unsafe_code)]
        let rc = unsafe { ((*decl).register)(&mut registrar) };
        if rc != 0 {
            return Err(PluginError::Panicked { path: p() });
        }
        let mut names = Vec::new();
        for t in registrar.task_types {
            names.push(t.name);
            self.register_task_type(guarded(t))
                .map_err(|source| PluginError::Registry { path: p(), source })?;
        }
        let mut robots = Vec::new();
        for r in registrar.robot_types {
            robots.push(r.name);
            self.register_robot_type(r)
                .map_err(|source| PluginError::Registry { path: p(), source })?;
        }
        // The plugin's code is referenced by the tasks and robots it builds: never unload it.
        std::mem::forget(lib);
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
}

#[cfg(test)]
mod tests {
    use super::*;

    /// libloading keeps the system's reason in `source()`; the message must carry it.
    #[test]
    fn load_errors_keep_the_os_reason() {
        #[allow(unsafe_code)]
        // SAFETY: the file does not exist: nothing is loaded.
        let e = unsafe { libloading::Library::new("/nonexistent/libnothing.so") }.unwrap_err();
        let bare = e.to_string();
        let full = chain(&e);
        assert!(full.starts_with(&bare), "{full}");
        assert!(
            full.contains("No such file") || full.contains("cannot open"),
            "{full}"
        );
    }

    #[test]
    fn a_bare_name_is_looked_for_here_only() {
        let e = resolve(Path::new("libnot-here-at-all.so")).unwrap_err();
        assert!(e.to_string().contains("current directory"), "{e}");
        assert_eq!(
            resolve(Path::new("dir/lib.so")).unwrap(),
            PathBuf::from("dir/lib.so")
        );
    }
}
