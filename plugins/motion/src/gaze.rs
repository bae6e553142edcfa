//! `Gaze`: point `axis` of a frame at a fixed `target` point.
//!
//! With `a = R·axis` the axis in the world and `u = (target − p)/‖target − p‖` the unit
//! vector from the frame origin `p` to the target, the error is `e = a − u` (its norm is
//! `2·sin(θ/2)`, monotonic in the angle θ between them). Since `ȧ = ω × a` and
//! `u̇ = −(I − u·uᵀ)·ṗ/‖target − p‖`, the rows are
//! `(−[a]×·J_ω + (I − u·uᵀ)·J_v/‖target − p‖)·qdot = −Kp·e`.

use nalgebra::{Matrix3, Vector3};
use sot_core::registry::{ParamDecl, ParamType, TaskTypeDecl, builder};
use sot_core::{
    FrameId, RobotModel, RowKind, Task, TaskContext, TaskError, TaskKind, TaskRows, check_finite,
    check_gain, resolve_frame,
};

/// The task.
#[derive(Debug, Clone)]
pub struct Gaze {
    frame: FrameId,
    axis: Vector3<f64>,
    target: Vector3<f64>,
    gain: f64,
    error: f64,
    angle: f64,
}

impl Gaze {
    /// Points `axis` (frame coordinates) of `frame` at `target` (world).
    ///
    /// ```
    /// # use sot_motion::gaze::Gaze;
    /// let panda = sot_panda::Panda::new();
    /// let look = Gaze::new(&panda, "tcp", [0.0, 0.0, 1.0], [0.6, 0.2, 0.0], 2.0);
    /// assert!(look.is_ok());
    /// ```
    pub fn new(
        robot: &dyn RobotModel,
        frame: &str,
        axis: [f64; 3],
        target: [f64; 3],
        gain: f64,
    ) -> Result<Self, TaskError> {
        check_finite("axis", &axis)?;
        let axis = Vector3::from(axis);
        if axis.norm() < 1e-12 {
            return Err(TaskError::Invalid {
                param: "axis",
                reason: "the axis is zero".into(),
            });
        }
        check_finite("target", &target)?;
        check_gain("gain", gain)?;
        Ok(Self {
            frame: resolve_frame(robot, frame)?,
            axis: axis.normalize(),
            target: Vector3::from(target),
            gain,
            error: f64::NAN,
            angle: f64::NAN,
        })
    }

    /// Moves the target while the task is active.
    pub fn set_target(&mut self, target: [f64; 3]) -> Result<(), TaskError> {
        check_finite("target", &target)?;
        self.target = Vector3::from(target);
        Ok(())
    }

    /// Angle (rad) between the axis and the line of sight at the last update.
    pub fn angle(&self) -> f64 {
        self.angle
    }
}

impl Task for Gaze {
    fn name(&self) -> &str {
        "gaze"
    }
    fn dim(&self) -> usize {
        3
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
        let (pose, jac) = ctx.frame(self.frame)?;
        let a = pose.rotation * self.axis;
        let r = self.target - pose.translation.vector;
        let dist = r.norm();
        if dist < 1e-9 {
            return Err(TaskError::Invalid {
                param: "target",
                reason: "the target is at the frame origin: no line of sight".into(),
            });
        }
        let u = r / dist;
        let e = a - u;
        let m_w = -a.cross_matrix();
        let m_v = (Matrix3::identity() - u * u.transpose()) / dist;
        let jv = jac.fixed_rows::<3>(0);
        let jw = jac.fixed_rows::<3>(3);
        let n = jac.ncols();
        for i in 0..3 {
            let row = rows.row_mut(i);
            for (j, o) in row.iter_mut().enumerate().take(n) {
                let mut s = 0.0;
                for k in 0..3 {
                    s += m_w[(i, k)] * jw[(k, j)] + m_v[(i, k)] * jv[(k, j)];
                }
                *o = s;
            }
            rows.set_target(i, -self.gain * e[i]);
        }
        self.error = e.norm();
        self.angle = a.dot(&u).clamp(-1.0, 1.0).acos();
        Ok(())
    }
    fn error_norm(&self) -> f64 {
        self.error
    }
}

/// The `Gaze` task type.
pub fn task_type() -> TaskTypeDecl {
    let p = |name, ty, default, description| ParamDecl {
        name,
        ty,
        default,
        description,
    };
    TaskTypeDecl {
        name: "Gaze",
        kind: TaskKind::Motion,
        default_priority: 3,
        default_gain: 2.0,
        params: vec![
            p(
                "frame",
                ParamType::Text,
                Some("tcp"),
                "frame whose axis points",
            ),
            p(
                "axis",
                ParamType::Vector(Some(3)),
                Some("0;0;1"),
                "the pointing axis in the frame's coordinates x;y;z",
            ),
            p(
                "target",
                ParamType::Vector(Some(3)),
                None,
                "the point to look at x;y;z (m, world)",
            ),
        ],
        build: builder(|p, robot, gain| {
            Ok(Box::new(Gaze::new(
                robot,
                p.text("frame")?,
                p.array("axis")?,
                p.array("target")?,
                gain,
            )?))
        }),
    }
}
