//! Error types. Every error names what it is about: the task, the level, the field.

use std::sync::Arc;

use crate::qp::QpError;

/// An error raised by a [`RobotModel`](crate::RobotModel) when computing kinematics.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum KinematicsError {
    /// The frame id does not exist in this model.
    #[error("unknown frame id {0}")]
    UnknownFrame(usize),
    /// The configuration vector has the wrong length.
    #[error("configuration has {got} entries, the robot has {expected} joints")]
    Dimension {
        /// The robot's number of joints.
        expected: usize,
        /// The length that was given.
        got: usize,
    },
}

/// An error raised by a task: at construction, when its parameters change, or when it updates its rows.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum TaskError {
    /// A parameter is NaN or infinite.
    #[error("parameter `{param}` is not finite")]
    NonFinite {
        /// The parameter's name.
        param: &'static str,
    },
    /// A parameter has the wrong number of entries.
    #[error("parameter `{param}` has {got} entries, expected {expected}")]
    Dimension {
        /// The parameter's name.
        param: &'static str,
        /// The number of entries expected.
        expected: usize,
        /// The number of entries given.
        got: usize,
    },
    /// A parameter is out of its valid range.
    #[error("parameter `{param}` is invalid: {reason}")]
    Invalid {
        /// The parameter's name.
        param: &'static str,
        /// Why it is invalid.
        reason: String,
    },
    /// The robot has no frame of this name.
    #[error("the robot has no frame named `{name}` (its frames: {known})")]
    UnknownFrame {
        /// The name asked for.
        name: String,
        /// The frames the robot has, comma-separated (the first 40).
        known: String,
    },
    /// Kinematics failed while the task updated its rows.
    #[error(transparent)]
    Kinematics(#[from] KinematicsError),
}

/// An error of [`HierarchicalSolver::solve`](crate::HierarchicalSolver::solve).
///
/// Whatever the error, the solver's `qdot` is set to zero, never to a non-finite value.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum SolveError {
    /// The stack holds no task.
    #[error("the stack is empty")]
    EmptyStack,
    /// The configuration has the wrong length.
    #[error("q has {got} entries, the robot has {expected} joints")]
    Dimension {
        /// The robot's number of joints.
        expected: usize,
        /// The length that was given.
        got: usize,
    },
    /// The configuration holds NaN or infinity.
    #[error("q[{index}] is not finite")]
    NonFiniteInput {
        /// The first offending index.
        index: usize,
    },
    /// A task failed to update its rows.
    #[error("task `{task}` at level {level}: {source}")]
    Task {
        /// The task's name.
        task: Arc<str>,
        /// The task's priority level (1 = highest).
        level: u32,
        /// What went wrong.
        source: TaskError,
    },
    /// A task wrote NaN or infinity into its rows.
    #[error("task `{task}` at level {level} produced a non-finite {what} in row {row}")]
    NonFiniteRows {
        /// The task's name.
        task: Arc<str>,
        /// The task's priority level.
        level: u32,
        /// Which array: "A", "lb" or "ub".
        what: &'static str,
        /// The row within the task.
        row: usize,
    },
    /// A hard task's row has a lower bound above its upper bound: it cannot be met.
    #[error("hard task `{task}` at level {level}: row {row} has lb {lb} > ub {ub}")]
    CrossedBounds {
        /// The task's name.
        task: Arc<str>,
        /// The task's priority level.
        level: u32,
        /// The row within the task.
        row: usize,
        /// Its lower bound.
        lb: f64,
        /// Its upper bound.
        ub: f64,
    },
    /// The stack has more rows than [`MAX_ROWS`](crate::MAX_ROWS).
    #[error("task `{task}` at level {level} brings the stack past {max} rows ({rows} rows)")]
    TooManyRows {
        /// The task that crossed the cap.
        task: Arc<str>,
        /// Its level.
        level: u32,
        /// Its rows.
        rows: usize,
        /// The cap.
        max: usize,
    },
    /// The settings are outside their documented range.
    #[error("solver settings: {0}")]
    Settings(&'static str),
    /// The QP of a level failed: for example, a hard level is infeasible.
    #[error("level {level} (first task `{task}`): {source}")]
    Qp {
        /// The level's priority.
        level: u32,
        /// The name of the level's first task.
        task: Arc<str>,
        /// The backend's error.
        source: QpError,
    },
}
