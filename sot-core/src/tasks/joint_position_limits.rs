use crate::error::TaskError;
use crate::robot::RobotModel;
use crate::task::{RowKind, Task, TaskContext, TaskRows, check_gain};

/// Joint position limits as a velocity damper:
/// `−Kp·(q − q_min − margin) ≤ qdot ≤ Kp·(q_max − margin − q)`.
///
/// Outside the limits the bounds push the joint back inside.
#[derive(Debug, Clone)]
pub struct JointPositionLimits {
    q_min: Vec<f64>,
    q_max: Vec<f64>,
    gain: f64,
    violation: f64,
    // The smallest distance of a joint to its (shrunk) limit at the last update, rad.
    closest: f64,
}

impl JointPositionLimits {
    /// The robot's limits shrunk by `margin` on each side, with damper gain `gain`.
    ///
    /// A margin larger than half a joint's range leaves it no room: its bounds then cross at
    /// every `q`. A soft task meets them in the middle, `qdot = Kp·(centre − q)`, which
    /// drives the joint to the centre of its range; a hard one makes the solve fail,
    /// naming the task and level.
    pub fn new(robot: &dyn RobotModel, margin: f64, gain: f64) -> Result<Self, TaskError> {
        check_gain("gain", gain)?;
        if !margin.is_finite() {
            return Err(TaskError::NonFinite { param: "margin" });
        }
        let l = robot.limits();
        let q_min: Vec<f64> = l.q_min.iter().map(|v| v + margin).collect();
        let q_max: Vec<f64> = l.q_max.iter().map(|v| v - margin).collect();
        Ok(Self {
            q_min,
            q_max,
            gain,
            violation: 0.0,
            closest: f64::NAN,
        })
    }
}

impl Task for JointPositionLimits {
    fn name(&self) -> &str {
        "joint_position_limits"
    }
    fn dim(&self) -> usize {
        self.q_min.len()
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
        crate::task::check_len("q", ctx.q, self.q_min.len())?;
        crate::task::check_len("q_min", &self.q_min, rows.ncols())?;
        let mut v2 = 0.0;
        let mut closest = f64::INFINITY;
        // Identity rows: written only when the solver does not hold them already.
        let write = !rows.keep_a();
        for i in 0..self.q_min.len() {
            let q = ctx.q[i];
            if write {
                let r = rows.row_mut(i);
                r.fill(0.0);
                r[i] = 1.0;
            }
            rows.set_bounds(
                i,
                -self.gain * (q - self.q_min[i]),
                self.gain * (self.q_max[i] - q),
            );
            let v = (self.q_min[i] - q).max(q - self.q_max[i]).max(0.0);
            v2 += v * v;
            closest = closest.min((q - self.q_min[i]).min(self.q_max[i] - q));
        }
        self.violation = v2.sqrt();
        self.closest = closest;
        Ok(())
    }
    fn error_norm(&self) -> f64 {
        self.violation
    }
    fn margin(&self) -> Option<f64> {
        self.closest.is_finite().then_some(self.closest)
    }
}
