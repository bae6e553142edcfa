//! Task types the BT nodes can set, with their ports and per-type defaults.
//!
//! Naming: for a task type `T`, the Non-Blocking node is `<T>` and the Blocking node is
//! `<TBlocking>` (for example `<Plane>` and `<PositionBlocking>`). Every node has the ports
//! `priority` and `gain` (defaults per type); Blocking nodes add `threshold` (on ‖e‖) and
//! `timeout` (seconds). Vector parameters are written `"x;y;z"` or point to the blackboard
//! (`target="{goal}"`), in which case a changed entry updates the active task in place.

use bt_core::api::FromValue;
use bt_core::value::Value;
use bt_core::{Ctx, PortDecl, PortType, TickError};
use sot_core::tasks::{FrameLine, FrameOrientation, FramePlane, FramePose, FramePosition, Posture};
use sot_core::{RobotModel, Task, TaskError, TaskKind};

/// The parameters of one task, as the BT set them.
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
pub enum TaskSpec {
    /// Frame position goal.
    Position {
        /// Frame name.
        frame: String,
        /// Goal.
        target: [f64; 3],
        /// Gain.
        gain: f64,
    },
    /// Frame orientation goal.
    Orientation {
        /// Frame name.
        frame: String,
        /// Goal quaternion `[w, x, y, z]`.
        target: [f64; 4],
        /// Gain.
        gain: f64,
    },
    /// Frame pose goal.
    Pose {
        /// Frame name.
        frame: String,
        /// Goal position.
        position: [f64; 3],
        /// Goal quaternion `[w, x, y, z]`.
        orientation: [f64; 4],
        /// Gain.
        gain: f64,
    },
    /// Half-space `normal·p ≥ offset` for a frame origin.
    Plane {
        /// Frame name.
        frame: String,
        /// Normal, pointing to the allowed side.
        normal: [f64; 3],
        /// Offset.
        offset: f64,
        /// Damper gain.
        gain: f64,
    },
    /// Keep a frame origin on a line.
    Line {
        /// Frame name.
        frame: String,
        /// A point of the line.
        point: [f64; 3],
        /// Its direction.
        direction: [f64; 3],
        /// Gain.
        gain: f64,
    },
    /// Joint posture goal.
    Posture {
        /// Reference configuration.
        q_ref: Vec<f64>,
        /// Gain.
        gain: f64,
    },
}

impl TaskSpec {
    /// The task-type name.
    pub fn type_name(&self) -> &'static str {
        match self {
            TaskSpec::Position { .. } => "Position",
            TaskSpec::Orientation { .. } => "Orientation",
            TaskSpec::Pose { .. } => "Pose",
            TaskSpec::Plane { .. } => "Plane",
            TaskSpec::Line { .. } => "Line",
            TaskSpec::Posture { .. } => "Posture",
        }
    }

    /// Builds the sot-core task for `robot`.
    pub fn build(&self, robot: &dyn RobotModel, name: &str) -> Result<Box<dyn Task>, TaskError> {
        Ok(match self {
            TaskSpec::Position {
                frame,
                target,
                gain,
            } => Box::new(FramePosition::new(robot, frame, *target, *gain)?.with_name(name)),
            TaskSpec::Orientation {
                frame,
                target,
                gain,
            } => Box::new(FrameOrientation::new(robot, frame, *target, *gain)?.with_name(name)),
            TaskSpec::Pose {
                frame,
                position,
                orientation,
                gain,
            } => Box::new(
                FramePose::new(robot, frame, *position, *orientation, *gain)?.with_name(name),
            ),
            TaskSpec::Plane {
                frame,
                normal,
                offset,
                gain,
            } => {
                let mut planes = frame
                    .split(';')
                    .map(|f| FramePlane::new(robot, f.trim(), *normal, *offset, *gain))
                    .collect::<Result<Vec<_>, _>>()?;
                if planes.len() == 1 {
                    Box::new(planes.remove(0).with_name(name))
                } else {
                    Box::new(PlaneGroup {
                        name: name.to_owned(),
                        planes,
                    })
                }
            }
            TaskSpec::Line {
                frame,
                point,
                direction,
                gain,
            } => Box::new(FrameLine::new(robot, frame, *point, *direction, *gain)?.with_name(name)),
            TaskSpec::Posture { q_ref, gain } => {
                sot_core::check_len("q_ref", q_ref, robot.dof())?;
                Box::new(Posture::new(q_ref.clone(), *gain)?)
            }
        })
    }
}

/// One half-space for several frames (`frame="tcp;link7"`): one row per frame.
struct PlaneGroup {
    name: String,
    planes: Vec<FramePlane>,
}

impl Task for PlaneGroup {
    fn name(&self) -> &str {
        &self.name
    }
    fn dim(&self) -> usize {
        self.planes.len()
    }
    fn row_kind(&self, _row: usize) -> sot_core::RowKind {
        sot_core::RowKind::Upper
    }
    fn update(
        &mut self,
        ctx: &mut sot_core::TaskContext<'_>,
        rows: &mut sot_core::TaskRows<'_>,
    ) -> Result<(), TaskError> {
        for (i, p) in self.planes.iter_mut().enumerate() {
            p.update(ctx, &mut rows.sub_rows(i, 1))?;
        }
        Ok(())
    }
    fn error_norm(&self) -> f64 {
        self.planes
            .iter()
            .map(|p| p.error_norm().powi(2))
            .sum::<f64>()
            .sqrt()
    }
}

/// A task type: its ports, defaults, and how to read a [`TaskSpec`] from a node's ports.
pub struct TaskType {
    /// Name; also the Non-Blocking node ID.
    pub name: &'static str,
    /// Motion or constraint (the paper's default node kind: Blocking for motions).
    pub kind: TaskKind,
    /// Default `priority` port.
    pub default_priority: u32,
    /// Default `gain` port.
    pub default_gain: f64,
    /// Type-specific ports.
    pub ports: fn() -> Vec<PortDecl>,
    /// Reads the spec at tick time.
    pub read: fn(&Ctx<'_>, f64) -> Result<TaskSpec, TickError>,
}

fn p(name: &str, ty: PortType, default: Option<&str>, doc: &str) -> PortDecl {
    PortDecl::input(name, ty, default, doc)
}

fn vec_n<const N: usize>(ctx: &Ctx<'_>, port: &str) -> Result<[f64; N], TickError> {
    let v: Vec<f64> = ctx
        .get(port)?
        .ok_or_else(|| ctx.error(&format!("port [{port}] has no value")))?;
    v.try_into().map_err(|v: Vec<f64>| {
        ctx.error(&format!("port [{port}] needs {N} numbers, got {}", v.len()))
    })
}

fn frame(ctx: &Ctx<'_>) -> Result<String, TickError> {
    Ok(ctx.get::<String>("frame")?.unwrap_or_else(|| "tcp".into()))
}

/// Parses a literal vector port at tree creation: `Err` names the problem.
pub fn check_literal_vector(raw: &str, len: Option<usize>) -> Result<(), String> {
    let v = Vec::<f64>::from_value(&Value::Str(raw.to_owned()))?;
    match len {
        Some(n) if v.len() != n => Err(format!(
            "needs {n} numbers separated by ';', got {}",
            v.len()
        )),
        _ => Ok(()),
    }
}

/// Every task type, in one table.
pub fn task_types() -> Vec<TaskType> {
    vec![
        TaskType {
            name: "Position",
            kind: TaskKind::Motion,
            default_priority: 3,
            default_gain: 2.0,
            ports: || {
                vec![
                    p(
                        "frame",
                        PortType::String,
                        Some("tcp"),
                        "frame of the robot model",
                    ),
                    p("target", PortType::String, None, "goal position x;y;z (m)"),
                ]
            },
            read: |ctx, gain| {
                Ok(TaskSpec::Position {
                    frame: frame(ctx)?,
                    target: vec_n(ctx, "target")?,
                    gain,
                })
            },
        },
        TaskType {
            name: "Orientation",
            kind: TaskKind::Motion,
            default_priority: 4,
            default_gain: 2.0,
            ports: || {
                vec![
                    p(
                        "frame",
                        PortType::String,
                        Some("tcp"),
                        "frame of the robot model",
                    ),
                    p("target", PortType::String, None, "goal quaternion w;x;y;z"),
                ]
            },
            read: |ctx, gain| {
                Ok(TaskSpec::Orientation {
                    frame: frame(ctx)?,
                    target: vec_n(ctx, "target")?,
                    gain,
                })
            },
        },
        TaskType {
            name: "Pose",
            kind: TaskKind::Motion,
            default_priority: 3,
            default_gain: 2.0,
            ports: || {
                vec![
                    p(
                        "frame",
                        PortType::String,
                        Some("tcp"),
                        "frame of the robot model",
                    ),
                    p(
                        "position",
                        PortType::String,
                        None,
                        "goal position x;y;z (m)",
                    ),
                    p(
                        "orientation",
                        PortType::String,
                        None,
                        "goal quaternion w;x;y;z",
                    ),
                ]
            },
            read: |ctx, gain| {
                Ok(TaskSpec::Pose {
                    frame: frame(ctx)?,
                    position: vec_n(ctx, "position")?,
                    orientation: vec_n(ctx, "orientation")?,
                    gain,
                })
            },
        },
        TaskType {
            name: "Plane",
            kind: TaskKind::Constraint,
            default_priority: 1,
            default_gain: 5.0,
            ports: || {
                vec![
                    p(
                        "frame",
                        PortType::String,
                        Some("tcp"),
                        "frame(s) of the robot model: tcp;link7",
                    ),
                    p(
                        "normal",
                        PortType::String,
                        None,
                        "normal x;y;z, towards the allowed side",
                    ),
                    p(
                        "offset",
                        PortType::Double,
                        Some("0"),
                        "keep normal·p ≥ offset (m)",
                    ),
                ]
            },
            read: |ctx, gain| {
                Ok(TaskSpec::Plane {
                    frame: frame(ctx)?,
                    normal: vec_n(ctx, "normal")?,
                    offset: ctx.get::<f64>("offset")?.unwrap_or(0.0),
                    gain,
                })
            },
        },
        TaskType {
            name: "Line",
            kind: TaskKind::Constraint,
            default_priority: 2,
            default_gain: 5.0,
            ports: || {
                vec![
                    p(
                        "frame",
                        PortType::String,
                        Some("tcp"),
                        "frame of the robot model",
                    ),
                    p(
                        "point",
                        PortType::String,
                        None,
                        "a point of the line x;y;z (m)",
                    ),
                    p(
                        "direction",
                        PortType::String,
                        None,
                        "direction of the line x;y;z",
                    ),
                ]
            },
            read: |ctx, gain| {
                Ok(TaskSpec::Line {
                    frame: frame(ctx)?,
                    point: vec_n(ctx, "point")?,
                    direction: vec_n(ctx, "direction")?,
                    gain,
                })
            },
        },
        TaskType {
            name: "Posture",
            kind: TaskKind::Motion,
            default_priority: 5,
            default_gain: 1.0,
            ports: || {
                vec![p(
                    "q_ref",
                    PortType::String,
                    None,
                    "reference configuration q1;q2;...",
                )]
            },
            read: |ctx, gain| {
                Ok(TaskSpec::Posture {
                    q_ref: ctx
                        .get("q_ref")?
                        .ok_or_else(|| ctx.error("port [q_ref] has no value"))?,
                    gain,
                })
            },
        },
    ]
}

/// The expected length of a vector port of a task type, for creation-time checks:
/// `None` if the port is not a vector, `Some(None)` for any length.
pub fn vector_len(task_type: &str, port: &str) -> Option<Option<usize>> {
    match (task_type, port) {
        ("Orientation", "target") | (_, "orientation") => Some(Some(4)),
        (_, "target" | "position" | "normal" | "point" | "direction") => Some(Some(3)),
        (_, "q_ref") => Some(None),
        _ => None,
    }
}
