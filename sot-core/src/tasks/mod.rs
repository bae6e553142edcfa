//! Built-in tasks that need no plugin.
//!
//! Naming grid: one task type per file, the file named after the type in snake_case
//! (`frame_position.rs` holds [`FramePosition`]). Motion tasks write `J·qdot = −Kp·e`;
//! constraints write velocity-damper rows such as `−J_d·qdot ≤ Kp·d` for `d(q) ≥ 0`.

mod frame_line;
mod frame_orientation;
mod frame_plane;
mod frame_pose;
mod frame_position;
mod group;
mod joint_position_limits;
mod joint_velocity_limits;
mod linear;
mod posture;

pub use frame_line::FrameLine;
pub use frame_orientation::FrameOrientation;
pub use frame_plane::{FramePlane, FramePlaneGroup};
pub use frame_pose::FramePose;
pub use frame_position::FramePosition;
pub use group::Group;
pub use joint_position_limits::JointPositionLimits;
pub use joint_velocity_limits::JointVelocityLimits;
pub use linear::LinearTask;
pub use posture::Posture;

use nalgebra::{UnitQuaternion, Vector3};

/// `log(R_d·Rᵀ)` as a rotation vector in the base frame.
pub(crate) fn orientation_error(
    target: &UnitQuaternion<f64>,
    current: &UnitQuaternion<f64>,
) -> Vector3<f64> {
    (target * current.inverse()).scaled_axis()
}
