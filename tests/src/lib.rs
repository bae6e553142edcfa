//! Helpers shared by the cross-crate integration tests in `tests/`.

use std::path::PathBuf;

/// The project's `shared/` folder: `$SOT_BT_SHARED`, or `../shared` beside the repository.
///
/// # Panics
/// When the folder is missing: these tests check against reference data and must fail, not
/// skip, without it.
pub fn shared_dir() -> PathBuf {
    let dir = std::env::var_os("SOT_BT_SHARED")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../shared"));
    assert!(
        dir.join("reference").is_dir(),
        "shared/ not found at {} (set SOT_BT_SHARED)",
        dir.display()
    );
    dir
}

/// Parses `shared/reference/sot/golden.json`.
pub fn golden() -> serde_json::Value {
    let path = shared_dir().join("reference/sot/golden.json");
    let text = std::fs::read_to_string(&path)
        .unwrap_or_else(|e| panic!("cannot read {}: {e}", path.display()));
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// A JSON array of numbers as a vector.
pub fn vec_f64(v: &serde_json::Value) -> Vec<f64> {
    v.as_array()
        .expect("array")
        .iter()
        .map(|x| x.as_f64().expect("number"))
        .collect()
}
