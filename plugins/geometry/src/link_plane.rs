//! `LinkPlane`: keep a sphere or capsule attached to a frame in the half-space
//! `normal·x ≥ offset`, as a velocity damper on the shape's signed distance to the plane.
//! The closest point is the segment end nearest the plane (its witness point), so the row is
//! `−n·J_w·qdot ≤ Kp·(d − margin)` with `d = n·w − offset − radius`.

use nalgebra::Vector3;
use sot_core::registry::{ParamDecl, ParamType, TaskTypeDecl, builder};
use sot_core::{
    FrameId, RobotModel, RowKind, Task, TaskContext, TaskError, TaskKind, TaskRows, check_finite,
    check_gain, resolve_frame,
};

use crate::{LinkShape, point_jacobian_row};

/// The task.
#[derive(Debug, Clone)]
pub struct LinkPlane {
    frame: FrameId,
    shape: LinkShape,
    normal: Vector3<f64>,
    offset: f64,
    gain: f64,
    distance: f64,
}

impl LinkPlane {
    /// Keeps `shape` on `frame` at `normal·x ≥ offset`.
    pub fn new(
        robot: &dyn RobotModel,
        frame: &str,
        shape: LinkShape,
        normal: [f64; 3],
        offset: f64,
        gain: f64,
    ) -> Result<Self, TaskError> {
        check_finite("normal", &normal)?;
        let n = Vector3::from(normal);
        if n.norm() < 1e-12 {
            return Err(TaskError::Invalid {
                param: "normal",
                reason: "the normal is zero".into(),
            });
        }
        if !offset.is_finite() {
            return Err(TaskError::NonFinite { param: "offset" });
        }
        check_gain("gain", gain)?;
        Ok(Self {
            frame: resolve_frame(robot, frame)?,
            shape,
            normal: n.normalize(),
            offset,
            gain,
            distance: f64::NAN,
        })
    }

    /// Signed distance of the shape to the plane at the last update.
    pub fn distance(&self) -> f64 {
        self.distance
    }
}

impl Task for LinkPlane {
    fn name(&self) -> &str {
        "link_plane"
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
        let origin = pose.translation.vector;
        let [a, b] = self
            .shape
            .segment()
            .map(|p| pose * nalgebra::Point3::from(p));
        let (wa, wb) = (a.coords, b.coords);
        let w = if self.normal.dot(&wa) <= self.normal.dot(&wb) {
            wa
        } else {
            wb
        };
        let d = self.normal.dot(&w) - self.offset - self.shape.radius;
        let row = rows.row_mut(0);
        point_jacobian_row(jac, &origin, &w, &self.normal, row);
        row.iter_mut().for_each(|v| *v = -*v);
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

pub(crate) fn shape_params() -> Vec<ParamDecl> {
    vec![
        ParamDecl {
            name: "frame",
            ty: ParamType::Text,
            default: Some("tcp"),
            description: "frame the shape is attached to",
        },
        ParamDecl {
            name: "radius",
            ty: ParamType::Number,
            default: Some("0.05"),
            description: "sphere or capsule radius (m)",
        },
        ParamDecl {
            name: "half_height",
            ty: ParamType::Number,
            default: Some("0"),
            description: "capsule half length along the frame's z (m); 0 for a sphere",
        },
        ParamDecl {
            name: "shape_offset",
            ty: ParamType::Vector(Some(3)),
            default: Some("0;0;0"),
            description: "shape centre in the frame x;y;z (m)",
        },
    ]
}

/// The `LinkPlane` task type.
pub fn task_type() -> TaskTypeDecl {
    let mut params = shape_params();
    params.push(ParamDecl {
        name: "normal",
        ty: ParamType::Vector(Some(3)),
        default: None,
        description: "plane normal x;y;z, towards the allowed side",
    });
    params.push(ParamDecl {
        name: "offset",
        ty: ParamType::Number,
        default: Some("0"),
        description: "keep normal·x ≥ offset for the whole shape (m)",
    });
    TaskTypeDecl {
        name: "LinkPlane",
        kind: TaskKind::Constraint,
        default_priority: 1,
        default_gain: 5.0,
        params,
        build: builder(|p, robot, gain| {
            let shape = LinkShape::new(
                p.number("radius")?,
                p.number("half_height")?,
                p.array("shape_offset")?,
            )?;
            Ok(Box::new(LinkPlane::new(
                robot,
                p.text("frame")?,
                shape,
                p.array("normal")?,
                p.number("offset")?,
                gain,
            )?))
        }),
    }
}
