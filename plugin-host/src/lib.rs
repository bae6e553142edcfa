//! Loading plugins, shared libraries that extend a host at run time, as safely as a process
//! can: the one loader of sot-core's task and robot plugins and of bt-core's node plugins, so
//! that both cores check a file the same way and neither depends on the other.
//!
//! A plugin exports a versioned `#[repr(C)]` declaration under a known symbol (each core
//! defines its own, and one library may export several). [`load`]:
//! - resolves a name without a slash (`libfoo.so`) in the current directory when the file is
//!   there, rather than in the system's library path;
//! - opens the file once and uses that open file throughout (checked from it, loaded through
//!   `/proc/self/fd/N`), so it cannot be swapped between the check and the load;
//! - reads it before the system loader maps it: on ELF platforms it must be a shared object
//!   for this machine's architecture, every segment must lie within the file (a truncated
//!   file would otherwise crash the process with SIGBUS when its pages are touched), and each
//!   declaration symbol asked for must either be absent or have the declaration's size, and
//!   one of them must be there;
//! - probes it first in a child process (Linux): the loader, the caller's checks of the
//!   declarations and their register functions run there, so a corrupt file that crashes the
//!   system loader, a NULL in a declaration or a register function that crashes kills the
//!   child, and the load is an error naming the file and the signal ([`LoadError::Crashed`]);
//! - then does the same in this process, and never unloads the library (its code stays
//!   referenced by what it registered).
//!
//! What no check can prevent: loading a library runs its code (its initialisers, then its
//! register function, in the probe and again in this process). A library that behaves in the
//! probe and not afterwards, or a malicious one, can still crash the process or do anything
//! the process may do. Load only files you built or trust.
//!
//! ```no_run
//! use std::path::Path;
//! let wanted = [plugin_host::Declared { symbol: "MY_DECLARATION", size: 32, align: 8 }];
//! let found = plugin_host::load(Path::new("./libmine.so"), &wanted, &|_lib, found| {
//!     // Read and check the declarations found, call their register functions.
//!     Ok(found.to_vec())
//! })?;
//! # Ok::<(), plugin_host::LoadError>(())
//! ```

use std::ffi::c_char;
use std::io::Read as _;
use std::path::{Path, PathBuf};

/// The compiler that built this crate, NUL-terminated: what crosses a plugin boundary are
/// Rust trait objects, which only one compiler version lays out the same way, so a host and
/// its plugins check that they agree on it.
pub const RUSTC_VERSION: &str = concat!(env!("PLUGIN_HOST_RUSTC_VERSION"), "\0");

/// The largest plugin file read: 1 GiB.
pub const LIBRARY_MAX_BYTES: u64 = 1 << 30;

/// Why a plugin was refused.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum LoadError {
    /// The file could not be read or loaded, or is not a plugin for this machine.
    #[error("plugin {path}: cannot load: {message}")]
    Load {
        /// The file.
        path: PathBuf,
        /// What the loader said.
        message: String,
    },
    /// The file has none of the declarations asked for, or a broken one.
    #[error("plugin {path}: {message}")]
    Symbol {
        /// The file.
        path: PathBuf,
        /// Which symbol, what is wrong, and the macro that writes it.
        message: String,
    },
    /// Declaration and host disagree.
    #[error("plugin {path}: {what} mismatch: the plugin has {plugin}, the host has {host}")]
    Mismatch {
        /// The file.
        path: PathBuf,
        /// `ABI version`, `rustc version`, `sot-core version`, …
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
}

/// A declaration a host looks for: its symbol, and the size and alignment of its type.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Declared {
    /// The exported name, without a NUL (`SOT_PLUGIN_DECLARATION`).
    pub symbol: &'static str,
    /// `size_of` the declaration's type.
    pub size: usize,
    /// `align_of` the declaration's type.
    pub align: usize,
}

impl Declared {
    /// The declaration of type `D` under `symbol`.
    pub const fn of<D>(symbol: &'static str) -> Self {
        Self {
            symbol,
            size: std::mem::size_of::<D>(),
            align: std::mem::align_of::<D>(),
        }
    }
}

/// The file to open: a name without a slash is looked for in the current directory (dlopen
/// would search the system's library path instead, and not find `libfoo.so` beside the user).
fn resolve(path: &Path) -> Result<PathBuf, LoadError> {
    let bare = path.components().count() == 1 && !path.to_string_lossy().contains('/');
    if !bare {
        return Ok(path.to_owned());
    }
    let here = Path::new(".").join(path);
    if here.is_file() {
        Ok(here)
    } else {
        Err(LoadError::Load {
            path: path.to_owned(),
            message: format!(
                "no such file in the current directory (give its path, for example ./{0} or \
                 target/release/{0})",
                path.display()
            ),
        })
    }
}

/// An error and the causes it carries (libloading keeps the OS's reason in `source()`): for
/// a host's own messages about a loaded library.
pub fn chain(e: &dyn std::error::Error) -> String {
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

/// Opens `path` for reading if it is a regular file of at most `max_bytes`, and returns the
/// open file with its bytes: the caller hands the system loader the very file it checked
/// (through `/proc/self/fd`), not whatever the path names by then. A FIFO would block on
/// `open`, and `/dev/zero` would be read until memory runs out: both are refused first.
pub fn open_and_read(path: &Path, max_bytes: u64) -> Result<(std::fs::File, Vec<u8>), String> {
    let meta = std::fs::metadata(path).map_err(|e| e.to_string())?;
    if !meta.is_file() {
        return Err("not a regular file (a directory, a FIFO, a socket or a device)".into());
    }
    let f = std::fs::File::open(path).map_err(|e| e.to_string())?;
    // The open file itself: the path may have been swapped since the check above.
    let meta = f.metadata().map_err(|e| e.to_string())?;
    if !meta.is_file() {
        return Err("not a regular file".into());
    }
    if meta.len() > max_bytes {
        return Err(format!(
            "{} bytes, more than the {max_bytes} allowed",
            meta.len()
        ));
    }
    let mut data = Vec::with_capacity(usize::try_from(meta.len()).unwrap_or(0));
    (&f).take(max_bytes + 1)
        .read_to_end(&mut data)
        .map_err(|e| e.to_string())?;
    if data.len() as u64 > max_bytes {
        return Err(format!("more than the {max_bytes} bytes allowed"));
    }
    Ok((f, data))
}

/// Reads the file's headers before the system loader maps it (see the module docs); `data`
/// is the file's bytes, `path` names it in errors. Returns which of `wanted` the file has.
#[cfg(target_os = "linux")]
fn check_bytes(data: &[u8], path: &Path, wanted: &[Declared]) -> Result<Vec<bool>, LoadError> {
    use object::{Object, ObjectSegment, ObjectSymbol};
    let load = |message: String| LoadError::Load {
        path: path.to_owned(),
        message,
    };
    let file =
        object::File::parse(data).map_err(|e| load(format!("not a shared library ({e})")))?;
    // `object` reads the program and section header tables lazily: check here that the file
    // covers both, as the system loader assumes.
    let loads = match object::FileKind::parse(data) {
        Ok(object::FileKind::Elf64) => {
            elf_layout::<object::elf::FileHeader64<object::Endianness>>(data)
        }
        Ok(object::FileKind::Elf32) => {
            elf_layout::<object::elf::FileHeader32<object::Endianness>>(data)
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
    let symbol = |d: &Declared, message: String| LoadError::Symbol {
        path: path.to_owned(),
        message: format!("its symbol {}: {message}", d.symbol),
    };
    let mut found = Vec::with_capacity(wanted.len());
    for d in wanted {
        let Some(sym) = file.dynamic_symbols().find(|s| s.name() == Ok(d.symbol)) else {
            found.push(false);
            continue;
        };
        let (want, align) = (d.size as u64, d.align as u64);
        if !mapped(&loads, sym.address(), want) || sym.address() % align != 0 {
            return Err(symbol(
                d,
                format!(
                    "its address {:#x} is outside the loaded segments or not {align}-byte aligned",
                    sym.address()
                ),
            ));
        }
        if sym.size() != want {
            return Err(symbol(
                d,
                format!(
                    "it is {} bytes, a declaration of this ABI is {want}",
                    sym.size()
                ),
            ));
        }
        found.push(true);
    }
    Ok(found)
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
    use object::Endian as _;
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
    // Tables the loader walks by address and size: the address's entry needs its size's
    // (glibc reads the size through a NULL pointer otherwise, at load or at exit), and the
    // whole table must lie in the loaded segments.
    let value = |tag: u32| {
        dynamic.iter().find_map(|d| {
            let t: u64 = d.d_tag(endian).into();
            (t == u64::from(tag)).then(|| d.d_val(endian).into())
        })
    };
    for (table, size, name) in [
        (elf::DT_INIT_ARRAY, elf::DT_INIT_ARRAYSZ, "INIT_ARRAY"),
        (elf::DT_FINI_ARRAY, elf::DT_FINI_ARRAYSZ, "FINI_ARRAY"),
        (
            elf::DT_PREINIT_ARRAY,
            elf::DT_PREINIT_ARRAYSZ,
            "PREINIT_ARRAY",
        ),
        (elf::DT_RELA, elf::DT_RELASZ, "RELA"),
        (elf::DT_REL, elf::DT_RELSZ, "REL"),
        (elf::DT_JMPREL, elf::DT_PLTRELSZ, "JMPREL"),
        (elf::DT_STRTAB, elf::DT_STRSZ, "STRTAB"),
    ] {
        let (Some(at), sz) = (value(table), value(size)) else {
            continue;
        };
        let Some(sz): Option<u64> = sz else {
            return Err(format!("the dynamic table has DT_{name} but not its size"));
        };
        if sz > 0 && !mapped(&loads, at, sz) {
            return Err(format!(
                "DT_{name} ({sz} bytes at {at:#x}) is outside the loaded segments"
            ));
        }
    }
    // Every relocation writes where its offset says: it must say a writable loaded
    // segment (a corrupt offset would otherwise write anywhere in the host, in silence), and
    // name a symbol the table has.
    if std::mem::size_of::<H::Word>() == 8 {
        let symbols = sections
            .iter()
            .find(|sh| sh.sh_type(endian) == elf::SHT_DYNSYM)
            .map_or(0, |sh| {
                let size: u64 = sh.sh_size(endian).into();
                size / 24
            });
        let file_offset = |addr: u64, len: u64| {
            loads.iter().find_map(|&(v, _, o, f, _)| {
                (addr >= v && addr.checked_add(len)? <= v.saturating_add(f)).then(|| o + (addr - v))
            })
        };
        for (table, size) in [
            (elf::DT_RELA, elf::DT_RELASZ),
            (elf::DT_JMPREL, elf::DT_PLTRELSZ),
        ] {
            let (Some(at), Some(sz)) = (value(table), value(size)) else {
                continue;
            };
            let Some(off) = file_offset(at, sz) else {
                return Err(format!("relocations at {at:#x} are not in the file"));
            };
            let bytes = data
                .get(off as usize..(off + sz) as usize)
                .ok_or("relocations past the end of the file")?;
            for (i, r) in bytes.chunks_exact(24).enumerate() {
                let word = |k: usize| {
                    let mut b = [0u8; 8];
                    b.copy_from_slice(&r[k..k + 8]);
                    if endian.is_little_endian() {
                        u64::from_le_bytes(b)
                    } else {
                        u64::from_be_bytes(b)
                    }
                };
                let (r_offset, r_info) = (word(0), word(8));
                let writable = loads.iter().any(|&(v, m, _, _, pf)| {
                    pf & elf::PF_W != 0
                        && r_offset >= v
                        && r_offset
                            .checked_add(8)
                            .is_some_and(|e| e <= v.saturating_add(m))
                });
                if !writable {
                    return Err(format!(
                        "relocation {i} writes at {r_offset:#x}, outside the writable segments"
                    ));
                }
                let sym = r_info >> 32;
                if sym >= symbols.max(1) {
                    return Err(format!(
                        "relocation {i} names symbol {sym}; the table has {symbols}"
                    ));
                }
            }
        }
    }
    for (entry, want, name) in [
        (elf::DT_RELAENT, 24u64, "RELAENT"),
        (elf::DT_SYMENT, 24, "SYMENT"),
    ] {
        if std::mem::size_of::<H::Word>() == 8
            && let Some(v) = value(entry)
            && v != want
        {
            return Err(format!("DT_{name} is {v}, expected {want}"));
        }
    }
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
fn check_bytes(_data: &[u8], _path: &Path, wanted: &[Declared]) -> Result<Vec<bool>, LoadError> {
    // Which symbols are there is for the loader to say, after the load.
    Ok(vec![true; wanted.len()])
}

/// The longest a string of the declaration may be (bytes, before its NUL).
pub const MAX_DECLARATION_STRING: usize = 256;

/// A NUL-terminated string of at most [`MAX_DECLARATION_STRING`] bytes at `p`.
///
/// # Safety
/// `p` is NULL or points into a loaded library's memory, and the probe read the same bytes
/// without a fault (it runs the same checks first).
#[allow(unsafe_code)]
pub unsafe fn bounded_cstr(p: *const c_char, field: &str) -> Result<String, String> {
    if p.is_null() {
        return Err(format!("{field} is NULL"));
    }
    let mut bytes = Vec::new();
    for i in 0..=MAX_DECLARATION_STRING {
        // SAFETY: the probe read these same bytes without a fault before the host does.
        let b = unsafe { *p.add(i) } as u8;
        if b == 0 {
            return Ok(String::from_utf8_lossy(&bytes).into_owned());
        }
        bytes.push(b);
    }
    Err(format!(
        "{field} has no end within {MAX_DECLARATION_STRING} bytes"
    ))
}

/// The declaration a plugin exports for one core (`#[repr(C)]`): each core names it (sot-core's
/// `PluginDeclaration`, bt-core's `BtPluginDeclaration`) with its registrar `R`, and a library
/// may export one for each. `abi_version` comes first and keeps its place in every ABI version,
/// so that the host can read it before trusting anything else.
#[repr(C)]
pub struct Declaration<R> {
    /// The core's ABI version the plugin was built for.
    pub abi_version: u32,
    /// NUL-terminated `rustc --version` of the plugin.
    pub rustc_version: *const c_char,
    /// NUL-terminated version of the core the plugin was built against.
    pub core_version: *const c_char,
    /// Registers the plugin's types; returns 0 on success, 1 if it panicked. `None` (NULL)
    /// is refused.
    pub register: Option<unsafe extern "C" fn(*mut R) -> i32>,
}

// SAFETY: a declaration is immutable static data: two pointers to static strings and a
// function pointer.
#[allow(unsafe_code)]
unsafe impl<R> Sync for Declaration<R> {}

/// What a core expects of its declaration, for [`collect`].
#[derive(Debug, Clone, Copy)]
pub struct Expected {
    /// Its symbol, size and alignment.
    pub declared: Declared,
    /// The host's ABI version, and its name in a mismatch (`ABI version`).
    pub abi_version: u32,
    /// The name of the ABI version in a mismatch.
    pub abi_what: &'static str,
    /// The host core's version (a trailing NUL is ignored), and its names: in a mismatch
    /// (`sot-core version`) and as a field (`sot_core_version is NULL`).
    pub core_version: &'static str,
    /// See `core_version`.
    pub core_what: &'static str,
    /// See `core_version`.
    pub core_field: &'static str,
    /// Ends the error when the symbol is missing: the macro that writes it.
    pub hint: &'static str,
}

/// Reads `expected`'s declaration in `lib` and checks it (the ABI version first, then no NULL,
/// strings of bounded length, the rustc and core versions the host's), then runs its register
/// function into a fresh registrar: what the plugin registers, on nothing yet.
pub fn collect<R: Default>(
    lib: &libloading::Library,
    path: &Path,
    expected: &Expected,
) -> Result<R, LoadError> {
    let decl = declaration::<Declaration<R>>(lib, &expected.declared, path, expected.hint)?;
    let broken = |message: String| LoadError::Declaration {
        path: path.to_owned(),
        message,
    };
    if decl.is_null() {
        return Err(broken("its address is NULL".into()));
    }
    let trim = |s: &'static str| s.trim_end_matches('\0');
    // SAFETY: `decl` is the declaration symbol of `lib`, which stays loaded; its first field
    // is a u32 in every ABI version.
    #[allow(unsafe_code)]
    let abi = unsafe { (*decl).abi_version };
    check_version(
        path,
        expected.abi_what,
        &abi.to_string(),
        &expected.abi_version.to_string(),
    )?;
    // SAFETY: the ABI version matches, so the layout is this one; the strings are read within
    // bounds, as the probe read them first.
    #[allow(unsafe_code)]
    let (rustc, core, register) = unsafe {
        (
            bounded_cstr((*decl).rustc_version, "rustc_version").map_err(broken)?,
            bounded_cstr((*decl).core_version, expected.core_field).map_err(broken)?,
            (*decl).register,
        )
    };
    check_version(path, "rustc version", &rustc, trim(RUSTC_VERSION))?;
    check_version(path, expected.core_what, &core, trim(expected.core_version))?;
    let register = register.ok_or_else(|| broken("register is NULL".into()))?;
    let mut registrar = R::default();
    // SAFETY: the declaration was checked; the register function takes an exclusive pointer
    // to a live registrar and catches its own panics (the export macros write it so).
    #[allow(unsafe_code)]
    let rc = unsafe { register(&mut registrar) };
    if rc != 0 {
        return Err(LoadError::Panicked {
            path: path.to_owned(),
        });
    }
    Ok(registrar)
}

/// `Ok` when the plugin's `plugin` equals the host's `host`; a [`LoadError::Mismatch`] naming
/// `what` and both sides otherwise.
pub fn check_version(path: &Path, what: &str, plugin: &str, host: &str) -> Result<(), LoadError> {
    if plugin == host {
        return Ok(());
    }
    Err(LoadError::Mismatch {
        path: path.to_owned(),
        what: what.to_owned(),
        plugin: plugin.to_owned(),
        host: host.to_owned(),
    })
}

/// The address of the declaration `d` in `lib`, as a pointer to `D` (nothing is read through
/// it here); `hint` ends the error when it is missing (the macro that writes it).
pub fn declaration<D>(
    lib: &libloading::Library,
    d: &Declared,
    path: &Path,
    hint: &str,
) -> Result<*const D, LoadError> {
    let mut name = Vec::with_capacity(d.symbol.len() + 1);
    name.extend_from_slice(d.symbol.as_bytes());
    name.push(0);
    // SAFETY: the symbol is looked up as a pointer; nothing is read through it here.
    #[allow(unsafe_code)]
    unsafe {
        lib.get::<*const D>(name.as_slice())
            .map(|s| *s)
            .map_err(|e| LoadError::Symbol {
                path: path.to_owned(),
                message: format!("no symbol {} ({}); {hint}", d.symbol, chain(&e)),
            })
    }
}

/// Opens a library with every relocation done at once (`RTLD_NOW`), in the probe as in the
/// host: a broken relocation then shows while loading, in the probe, not in a later call.
#[allow(unsafe_code)]
fn open_library(file: &Path) -> Result<libloading::Library, String> {
    // SAFETY: loading a library runs its initialisers; see `Registry::load_plugin`.
    #[cfg(unix)]
    let lib = unsafe {
        libloading::os::unix::Library::open(
            Some(file),
            libloading::os::unix::RTLD_NOW | libloading::os::unix::RTLD_LOCAL,
        )
    }
    .map(libloading::Library::from);
    // SAFETY: as above.
    #[cfg(not(unix))]
    let lib = unsafe { libloading::Library::new(file) };
    lib.map_err(|e| chain(&e))
}

/// One plugin load at a time in this process: the probe forks, and a fork taken while
/// another thread is inside the system loader could leave the child waiting on its lock.
static LOADING: std::sync::Mutex<()> = std::sync::Mutex::new(());

/// The open files of the libraries this process loaded, kept open for its life (the
/// libraries are never unloaded either). The system loader knows a library by the name it
/// was opened with, `/proc/self/fd/N`, and returns the library already loaded under a name
/// it has seen: were `N` closed and reused by the next plugin's file, loading that plugin
/// would hand back the first one. Keeping `N` open keeps every name unique.
static LOADED_FILES: std::sync::Mutex<Vec<std::fs::File>> = std::sync::Mutex::new(Vec::new());

/// The probe: the file is loaded in a child process first (fork; dlopen, dlsym, the
/// caller's checks of the declarations and its register functions there), which reports back
/// through a pipe.
/// A corrupt file that crashes the system loader, or a register function that crashes, kills
/// the child, not the host.
#[cfg(target_os = "linux")]
mod probe {
    use super::{LoadError, open_library};
    use std::path::Path;
    use std::time::{Duration, Instant};

    /// A probe that has not answered by then is killed and the load refused (a plugin's
    /// initialiser that never returns, or a loader lock left held at the fork).
    pub const TIMEOUT: Duration = Duration::from_secs(30);

    /// What the child found, as it crosses the pipe: a tag, then NUL-separated fields.
    pub(super) fn encode(r: &Result<(), LoadError>) -> Vec<u8> {
        let fields: Vec<&str> = match r {
            Ok(()) => vec!["ok"],
            Err(LoadError::Load { message, .. }) => vec!["load", message],
            Err(LoadError::Symbol { message, .. }) => vec!["symbol", message],
            Err(LoadError::Mismatch {
                what, plugin, host, ..
            }) => vec!["mismatch", what, plugin, host],
            Err(LoadError::Panicked { .. }) => vec!["panicked"],
            Err(LoadError::Declaration { message, .. }) => vec!["declaration", message],
            Err(LoadError::Crashed { message, .. }) => vec!["crashed", message],
        };
        fields.join("\0").into_bytes()
    }

    pub(super) fn decode(bytes: &[u8], path: &Path) -> Result<(), LoadError> {
        let text = String::from_utf8_lossy(bytes);
        let f: Vec<&str> = text.split('\0').collect();
        let p = || path.to_owned();
        let field = |i: usize| f.get(i).copied().unwrap_or("").to_owned();
        Err(match f[0] {
            "ok" => return Ok(()),
            "symbol" => LoadError::Symbol {
                path: p(),
                message: field(1),
            },
            "mismatch" => LoadError::Mismatch {
                path: p(),
                what: field(1),
                plugin: field(2),
                host: field(3),
            },
            "panicked" => LoadError::Panicked { path: p() },
            "declaration" => LoadError::Declaration {
                path: p(),
                message: field(1),
            },
            "load" => LoadError::Load {
                path: p(),
                message: field(1),
            },
            "crashed" => LoadError::Crashed {
                path: p(),
                message: field(1),
            },
            _ => LoadError::Crashed {
                path: p(),
                message: "the probe process gave no answer".into(),
            },
        })
    }

    /// What the child does: everything the host will do (`body` gets the library as the host
    /// will), its results dropped.
    #[allow(unsafe_code)]
    fn in_child(
        file: &Path,
        shown: &Path,
        body: &dyn Fn(&libloading::Library) -> Result<(), LoadError>,
    ) -> Result<(), LoadError> {
        let lib = open_library(file).map_err(|message| LoadError::Load {
            path: shown.to_owned(),
            message,
        })?;
        body(&lib)?;
        // The host runs the library's finalisers when it exits (the library is never
        // unloaded): the probe runs them now, so that a corrupt finaliser table crashes the
        // probe, not the host at its exit.
        #[cfg(all(target_env = "gnu", target_pointer_width = "64"))]
        {
            let raw: libloading::os::unix::Library = lib.into();
            // SAFETY: `raw` is a live handle; `run_finalisers` reads the loader's own record
            // of it.
            unsafe { run_finalisers(raw.into_raw()) };
        }
        #[cfg(not(all(target_env = "gnu", target_pointer_width = "64")))]
        std::mem::forget(lib);
        Ok(())
    }

    /// The start of glibc's `struct link_map` (public in `<link.h>`).
    #[cfg(all(target_env = "gnu", target_pointer_width = "64"))]
    #[repr(C)]
    struct LinkMap {
        l_addr: usize,
        l_name: *const std::ffi::c_char,
        l_ld: *const Dyn,
    }

    /// `Elf64_Dyn`.
    #[cfg(all(target_env = "gnu", target_pointer_width = "64"))]
    #[repr(C)]
    struct Dyn {
        d_tag: i64,
        d_val: u64,
    }

    /// Runs the library's finalisers as glibc does at exit: `DT_FINI_ARRAY` from its end,
    /// then `DT_FINI`.
    ///
    /// # Safety
    /// `handle` is a live `dlopen` handle, in a process about to end.
    #[cfg(all(target_env = "gnu", target_pointer_width = "64"))]
    #[allow(unsafe_code)]
    unsafe fn run_finalisers(handle: *mut std::ffi::c_void) {
        const DT_NULL: i64 = 0;
        const DT_FINI: i64 = 13;
        const DT_FINI_ARRAY: i64 = 26;
        const DT_FINI_ARRAYSZ: i64 = 28;
        let mut lm: *const LinkMap = std::ptr::null();
        // SAFETY: RTLD_DI_LINKMAP writes one pointer.
        let ok = unsafe {
            libc::dlinfo(
                handle,
                libc::RTLD_DI_LINKMAP,
                (&raw mut lm).cast::<std::ffi::c_void>(),
            )
        };
        if ok != 0 || lm.is_null() {
            return;
        }
        // SAFETY: the loader's record of a library it loaded; its dynamic table was checked
        // against the file's loaded segments before the load.
        unsafe {
            let base = (*lm).l_addr;
            let (mut array, mut size, mut fini) = (0u64, 0u64, 0u64);
            let mut d = (*lm).l_ld;
            while !d.is_null() && (*d).d_tag != DT_NULL {
                match (*d).d_tag {
                    DT_FINI_ARRAY => array = (*d).d_val,
                    DT_FINI_ARRAYSZ => size = (*d).d_val,
                    DT_FINI => fini = (*d).d_val,
                    _ => {}
                }
                d = d.add(1);
            }
            if array != 0 {
                let fns = (base + array as usize) as *const Option<unsafe extern "C" fn()>;
                for i in (0..(size as usize / std::mem::size_of::<usize>())).rev() {
                    if let Some(f) = *fns.add(i) {
                        f();
                    }
                }
            }
            if fini != 0 {
                let f: unsafe extern "C" fn() = std::mem::transmute(base + fini as usize);
                f();
            }
        }
    }

    fn signal_name(sig: i32) -> String {
        let name = match sig {
            libc::SIGSEGV => "SIGSEGV",
            libc::SIGBUS => "SIGBUS",
            libc::SIGABRT => "SIGABRT",
            libc::SIGILL => "SIGILL",
            libc::SIGFPE => "SIGFPE",
            libc::SIGKILL => "SIGKILL",
            libc::SIGTRAP => "SIGTRAP",
            _ => return format!("signal {sig}"),
        };
        format!("{name} (signal {sig})")
    }

    /// Probes `file` (the path the loader opens) in a child process, which runs `body` on
    /// it; `shown` names it in errors.
    #[allow(unsafe_code)]
    pub fn run(
        file: &Path,
        shown: &Path,
        body: &dyn Fn(&libloading::Library) -> Result<(), LoadError>,
    ) -> Result<(), LoadError> {
        let fail = |message: String| LoadError::Crashed {
            path: shown.to_owned(),
            message,
        };
        let mut fds = [0i32; 2];
        // SAFETY: `fds` has room for the two descriptors.
        if unsafe { libc::pipe2(fds.as_mut_ptr(), libc::O_CLOEXEC) } != 0 {
            return Err(fail(format!(
                "cannot start the probe: pipe: {}",
                std::io::Error::last_os_error()
            )));
        }
        let (rd, wr) = (fds[0], fds[1]);
        // SAFETY: the child only loads the library, writes to the pipe and `_exit`s; it never
        // returns into the host's code.
        let pid = unsafe { libc::fork() };
        if pid < 0 {
            // SAFETY: both are our descriptors.
            unsafe {
                libc::close(rd);
                libc::close(wr);
            }
            return Err(fail(format!(
                "cannot start the probe: fork: {}",
                std::io::Error::last_os_error()
            )));
        }
        if pid == 0 {
            // SAFETY: in the child: close our copy of the read end, answer, and leave without
            // running the host's exit handlers.
            unsafe {
                libc::close(rd);
                let r = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
                    in_child(file, shown, body)
                }))
                .unwrap_or_else(|_| {
                    Err(LoadError::Panicked {
                        path: shown.to_owned(),
                    })
                });
                let msg = encode(&r);
                let mut off = 0;
                while off < msg.len() {
                    let n = libc::write(wr, msg[off..].as_ptr().cast(), msg.len() - off);
                    if n <= 0 {
                        break;
                    }
                    off += n as usize;
                }
                libc::_exit(0);
            }
        }
        // SAFETY: the parent's copy of the write end: closed, so that the read sees EOF
        // when the child is gone.
        unsafe { libc::close(wr) };
        let start = Instant::now();
        let mut answer = Vec::new();
        let mut timed_out = false;
        loop {
            let left = TIMEOUT.saturating_sub(start.elapsed());
            if left.is_zero() {
                timed_out = true;
                break;
            }
            let mut pfd = libc::pollfd {
                fd: rd,
                events: libc::POLLIN,
                revents: 0,
            };
            let ms = left.as_millis().min(1000) as i32;
            // SAFETY: one valid pollfd.
            let n = unsafe { libc::poll(&mut pfd, 1, ms) };
            if n < 0 {
                if std::io::Error::last_os_error().kind() == std::io::ErrorKind::Interrupted {
                    continue;
                }
                break;
            }
            if n == 0 {
                continue;
            }
            let mut buf = [0u8; 4096];
            // SAFETY: `buf` is writable for its length.
            let k = unsafe { libc::read(rd, buf.as_mut_ptr().cast(), buf.len()) };
            if k <= 0 {
                break;
            }
            answer.extend_from_slice(&buf[..k as usize]);
        }
        // SAFETY: our descriptor; the child is ours to kill and reap.
        unsafe {
            libc::close(rd);
            if timed_out {
                libc::kill(pid, libc::SIGKILL);
            }
        }
        let mut status = 0;
        loop {
            // SAFETY: `pid` is our child.
            let r = unsafe { libc::waitpid(pid, &mut status, 0) };
            if r == pid {
                break;
            }
            if std::io::Error::last_os_error().kind() != std::io::ErrorKind::Interrupted {
                return Err(fail(format!(
                    "waiting for the probe: {}",
                    std::io::Error::last_os_error()
                )));
            }
        }
        if timed_out {
            return Err(fail(format!(
                "loading it in the probe process did not finish within {} s",
                TIMEOUT.as_secs()
            )));
        }
        if libc::WIFSIGNALED(status) {
            return Err(fail(format!(
                "loading it killed the probe process with {}: the file is corrupt, or its \
                 initialisers, register function or finalisers crash",
                signal_name(libc::WTERMSIG(status))
            )));
        }
        if answer.is_empty() {
            return Err(fail(format!(
                "the probe process exited with status {} without an answer (the plugin's \
                 code ended the process)",
                libc::WEXITSTATUS(status)
            )));
        }
        decode(&answer, shown)
    }
}

/// What [`load`] runs on the loaded library, in the probe and then here: it gets the library
/// and which of the wanted declarations the file has.
pub type Body<'a, T> = dyn Fn(&libloading::Library, &[bool]) -> Result<T, LoadError> + 'a;

/// Loads the plugin at `path` (see the module docs), looking for the declarations `wanted`:
/// `body` reads and checks those the file has (`found[i]` for `wanted[i]`) and calls their
/// register functions, first in the probe process, then here; what it returns here is the
/// answer. The library is never unloaded. Errors name the file and say why (the OS's reason
/// when the loader refused it, the signal when the probe crashed).
pub fn load<T>(path: &Path, wanted: &[Declared], body: &Body<'_, T>) -> Result<T, LoadError> {
    let p = || path.to_owned();
    let file = resolve(path)?;
    let (opened, data) = open_and_read(&file, LIBRARY_MAX_BYTES)
        .map_err(|message| LoadError::Load { path: p(), message })?;
    let found = check_bytes(&data, path, wanted)?;
    drop(data);
    if !found.iter().any(|f| *f) {
        let names: Vec<&str> = wanted.iter().map(|d| d.symbol).collect();
        return Err(LoadError::Symbol {
            path: p(),
            message: format!(
                "no symbol {} in its dynamic symbol table: not a plugin for this host",
                names.join(" or ")
            ),
        });
    }
    #[cfg(target_os = "linux")]
    let file = {
        use std::os::fd::AsRawFd as _;
        PathBuf::from(format!("/proc/self/fd/{}", opened.as_raw_fd()))
    };
    let _one_at_a_time = LOADING
        .lock()
        .unwrap_or_else(std::sync::PoisonError::into_inner);
    #[cfg(target_os = "linux")]
    probe::run(&file, path, &|lib| body(lib, &found).map(drop))?;
    // Loading a library runs its initialisers. The user asked for this file by name; it is
    // the documented way to extend the host (see the module docs for what no check can
    // prevent).
    let lib = open_library(&file).map_err(|message| LoadError::Load { path: p(), message })?;
    // Loaded, so known to the system loader by the descriptor's name from now on.
    LOADED_FILES
        .lock()
        .unwrap_or_else(std::sync::PoisonError::into_inner)
        .push(opened);
    let out = body(&lib, &found);
    // The plugin's code is referenced by what it registered: never unload it.
    std::mem::forget(lib);
    out
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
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

    /// Files that are not plugins are refused before the system loader sees them, and the
    /// error names the file.
    #[cfg(target_os = "linux")]
    #[test]
    fn files_that_are_not_libraries_are_refused_by_name() {
        let dir = std::env::temp_dir().join(format!("plugin-host-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let text = dir.join("notes.txt");
        std::fs::write(&text, "not a library").unwrap();
        let wanted = [Declared::of::<u64>("X_DECLARATION")];
        let body = |_: &libloading::Library, _: &[bool]| Ok(());
        for (p, why) in [
            (text.as_path(), "not a shared library"),
            (dir.as_path(), "not a regular file"),
            (Path::new("/dev/zero"), "not a regular file"),
        ] {
            let e = load(p, &wanted, &body).unwrap_err();
            let s = e.to_string();
            assert!(
                s.contains(&p.display().to_string()) && s.contains(why),
                "{s}"
            );
        }
        // This test binary is an ELF file (a position-independent executable, which the
        // headers cannot tell from a library) without the declaration.
        let me = std::env::current_exe().unwrap();
        let e = load(&me, &wanted, &body).unwrap_err().to_string();
        assert!(e.contains("no symbol X_DECLARATION"), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[cfg(target_os = "linux")]
    proptest::proptest! {
        /// What the probe finds crosses the pipe unchanged: decode(encode(r)) = r for every
        /// answer, whatever its messages hold (but NUL, which the loader's and the
        /// declaration's strings cannot contain).
        #[test]
        fn probe_answers_round_trip(kind in 0u8..7, a in "[^\\x00]{0,40}", b in "[^\\x00]{0,40}", c in "[^\\x00]{0,40}") {
            let path = PathBuf::from("lib.so");
            let r = match kind {
                0 => Ok(()),
                1 => Err(LoadError::Load { path: path.clone(), message: a }),
                2 => Err(LoadError::Symbol { path: path.clone(), message: a }),
                3 => Err(LoadError::Mismatch { path: path.clone(), what: a, plugin: b, host: c }),
                4 => Err(LoadError::Panicked { path: path.clone() }),
                5 => Err(LoadError::Declaration { path: path.clone(), message: a }),
                _ => Err(LoadError::Crashed { path: path.clone(), message: a }),
            };
            let back = probe::decode(&probe::encode(&r), &path);
            proptest::prop_assert_eq!(back, r);
        }
    }

    #[test]
    fn versions_are_compared_exactly_and_named() {
        assert!(check_version(Path::new("a.so"), "ABI version", "2", "2").is_ok());
        let e = check_version(Path::new("a.so"), "bt-core version", "0.1.0", "0.2.0").unwrap_err();
        assert_eq!(
            e.to_string(),
            "plugin a.so: bt-core version mismatch: the plugin has 0.1.0, the host has 0.2.0"
        );
    }
}
