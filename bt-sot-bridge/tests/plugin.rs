//! Dynamic task plugins: the example plugin is built, loaded and used by a tree; a wrong ABI,
//! a missing file and a missing symbol are clear errors.
#![allow(clippy::unwrap_used)] // a failed unwrap is a failed test

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::{Arc, OnceLock};

use bt_core::NodeStatus;
use bt_sot_bridge::example::{Session, run};
use bt_sot_bridge::runner::Lockstep;
use sot_core::plugin::PluginError;
use sot_core::registry::Registry;
use sot_panda::Panda;

fn lib_name(crate_name: &str) -> String {
    format!(
        "{}{}{}",
        std::env::consts::DLL_PREFIX,
        crate_name.replace('-', "_"),
        std::env::consts::DLL_SUFFIX
    )
}

/// Builds the plugin crates once, into their own target folder (the outer `cargo test` may
/// still hold the main one).
fn plugins() -> &'static PathBuf {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| {
        let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
        let target = root.join("target/plugin-tests");
        let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
        say(
            "building the seven plugin crates into target/plugin-tests (their own target \
             folder: the outer cargo test holds the main one); cold, about 3-4 min on 2 cores \
             (~400 MB), then seconds",
        );
        let t0 = std::time::Instant::now();
        let status = Command::new(cargo)
            .current_dir(&root)
            .args([
                "build",
                "-q",
                "-p",
                "custom-task-plugin",
                "-p",
                "bad-abi-plugin",
                "-p",
                "dh-robot-plugin",
                "-p",
                "null-strings-plugin",
                "-p",
                "null-register-plugin",
                "-p",
                "bt-node-plugin",
                "-p",
                "both-kinds-plugin",
            ])
            .arg("--target-dir")
            .arg(&target)
            .status()
            .unwrap();
        say(&format!(
            "the plugin crates built in {:.0} s",
            t0.elapsed().as_secs_f64()
        ));
        assert!(status.success(), "building the plugins failed");
        target.join("debug")
    })
}

#[test]
fn the_example_plugin_loads_and_a_tree_uses_it() {
    let mut reg = Registry::with_linked();
    let info = reg
        .load_plugin(&plugins().join(lib_name("custom-task-plugin")))
        .unwrap();
    assert_eq!(info.task_types, vec!["KeepInSphere"]);
    // The goal lies outside the sphere: the plugin's constraint (priority 1) keeps the TCP in.
    let xml = r#"<root BTCPP_format="4"><BehaviorTree ID="T">
      <Sequence>
        <KeepInSphere center="0.31;0;0.49" radius="0.08"/>
        <PositionBlocking target="0.5;0.2;0.4" threshold="0.001" timeout="2"/>
      </Sequence></BehaviorTree></root>"#;
    let mut s = Session::with_registry(
        xml,
        Path::new("t.xml"),
        Arc::new(Panda::new()),
        &Panda::NEUTRAL,
        reg,
    )
    .unwrap();
    let r = run(
        &mut s,
        Lockstep {
            max_time: 3.0,
            ..Lockstep::default()
        },
        10,
    )
    .unwrap();
    assert_eq!(
        r.status,
        Some(NodeStatus::Failure),
        "the goal is unreachable: timeout"
    );
    let centre = nalgebra::Vector3::new(0.31, 0.0, 0.49);
    let worst = r
        .tcp
        .iter()
        .map(|(_, p)| (nalgebra::Vector3::from(*p) - centre).norm())
        .fold(0.0, f64::max);
    assert!(worst <= 0.08 + 1e-4, "the TCP left the sphere: {worst}");
    assert!(worst > 0.07, "the constraint was reached: {worst}");
}

#[test]
fn a_wrong_abi_version_is_refused_naming_both_sides() {
    let mut reg = Registry::with_builtins();
    let e = reg
        .load_plugin(&plugins().join(lib_name("bad-abi-plugin")))
        .unwrap_err();
    match &e {
        PluginError::Mismatch {
            what, plugin, host, ..
        } => {
            assert_eq!(*what, "ABI version");
            assert_eq!(plugin, "999");
            assert_eq!(host, &sot_core::plugin::ABI_VERSION.to_string());
        }
        other => panic!("{other:?}"),
    }
    assert!(e.to_string().contains("bad_abi_plugin"), "{e}");
}

/// Several plugins loaded one after another in one process each give their own types. The
/// host loads a plugin through its open file's name (`/proc/self/fd/N`); when that
/// descriptor was closed after a load, the next file got the same `N`, and the system loader
/// handed back the library already loaded under that name: the wrong-ABI plugin "loaded" as
/// the DH robot plugin (CI found it).
#[test]
fn plugins_loaded_in_turn_are_each_themselves() {
    let load = |name: &str| Registry::with_builtins().load_plugin(&plugins().join(lib_name(name)));
    let dh = load("dh-robot-plugin").unwrap();
    assert_eq!(dh.robot_types, vec!["dh"]);
    assert!(
        matches!(load("bad-abi-plugin"), Err(PluginError::Mismatch { .. })),
        "the wrong-ABI plugin after the DH plugin"
    );
    assert!(
        matches!(
            load("null-strings-plugin"),
            Err(PluginError::Declaration { .. })
        ),
        "the NULL-strings plugin after the others"
    );
    let custom = load("custom-task-plugin").unwrap();
    assert_eq!(custom.task_types, vec!["KeepInSphere"]);
    assert!(custom.robot_types.is_empty(), "{custom:?}");
    // The same file again is the same library, registered anew.
    assert_eq!(load("dh-robot-plugin").unwrap().robot_types, vec!["dh"]);
}

#[test]
fn missing_files_and_symbols_are_errors() {
    let mut reg = Registry::with_builtins();
    let e = reg
        .load_plugin(Path::new("/nonexistent/libnothing.so"))
        .unwrap_err();
    assert!(matches!(e, PluginError::Load { .. }), "{e:?}");
    assert!(e.to_string().contains("/nonexistent/libnothing.so"), "{e}");
    // A real shared library that is not a plugin: the C maths library of the system.
    let libm = [
        "/lib/x86_64-linux-gnu/libm.so.6",
        "/usr/lib/x86_64-linux-gnu/libm.so.6",
        "/lib/aarch64-linux-gnu/libm.so.6",
        "/usr/lib/aarch64-linux-gnu/libm.so.6",
        "/lib64/libm.so.6",
        "/usr/lib64/libm.so.6",
    ]
    .into_iter()
    .map(Path::new)
    .find(|p| p.is_file())
    .expect("no libm.so.6 on this machine");
    match reg.load_plugin(libm) {
        Err(PluginError::Symbol { message, .. }) => assert!(!message.is_empty()),
        other => panic!("{other:?}"),
    }
    // A file that is no library at all.
    let f = std::env::temp_dir().join(format!("not-a-plugin-{}.so", std::process::id()));
    std::fs::write(&f, b"not an ELF file").unwrap();
    let e = reg.load_plugin(&f).unwrap_err();
    assert!(matches!(e, PluginError::Load { .. }), "{e:?}");
    std::fs::remove_file(&f).unwrap();
}

fn sotbt() -> Command {
    Command::new(env!("CARGO_BIN_EXE_sotbt"))
}

fn scratch(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("sotbt-plugin-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// The offset in the file of the declaration symbol's `st_size` (ELF64), found with `object`.
fn declaration_size_offset(bytes: &[u8]) -> usize {
    use object::{Object, ObjectSection, ObjectSymbol};
    let file = object::File::parse(bytes).unwrap();
    let sym = file
        .dynamic_symbols()
        .find(|s| s.name() == Ok("SOT_PLUGIN_DECLARATION"))
        .unwrap();
    let dynsym = file.section_by_name(".dynsym").unwrap();
    let (offset, _) = dynsym.file_range().unwrap();
    // Elf64_Sym: name u32, info u8, other u8, shndx u16, value u64, size u64.
    offset as usize + sym.index().0 * 24 + 16
}

/// `sotbt models --plugin FILE` in a child process: (exit code, or None if a signal ended it;
/// stderr).
fn load_in_child(file: &Path) -> (Option<i32>, String) {
    let out = sotbt()
        .args(["models", "--plugin"])
        .arg(file)
        .output()
        .unwrap();
    (
        out.status.code(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

/// Truncated plugin files are refused before dlopen (unchecked, the loader maps the missing
/// pages and the process dies of SIGBUS when they are touched).
#[test]
fn truncated_plugins_are_errors_not_crashes() {
    let good = std::fs::read(plugins().join(lib_name("custom-task-plugin"))).unwrap();
    let dir = scratch("truncated");
    let mut reg = Registry::with_builtins();
    for keep in [
        10,
        64,
        1000,
        good.len() / 4,
        good.len() / 2,
        good.len() * 9 / 10,
        good.len() - 1,
    ] {
        let f = dir.join(format!("cut-{keep}.so"));
        std::fs::write(&f, &good[..keep]).unwrap();
        let e = reg.load_plugin(&f).unwrap_err();
        assert!(
            matches!(e, PluginError::Load { .. } | PluginError::Symbol { .. }),
            "{keep} bytes: {e:?}"
        );
        assert!(e.to_string().contains(&*f.to_string_lossy()), "{e}");
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

/// Corrupt headers are refused before dlopen: a segment past the end of the file, an absurd
/// program-header table, another architecture, a declaration symbol of the wrong size.
#[test]
fn corrupt_headers_and_a_wrong_declaration_size_are_refused() {
    let good = std::fs::read(plugins().join(lib_name("custom-task-plugin"))).unwrap();
    let dir = scratch("corrupt");
    let mut reg = Registry::with_builtins();
    let le16 = |b: &[u8], at: usize| u16::from_le_bytes([b[at], b[at + 1]]) as usize;
    let le64 = |b: &[u8], at: usize| u64::from_le_bytes(b[at..at + 8].try_into().unwrap()) as usize;
    let phoff = le64(&good, 0x20);
    let phentsize = le16(&good, 0x36);
    let phnum = le16(&good, 0x38);
    // The first PT_LOAD (type 1): make its file size run past the end of the file.
    let load = (0..phnum)
        .map(|i| phoff + i * phentsize)
        .find(|&at| u32::from_le_bytes(good[at..at + 4].try_into().unwrap()) == 1)
        .unwrap();
    let mut past_end = good.clone();
    past_end[load + 0x20..load + 0x28].copy_from_slice(&(good.len() as u64 * 2).to_le_bytes());
    // e_phoff: the program-header table starts 10 bytes before the end of the file.
    let mut table = good.clone();
    table[0x20..0x28].copy_from_slice(&(good.len() as u64 - 10).to_le_bytes());
    let mut arch = good.clone();
    // e_machine: 0x28 is 32-bit ARM.
    arch[0x12..0x14].copy_from_slice(&0x28u16.to_le_bytes());
    let mut size = good.clone();
    let at = declaration_size_offset(&good);
    size[at..at + 8].copy_from_slice(&8u64.to_le_bytes());
    for (name, bytes, want) in [
        ("past-end", past_end, "segment"),
        ("table", table, "program header"),
        ("arch", arch, ""),
        ("size", size, "bytes"),
    ] {
        let f = dir.join(format!("{name}.so"));
        std::fs::write(&f, &bytes).unwrap();
        let e = reg.load_plugin(&f).unwrap_err();
        assert!(e.to_string().contains(want), "{name}: {e}");
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

/// Random byte flips in the parts of the file the loader reads first (the ELF header, the
/// program headers, the declaration symbol's entry) end in a clean error or a clean load,
/// never a crash. Each load runs in a child process, so that a crash is seen, not suffered.
/// Flips in the code itself cannot be checked by anyone (loading a library runs its code):
/// see `sot_core::plugin`.
#[test]
fn byte_flips_in_the_headers_never_crash_the_loader() {
    let good = std::fs::read(plugins().join(lib_name("custom-task-plugin"))).unwrap();
    let dir = scratch("flips");
    let le16 = |at: usize| u16::from_le_bytes([good[at], good[at + 1]]) as usize;
    let phoff = u64::from_le_bytes(good[0x20..0x28].try_into().unwrap()) as usize;
    let ph_end = phoff + le16(0x36) * le16(0x38);
    let sym = declaration_size_offset(&good) - 16;
    let mut regions: Vec<usize> = (0..64).collect();
    regions.extend(phoff..ph_end);
    regions.extend(sym..sym + 24);
    // A fixed generator: the same flips on every run.
    let mut x: u64 = 0x9e37_79b9_7f4a_7c15;
    let mut next = || {
        x ^= x << 13;
        x ^= x >> 7;
        x ^= x << 17;
        x
    };
    let mut outcomes = (0, 0);
    let flips: usize = std::env::var("PLUGIN_FLIPS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(40);
    for i in 0..flips {
        let mut bytes = good.clone();
        for _ in 0..3 {
            let at = regions[next() as usize % regions.len()];
            bytes[at] ^= 1 << (next() % 8);
        }
        let f = dir.join(format!("flip-{i}.so"));
        std::fs::write(&f, &bytes).unwrap();
        let (code, err) = load_in_child(&f);
        match code {
            Some(0) => outcomes.0 += 1,
            Some(2) => {
                assert!(err.contains("plugin"), "flip {i}: {err}");
                outcomes.1 += 1;
            }
            other => panic!("flip {i}: the loader ended with {other:?}: {err}"),
        }
        // Kept only when it crashed (above), for a look.
        std::fs::remove_file(&f).unwrap();
    }
    assert!(outcomes.1 > 0, "no flip was refused: {outcomes:?}");
    std::fs::remove_dir_all(&dir).unwrap();
}

/// `--plugin libfoo.so` (a bare name, as the docs show) loads the file from the current
/// directory; `sotbt models --plugin` lists the plugin's nodes for Groot2.
#[test]
fn a_bare_name_loads_from_the_current_directory_and_models_list_its_nodes() {
    let name = lib_name("custom-task-plugin");
    let out = sotbt()
        .current_dir(plugins())
        .args(["models", "--plugin", &name])
        .output()
        .unwrap();
    let models = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(models.contains("ID=\"KeepInSphere\""), "{models}");
    assert!(models.contains("ID=\"KeepInSphereBlocking\""));
    // A bare name that is not there says where it looked.
    let out = sotbt()
        .current_dir(std::env::temp_dir())
        .args(["models", "--plugin", "libnot_there.so"])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2));
    assert!(
        err.contains("libnot_there.so") && err.contains("current directory"),
        "{err}"
    );
}

/// The template's tree runs with the template's plugin: the TCP stays in the sphere, the
/// goal outside times out (its reason is printed), the retreat inside succeeds.
#[test]
fn the_template_tree_runs_with_the_template_plugin() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let dir = scratch("template-tree");
    let out = sotbt()
        .arg("run")
        .arg(root.join("examples/custom-task-plugin/tree.xml"))
        .arg("--plugin")
        .arg(plugins().join(lib_name("custom-task-plugin")))
        .arg("--out")
        .arg(&dir)
        .output()
        .unwrap();
    let s = String::from_utf8_lossy(&out.stdout);
    assert_eq!(out.status.code(), Some(0), "{s}");
    assert!(s.contains("Outside goal: timed out"), "{s}");
    let summary = s.lines().find(|l| l.starts_with("summary")).unwrap();
    assert!(summary.contains("max_violation_Sphere=0.0000"), "{summary}");
    std::fs::remove_dir_all(&dir).unwrap();
}

/// A robot from a plugin: `--plugin libdh_robot_plugin.so --robot dh:FILE` drives a 6-joint
/// arm given by its DH table (here the UR5e's, from a file), and the tree reaches its goal.
#[test]
fn a_robot_from_a_plugin_runs_a_tree() {
    let mut reg = Registry::with_builtins();
    let info = reg
        .load_plugin(&plugins().join(lib_name("dh-robot-plugin")))
        .unwrap();
    assert_eq!(info.robot_types, vec!["dh"]);
    let dir = scratch("dh");
    let table = dir.join("ur5e.dh");
    std::fs::write(
        &table,
        "# a d alpha offset\n0 0.1625 1.5707963267948966 0\n-0.425 0 0 0\n-0.3922 0 0 0\n\
         0 0.1333 1.5707963267948966 0\n0 0.0997 -1.5707963267948966 0\n0 0.0996 0 0\n",
    )
    .unwrap();
    let tree = dir.join("tree.xml");
    std::fs::write(
        &tree,
        r#"<root BTCPP_format="4" main_tree_to_execute="M"><BehaviorTree ID="M">
  <SoTSequence><PositionBlocking name="Reach" frame="tcp" target="0.3;-0.3;0.4" threshold="0.002" timeout="10"/></SoTSequence>
</BehaviorTree></root>"#,
    )
    .unwrap();
    let out = sotbt()
        .arg("run")
        .arg(&tree)
        .arg("--plugin")
        .arg(plugins().join(lib_name("dh-robot-plugin")))
        .arg("--robot")
        .arg(format!("dh:{}", table.display()))
        .arg("--out")
        .arg(dir.join("out"))
        .output()
        .unwrap();
    let s = String::from_utf8_lossy(&out.stdout);
    assert_eq!(
        out.status.code(),
        Some(0),
        "{s}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(s.contains("robot dh"), "{s}");
    assert!(s.contains("on the simulated ur5e"), "{s}");
    assert!(s.contains("goals_reached=1/1"), "{s}");
    std::fs::remove_dir_all(&dir).unwrap();
}

/// The templates build once copied out of the workspace, after the one documented change
/// (the path of sot-core, or of bt-core).
#[test]
fn the_templates_build_outside_the_workspace() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("..")
        .canonicalize()
        .unwrap();
    for (template, core, files) in [
        (
            "custom-task-plugin",
            "sot-core",
            &["src/lib.rs", "tests/keep_in_sphere.rs", "tree.xml"][..],
        ),
        (
            "bt-node-plugin",
            "bt-core",
            &["src/lib.rs", "tests/nodes.rs", "tree.xml"][..],
        ),
    ] {
        let dir = scratch(&format!("{template}-copy"));
        let copy = dir.join("my-plugin");
        std::fs::create_dir_all(copy.join("src")).unwrap();
        std::fs::create_dir_all(copy.join("tests")).unwrap();
        let src = root.join("examples").join(template);
        for f in files {
            std::fs::copy(src.join(f), copy.join(f)).unwrap();
        }
        let manifest = std::fs::read_to_string(src.join("Cargo.toml")).unwrap();
        let line = format!("path = \"../../{core}\"");
        assert_eq!(manifest.matches(&line).count(), 1, "the one line to change");
        let manifest =
            manifest.replace(&line, &format!("path = \"{}\"", root.join(core).display()));
        std::fs::write(copy.join("Cargo.toml"), manifest).unwrap();
        // The template's own lock file, as a user copies it: `--locked` fails if it does not
        // cover the template's dependencies, and every version in it is the workspace's.
        std::fs::copy(src.join("Cargo.lock"), copy.join("Cargo.lock")).unwrap();
        let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
        say(&format!(
            "building the copied template (examples/{template}, its own Cargo.lock) into \
             target/plugin-tests"
        ));
        let t0 = std::time::Instant::now();
        let out = Command::new(cargo)
            .current_dir(&copy)
            .args(["build", "-q", "--offline", "--locked", "--lib"])
            .arg("--target-dir")
            .arg(root.join("target/plugin-tests"))
            .output()
            .unwrap();
        say(&format!(
            "the copied template built in {:.0} s",
            t0.elapsed().as_secs_f64()
        ));
        assert!(
            out.status.success(),
            "{template}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }
}

/// (name, version) of every package of a Cargo.lock.
fn locked_versions(lock: &str) -> std::collections::BTreeSet<(String, String)> {
    let mut out = std::collections::BTreeSet::new();
    let mut name = None;
    for line in lock.lines() {
        if let Some(n) = line.strip_prefix("name = ") {
            name = Some(n.trim_matches('"').to_owned());
        } else if let Some(v) = line.strip_prefix("version = ")
            && let Some(n) = name.take()
        {
            out.insert((n, v.trim_matches('"').to_owned()));
        }
    }
    out
}

/// The template's Cargo.lock pins what the workspace builds with: a copy resolves no other
/// versions than the sotbt that loads it (without it, a copy once got inventory 0.3.26
/// against the workspace's 0.3.25).
#[test]
fn the_template_lock_files_have_the_workspace_versions() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let read = |p: &str| std::fs::read_to_string(root.join(p)).unwrap();
    let workspace = locked_versions(&read("Cargo.lock"));
    for (template, deps) in [
        (
            "custom-task-plugin",
            &[
                "sot-core",
                "plugin-host",
                "nalgebra",
                "inventory",
                "proptest",
            ][..],
        ),
        (
            "bt-node-plugin",
            &["bt-core", "plugin-host", "quick-xml", "proptest"][..],
        ),
    ] {
        let lock = locked_versions(&read(&format!("examples/{template}/Cargo.lock")));
        assert!(lock.len() > 20, "{template}: {lock:?}");
        for dep in deps {
            assert!(
                lock.iter().any(|(n, _)| n == dep),
                "{dep} missing from the lock of {template}"
            );
        }
        let other: Vec<_> = lock.difference(&workspace).collect();
        assert!(
            other.is_empty(),
            "{template}: versions the workspace does not use: {other:?}"
        );
    }
}

/// A line on the terminal even while the test harness captures output: the plugin builds
/// take minutes when cold, and silence looks like a hang.
fn say(line: &str) {
    use std::io::Write as _;
    let _ = writeln!(std::io::stderr(), "[plugin tests] {line}");
}

/// A declaration with NULL strings, or a NULL register function, is an error naming the
/// field (reading or calling it was a SIGSEGV).
#[test]
fn null_fields_in_the_declaration_are_errors_naming_them() {
    for (name, field) in [
        ("null-strings-plugin", "rustc_version is NULL"),
        ("null-register-plugin", "register is NULL"),
    ] {
        let mut reg = Registry::with_builtins();
        let e = reg
            .load_plugin(&plugins().join(lib_name(name)))
            .unwrap_err();
        assert!(
            matches!(e, PluginError::Declaration { .. }),
            "{name}: {e:?}"
        );
        assert!(e.to_string().contains(field), "{name}: {e}");
        assert!(e.to_string().contains(&name.replace('-', "_")), "{e}");
    }
}

/// One-byte changes in what the system loader follows (the dynamic table, the symbol tables
/// and their hash, the relocations): the audit crashed the host inside glibc's loader with 66
/// of 500 (46 SIGSEGV, 20 aborts), after the header check passed. Every change is now a clean
/// load or an error (a crash is caught in the probe process and named); the host, here
/// `sotbt models --plugin`, never dies of a signal. PLUGIN_CORRUPTIONS sets how many (300 by
/// default).
#[test]
fn corruptions_of_the_dynamic_tables_and_relocations_never_crash_the_host() {
    use object::{Object, ObjectSection};
    let good = std::fs::read(plugins().join(lib_name("custom-task-plugin"))).unwrap();
    let file = object::File::parse(&*good).unwrap();
    let mut regions = Vec::new();
    for name in [
        ".dynamic",
        ".dynsym",
        ".dynstr",
        ".gnu.hash",
        ".rela.dyn",
        ".rela.plt",
    ] {
        if let Some((off, len)) = file.section_by_name(name).and_then(|s| s.file_range()) {
            regions.push((name, off as usize, len as usize));
        }
    }
    assert!(regions.len() >= 5, "{regions:?}");
    let dir = scratch("corruptions");
    let n: usize = std::env::var("PLUGIN_CORRUPTIONS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(300);
    // A fixed generator: the same corruptions on every run.
    let mut x: u64 = 0x2545_f491_4f6c_dd1d;
    let mut next = || {
        x ^= x << 13;
        x ^= x >> 7;
        x ^= x << 17;
        x
    };
    let (mut loaded, mut refused, mut crashed_in_probe) = (0, 0, 0);
    for i in 0..n {
        let (name, off, len) = regions[i % regions.len()];
        let at = off + next() as usize % len;
        let mut bytes = good.clone();
        // Any other value of the byte.
        bytes[at] = bytes[at].wrapping_add(1 + (next() % 255) as u8);
        let f = dir.join(format!("c-{i}.so"));
        std::fs::write(&f, &bytes).unwrap();
        let (code, err) = load_in_child(&f);
        match code {
            Some(0) => loaded += 1,
            Some(2) => {
                assert!(err.contains("plugin"), "{name} byte {at}: {err}");
                refused += 1;
                if err.contains("killed the probe process") {
                    crashed_in_probe += 1;
                }
            }
            other => panic!("{name} byte {at:#x}: the host ended with {other:?}: {err}"),
        }
        std::fs::remove_file(&f).unwrap();
    }
    println!(
        "{n} corruptions: {loaded} loaded, {refused} refused ({crashed_in_probe} of them crashed the probe)"
    );
    assert_eq!(loaded + refused, n);
    assert!(refused > 0);
    std::fs::remove_dir_all(&dir).unwrap();
}

/// The example node plugin puts one node type of each kind, with its ports, on a bare bt-core
/// factory, and a tree of all four runs as their docs say.
#[test]
fn a_node_plugin_registers_one_node_of_each_kind_on_a_bt_core_factory() {
    use bt_core::{Factory, NodeKind, TickMode};
    let path = plugins().join(lib_name("bt-node-plugin"));
    let mut f = Factory::new();
    let info = f.load_plugin(&path).unwrap();
    let got: Vec<(&str, NodeKind)> = info.nodes.iter().map(|(n, k)| (n.as_str(), *k)).collect();
    assert_eq!(
        got,
        [
            ("CountTo", NodeKind::Action),
            ("IsMultipleOf", NodeKind::Condition),
            ("Negate", NodeKind::Decorator),
            ("RoundRobin", NodeKind::Control),
        ]
    );
    let model = f.tree_nodes_model_document();
    assert!(
        model.contains(
            r#"<input_port name="n" type="int" default="3">ticks until SUCCESS</input_port>"#
        ),
        "{model}"
    );
    // CountTo runs 2 ticks (c = 2), then Negate(IsMultipleOf 2 of 3) and IsMultipleOf(2 of 2)
    // succeed on one tick each: RoundRobin ends on the 4th tick.
    f.load_text(
        r#"<root BTCPP_format="4"><BehaviorTree ID="M"><RoundRobin>
            <CountTo n="2" count="{c}"/>
            <Negate><IsMultipleOf value="{c}" of="3"/></Negate>
            <IsMultipleOf value="{c}"/>
        </RoundRobin></BehaviorTree></root>"#,
    )
    .unwrap();
    let mut tree = f.create_tree(None).unwrap();
    let mut statuses = Vec::new();
    for _ in 0..4 {
        statuses.push(tree.tick(TickMode::ExactlyOnce).unwrap());
    }
    use bt_core::NodeStatus::{Running, Success};
    assert_eq!(statuses, [Running, Running, Running, Success]);
    let c = tree
        .blackboards()
        .get(0, "c")
        .unwrap()
        .value
        .clone()
        .unwrap();
    assert_eq!(c, bt_core::Value::Int(2));
}

/// A plugin's names cannot take registered ones: loading it again is an error naming the
/// type and the file, and registers nothing more; a file with the other core's declaration
/// only is refused by name.
#[test]
fn node_plugin_clashes_and_wrong_kinds_of_plugin_are_errors() {
    use bt_core::Factory;
    let path = plugins().join(lib_name("bt-node-plugin"));
    let mut f = Factory::new();
    f.load_plugin(&path).unwrap();
    let before = f.manifests().count();
    let e = f.load_plugin(&path).unwrap_err().to_string();
    assert!(
        e.contains("[CountTo] is already registered") && e.contains("bt_node_plugin"),
        "{e}"
    );
    assert_eq!(f.manifests().count(), before);
    // A task plugin is no node plugin, and the other way round.
    let e = f
        .load_plugin(&plugins().join(lib_name("custom-task-plugin")))
        .unwrap_err()
        .to_string();
    assert!(e.contains("no symbol BT_PLUGIN_DECLARATION"), "{e}");
    let e = Registry::with_builtins()
        .load_plugin(&path)
        .unwrap_err()
        .to_string();
    assert!(e.contains("no symbol SOT_PLUGIN_DECLARATION"), "{e}");
}

/// One file with both declarations is loaded once: the node type reads the static its task
/// type writes (a count of the tasks built), so both see one copy of the library.
#[test]
fn one_library_with_both_declarations_is_loaded_once_for_both_cores() {
    let mut reg = Registry::with_linked();
    let path = plugins().join(lib_name("both-kinds-plugin"));
    let plugin = bt_sot_bridge::plugins::load(&path, &mut reg).unwrap();
    assert_eq!(
        plugin.types.as_ref().unwrap().task_types,
        ["PanicTask", "CountedPosture"]
    );
    assert_eq!(
        plugin.describe(),
        "PanicTask, CountedPosture, node PostureBuilt, node Panics, node BadBuilder"
    );
    // The task is built when the tree is created (its parameters are literal) and again
    // when ticked; a count of 1000 is not reached, which shows the condition can fail.
    let xml = r#"<root BTCPP_format="4"><BehaviorTree ID="T">
      <Sequence>
        <CountedPosture/>
        <PostureBuilt at_least="1"/>
        <Inverter><PostureBuilt at_least="1000"/></Inverter>
      </Sequence></BehaviorTree></root>"#;
    let mut options = bt_sot_bridge::example::SessionOptions::default();
    options.node_plugins.extend(plugin.nodes);
    let mut s = Session::with_options(
        xml,
        Path::new("t.xml"),
        Arc::new(Panda::new()),
        Box::new(bt_sot_bridge::runner::SimulatedRobot::new(
            &Panda::new(),
            &Panda::NEUTRAL,
        )),
        reg,
        options,
    )
    .unwrap();
    assert_eq!(s.tick_at(0.0).unwrap(), NodeStatus::Success);
}

/// A plugin node that panics in `tick` gives a tick error naming it, and one whose builder
/// panics a create error: the host goes on.
#[test]
fn a_panicking_plugin_node_is_an_error_not_a_crash() {
    use bt_core::{Factory, TickMode};
    let mut f = Factory::new();
    f.load_plugin(&plugins().join(lib_name("both-kinds-plugin")))
        .unwrap();
    f.load_text(
        r#"<root BTCPP_format="4"><BehaviorTree ID="A"><Panics/></BehaviorTree>
           <BehaviorTree ID="B"><BadBuilder/></BehaviorTree></root>"#,
    )
    .unwrap();
    let mut tree = f.create_tree(Some("A")).unwrap();
    let e = tree.tick(TickMode::ExactlyOnce).unwrap_err().to_string();
    assert!(e.contains("plugin node [Panics] panicked in tick"), "{e}");
    let e = f.create_tree(Some("B")).err().unwrap().message;
    assert!(
        e.contains("the builder of plugin node [BadBuilder] panicked"),
        "{e}"
    );
    // The factory still works.
    assert!(f.create_tree(Some("A")).is_ok());
    // A task type whose builder panics: an error at tree creation, naming it.
    let mut reg = Registry::with_linked();
    bt_sot_bridge::plugins::load(&plugins().join(lib_name("both-kinds-plugin")), &mut reg).unwrap();
    let xml = r#"<root BTCPP_format="4"><BehaviorTree ID="T"><PanicTask/></BehaviorTree></root>"#;
    let e = Session::with_registry(
        xml,
        Path::new("t.xml"),
        Arc::new(Panda::new()),
        &Panda::NEUTRAL,
        reg,
    )
    .err()
    .unwrap();
    assert!(e.contains("the builder of `PanicTask` panicked"), "{e}");
}

/// `bt-trace run --plugin` (bt-core's tracer, as a library call here) and `sotbt run
/// --plugin` run trees of plugin nodes; `sotbt models --plugin` lists them.
#[test]
fn bt_trace_and_sotbt_load_node_plugins_from_the_command_line() {
    let lib = plugins().join(lib_name("bt-node-plugin"));
    let dir = scratch("node-plugin");
    let tree = dir.join("tree.xml");
    std::fs::write(
        &tree,
        r#"<root BTCPP_format="4"><BehaviorTree ID="M"><Sequence>
            <CountTo n="3" count="{c}"/>
            <Negate><IsMultipleOf value="{c}" of="2"/></Negate>
        </Sequence></BehaviorTree></root>"#,
    )
    .unwrap();
    let (out, code) =
        bt_core::trace::run(&tree, &["--plugin".to_owned(), lib.display().to_string()]);
    assert_eq!(code, 0, "{out}");
    assert!(out.contains("result ticks=3 status=SUCCESS"), "{out}");
    let (out, code) = bt_core::trace::run(&tree, &[]);
    assert_eq!(code, 2, "{out}");
    assert!(out.contains("CountTo"), "{out}");

    let out = sotbt()
        .arg("run")
        .arg(&tree)
        .arg("--plugin")
        .arg(&lib)
        .arg("--out")
        .arg(&dir)
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert_eq!(
        out.status.code(),
        Some(0),
        "{text}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(text.contains("summary status=SUCCESS"), "{text}");
    let said = format!("{text}{}", String::from_utf8_lossy(&out.stderr));
    assert!(
        said.contains(": node CountTo, node IsMultipleOf, node Negate, node RoundRobin"),
        "{said}"
    );
    let out = sotbt()
        .args(["models", "--plugin"])
        .arg(&lib)
        .output()
        .unwrap();
    let models = String::from_utf8_lossy(&out.stdout);
    assert!(models.contains(r#"<Control ID="RoundRobin"/>"#), "{models}");
    assert!(models.contains(r#"<Decorator ID="Negate"/>"#), "{models}");
}
