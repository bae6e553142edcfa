//! `Distance`: keep a robot shape (sphere or capsule on a frame) at least `d_min` from an
//! obstacle: a box, a sphere or a capsule, in any pose. The signed distance `d`, the witness
//! point `w` on the robot shape and the normal `n` towards the obstacle give
//! `ḋ = −n·J_w·qdot`, so the velocity damper is `n·J_w·qdot ≤ Kp·(d − d_min)`. Beyond `range`
//! the row is inactive.
//!
//! Everything is closed form, without iteration or allocation: while the robot shape's core
//! segment is clear of the obstacle's core (the box itself, or the obstacle's segment), the
//! closest points come from [`crate::segment_box::closest`] or parry's segment–segment routine;
//! when the cores meet (deep penetration), [`crate::segment_box::penetration`] gives the
//! penetration depth (minus the signed distance), its direction and the contact point for a
//! box, and for crossing segments any direction across both serves as the (sub)gradient. parry's GJK/EPA `contact` is not used: its witness points are not accurate
//! enough for the row, and in penetration it allocates (see [`crate::segment_box`]).

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use parry3d_f64::math::Vector;
use parry3d_f64::query;
use parry3d_f64::shape::Segment;
use sot_core::registry::{ParamDecl, ParamType, TaskTypeDecl, builder, per_frame};
use sot_core::{
    FrameId, RobotModel, RowKind, Task, TaskContext, TaskError, TaskKind, TaskRows, check_finite,
    check_gain, resolve_frame,
};

use crate::{LinkShape, point_jacobian_row, segment_box};

/// The obstacle's shape, in its own frame (centred; a capsule lies along its z axis).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Obstacle {
    /// A box of these half extents (m), each > 0.
    Box {
        /// Half extents x, y, z.
        half_extents: [f64; 3],
    },
    /// A sphere.
    Sphere {
        /// Radius (m), > 0.
        radius: f64,
    },
    /// A capsule: the points within `radius` of the segment from −`half_height` to
    /// +`half_height` on z.
    Capsule {
        /// Radius (m), > 0.
        radius: f64,
        /// Half the segment's length (m), ≥ 0.
        half_height: f64,
    },
}

/// The obstacle's core in its own frame: a box (half extents), or a segment and a radius.
#[derive(Debug, Clone)]
enum Core {
    Box(Vector3<f64>),
    Segment([Vector3<f64>; 2], f64),
}

/// The task.
#[derive(Debug, Clone)]
pub struct Distance {
    frame: FrameId,
    segment: [Point3<f64>; 2],
    radius: f64,
    core: Core,
    box_pose: Isometry3<f64>,
    d_min: f64,
    range: f64,
    gain: f64,
    distance: f64,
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
        Self::to_obstacle(
            robot,
            frame,
            shape,
            Obstacle::Box { half_extents },
            center,
            d_min,
            range,
            gain,
        )
    }

    /// Keeps `shape` on `frame` at least `d_min` from `obstacle`, centred at `center`.
    ///
    /// ```
    /// # use sot_geometry::{LinkShape, distance::{Distance, Obstacle}};
    /// let panda = sot_panda::Panda::new();
    /// let hand = LinkShape::new(0.04, 0.05, [0.0, 0.0, -0.05]).unwrap();
    /// let pole = Obstacle::Capsule { radius: 0.03, half_height: 0.4 };
    /// let task = Distance::to_obstacle(&panda, "flange", hand, pole, [0.5, 0.3, 0.4], 0.02, 0.5, 5.0);
    /// assert!(task.is_ok());
    /// ```
    #[allow(clippy::too_many_arguments)]
    pub fn to_obstacle(
        robot: &dyn RobotModel,
        frame: &str,
        shape: LinkShape,
        obstacle: Obstacle,
        center: [f64; 3],
        d_min: f64,
        range: f64,
        gain: f64,
    ) -> Result<Self, TaskError> {
        check_finite("center", &center)?;
        let positive = |param: &'static str, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(v)
            } else {
                Err(TaskError::Invalid {
                    param,
                    reason: format!("must be > 0, got {v}"),
                })
            }
        };
        let core = match obstacle {
            Obstacle::Box { half_extents } => {
                check_finite("half_extents", &half_extents)?;
                if half_extents.iter().any(|h| *h <= 0.0) {
                    return Err(TaskError::Invalid {
                        param: "half_extents",
                        reason: format!(
                            "every half extent of a box obstacle must be > 0, got {half_extents:?}"
                        ),
                    });
                }
                let [x, y, z] = half_extents;
                Core::Box(Vector3::new(x, y, z))
            }
            Obstacle::Sphere { radius } | Obstacle::Capsule { radius, .. } => {
                let radius = positive("obstacle_radius", radius)?;
                let h = match obstacle {
                    Obstacle::Capsule { half_height, .. } => {
                        if !(half_height.is_finite() && half_height >= 0.0) {
                            return Err(TaskError::Invalid {
                                param: "obstacle_half_height",
                                reason: format!("must be ≥ 0, got {half_height}"),
                            });
                        }
                        half_height
                    }
                    _ => 0.0,
                };
                Core::Segment(
                    [Vector3::new(0.0, 0.0, -h), Vector3::new(0.0, 0.0, h)],
                    radius,
                )
            }
        };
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
            core,
            segment: [Point3::from(a), Point3::from(b)],
            radius: shape.radius,
            box_pose: Isometry3::from_parts(
                Translation3::new(center[0], center[1], center[2]),
                UnitQuaternion::identity(),
            ),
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
        let near = match &self.core {
            Core::Box(half) => {
                let c = segment_box::closest(&a.coords, &b.coords, half);
                (c.on_segment, c.on_box, c.dist_sq, 0.0)
            }
            Core::Segment([oa, ob], r) => {
                let v = |p: &Vector3<f64>| Vector::new(p.x, p.y, p.z);
                let (l1, l2) = query::details::closest_points_segment_segment_with_locations_nD(
                    (&v(&a.coords), &v(&b.coords)),
                    (&v(oa), &v(ob)),
                );
                let p1 = v3(Segment::new(v(&a.coords), v(&b.coords)).point_at(&l1));
                let p2 = v3(Segment::new(v(oa), v(ob)).point_at(&l2));
                (p1, p2, (p2 - p1).norm_squared(), *r)
            }
        };
        let (on_segment, on_core, dist_sq, core_radius) = near;
        let row = rows.row_mut(0);
        // Below this the cores touch and the normal is undefined.
        const TOUCH: f64 = 1e-9;
        let (d, w, n) = if dist_sq > TOUCH * TOUCH {
            let gap = dist_sq.sqrt();
            let n_local = (on_core - on_segment) / gap;
            let w = self.box_pose * Point3::from(on_segment + n_local * self.radius);
            (
                gap - self.radius - core_radius,
                w.coords,
                self.box_pose.rotation * n_local,
            )
        } else {
            // The cores meet: the shape penetrates deeper than its radius.
            match &self.core {
                Core::Box(half) => {
                    let p = segment_box::penetration(&a.coords, &b.coords, half);
                    let n_local = -p.direction;
                    let w = self.box_pose * Point3::from(p.contact + n_local * self.radius);
                    (
                        -p.depth - self.radius,
                        w.coords,
                        self.box_pose.rotation * n_local,
                    )
                }
                Core::Segment(_, r) => {
                    // The segments cross: the distance has no gradient there; any direction
                    // across both is a subgradient, and one across both leaves them apart.
                    let (d1, d2) = (b - a, Vector3::z());
                    let across = d1.cross(&d2);
                    let n_local = if across.norm() > 1e-12 {
                        across.normalize()
                    } else {
                        d2.cross(&Vector3::x()).normalize()
                    };
                    let w = self.box_pose * Point3::from(on_segment + n_local * self.radius);
                    (
                        dist_sq.sqrt() - self.radius - *r,
                        w.coords,
                        self.box_pose.rotation * n_local,
                    )
                }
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
    fn margin(&self) -> Option<f64> {
        // Beyond `range` the obstacle is not measured (NaN): no margin to report.
        (!self.distance.is_nan()).then_some(self.distance - self.d_min)
    }
}

/// The `Distance` task type.
pub fn task_type() -> TaskTypeDecl {
    let mut params = crate::link_plane::shape_params();
    if let Some(f) = params.iter_mut().find(|p| p.name == "frame") {
        f.description = "frame(s) the shape is attached to: flange;link7 gives one row per frame";
    }
    for (name, ty, default, description) in [
        (
            "center",
            ParamType::Vector(Some(3)),
            None,
            "obstacle centre x;y;z (m)",
        ),
        (
            "obstacle",
            ParamType::Text,
            Some("box"),
            "obstacle shape: box, sphere or capsule (along its own z)",
        ),
        (
            "half_extents",
            ParamType::Vector(Some(3)),
            Some("0;0;0"),
            "box half extents x;y;z (m); required for a box",
        ),
        (
            "obstacle_radius",
            ParamType::Number,
            Some("0.05"),
            "sphere or capsule obstacle radius (m)",
        ),
        (
            "obstacle_half_height",
            ParamType::Number,
            Some("0"),
            "capsule obstacle half length along its z (m)",
        ),
        (
            "rpy",
            ParamType::Vector(Some(3)),
            Some("0;0;0"),
            "obstacle orientation roll;pitch;yaw (rad, fixed axes x then y then z)",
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
            let obstacle = match p.text("obstacle")? {
                "box" => Obstacle::Box {
                    half_extents: p.array("half_extents")?,
                },
                "sphere" => Obstacle::Sphere {
                    radius: p.number("obstacle_radius")?,
                },
                "capsule" => Obstacle::Capsule {
                    radius: p.number("obstacle_radius")?,
                    half_height: p.number("obstacle_half_height")?,
                },
                other => {
                    return Err(TaskError::Invalid {
                        param: "obstacle",
                        reason: format!("unknown shape `{other}`; expected box, sphere or capsule"),
                    });
                }
            };
            let [roll, pitch, yaw] = p.array("rpy")?;
            check_finite("rpy", &[roll, pitch, yaw])?;
            let rotation = UnitQuaternion::from_euler_angles(roll, pitch, yaw);
            // One row per frame, the same shape on each (as Plane's `frame="tcp;link7"`).
            per_frame(p.text("frame")?, "distance", |f| {
                Ok(Distance::to_obstacle(
                    robot,
                    f,
                    shape,
                    obstacle,
                    p.array("center")?,
                    p.number("d_min")?,
                    p.number("range")?,
                    gain,
                )?
                .with_rotation(rotation))
            })
        }),
    }
}
