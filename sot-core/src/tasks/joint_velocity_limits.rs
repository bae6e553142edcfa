use crate::error::TaskError;
use crate::robot::RobotModel;
use crate::task::{RowKind, Task, TaskContext, TaskRows};

/// `|qdot_i| ≤ scale·qd_max_i` for every joint.
#[derive(Debug, Clone)]
pub struct JointVelocityLimits {
    limit: Vec<f64>,
}

impl JointVelocityLimits {
    /// Uses the robot's velocity limits scaled by `scale` (0 < scale, typically ≤ 1).
    pub fn new(robot: &dyn RobotModel, scale: f64) -> Result<Self, TaskError> {
        if !scale.is_finite() {
            return Err(TaskError::NonFinite { param: "scale" });
        }
        if scale <= 0.0 {
            return Err(TaskError::Invalid {
                param: "scale",
                reason: format!("must be > 0, got {scale}"),
            });
        }
        Ok(Self {
            limit: robot.limits().qd_max.iter().map(|v| v * scale).collect(),
        })
    }
}

impl Task for JointVelocityLimits {
    fn name(&self) -> &str {
        "joint_velocity_limits"
    }
    fn dim(&self) -> usize {
        self.limit.len()
    }
    fn row_kind(&self, _row: usize) -> RowKind {
        RowKind::Double
    }
    fn update(
        &mut self,
        ctx: &mut TaskContext<'_>,
        rows: &mut TaskRows<'_>,
    ) -> Result<(), TaskError> {
        // Built for one robot, used with another: an error, as Posture's, not an index panic.
        crate::task::check_len("q", ctx.q, self.limit.len())?;
        crate::task::check_len("limit", &self.limit, rows.ncols())?;
        // Identity rows: written only when the solver does not hold them already.
        let write = !rows.keep_a();
        for (i, &l) in self.limit.iter().enumerate() {
            if write {
                let r = rows.row_mut(i);
                r.fill(0.0);
                r[i] = 1.0;
            }
            rows.set_bounds(i, -l, l);
        }
        Ok(())
    }
    fn error_norm(&self) -> f64 {
        0.0
    }
}
