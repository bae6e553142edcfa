//! The stack shared by the behaviour tree (which edits it) and the controller (which solves
//! it).
//!
//! - During a tick, nodes `set` and `remove` tasks in a pending table only the BT thread
//!   touches.
//! - [`SharedStack::commit`] publishes the pending table as one immutable snapshot through
//!   `arc-swap`: the controller loads the latest snapshot wait-free and always sees a whole
//!   tick's edits, never half of them.
//! - Error norms flow back through per-task atomics that the controller writes every cycle
//!   and the BT reads: neither side waits for the other, and the control cycle allocates
//!   nothing to report them.

use std::collections::BTreeMap;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex, PoisonError};

use arc_swap::ArcSwap;

use crate::spec::TaskSpec;

/// Identity of a task on the stack: the uid of the BT node that set it.
pub type TaskKey = u32;

/// What the controller reports for one task.
#[derive(Debug, Default)]
pub struct Feedback {
    norm_bits: AtomicU64,
    cycles: AtomicU64,
    failed: AtomicBool,
}

impl Feedback {
    /// Writes one cycle's result (controller side).
    pub fn report(&self, norm: f64, failed: bool) {
        self.norm_bits.store(norm.to_bits(), Ordering::Relaxed);
        self.failed.store(failed, Ordering::Relaxed);
        self.cycles.fetch_add(1, Ordering::Release);
    }
    /// `‖e‖` as the controller last computed it, once it has solved with this task.
    pub fn error_norm(&self) -> Option<f64> {
        (self.cycles.load(Ordering::Acquire) > 0)
            .then(|| f64::from_bits(self.norm_bits.load(Ordering::Relaxed)))
    }
    /// Whether the controller could not set the task (for example an unknown frame).
    pub fn failed(&self) -> bool {
        self.failed.load(Ordering::Relaxed)
    }
    /// Control cycles that reported on this task.
    pub fn cycles(&self) -> u64 {
        self.cycles.load(Ordering::Acquire)
    }
}

/// One task of a snapshot.
#[derive(Debug, Clone)]
pub struct StackEntry {
    /// Who set it.
    pub key: TaskKey,
    /// The node's name, for tables.
    pub label: String,
    /// Priority (1 = highest).
    pub priority: u32,
    /// What to build.
    pub spec: TaskSpec,
    /// Where the controller reports.
    pub feedback: Arc<Feedback>,
}

/// The stack as of one BT tick.
#[derive(Debug, Clone, Default)]
pub struct Snapshot {
    /// Increases with every commit that changed something.
    pub version: u64,
    /// Tasks by key.
    pub tasks: Vec<StackEntry>,
}

#[derive(Default)]
struct Pending {
    tasks: BTreeMap<TaskKey, StackEntry>,
    dirty: bool,
    version: u64,
}

/// The shared stack. Clone the `Arc` to hand it to the BT nodes and to the controller.
pub struct SharedStack {
    pending: Mutex<Pending>,
    published: ArcSwap<Snapshot>,
}

impl Default for SharedStack {
    fn default() -> Self {
        Self {
            pending: Mutex::new(Pending::default()),
            published: ArcSwap::from_pointee(Snapshot::default()),
        }
    }
}

impl SharedStack {
    /// An empty stack.
    pub fn new() -> Arc<Self> {
        Arc::new(Self::default())
    }

    fn pending(&self) -> std::sync::MutexGuard<'_, Pending> {
        self.pending.lock().unwrap_or_else(PoisonError::into_inner)
    }

    /// Sets or updates the task of node `key` (BT side). Setting the same spec again changes
    /// nothing; a changed spec updates the task in place (same identity, same feedback).
    pub fn set(&self, key: TaskKey, label: &str, priority: u32, spec: TaskSpec) -> Arc<Feedback> {
        let mut guard = self.pending();
        let p = &mut *guard;
        if let Some(e) = p.tasks.get_mut(&key) {
            if e.spec != spec || e.priority != priority {
                e.spec = spec;
                e.priority = priority;
                p.dirty = true;
            }
            return e.feedback.clone();
        }
        let feedback = Arc::new(Feedback::default());
        p.tasks.insert(
            key,
            StackEntry {
                key,
                label: label.to_owned(),
                priority,
                spec,
                feedback: feedback.clone(),
            },
        );
        p.dirty = true;
        feedback
    }

    /// Removes the task of node `key`, if any (BT side).
    pub fn remove(&self, key: TaskKey) -> bool {
        let mut p = self.pending();
        let removed = p.tasks.remove(&key).is_some();
        p.dirty |= removed;
        removed
    }

    /// Whether node `key` has a task in the pending table.
    pub fn contains(&self, key: TaskKey) -> bool {
        self.pending().tasks.contains_key(&key)
    }

    /// The feedback of node `key`'s task, if it has one.
    pub fn feedback(&self, key: TaskKey) -> Option<Arc<Feedback>> {
        self.pending().tasks.get(&key).map(|e| e.feedback.clone())
    }

    /// Publishes this tick's edits as one snapshot (BT side, after each tick). Returns whether
    /// anything changed.
    pub fn commit(&self) -> bool {
        let mut p = self.pending();
        if !p.dirty {
            return false;
        }
        p.dirty = false;
        p.version += 1;
        let snap = Snapshot {
            version: p.version,
            tasks: p.tasks.values().cloned().collect(),
        };
        drop(p);
        self.published.store(Arc::new(snap));
        true
    }

    /// The latest published snapshot (controller side, wait-free).
    pub fn load(&self) -> arc_swap::Guard<Arc<Snapshot>> {
        self.published.load()
    }

    /// The keys and priorities in the latest snapshot, for tables and tests.
    pub fn published_keys(&self) -> Vec<(TaskKey, u32)> {
        self.load()
            .tasks
            .iter()
            .map(|e| (e.key, e.priority))
            .collect()
    }
}
