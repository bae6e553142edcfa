//! `Distance`: keep a robot shape (sphere or capsule on a frame) at least `d_min` from an
//! obstacle box (any pose). The signed distance `d`, the witness point `w` on the robot shape
//! and the normal `n` towards the obstacle give `ḋ = −n·J_w·qdot`, so the velocity damper is
//! `n·J_w·qdot ≤ Kp·(d − d_min)`. Beyond `range` the row is inactive.
//!
//! While the shape's core segment is outside the box, `d`, `w` and `n` come from the exact
//! segment–box routine in [`crate::segment_box`]; only when the segment itself enters the box
//! (deep penetration) does parry's `contact` give the penetration depth and normal.

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use parry3d_f64::math::{Pose, Rotation, Vector};
use parry3d_f64::query;
use parry3d_f64::shape::{Capsule, Cuboid};
use sot_core::registry::{ParamDecl, ParamType, TaskTypeDecl, builder};
use sot_core::{
    FrameId, RobotModel, RowKind, Task, TaskContext, TaskError, TaskKind, TaskRows, check_finite,
    check_gain, resolve_frame,
};

use crate::{LinkShape, point_jacobian_row, segment_box};

/// The task.
#[derive(Debug, Clone)]
pub struct Distance {
    frame: FrameId,
    capsule: Capsule,
    segment: [Point3<f64>; 2],
    radius: f64,
    obstacle: Cuboid,
    half_extents: Vector3<f64>,
    box_pose: Isometry3<f64>,
    obstacle_pose: Pose,
    d_min: f64,
    range: f64,
    gain: f64,
    distance: f64,
}

fn to_pose(iso: &Isometry3<f64>) -> Pose {
    let t = iso.translation.vector;
    let q = iso.rotation.quaternion();
    Pose::from_parts(
        Vector::new(t.x, t.y, t.z),
        Rotation::from_xyzw(q.i, q.j, q.k, q.w),
    )
}

fn v3(v: Vector) -> Vector3<f64> {
    Vector3::new(v.x, v.y, v.z)
}

impl Distance {
    /// Keeps `shape` on `frame` at least `d_min` from a box of `half_extents` centred at
    /// `center`, axis-aligned until [`Distance::with_rotation`]. `range` bounds the query:
    /// farther, the row is inactive.
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        robot: &dyn RobotModel,
        frame: &str,
        shape: LinkShape,
        center: [f64; 3],
        half_extents: [f64; 3],
        d_min: f64,
        range: f64,
        gain: f64,
    ) -> Result<Self, TaskError> {
        check_finite("center", &center)?;
        check_finite("half_extents", &half_extents)?;
        if half_extents.iter().any(|h| *h <= 0.0) {
            return Err(TaskError::Invalid {
                param: "half_extents",
                reason: "every half extent must be > 0".into(),
            });
        }
        if !(d_min.is_finite() && d_min >= 0.0) {
            return Err(TaskError::Invalid {
                param: "d_min",
                reason: format!("must be ≥ 0, got {d_min}"),
            });
        }
        if !(range.is_finite() && range > d_min) {
            return Err(TaskError::Invalid {
                param: "range",
                reason: format!("must be > d_min, got {range}"),
            });
        }
        check_gain("gain", gain)?;
        let [a, b] = shape.segment();
        Ok(Self {
            frame: resolve_frame(robot, frame)?,
            capsule: Capsule::new(
                Vector::new(a.x, a.y, a.z),
                Vector::new(b.x, b.y, b.z),
                shape.radius,
            ),
            obstacle: Cuboid::new(Vector::new(
                half_extents[0],
                half_extents[1],
                half_extents[2],
            )),
            segment: [Point3::from(a), Point3::from(b)],
            radius: shape.radius,
            half_extents: Vector3::from(half_extents),
            box_pose: Isometry3::from_parts(
                Translation3::new(center[0], center[1], center[2]),
                UnitQuaternion::identity(),
            ),
            obstacle_pose: Pose::from_translation(Vector::new(center[0], center[1], center[2])),
            d_min,
            range,
            gain,
            distance: f64::NAN,
        })
    }

    /// Turns the box about its centre: `rotation` maps box axes to world axes.
    ///
    /// ```
    /// # use sot_geometry::{LinkShape, distance::Distance};
    /// # use nalgebra::UnitQuaternion;
    /// let panda = sot_panda::Panda::new();
    /// let shape = LinkShape::new(0.04, 0.05, [0.0, 0.0, -0.05]).unwrap();
    /// let table = Distance::new(&panda, "flange", shape, [0.5, 0.0, 0.2], [0.3, 0.2, 0.01], 0.02, 0.5, 5.0)
    ///     .unwrap()
    ///     .with_rotation(UnitQuaternion::from_euler_angles(0.0, 0.1, 0.0));
    /// ```
    pub fn with_rotation(mut self, rotation: UnitQuaternion<f64>) -> Self {
        self.box_pose.rotation = rotation;
        self.obstacle_pose = to_pose(&self.box_pose);
        self
    }

    /// Signed distance at the last update (`NAN` if beyond range).
    pub fn distance(&self) -> f64 {
        self.distance
    }
}

impl Task for Distance {
    fn name(&self) -> &str {
        "distance"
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
            .segment
            .map(|p| self.box_pose.inverse_transform_point(&(pose * p)));
        let near = segment_box::closest(&a.coords, &b.coords, &self.half_extents);
        let row = rows.row_mut(0);
        // Below this the segment touches the box and the normal is undefined.
        const TOUCH: f64 = 1e-9;
        let (d, w, n) = if near.dist_sq > TOUCH * TOUCH {
            let gap = near.dist_sq.sqrt();
            let n_box = (near.on_box - near.on_segment) / gap;
            let w = self.box_pose * Point3::from(near.on_segment + n_box * self.radius);
            (gap - self.radius, w.coords, self.box_pose.rotation * n_box)
        } else {
            let found = query::contact(
                &to_pose(pose),
                &self.capsule,
                &self.obstacle_pose,
                &self.obstacle,
                self.range,
            )
            .map_err(|_| TaskError::Invalid {
                param: "shape",
                reason: "parry cannot compute this pair".into(),
            })?;
            match found {
                Some(c) => (c.dist, v3(c.point1), v3(c.normal1)),
                None => (f64::INFINITY, origin, Vector3::zeros()),
            }
        };
        if d <= self.range {
            point_jacobian_row(jac, &origin, &w, &n, row);
            rows.set_bounds(0, f64::NEG_INFINITY, self.gain * (d - self.d_min));
            self.distance = d;
        } else {
            row.fill(0.0);
            rows.set_bounds(0, f64::NEG_INFINITY, 1e9);
            self.distance = f64::NAN;
        }
        Ok(())
    }
    fn error_norm(&self) -> f64 {
        if self.distance.is_nan() {
            0.0
        } else {
            (self.d_min - self.distance).max(0.0)
        }
    }
}

/// The `Distance` task type.
pub fn task_type() -> TaskTypeDecl {
    let mut params = crate::link_plane::shape_params();
    for (name, ty, default, description) in [
        (
            "center",
            ParamType::Vector(Some(3)),
            None,
            "obstacle box centre x;y;z (m)",
        ),
        (
            "half_extents",
            ParamType::Vector(Some(3)),
            None,
            "obstacle box half extents x;y;z (m)",
        ),
        (
            "rpy",
            ParamType::Vector(Some(3)),
            Some("0;0;0"),
            "obstacle box orientation roll;pitch;yaw (rad, fixed axes x then y then z)",
        ),
        (
            "d_min",
            ParamType::Number,
            Some("0.02"),
            "distance to keep (m)",
        ),
        (
            "range",
            ParamType::Number,
            Some("0.5"),
            "no constraint beyond this distance (m)",
        ),
    ] {
        params.push(ParamDecl {
            name,
            ty,
            default,
            description,
        });
    }
    TaskTypeDecl {
        name: "Distance",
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
            Ok(Box::new(
                Distance::new(
                    robot,
                    p.text("frame")?,
                    shape,
                    p.array("center")?,
                    p.array("half_extents")?,
                    p.number("d_min")?,
                    p.number("range")?,
                    gain,
                )?
                .with_rotation({
                    let [r, p_, y] = p.array("rpy")?;
                    UnitQuaternion::from_euler_angles(r, p_, y)
                }),
            ))
        }),
    }
}
