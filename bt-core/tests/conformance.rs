//! The BehaviorTree.CPP 4.10 conformance cases (`tests/conformance/cases`, a copy of
//! `shared/conformance/bt/cases`), run in-process
//! through `bt_core::trace::run`, compared exactly as `run-cases` compares them.
#![allow(clippy::unwrap_used)] // a failed unwrap is a failed test

use std::path::PathBuf;

/// The repository's copy of the cases (`tests/conformance`, equal to
/// `shared/conformance/bt`: the cross-crate test `reference_copy` checks that).
fn cases_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/conformance/cases")
}

/// `error stage=...` cut before ` msg=`, plus the exit line: the error-case comparison.
fn error_prefix(out: &str) -> String {
    let first = out
        .lines()
        .find(|l| l.starts_with("error stage="))
        .map(|l| l.split(" msg=").next().unwrap_or(l).to_owned())
        .unwrap_or_else(|| "<no error line>".into());
    let exit = out.lines().rfind(|l| l.starts_with("exit=")).unwrap_or("");
    format!("{first}\n{exit}")
}

#[test]
fn all_conformance_cases_pass() {
    let dir = cases_dir();
    let mut names: Vec<PathBuf> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.join("tree.xml").is_file() && p.join("expected").is_file())
        .collect();
    names.sort();
    assert!(
        names.len() >= 89,
        "only {} cases found in {}",
        names.len(),
        dir.display()
    );
    let mut failed = Vec::new();
    for case in &names {
        let args: Vec<String> = std::fs::read_to_string(case.join("args"))
            .unwrap_or_default()
            .lines()
            .map(str::to_owned)
            .collect();
        let (out, code) = bt_core::trace::run(&case.join("tree.xml"), &args);
        let actual = format!("{out}exit={code}\n");
        let expected = std::fs::read_to_string(case.join("expected")).unwrap();
        let ok = if case.join("compare-error-prefix-only").exists() {
            error_prefix(&actual) == error_prefix(&expected)
        } else {
            actual == expected
        };
        if !ok {
            failed.push(case.file_name().unwrap().to_string_lossy().into_owned());
        }
    }
    let passed = names.len() - failed.len();
    println!("{passed} passed, {} failed", failed.len());
    assert!(failed.is_empty(), "failed cases: {failed:?}");
}
