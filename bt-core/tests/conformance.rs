//! The BehaviorTree.CPP 4.10 conformance cases (`tests/conformance/cases`, a copy of
//! `shared/conformance/bt/cases`) and the cases recorded here from the same version
//! (`tests/recorded/cases`), run in-process through `bt_core::trace::run`, compared exactly as
//! `run-cases` compares them; and the TreeNodesModel export against BehaviorTree.CPP's.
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

/// Runs every case of `dir`; the names of those that fail. At least `min` must be there.
fn run_cases(dir: &std::path::Path, min: usize) -> Vec<String> {
    let mut names: Vec<PathBuf> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.join("tree.xml").is_file() && p.join("expected").is_file())
        .collect();
    names.sort();
    assert!(
        names.len() >= min,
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
    println!(
        "{} passed, {} failed",
        names.len() - failed.len(),
        failed.len()
    );
    failed
}

#[test]
fn all_conformance_cases_pass() {
    let failed = run_cases(&cases_dir(), 89);
    assert!(failed.is_empty(), "failed cases: {failed:?}");
}

#[test]
fn all_recorded_cases_pass() {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/recorded/cases");
    let failed = run_cases(&dir, 19);
    assert!(failed.is_empty(), "failed cases: {failed:?}");
}

/// Node ID → (kind, sorted ports as (name, direction, type, default)).
type Model = std::collections::BTreeMap<String, (String, Vec<[String; 4]>)>;

fn model_of(xml: &str) -> Model {
    let root = bt_core::xml::parse::parse_document(xml, std::path::Path::new("model")).unwrap();
    let models = root
        .children
        .iter()
        .find(|c| c.name == "TreeNodesModel")
        .expect("a <TreeNodesModel>");
    models
        .children
        .iter()
        .map(|n| {
            let mut ports: Vec<[String; 4]> = n
                .children
                .iter()
                .map(|p| {
                    let a = |k: &str| p.attr(k).unwrap_or("").to_owned();
                    [a("name"), p.name.clone(), a("type"), a("default")]
                })
                .collect();
            ports.sort();
            (n.attr("ID").unwrap().to_owned(), (n.name.clone(), ports))
        })
        .collect()
}

#[test]
fn tree_nodes_model_matches_behaviortree_cpp() {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/recorded/models.xml");
    let reference = model_of(&std::fs::read_to_string(path).unwrap());
    // bt-trace's factory: the built-ins and the tracer's test nodes, as the reference's.
    let ours = model_of(&bt_core::trace::models());
    assert_eq!(ours.len(), reference.len());
    for (id, want) in &reference {
        assert_eq!(ours.get(id), Some(want), "{id}");
    }
}
