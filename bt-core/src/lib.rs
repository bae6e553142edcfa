//! # bt-core
//!
//! A BehaviorTree.CPP v4-compatible behaviour-tree engine, with no robotics dependency.
//!
//! **Status:** only the node-status type exists so far; the XML engine is tracked in its own
//! issue and is not implemented yet.

/// The status a node returns from a tick, as in BehaviorTree.CPP.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum NodeStatus {
    /// Not running; the state before the first tick and after a halt.
    Idle,
    /// Still working; tick again.
    Running,
    /// Done, successfully.
    Success,
    /// Done, unsuccessfully.
    Failure,
    /// Skipped by a pre-condition.
    Skipped,
}

impl NodeStatus {
    /// Whether the node finished (success or failure).
    pub fn is_completed(self) -> bool {
        matches!(self, NodeStatus::Success | NodeStatus::Failure)
    }
}
