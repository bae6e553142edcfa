//! Helpers shared by the cross-crate integration tests in `tests/`.
//!
//! The README's Rust snippets are compiled (and the runnable ones run) as doctests of this
//! crate: `cargo test -p sot-bt-tests --doc`.

#[cfg(doctest)]
#[doc = include_str!("../../README.md")]
pub struct ReadmeSnippets;

use std::path::{Path, PathBuf};

/// The golden data in the repository (`tests/data`), a copy of `shared/reference`: a fresh
/// clone has what its tests need. The copy is compared with `shared/` by
/// `tests/reference_copy.rs` whenever `shared/` is there.
pub fn data_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("data")
}

/// The project's `shared/` folder, when it is there: `$SOT_BT_SHARED` (which must then exist),
/// or `../shared` beside the repository.
///
/// # Panics
/// When `SOT_BT_SHARED` names a folder without `reference/` in it: the variable says the
/// reference copy is meant to be there.
pub fn shared_dir() -> Option<PathBuf> {
    if let Some(dir) = std::env::var_os("SOT_BT_SHARED").map(PathBuf::from) {
        assert!(
            dir.join("reference").is_dir(),
            "SOT_BT_SHARED={} has no reference/ folder",
            dir.display()
        );
        return Some(dir);
    }
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../shared");
    dir.join("reference").is_dir().then_some(dir)
}

/// Parses `tests/data/reference/sot/golden.json`.
pub fn golden() -> serde_json::Value {
    read_json(&data_dir().join("reference/sot/golden.json"))
}

fn read_json(path: &Path) -> serde_json::Value {
    let text = std::fs::read_to_string(path)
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

/// `(A, lb, ub)` of one task: `A` is `dim × dof`, row-major.
pub type Rows = (Vec<f64>, Vec<f64>, Vec<f64>);

/// The rows `task` writes at `q`, with the bounds its row kinds ignore set to ±∞ (and
/// `ub = lb` for equalities), as the solver reads them.
///
/// # Panics
/// If the task fails to update: in a test, that is a failure.
pub fn rows_of(task: &mut dyn sot_core::Task, robot: &dyn sot_core::RobotModel, q: &[f64]) -> Rows {
    let r = sot_core::rows_at(task, robot, q, 0.0).expect("update");
    (r.a, r.lb, r.ub)
}

/// The bench's chain stack (`sotbt bench --stacks chain30`) on `robot`, a planar chain of
/// 0.1 m links: hard velocity limits at level 1, the tip to a goal at level 2 (with `beside`,
/// more tasks of that level after it), a posture at level 3.
pub fn chain_stack<B: sot_core::qp::QpBackend>(
    robot: &sot_planar::Planar,
    backend: B,
    beside: Vec<Box<dyn sot_core::Task>>,
) -> sot_core::HierarchicalSolver<B> {
    use sot_core::RobotModel;
    use sot_core::tasks::{FramePosition, JointVelocityLimits, Posture};
    let n = robot.dof();
    let mut s = sot_core::HierarchicalSolver::with_backend(backend, Default::default());
    s.add_hard_task(
        1,
        Box::new(JointVelocityLimits::new(robot, 1.0).expect("limits")),
    );
    let reach = 0.5 * n as f64 * 0.1;
    s.add_task(
        2,
        Box::new(FramePosition::new(robot, "tip", [reach, reach, 0.0], 5.0).expect("the tip")),
    );
    for task in beside {
        s.add_task(2, task);
    }
    s.add_task(
        3,
        Box::new(Posture::new(vec![0.1; n], 1.0).expect("a posture")),
    );
    s
}

/// A global allocator that counts allocations made by threads that armed it, for the
/// zero-allocation tests. Each test binary installs it:
/// `#[global_allocator] static GLOBAL: sot_bt_tests::counting::Counting = sot_bt_tests::counting::Counting;`
pub mod counting {
    use std::alloc::{GlobalAlloc, Layout, System};
    use std::cell::Cell;
    use std::sync::atomic::{AtomicUsize, Ordering};

    /// The allocator.
    pub struct Counting;

    static ALLOCS: AtomicUsize = AtomicUsize::new(0);
    static FREES: AtomicUsize = AtomicUsize::new(0);
    thread_local! {
        // Only the measuring thread counts: the test harness's own threads do not interfere.
        static ARMED: Cell<bool> = const { Cell::new(false) };
    }

    // SAFETY: forwards every call to the system allocator; counting does not touch memory.
    #[allow(unsafe_code)]
    unsafe impl GlobalAlloc for Counting {
        unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
            if ARMED.with(Cell::get) {
                ALLOCS.fetch_add(1, Ordering::Relaxed);
            }
            // SAFETY: same contract as the caller's.
            unsafe { System.alloc(layout) }
        }
        unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
            if ARMED.with(Cell::get) {
                FREES.fetch_add(1, Ordering::Relaxed);
            }
            // SAFETY: same contract as the caller's.
            unsafe { System.dealloc(ptr, layout) }
        }
        unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
            if ARMED.with(Cell::get) {
                ALLOCS.fetch_add(1, Ordering::Relaxed);
            }
            // SAFETY: same contract as the caller's.
            unsafe { System.realloc(ptr, layout, new_size) }
        }
    }

    /// Tests that measure run one at a time: a failing test's panic report on another
    /// thread must not land inside a measured window.
    pub static SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());

    /// Runs `f` and returns its result with the number of allocations it made on this thread.
    pub fn counted<R>(f: impl FnOnce() -> R) -> (R, usize) {
        let (r, allocs, _) = counted_with_frees(f);
        (r, allocs)
    }

    /// Runs `f` and returns its result with the numbers of allocations and of frees it made
    /// on this thread.
    pub fn counted_with_frees<R>(f: impl FnOnce() -> R) -> (R, usize, usize) {
        let (a0, f0) = (
            ALLOCS.load(Ordering::Relaxed),
            FREES.load(Ordering::Relaxed),
        );
        ARMED.with(|a| a.set(true));
        let r = f();
        ARMED.with(|a| a.set(false));
        (
            r,
            ALLOCS.load(Ordering::Relaxed) - a0,
            FREES.load(Ordering::Relaxed) - f0,
        )
    }
}
