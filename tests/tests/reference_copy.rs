//! The repository's copies of the reference data equal `shared/`, the reference copy.
//!
//! The tests read the copies (`tests/data/reference`, `bt-core/tests/conformance`) so a fresh
//! clone passes without `shared/`. This test is what keeps the copies honest. It needs `shared/`
//! and is therefore ignored by default; `.ci/run` runs it with `--ignored` and
//! `SOT_BT_SHARED` set, and it fails (it does not skip) when `shared/` is absent.
#![allow(clippy::unwrap_used)] // a failed unwrap is a failed test

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// Every file below `root`, by its path relative to `root`, with its bytes.
fn files(root: &Path) -> BTreeMap<PathBuf, Vec<u8>> {
    fn walk(root: &Path, dir: &Path, out: &mut BTreeMap<PathBuf, Vec<u8>>) {
        for e in std::fs::read_dir(dir).unwrap_or_else(|e| panic!("{}: {e}", dir.display())) {
            let p = e.unwrap().path();
            if p.is_dir() {
                walk(root, &p, out);
            } else {
                let rel = p.strip_prefix(root).unwrap().to_path_buf();
                out.insert(rel, std::fs::read(&p).unwrap());
            }
        }
    }
    let mut out = BTreeMap::new();
    walk(root, root, &mut out);
    out
}

fn assert_same_tree(copy: &Path, reference: &Path) {
    let ours = files(copy);
    let theirs = files(reference);
    let only_ours: Vec<_> = ours.keys().filter(|k| !theirs.contains_key(*k)).collect();
    let only_theirs: Vec<_> = theirs.keys().filter(|k| !ours.contains_key(*k)).collect();
    let differ: Vec<_> = ours
        .iter()
        .filter(|(k, v)| theirs.get(*k).is_some_and(|t| t != *v))
        .map(|(k, _)| k)
        .collect();
    assert!(
        only_ours.is_empty() && only_theirs.is_empty() && differ.is_empty(),
        "{} differs from {}:\n only in the copy: {only_ours:?}\n only in the reference: \
         {only_theirs:?}\n different: {differ:?}",
        copy.display(),
        reference.display()
    );
    assert!(!ours.is_empty(), "{} is empty", copy.display());
}

fn shared() -> PathBuf {
    sot_bt_tests::shared_dir()
        .expect("shared/ is not there: set SOT_BT_SHARED or put it beside the repository")
}

#[test]
#[ignore = "needs shared/: .ci/run runs it with --ignored"]
fn golden_data_copy_equals_shared_reference() {
    let data = sot_bt_tests::data_dir().join("reference/sot");
    assert_same_tree(&data, &shared().join("reference/sot"));
}

#[test]
#[ignore = "needs shared/: .ci/run runs it with --ignored"]
fn conformance_copy_equals_shared_conformance() {
    let copy = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../bt-core/tests/conformance");
    assert_same_tree(&copy, &shared().join("conformance/bt"));
}

#[test]
#[ignore = "needs shared/: .ci/run runs it with --ignored"]
fn cdr_fixtures_copy_equals_shared_reference() {
    let copy =
        PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../robots/zenoh/tests/data/ros2-cdr");
    assert_same_tree(&copy, &shared().join("reference/ros2-cdr"));
}
