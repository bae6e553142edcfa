use nalgebra::{UnitQuaternion, Vector3};

use super::frame_orientation::quat_from_wxyz;
use crate::error::TaskError;
use crate::robot::{FrameId, RobotModel};
use crate::task::{RowKind, Task, TaskContext, TaskRows, check_finite, check_gain, resolve_frame};

/// Full pose goal: position rows then orientation rows, six equalities.
///
/// `‖e‖` is `‖[p − p*; log(R*·Rᵀ)]‖`.
#[derive(Debug, Clone)]
pub struct FramePose {
    name: String,
    frame: FrameId,
    position: Vector3<f64>,
    orientation: UnitQuaternion<f64>,
    gain: f64,
    error: f64,
}

impl FramePose {
    /// A pose goal for the frame named `frame`.
    pub fn new(
        robot: &dyn RobotModel,
        frame: &str,
        position: [f64; 3],
        orientation_wxyz: [f64; 4],
        gain: f64,
    ) -> Result<Self, TaskError> {
        let id = resolve_frame(robot, frame)?;
        check_finite("position", &position)?;
        let orientation = quat_from_wxyz("orientation", orientation_wxyz)?;
        check_gain("gain", gain)?;
        Ok(Self {
            name: format!("pose({frame})"),
            frame: id,
            position: Vector3::from(position),
            orientation,
            gain,
            error: f64::NAN,
        })
    }
    /// Renames the task.
    pub fn with_name(mut self, name: impl Into<String>) -> Self {
        self.name = name.into();
        self
    }
    /// Moves the goal.
    pub fn set_target(
        &mut self,
        position: [f64; 3],
        orientation_wxyz: [f64; 4],
    ) -> Result<(), TaskError> {
        check_finite("position", &position)?;
        self.orientation = quat_from_wxyz("orientation", orientation_wxyz)?;
        self.position = Vector3::from(position);
        Ok(())
    }
}

impl Task for FramePose {
    fn name(&self) -> &str {
        &self.name
    }
    fn dim(&self) -> usize {
        6
    }
    fn row_kind(&self, _row: usize) -> RowKind {
        RowKind::Equality
    }
    fn update(
        &mut self,
        ctx: &mut TaskContext<'_>,
        rows: &mut TaskRows<'_>,
    ) -> Result<(), TaskError> {
        let (pose, jac) = ctx.frame(self.frame)?;
        let ep = pose.translation.vector - self.position;
        let eo = super::orientation_error(&self.orientation, &pose.rotation);
        rows.a_mut().copy_from(jac);
        for i in 0..3 {
            rows.set_target(i, -self.gain * ep[i]);
            rows.set_target(3 + i, self.gain * eo[i]);
        }
        self.error = (ep.norm_squared() + eo.norm_squared()).sqrt();
        Ok(())
    }
    fn error_norm(&self) -> f64 {
        self.error
    }
}
