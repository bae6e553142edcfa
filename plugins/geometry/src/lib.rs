//! # sot-geometry
//!
//! Task types built on parry3d-f64 geometry. Linking this crate registers them with
//! [`sot_core::registry::Registry::with_linked`] (through `inventory`); call [`link`] once
//! from your binary so that the linker keeps the crate.
//!
//! Naming grid: one task type per file, named after the type in snake_case:
//! - [`link_plane`]: `LinkPlane`, a half-space for a sphere or capsule attached to a frame;
//! - [`distance`]: `Distance`, keep a robot shape at least `d_min` from an obstacle box, with
//!   the signed distance and the Jacobian of the witness point;
//! - [`axis_cone`]: `AxisCone`, keep an axis of a frame within an angle of a direction;
//! - [`segment_box`]: exact closest points and penetration of a segment and a box (not a task type: the
//!   geometry under `Distance`).

pub mod axis_cone;
pub mod distance;
pub mod link_plane;
pub mod segment_box;

use sot_core::registry::TaskTypeRegistration;

inventory::submit! { TaskTypeRegistration(link_plane::task_type) }
inventory::submit! { TaskTypeRegistration(distance::task_type) }
inventory::submit! { TaskTypeRegistration(axis_cone::task_type) }

/// Keeps this crate in the final binary: `inventory` registrations of a crate that nothing
/// references can be dropped by the linker.
pub fn link() {}

/// The robot-side shape of a geometric task: a sphere (`half_height = 0`) or a capsule along
/// the frame's z axis, centred at `offset` in the frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LinkShape {
    /// Radius (m), > 0.
    pub radius: f64,
    /// Half the length of the capsule's segment (m), ≥ 0.
    pub half_height: f64,
    /// Centre in the frame (m).
    pub offset: [f64; 3],
}

impl LinkShape {
    /// Checks the dimensions, naming the bad parameter.
    pub fn new(
        radius: f64,
        half_height: f64,
        offset: [f64; 3],
    ) -> Result<Self, sot_core::TaskError> {
        if !(radius.is_finite() && radius > 0.0) {
            return Err(sot_core::TaskError::Invalid {
                param: "radius",
                reason: format!("must be > 0, got {radius}"),
            });
        }
        if !(half_height.is_finite() && half_height >= 0.0) {
            return Err(sot_core::TaskError::Invalid {
                param: "half_height",
                reason: format!("must be ≥ 0, got {half_height}"),
            });
        }
        sot_core::check_finite("offset", &offset)?;
        Ok(Self {
            radius,
            half_height,
            offset,
        })
    }

    /// The segment's end points in the frame.
    pub fn segment(&self) -> [nalgebra::Vector3<f64>; 2] {
        let c = nalgebra::Vector3::from(self.offset);
        let h = nalgebra::Vector3::new(0.0, 0.0, self.half_height);
        [c - h, c + h]
    }
}

/// The Jacobian (3×n, linear velocity) of a point `p` (world) rigidly attached to a frame at
/// `origin` whose geometric Jacobian is `jac`: `J_p = J_v − [p − origin]× J_ω`.
pub(crate) fn point_jacobian_row(
    jac: &nalgebra::Matrix6xX<f64>,
    origin: &nalgebra::Vector3<f64>,
    p: &nalgebra::Vector3<f64>,
    dir: &nalgebra::Vector3<f64>,
    out: &mut [f64],
) {
    // dirᵀ·(v + ω × r) = dirᵀ·v + (r × dir)ᵀ·ω
    let r = p - origin;
    let rd = r.cross(dir);
    for (j, o) in out.iter_mut().enumerate() {
        *o = dir.x * jac[(0, j)]
            + dir.y * jac[(1, j)]
            + dir.z * jac[(2, j)]
            + rd.x * jac[(3, j)]
            + rd.y * jac[(4, j)]
            + rd.z * jac[(5, j)];
    }
}
