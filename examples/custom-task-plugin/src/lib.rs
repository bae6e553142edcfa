//! A template task plugin: copy this crate to write your own task type.
//!
//! It defines `KeepInSphere`: keep a frame origin inside a sphere (`center`, `radius`), a
//! velocity-damper inequality `−J_d·qdot ≤ Kp·d` with `d = radius − ‖p − center‖`. Built as a
//! cdylib, it is loaded at run time with `sotbt run --plugin libcustom_task_plugin.so` or
//! `Registry::load_plugin`; the tree then uses `<KeepInSphere center="0.4;0;0.4" radius="0.1"/>`.

use nalgebra::Vector3;
use sot_core::plugin::PluginRegistrar;
use sot_core::registry::{ParamDecl, ParamType, TaskTypeDecl, builder};
use sot_core::{
    FrameId, RobotModel, RowKind, Task, TaskContext, TaskError, TaskKind, TaskRows, check_gain,
    resolve_frame,
};

/// Keeps a frame origin inside a sphere.
pub struct KeepInSphere {
    frame: FrameId,
    center: Vector3<f64>,
    radius: f64,
    gain: f64,
    margin: f64,
}

impl KeepInSphere {
    /// The task for the frame named `frame`.
    pub fn new(
        robot: &dyn RobotModel,
        frame: &str,
        center: [f64; 3],
        radius: f64,
        gain: f64,
    ) -> Result<Self, TaskError> {
        if radius.is_nan() || radius <= 0.0 {
            return Err(TaskError::Invalid {
                param: "radius",
                reason: format!("must be > 0, got {radius}"),
            });
        }
        sot_core::check_finite("center", &center)?;
        check_gain("gain", gain)?;
        Ok(Self {
            frame: resolve_frame(robot, frame)?,
            center: Vector3::from(center),
            radius,
            gain,
            margin: f64::NAN,
        })
    }
}

impl Task for KeepInSphere {
    fn name(&self) -> &str {
        "keep_in_sphere"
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
        let r = pose.translation.vector - self.center;
        let dist = r.norm().max(1e-12);
        let u = r / dist;
        self.margin = self.radius - dist;
        // d = radius − ‖r‖, so ∂d/∂q = −uᵀ·J_v and the row is −∂d/∂q = uᵀ·J_v.
        sot_core::linear_row(jac, &u, 1.0, rows.row_mut(0));
        rows.set_bounds(0, f64::NEG_INFINITY, self.gain * self.margin);
        Ok(())
    }
    fn error_norm(&self) -> f64 {
        (-self.margin).max(0.0)
    }
    // Reports and plots show how far inside the sphere the frame stays.
    fn margin(&self) -> Option<f64> {
        (!self.margin.is_nan()).then_some(self.margin)
    }
}

impl KeepInSphere {
    /// `radius − ‖p − center‖` at the last update: > 0 inside the sphere.
    pub fn margin(&self) -> f64 {
        self.margin
    }
}

/// The task type's declaration.
pub fn keep_in_sphere_type() -> TaskTypeDecl {
    TaskTypeDecl {
        name: "KeepInSphere",
        kind: TaskKind::Constraint,
        default_priority: 1,
        default_gain: 5.0,
        params: vec![
            ParamDecl {
                name: "frame",
                ty: ParamType::Text,
                default: Some("tcp"),
                description: "frame of the robot model",
            },
            ParamDecl {
                name: "center",
                ty: ParamType::Vector(Some(3)),
                default: None,
                description: "centre of the sphere x;y;z (m)",
            },
            ParamDecl {
                name: "radius",
                ty: ParamType::Number,
                default: None,
                description: "radius (m)",
            },
        ],
        build: builder(|p, robot, gain| {
            Ok(Box::new(KeepInSphere::new(
                robot,
                p.text("frame")?,
                p.array("center")?,
                p.number("radius")?,
                gain,
            )?))
        }),
    }
}

fn register(r: &mut PluginRegistrar) {
    r.add_task_type(keep_in_sphere_type());
}

sot_core::export_plugin!(register);
