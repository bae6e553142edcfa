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
        let status = Command::new(cargo)
            .current_dir(&root)
            .args([
                "build",
                "-q",
                "-p",
                "custom-task-plugin",
                "-p",
                "bad-abi-plugin",
            ])
            .arg("--target-dir")
            .arg(&target)
            .status()
            .unwrap();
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

#[test]
fn missing_files_and_symbols_are_errors() {
    let mut reg = Registry::with_builtins();
    let e = reg
        .load_plugin(Path::new("/nonexistent/libnothing.so"))
        .unwrap_err();
    assert!(matches!(e, PluginError::Load { .. }), "{e:?}");
    assert!(e.to_string().contains("/nonexistent/libnothing.so"), "{e}");
    // A real shared library that is not a plugin: the C maths library of the system.
    match reg.load_plugin(Path::new("libm.so.6")) {
        Err(PluginError::Symbol { message, .. }) => assert!(!message.is_empty()),
        Err(PluginError::Load { .. }) => {
            // Not a glibc system: a file that is no library at all is refused as well.
            let f = std::env::temp_dir().join(format!("not-a-plugin-{}.so", std::process::id()));
            std::fs::write(&f, b"not an ELF file").unwrap();
            let e = reg.load_plugin(&f).unwrap_err();
            assert!(matches!(e, PluginError::Load { .. }), "{e:?}");
            std::fs::remove_file(&f).unwrap();
        }
        other => panic!("{other:?}"),
    }
}
