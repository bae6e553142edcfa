//! # sot-motion
//!
//! Motion task types for sot-core beyond its built-ins. The goals every stack needs (frame
//! position, orientation and pose, posture, joint position and velocity limits) are built into
//! `sot-core`, so that a controller needs no plugin; this crate adds:
//! - [`gaze`]: `Gaze`, point an axis of a frame at a target point (a camera, a tool);
//! - [`joint_targets`]: `JointTargets`, goals for some joints only ("keep the elbow up").
//!
//! Linking this crate registers both with
//! [`sot_core::registry::Registry::with_linked`] (through `inventory`); call [`link`] once
//! from your binary so that the linker keeps the crate.

pub mod gaze;
pub mod joint_targets;

use sot_core::registry::TaskTypeRegistration;

inventory::submit! { TaskTypeRegistration(gaze::task_type) }
inventory::submit! { TaskTypeRegistration(joint_targets::task_type) }

/// Keeps this crate in the final binary: `inventory` registrations of a crate that nothing
/// references can be dropped by the linker.
pub fn link() {}
