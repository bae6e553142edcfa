use nalgebra::Vector3;

use crate::error::TaskError;
use crate::robot::{FrameId, RobotModel};
use crate::task::{RowKind, Task, TaskContext, TaskRows, check_finite, check_gain, resolve_frame};

/// Keeps a frame origin in the half-space `n·p ≥ offset` (n a unit normal), as a velocity
/// damper with `d = n·p − offset`: `−n·J_v·qdot ≤ Kp·d`. One upper-bounded row.
///
/// `plane_z_min` of the JSON format is `FramePlane::z_min`: `−J_z·qdot ≤ Kp·(z − z_min)`.
#[derive(Debug, Clone)]
pub struct FramePlane {
    name: String,
    frame: FrameId,
    normal: Vector3<f64>,
    offset: f64,
    gain: f64,
    distance: f64,
}

impl FramePlane {
    /// Half-space `normal·p ≥ offset`; `normal` is normalised and must not be zero.
    pub fn new(
        robot: &dyn RobotModel,
        frame: &str,
        normal: [f64; 3],
        offset: f64,
        gain: f64,
    ) -> Result<Self, TaskError> {
        let id = resolve_frame(robot, frame)?;
        let normal = unit_normal(normal)?;
        if !offset.is_finite() {
            return Err(TaskError::NonFinite { param: "offset" });
        }
        check_gain("gain", gain)?;
        Ok(Self {
            name: format!("plane({frame})"),
            frame: id,
            normal,
            offset,
            gain,
            distance: f64::NAN,
        })
    }
    /// `z ≥ z_min` for the frame origin.
    pub fn z_min(
        robot: &dyn RobotModel,
        frame: &str,
        z_min: f64,
        gain: f64,
    ) -> Result<Self, TaskError> {
        if !z_min.is_finite() {
            return Err(TaskError::NonFinite { param: "z_min" });
        }
        Self::new(robot, frame, [0.0, 0.0, 1.0], z_min, gain)
    }
    /// Renames the task.
    pub fn with_name(mut self, name: impl Into<String>) -> Self {
        self.name = name.into();
        self
    }
    /// Moves the plane.
    pub fn set_plane(&mut self, normal: [f64; 3], offset: f64) -> Result<(), TaskError> {
        let n = unit_normal(normal)?;
        if !offset.is_finite() {
            return Err(TaskError::NonFinite { param: "offset" });
        }
        self.normal = n;
        self.offset = offset;
        Ok(())
    }
    /// Signed distance `n·p − offset` at the last update.
    pub fn distance(&self) -> f64 {
        self.distance
    }
}

fn unit_normal(normal: [f64; 3]) -> Result<Vector3<f64>, TaskError> {
    check_finite("normal", &normal)?;
    let n = Vector3::from(normal);
    let len = n.norm();
    if len < 1e-12 {
        return Err(TaskError::Invalid {
            param: "normal",
            reason: "the normal is zero".into(),
        });
    }
    Ok(n / len)
}

impl Task for FramePlane {
    fn name(&self) -> &str {
        &self.name
    }
    fn dim(&self) -> usize {
        1
    }
    fn row_kind(&self, _row: usize) -> RowKind {
        RowKind::Upper
    }
    fn update(
        &mut self,
        ctx: &mut TaskContext<'_>,
        rows: &mut TaskRows<'_>,
    ) -> Result<(), TaskError> {
        let (pose, jac) = ctx.frame(self.frame)?;
        let d = self.normal.dot(&pose.translation.vector) - self.offset;
        crate::task::linear_row(jac, &self.normal, -1.0, rows.row_mut(0));
        rows.set_bounds(0, f64::NEG_INFINITY, self.gain * d);
        self.distance = d;
        Ok(())
    }
    fn error_norm(&self) -> f64 {
        (-self.distance).max(0.0)
    }
    fn margin(&self) -> Option<f64> {
        (!self.distance.is_nan()).then_some(self.distance)
    }
}

/// One half-space for several frames (`frame="tcp;link7"`): one row per frame.
pub type FramePlaneGroup = super::Group<FramePlane>;
