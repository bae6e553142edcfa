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
//! - Heap work stays on the BT thread. A stack made [`with_robot`](SharedStack::with_robot)
//!   builds each new or changed task at commit, and the controller only moves it into its
//!   solver; what the controller removes (tasks, entries) goes back to a graveyard that the
//!   next commit empties. So applying a new snapshot does not allocate or free on the control
//!   thread once its buffers are warm (a counting-allocator test shows it).

use std::collections::BTreeMap;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex, PoisonError};

use arc_swap::ArcSwap;
use sot_core::driver::Health;
use sot_core::{RobotModel, Task, TaskError};

use crate::spec::TaskSpec;

/// A task built on the BT thread, waiting for the controller to take it.
pub type Prebuilt = Mutex<Option<Result<Box<dyn Task>, TaskError>>>;

/// What the controller hands back for the BT thread to drop.
pub enum Buried {
    /// A task it removed from its solver.
    Task(Box<dyn Task>),
    /// An entry it no longer uses.
    Entry(Arc<StackEntry>),
}

/// How many buried items the graveyard holds between commits; beyond that the controller
/// drops them itself.
const GRAVEYARD: usize = 256;

/// Identity of a task on the stack: the uid of the BT node that set it.
pub type TaskKey = u32;

/// What the controller reports for one task.
#[derive(Debug, Default)]
pub struct Feedback {
    norm_bits: AtomicU64,
    cycles: AtomicU64,
    failed: AtomicBool,
    // A Blocking node's threshold on ‖e‖, as f64 bits; `has_threshold` says whether one was
    // given (a plain action's task has none). For the report, never for control.
    threshold_bits: AtomicU64,
    has_threshold: AtomicBool,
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
    /// Records the threshold on `‖e‖` a Blocking node waits for (BT side), so that a report
    /// can say whether the goal was reached by the node's own measure.
    pub fn set_threshold(&self, threshold: f64) {
        self.threshold_bits
            .store(threshold.to_bits(), Ordering::Relaxed);
        self.has_threshold.store(true, Ordering::Release);
    }
    /// The threshold of the Blocking node that set the task, once it has ticked with one.
    ///
    /// ```
    /// let f = bt_sot_bridge::stack::Feedback::default();
    /// assert_eq!(f.threshold(), None);
    /// f.set_threshold(0.004);
    /// assert_eq!(f.threshold(), Some(0.004));
    /// ```
    pub fn threshold(&self) -> Option<f64> {
        self.has_threshold
            .load(Ordering::Acquire)
            .then(|| f64::from_bits(self.threshold_bits.load(Ordering::Relaxed)))
    }
}

/// One task of a snapshot. Entries are immutable once published: a changed task is a new
/// entry under the same key, so the controller tells changes apart by pointer.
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
    /// The task, built at commit on the BT thread (for a stack with a robot).
    pub prebuilt: Prebuilt,
}

impl StackEntry {
    fn new(
        key: TaskKey,
        label: String,
        priority: u32,
        spec: TaskSpec,
        feedback: Arc<Feedback>,
    ) -> Self {
        Self {
            key,
            label,
            priority,
            spec,
            feedback,
            prebuilt: Mutex::new(None),
        }
    }

    /// Takes the task built at commit, if there is one and nobody took it (controller side;
    /// never waits).
    pub fn take_prebuilt(&self) -> Option<Result<Box<dyn Task>, TaskError>> {
        self.prebuilt.try_lock().ok().and_then(|mut g| g.take())
    }
}

impl std::fmt::Debug for StackEntry {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("StackEntry")
            .field("key", &self.key)
            .field("label", &self.label)
            .field("priority", &self.priority)
            .field("spec", &self.spec)
            .finish()
    }
}

/// The stack as of one BT tick.
#[derive(Debug, Clone, Default)]
pub struct Snapshot {
    /// Increases with every commit that changed something.
    pub version: u64,
    /// Tasks by key.
    pub tasks: Vec<Arc<StackEntry>>,
}

#[derive(Default)]
struct Pending {
    tasks: BTreeMap<TaskKey, Arc<StackEntry>>,
    dirty: bool,
    version: u64,
    /// The snapshot published last: the BT thread keeps a reference, so that the controller
    /// is not the one to free it when a newer one replaces it.
    last: Option<Arc<Snapshot>>,
}

/// The shared stack. Clone the `Arc` to hand it to the BT nodes and to the controller.
pub struct SharedStack {
    pending: Mutex<Pending>,
    published: ArcSwap<Snapshot>,
    robot: Option<Arc<dyn RobotModel>>,
    graveyard: Mutex<Vec<Buried>>,
    // The robot's health as the control side saw it last: a kind and two f64s as bits, so
    // that the control thread writes it without a lock.
    health_kind: AtomicU64,
    health_age: AtomicU64,
    health_limit: AtomicU64,
}

impl Default for SharedStack {
    fn default() -> Self {
        Self {
            pending: Mutex::new(Pending::default()),
            published: ArcSwap::from_pointee(Snapshot::default()),
            robot: None,
            graveyard: Mutex::new(Vec::with_capacity(GRAVEYARD)),
            health_kind: AtomicU64::new(0),
            health_age: AtomicU64::new(0),
            health_limit: AtomicU64::new(0),
        }
    }
}

impl SharedStack {
    /// An empty stack; the controller builds the tasks it is handed.
    pub fn new() -> Arc<Self> {
        Arc::new(Self::default())
    }

    /// An empty stack that builds each new or changed task for `robot` at commit, on the BT
    /// thread, so that the controller never allocates to apply a snapshot.
    pub fn with_robot(robot: Arc<dyn RobotModel>) -> Arc<Self> {
        Arc::new(Self {
            robot: Some(robot),
            ..Self::default()
        })
    }

    /// Hands `item` back for the BT thread to drop at its next commit (controller side; never
    /// waits, never allocates: when the graveyard is busy or full, `item` is dropped here).
    pub fn bury(&self, item: Buried) {
        if let Ok(mut g) = self.graveyard.try_lock()
            && g.len() < g.capacity()
        {
            g.push(item);
        }
    }

    /// Control side: the robot's health this cycle (wait-free).
    pub fn set_robot_health(&self, h: Health) {
        let (kind, age, limit) = match h {
            Health::Ok => (0, 0.0, 0.0),
            Health::NoState => (1, 0.0, 0.0),
            Health::Stale { age_s, limit_s } => (2, age_s, limit_s),
            Health::Rejected => (3, 0.0, 0.0),
            Health::Fault => (4, 0.0, 0.0),
        };
        self.health_age.store(age.to_bits(), Ordering::Relaxed);
        self.health_limit.store(limit.to_bits(), Ordering::Relaxed);
        self.health_kind.store(kind, Ordering::Release);
    }

    /// BT side: the robot's health as the controller saw it last ([`Health::Ok`] until a
    /// controller says otherwise).
    pub fn robot_health(&self) -> Health {
        match self.health_kind.load(Ordering::Acquire) {
            0 => Health::Ok,
            1 => Health::NoState,
            2 => Health::Stale {
                age_s: f64::from_bits(self.health_age.load(Ordering::Relaxed)),
                limit_s: f64::from_bits(self.health_limit.load(Ordering::Relaxed)),
            },
            4 => Health::Fault,
            _ => Health::Rejected,
        }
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
                // A new entry under the same key, with the same identity and feedback.
                *e = Arc::new(StackEntry::new(
                    key,
                    e.label.clone(),
                    priority,
                    spec,
                    e.feedback.clone(),
                ));
                p.dirty = true;
            }
            return e.feedback.clone();
        }
        let feedback = Arc::new(Feedback::default());
        p.tasks.insert(
            key,
            Arc::new(StackEntry::new(
                key,
                label.to_owned(),
                priority,
                spec,
                feedback.clone(),
            )),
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
        // What the controller handed back is dropped here, on the BT thread (the capacity
        // stays, so the controller's pushes never allocate).
        self.graveyard
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
            .clear();
        let mut p = self.pending();
        if !p.dirty {
            return false;
        }
        p.dirty = false;
        p.version += 1;
        if let Some(robot) = &self.robot {
            for e in p.tasks.values() {
                // Entries are new Arcs when they change; build those that have no task yet.
                let mut slot = e.prebuilt.lock().unwrap_or_else(PoisonError::into_inner);
                if slot.is_none() && Arc::strong_count(e) == 1 {
                    *slot = Some(e.spec.build(&**robot, &e.label));
                }
            }
        }
        let snap = Arc::new(Snapshot {
            version: p.version,
            tasks: p.tasks.values().cloned().collect(),
        });
        let previous = p.last.replace(snap.clone());
        drop(p);
        self.published.store(snap);
        drop(previous);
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
