//! `AxisCone`: keep an axis of a frame within `angle` of a fixed direction (a tool that must
//! stay roughly vertical, a cup that must not spill, a camera that must keep looking ahead).
//!
//! With `a = R·axis` the axis in the world and `d` the direction, `c = a·d = cos θ` must stay
//! ≥ `cos angle`. Since `ȧ = ω × a`, `ċ = (ω × a)·d = (a × d)·ω`, so the velocity damper
//! `ċ ≥ −Kp·(c − cos angle)` is the row `−(a × d)ᵀ·J_ω·qdot ≤ Kp·(c − cos angle)`.
//! The row vanishes when `a = ±d`: aligned, the constraint holds with margin; opposite, no
//! first-order rotation improves `c`, so this row alone does not recover a start exactly
//! there.

use nalgebra::Vector3;
use sot_core::registry::{ParamDecl, ParamType, TaskTypeDecl, builder};
use sot_core::{
    FrameId, RobotModel, RowKind, Task, TaskContext, TaskError, TaskKind, TaskRows, check_finite,
    check_gain, resolve_frame,
};

/// The task.
#[derive(Debug, Clone)]
pub struct AxisCone {
    frame: FrameId,
    axis: Vector3<f64>,
    direction: Vector3<f64>,
    cos_angle: f64,
    angle: f64,
    gain: f64,
    cos_now: f64,
}

fn unit(param: &'static str, v: [f64; 3]) -> Result<Vector3<f64>, TaskError> {
    check_finite(param, &v)?;
    let v = Vector3::from(v);
    if v.norm() < 1e-12 {
        return Err(TaskError::Invalid {
            param,
            reason: "the vector is zero".into(),
        });
    }
    Ok(v.normalize())
}

impl AxisCone {
    /// Keeps `axis` (in the frame's coordinates) of `frame` within `angle` (rad, in (0, π))
    /// of `direction` (world).
    ///
    /// ```
    /// # use sot_geometry::axis_cone::AxisCone;
    /// let panda = sot_panda::Panda::new();
    /// // The gripper's approach axis within 10° of straight down.
    /// let upright = AxisCone::new(&panda, "tcp", [0.0, 0.0, 1.0], [0.0, 0.0, -1.0], 10f64.to_radians(), 5.0);
    /// assert!(upright.is_ok());
    /// ```
    pub fn new(
        robot: &dyn RobotModel,
        frame: &str,
        axis: [f64; 3],
        direction: [f64; 3],
        angle: f64,
        gain: f64,
    ) -> Result<Self, TaskError> {
        let axis = unit("axis", axis)?;
        let direction = unit("direction", direction)?;
        if !(angle.is_finite() && angle > 0.0 && angle < std::f64::consts::PI) {
            return Err(TaskError::Invalid {
                param: "angle",
                reason: format!("must be in (0, π) rad, got {angle}"),
            });
        }
        check_gain("gain", gain)?;
        Ok(Self {
            frame: resolve_frame(robot, frame)?,
            axis,
            direction,
            cos_angle: angle.cos(),
            angle,
            gain,
            cos_now: f64::NAN,
        })
    }

    /// Angle (rad) between the axis and the direction at the last update.
    pub fn angle_now(&self) -> f64 {
        self.cos_now.clamp(-1.0, 1.0).acos()
    }

    /// `cos θ − cos angle` at the last update: ≥ 0 inside the cone (the damper's measure;
    /// [`Task::margin`] is the same in radians).
    pub fn cos_margin(&self) -> f64 {
        self.cos_now - self.cos_angle
    }
}

impl Task for AxisCone {
    fn name(&self) -> &str {
        "axis_cone"
    }
    fn dim(&self) -> usize {
        1
    }
    fn row_kind(&self, _row: usize) -> RowKind {
        RowKind::Upper
    }
    fn kind(&self) -> TaskKind {
        TaskKind::Constraint
    }
    fn update(
        &mut self,
        ctx: &mut TaskContext<'_>,
        rows: &mut TaskRows<'_>,
    ) -> Result<(), TaskError> {
        let (pose, jac) = ctx.frame(self.frame)?;
        let a = pose.rotation * self.axis;
        self.cos_now = a.dot(&self.direction);
        let g = a.cross(&self.direction);
        let row = rows.row_mut(0);
        for (j, o) in row.iter_mut().enumerate() {
            *o = -(g.x * jac[(3, j)] + g.y * jac[(4, j)] + g.z * jac[(5, j)]);
        }
        rows.set_bounds(0, f64::NEG_INFINITY, self.gain * self.cos_margin());
        Ok(())
    }
    fn error_norm(&self) -> f64 {
        (self.angle_now() - self.angle).max(0.0)
    }
    fn margin(&self) -> Option<f64> {
        (!self.cos_now.is_nan()).then(|| self.angle - self.angle_now())
    }
}

/// The `AxisCone` task type.
pub fn task_type() -> TaskTypeDecl {
    let p = |name, ty, default, description| ParamDecl {
        name,
        ty,
        default,
        description,
    };
    TaskTypeDecl {
        name: "AxisCone",
        kind: TaskKind::Constraint,
        default_priority: 1,
        default_gain: 5.0,
        params: vec![
            p(
                "frame",
                ParamType::Text,
                Some("tcp"),
                "frame whose axis is constrained",
            ),
            p(
                "axis",
                ParamType::Vector(Some(3)),
                Some("0;0;1"),
                "the axis in the frame's coordinates x;y;z",
            ),
            p(
                "direction",
                ParamType::Vector(Some(3)),
                Some("0;0;-1"),
                "the cone's axis in the world x;y;z",
            ),
            p(
                "angle",
                ParamType::Number,
                None,
                "the cone's half-angle (rad), in (0, π)",
            ),
        ],
        build: builder(|p, robot, gain| {
            Ok(Box::new(AxisCone::new(
                robot,
                p.text("frame")?,
                p.array("axis")?,
                p.array("direction")?,
                p.number("angle")?,
                gain,
            )?))
        }),
    }
}
