//! The `bt-trace` command line (feature `cli`): help exits 0, usage errors 64.
#![allow(clippy::unwrap_used)] // a failed unwrap is a failed test

use std::process::Command;

fn bt_trace(args: &[&str]) -> (i32, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_bt-trace"))
        .args(args)
        .output()
        .unwrap();
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[test]
fn help_prints_and_exits_zero() {
    for args in [
        &["--help"][..],
        &["run", "--help"],
        &["bench", "--help"],
        &["models", "--help"],
    ] {
        let (code, out, _) = bt_trace(args);
        assert_eq!(code, 0, "{args:?}");
        assert!(out.contains("Usage: bt-trace"), "{args:?}: {out}");
    }
    let (_, run_help, _) = bt_trace(&["run", "--help"]);
    assert!(run_help.contains("--sleep-ms MS") && run_help.contains("--btlog"));
}

#[test]
fn usage_errors_exit_64() {
    for args in [&[][..], &["frobnicate"], &["run"], &["bench"]] {
        let (code, _, err) = bt_trace(args);
        assert_eq!(code, 64, "{args:?}: {err}");
        assert!(err.contains("Usage"), "{args:?}: {err}");
    }
}

#[test]
fn run_passes_the_options_through() {
    let dir = std::env::temp_dir().join(format!("bt-trace-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let tree = dir.join("t.xml");
    std::fs::write(
        &tree,
        r#"<root BTCPP_format="4"><BehaviorTree ID="M"><BBCondition key="go"/></BehaviorTree></root>"#,
    )
    .unwrap();
    let (code, out, _) = bt_trace(&[
        "run",
        tree.to_str().unwrap(),
        "--bb",
        "go=true",
        "--no-idle",
    ]);
    std::fs::remove_dir_all(&dir).ok();
    assert_eq!(code, 0);
    assert_eq!(
        out,
        "tick=1 uid=1 path=BBCondition::1 prev=IDLE status=SUCCESS\ntick=1 root=SUCCESS\nresult ticks=1 status=SUCCESS\n"
    );
}
