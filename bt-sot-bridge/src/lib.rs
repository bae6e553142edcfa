//! # bt-sot-bridge
//!
//! Behaviour trees (bt-core) that configure a Stack-of-Tasks controller (sot-core), as in the
//! paper "Combining SoT with BTs": Action nodes set tasks, SoT-Control nodes remove them, and
//! the controller solves the resulting hierarchy at a much higher rate.
//!
//! - [`nodes`]: the Non-Blocking / Blocking Action nodes and the SoT-Control nodes;
//! - [`stack`]: the stack shared by the BT and the controller (whole-tick snapshots);
//! - [`controller`]: applies snapshots, solves, reports ‖e‖, commands zero on failure;
//! - [`hardware`]: the gripper nodes and the tracker's blackboard entries;
//! - [`objects`]: nodes about a tracked object (goals relative to it, where it is);
//! - [`runner`]: the robot interface, the simulated robot, lockstep and threaded runners;
//! - [`example`]: the paper's framework example;
//! - [`experiment`]: the paper's pick-place-push experiment and its protocols;
//! - [`stats`]: fixed-size histograms, deadline counts, a seeded generator.
//!
//! The control-cycle benchmark (`sotbt bench`) lives in the `sotbt` binary, not here.

pub mod controller;
pub mod diagnostics;
pub mod example;
pub mod experiment;
#[doc(hidden)]
pub mod fixtures;
pub mod hardware;
pub mod mcap_log;
pub mod nodes;
pub mod objects;
pub mod plot;
pub mod plugins;
pub mod runner;
pub mod spec;
pub mod stack;
pub mod stats;

/// Keeps the crates the bridge ships with (`sot-geometry`, `sot-motion`, `sot-urdf`) in the
/// final binary, so that [`Registry::with_linked`](sot_core::registry::Registry::with_linked)
/// finds their task and robot types: `inventory` registrations of a crate nothing references
/// can be dropped.
pub fn link_types() {
    sot_geometry::link();
    sot_motion::link();
    sot_urdf::link();
}
