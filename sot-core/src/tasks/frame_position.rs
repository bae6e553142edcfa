use nalgebra::Vector3;

use crate::error::TaskError;
use crate::robot::{FrameId, RobotModel};
use crate::task::{RowKind, Task, TaskContext, TaskRows, check_finite, check_gain, resolve_frame};

/// Position goal for a frame origin: `J_v·qdot = Kp·(p* − p)`, three equality rows.
///
/// ```
/// # fn demo(robot: &dyn sot_core::RobotModel) -> Result<(), sot_core::TaskError> {
/// use sot_core::tasks::FramePosition;
/// let mut goal = FramePosition::new(robot, "tcp", [0.5, 0.0, 0.3], 5.0)?;
/// goal.set_target([0.5, 0.1, 0.3])?; // a moving goal, while the task is active
/// # Ok(()) }
/// ```
#[derive(Debug, Clone)]
pub struct FramePosition {
    name: String,
    frame: FrameId,
    target: Vector3<f64>,
    gain: f64,
    error: f64,
}

impl FramePosition {
    /// A goal for the frame named `frame` of `robot`.
    pub fn new(
        robot: &dyn RobotModel,
        frame: &str,
        target: [f64; 3],
        gain: f64,
    ) -> Result<Self, TaskError> {
        let id = resolve_frame(robot, frame)?;
        check_finite("target", &target)?;
        check_gain("gain", gain)?;
        Ok(Self {
            name: format!("position({frame})"),
            frame: id,
            target: Vector3::from(target),
            gain,
            error: f64::NAN,
        })
    }
    /// Renames the task (for messages and tables).
    pub fn with_name(mut self, name: impl Into<String>) -> Self {
        self.name = name.into();
        self
    }
    /// Moves the goal.
    pub fn set_target(&mut self, target: [f64; 3]) -> Result<(), TaskError> {
        check_finite("target", &target)?;
        self.target = Vector3::from(target);
        Ok(())
    }
    /// Changes the gain.
    pub fn set_gain(&mut self, gain: f64) -> Result<(), TaskError> {
        check_gain("gain", gain)?;
        self.gain = gain;
        Ok(())
    }
    /// The current goal.
    pub fn target(&self) -> [f64; 3] {
        self.target.into()
    }
}

impl Task for FramePosition {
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
        let e = pose.translation.vector - self.target;
        rows.copy_jacobian_rows(jac, 0)?;
        for i in 0..3 {
            rows.set_target(i, -self.gain * e[i]);
        }
        self.error = e.norm();
        Ok(())
    }
    fn error_norm(&self) -> f64 {
        self.error
    }
}
