//! Node statuses.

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
    /// Skipped by a pre-condition. Never stored as a node's status.
    Skipped,
}

impl NodeStatus {
    /// Whether the node finished (success or failure).
    pub fn is_completed(self) -> bool {
        matches!(self, NodeStatus::Success | NodeStatus::Failure)
    }

    /// Whether the status is neither IDLE nor SKIPPED.
    pub fn is_active(self) -> bool {
        !matches!(self, NodeStatus::Idle | NodeStatus::Skipped)
    }

    /// The upper-case name used by BehaviorTree.CPP.
    pub fn as_str(self) -> &'static str {
        match self {
            NodeStatus::Idle => "IDLE",
            NodeStatus::Running => "RUNNING",
            NodeStatus::Success => "SUCCESS",
            NodeStatus::Failure => "FAILURE",
            NodeStatus::Skipped => "SKIPPED",
        }
    }

    /// Parses an upper-case status name.
    pub fn parse(s: &str) -> Option<Self> {
        Some(match s {
            "IDLE" => NodeStatus::Idle,
            "RUNNING" => NodeStatus::Running,
            "SUCCESS" => NodeStatus::Success,
            "FAILURE" => NodeStatus::Failure,
            "SKIPPED" => NodeStatus::Skipped,
            _ => return None,
        })
    }
}

impl std::fmt::Display for NodeStatus {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}
