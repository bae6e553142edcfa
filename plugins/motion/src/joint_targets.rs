//! `JointTargets`: position goals for some joints only, `qdot_j = −Kp·(q_j − target_j)` for
//! each listed joint `j`; the others stay free for the rest of the stack.

use sot_core::registry::{ParamDecl, ParamType, TaskTypeDecl, builder};
use sot_core::{RobotModel, RowKind, Task, TaskContext, TaskError, TaskKind, TaskRows, check_gain};

/// The task.
#[derive(Debug, Clone)]
pub struct JointTargets {
    joints: Vec<usize>,
    targets: Vec<f64>,
    gain: f64,
    error: f64,
}

impl JointTargets {
    /// Goals `targets[k]` for joints `joints[k]` (0-based) of `robot`.
    ///
    /// ```
    /// # use sot_motion::joint_targets::JointTargets;
    /// let panda = sot_panda::Panda::new();
    /// let elbow_up = JointTargets::new(&panda, &[3], &[-1.8], 1.0);
    /// assert!(elbow_up.is_ok());
    /// ```
    pub fn new(
        robot: &dyn RobotModel,
        joints: &[usize],
        targets: &[f64],
        gain: f64,
    ) -> Result<Self, TaskError> {
        if joints.is_empty() || joints.len() != targets.len() {
            return Err(TaskError::Invalid {
                param: "targets",
                reason: format!(
                    "needs one target per joint: {} joints, {} targets",
                    joints.len(),
                    targets.len()
                ),
            });
        }
        for (k, &j) in joints.iter().enumerate() {
            if j >= robot.dof() {
                return Err(TaskError::Invalid {
                    param: "joints",
                    reason: format!(
                        "joint {j} does not exist ({} has {})",
                        robot.name(),
                        robot.dof()
                    ),
                });
            }
            if joints[..k].contains(&j) {
                return Err(TaskError::Invalid {
                    param: "joints",
                    reason: format!("joint {j} is listed twice"),
                });
            }
        }
        sot_core::check_finite("targets", targets)?;
        check_gain("gain", gain)?;
        Ok(Self {
            joints: joints.to_vec(),
            targets: targets.to_vec(),
            gain,
            error: f64::NAN,
        })
    }

    /// Moves the targets while the task is active (one per listed joint).
    pub fn set_targets(&mut self, targets: &[f64]) -> Result<(), TaskError> {
        sot_core::check_len("targets", targets, self.targets.len())?;
        sot_core::check_finite("targets", targets)?;
        self.targets.copy_from_slice(targets);
        Ok(())
    }
}

impl Task for JointTargets {
    fn name(&self) -> &str {
        "joint_targets"
    }
    fn dim(&self) -> usize {
        self.joints.len()
    }
    fn row_kind(&self, _row: usize) -> RowKind {
        RowKind::Equality
    }
    fn kind(&self) -> TaskKind {
        TaskKind::Motion
    }
    fn update(
        &mut self,
        ctx: &mut TaskContext<'_>,
        rows: &mut TaskRows<'_>,
    ) -> Result<(), TaskError> {
        let mut e2 = 0.0;
        for (k, (&j, &t)) in self.joints.iter().zip(&self.targets).enumerate() {
            let Some(&q) = ctx.q.get(j) else {
                return Err(TaskError::Invalid {
                    param: "joints",
                    reason: format!("joint {j} is beyond the robot's {} joints", ctx.q.len()),
                });
            };
            let e = q - t;
            e2 += e * e;
            let row = rows.row_mut(k);
            row.fill(0.0);
            row[j] = 1.0;
            rows.set_target(k, -self.gain * e);
        }
        self.error = e2.sqrt();
        Ok(())
    }
    fn error_norm(&self) -> f64 {
        self.error
    }
}

/// The `JointTargets` task type.
pub fn task_type() -> TaskTypeDecl {
    TaskTypeDecl {
        name: "JointTargets",
        kind: TaskKind::Motion,
        default_priority: 4,
        default_gain: 1.0,
        params: vec![
            ParamDecl {
                name: "joints",
                ty: ParamType::Vector(None),
                default: None,
                description: "joint indices, 0-based, separated by ;",
            },
            ParamDecl {
                name: "targets",
                ty: ParamType::Vector(None),
                default: None,
                description: "one target per listed joint (rad or m)",
            },
        ],
        build: builder(|p, robot, gain| {
            let mut joints = Vec::new();
            for v in p.vector("joints")? {
                if !(v >= 0.0 && v.fract() == 0.0 && v < 1e6) {
                    return Err(TaskError::Invalid {
                        param: "joints",
                        reason: format!("`{v}` is not a joint index"),
                    });
                }
                joints.push(v as usize);
            }
            Ok(Box::new(JointTargets::new(
                robot,
                &joints,
                &p.vector("targets")?,
                gain,
            )?))
        }),
    }
}
