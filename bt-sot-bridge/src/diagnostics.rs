//! Why nodes failed.
//!
//! A bridge node that returns FAILURE because of bad data (a missing blackboard entry, a NaN
//! target, an unknown frame), a task the controller could not set, or a timeout says why. The
//! reason goes three ways:
//! - a note event (`failure: <reason>`) that any tree observer sees, for example a
//!   [`FailureLog`];
//! - the blackboard entry [`LAST_FAILURE_KEY`] of the node's blackboard, as
//!   `<node name>: <reason>`, so that the tree itself can read it (`<Script code="..."/>`,
//!   a condition);
//! - `sotbt run` prints the log and lists the failing nodes in its summary.
//!
//! Conditions that are simply false (`ObjectInRegion` outside its box, `CheckFlag` on
//! `false`) fail without a reason: that is their answer, not an error.

use std::sync::{Arc, Mutex, PoisonError};

use bt_core::{Ctx, Event, NodeStatus, TickError, Tree, Value};

use crate::nodes::BtClock;

/// The blackboard entry that holds the last failure reason of a node of that blackboard.
pub const LAST_FAILURE_KEY: &str = "last_failure";

const PREFIX: &str = "failure: ";

/// Records why the node fails, and returns `Ok(FAILURE)`: `return fail(ctx, "…")`.
pub fn fail(ctx: &mut Ctx<'_>, reason: &str) -> Result<NodeStatus, TickError> {
    ctx.note(&format!("{PREFIX}{reason}"));
    let text = format!("{}: {reason}", ctx.name());
    // A user's typed entry of that name must not turn a failure into a tick error.
    let _ = ctx.bb_set(LAST_FAILURE_KEY, Value::Str(text));
    Ok(NodeStatus::Failure)
}

/// One node's failures with one reason.
#[derive(Debug, Clone, PartialEq)]
pub struct Failure {
    /// The node's uid.
    pub uid: u32,
    /// Its path in the tree, as `bt-trace` prints it.
    pub path: String,
    /// Why.
    pub reason: String,
    /// How many ticks it failed for that reason.
    pub count: u64,
    /// BT time of the first and the last of them, s.
    pub first_t: f64,
    /// BT time of the last.
    pub last_t: f64,
}

/// The failures of a tree's nodes, in the order they first happened. A node that fails for
/// the same reason on many ticks (inside a retry) has one entry with a count.
#[derive(Debug, Clone, Default)]
pub struct FailureLog {
    /// The entries.
    pub failures: Vec<Failure>,
}

/// Entries kept: a tree that fails for ever new reasons must not grow memory without bound.
const MAX_ENTRIES: usize = 1000;

impl FailureLog {
    /// A log that observes `tree` from now on, with BT time from `clock`.
    pub fn attach(tree: &mut Tree, clock: &Arc<BtClock>) -> Arc<Mutex<FailureLog>> {
        let log = Arc::new(Mutex::new(FailureLog::default()));
        let (sink, clock) = (log.clone(), clock.clone());
        tree.observe(move |ev| {
            if let Event::Note { uid, path, text } = ev
                && let Some(reason) = text.strip_prefix(PREFIX)
            {
                let t = clock.now();
                let mut g = sink.lock().unwrap_or_else(PoisonError::into_inner);
                g.record(*uid, path, reason, t);
            }
        });
        log
    }

    fn record(&mut self, uid: u32, path: &str, reason: &str, t: f64) {
        if let Some(f) = self
            .failures
            .iter_mut()
            .find(|f| f.uid == uid && f.reason == reason)
        {
            f.count += 1;
            f.last_t = t;
        } else if self.failures.len() < MAX_ENTRIES {
            self.failures.push(Failure {
                uid,
                path: path.to_owned(),
                reason: reason.to_owned(),
                count: 1,
                first_t: t,
                last_t: t,
            });
        }
    }

    /// One line per entry: `failure at t = 1.230 s: Root/Seq/MoveTo: port [target] ... (×3)`.
    pub fn lines(&self) -> impl Iterator<Item = String> + '_ {
        self.failures.iter().map(|f| {
            let times = if f.count > 1 {
                format!(" (×{}, last at {:.3} s)", f.count, f.last_t)
            } else {
                String::new()
            };
            format!(
                "failure at t = {:.3} s: {}: {}{times}",
                f.first_t, f.path, f.reason
            )
        })
    }
}
