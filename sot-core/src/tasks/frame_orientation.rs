use nalgebra::{Quaternion, UnitQuaternion};

use crate::error::TaskError;
use crate::robot::{FrameId, RobotModel};
use crate::task::{RowKind, Task, TaskContext, TaskRows, check_finite, check_gain, resolve_frame};

/// Orientation goal for a frame: `J_ω·qdot = Kp·log(R*·Rᵀ)`, three equality rows.
#[derive(Debug, Clone)]
pub struct FrameOrientation {
    name: String,
    frame: FrameId,
    target: UnitQuaternion<f64>,
    gain: f64,
    error: f64,
}

/// Checks and normalises a `[w, x, y, z]` quaternion.
pub(crate) fn quat_from_wxyz(
    param: &'static str,
    wxyz: [f64; 4],
) -> Result<UnitQuaternion<f64>, TaskError> {
    check_finite(param, &wxyz)?;
    let q = Quaternion::new(wxyz[0], wxyz[1], wxyz[2], wxyz[3]);
    let n = q.norm();
    if n < 1e-9 {
        return Err(TaskError::Invalid {
            param,
            reason: "quaternion has zero norm".into(),
        });
    }
    Ok(UnitQuaternion::new_unchecked(q / n))
}

impl FrameOrientation {
    /// A goal for the frame named `frame`; `target_wxyz` is normalised.
    pub fn new(
        robot: &dyn RobotModel,
        frame: &str,
        target_wxyz: [f64; 4],
        gain: f64,
    ) -> Result<Self, TaskError> {
        let id = resolve_frame(robot, frame)?;
        let target = quat_from_wxyz("target", target_wxyz)?;
        check_gain("gain", gain)?;
        Ok(Self {
            name: format!("orientation({frame})"),
            frame: id,
            target,
            gain,
            error: f64::NAN,
        })
    }
    /// Renames the task.
    pub fn with_name(mut self, name: impl Into<String>) -> Self {
        self.name = name.into();
        self
    }
    /// Moves the goal (`[w, x, y, z]`, normalised here).
    pub fn set_target(&mut self, target_wxyz: [f64; 4]) -> Result<(), TaskError> {
        self.target = quat_from_wxyz("target", target_wxyz)?;
        Ok(())
    }
}

impl Task for FrameOrientation {
    fn name(&self) -> &str {
        &self.name
    }
    fn dim(&self) -> usize {
        3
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
        let e = super::orientation_error(&self.target, &pose.rotation);
        rows.copy_jacobian_rows(jac, 3)?;
        for i in 0..3 {
            rows.set_target(i, self.gain * e[i]);
        }
        self.error = e.norm();
        Ok(())
    }
    fn error_norm(&self) -> f64 {
        self.error
    }
}
