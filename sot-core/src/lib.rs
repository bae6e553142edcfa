//! # sot-core
//!
//! A hierarchical Stack-of-Tasks velocity controller. Tasks contribute rows
//! `lb ≤ A·qdot ≤ ub` at a priority level; the [`HierarchicalSolver`] solves the levels as a
//! cascade of QPs with frozen slacks, so that **no level ever degrades a higher one**.
//!
//! The crate knows nothing of behaviour trees or XML. It has three traits:
//! - [`RobotModel`]: joints, limits, named frames, FK and Jacobians into caller buffers;
//! - [`Task`]: writes its rows in place every cycle and reports `‖e‖`;
//! - [`qp::QpBackend`]: one dense QP. [`qp::ActiveSetBackend`] (native, allocation-free) is the
//!   default; [`qp::ClarabelBackend`] is the robust reference (feature `clarabel`).
//!
//! ```
//! use sot_core::{HierarchicalSolver, tasks::LinearTask};
//! # struct Point;
//! # impl sot_core::RobotModel for Point {
//! #     fn name(&self) -> &str { "point" }
//! #     fn dof(&self) -> usize { 2 }
//! #     fn limits(&self) -> &sot_core::JointLimits {
//! #         static L: std::sync::OnceLock<sot_core::JointLimits> = std::sync::OnceLock::new();
//! #         L.get_or_init(|| sot_core::JointLimits { q_min: vec![-1.0; 2], q_max: vec![1.0; 2],
//! #             qd_max: vec![1.0; 2] })
//! #     }
//! #     fn frame_count(&self) -> usize { 0 }
//! #     fn frame_name(&self, _: usize) -> Option<&str> { None }
//! #     fn frame_kinematics(&self, _: &[f64], f: usize, _: &mut nalgebra::Isometry3<f64>,
//! #         _: Option<&mut nalgebra::Matrix6xX<f64>>) -> Result<(), sot_core::KinematicsError> {
//! #         Err(sot_core::KinematicsError::UnknownFrame(f)) }
//! # }
//! # let robot = Point;
//! let mut solver = HierarchicalSolver::new();
//! // Level 1: qdot_0 + qdot_1 ≤ 1. Level 2: qdot = (1, 1), which level 1 forbids.
//! solver.add_task(1, Box::new(LinearTask::new("sum", 2, vec![1.0, 1.0],
//!     vec![f64::NEG_INFINITY], vec![1.0]).unwrap()));
//! solver.add_task(2, Box::new(LinearTask::new("goal", 2, vec![1.0, 0.0, 0.0, 1.0],
//!     vec![1.0, 1.0], vec![1.0, 1.0]).unwrap()));
//! let qdot = solver.solve(&robot, &[0.0, 0.0], 0.0).unwrap();
//! assert!((qdot[0] + qdot[1] - 1.0).abs() < 1e-8); // level 1 holds
//! assert!((qdot[0] - 0.5).abs() < 1e-6);           // level 2 does its best inside it
//! ```

pub mod driver;
pub mod error;
pub mod files;
mod hierarchy;
pub mod perception;
#[cfg(feature = "plugins")]
pub mod plugin;
pub mod qp;
pub mod registry;
mod robot;
#[cfg(feature = "spec")]
pub mod spec;
mod task;
pub mod tasks;

pub use error::{KinematicsError, SolveError, TaskError};
pub use hierarchy::{
    FreezeRule, HierarchicalSolver, LevelReport, MAX_EPS, MAX_ROWS, MIN_EPS, SolverSettings, TaskId,
};
pub use robot::{FrameId, JointLimits, KinematicsCache, RobotModel};
pub use task::{
    MAX_MAGNITUDE, RowKind, Rows, Task, TaskContext, TaskKind, TaskRows, check_finite, check_gain,
    check_len, clip, linear_row, resolve_frame, rows_at,
};
