//! Task types and robot types, registered by name: the built-ins, those of crates linked into
//! the binary (through `inventory`), and those of shared libraries loaded at run time
//! ([`crate::plugin`], feature `plugins`).
//!
//! A task type declares its name, its parameters (with types, defaults and descriptions),
//! whether it is a motion or a constraint, its default priority and gain, and a builder from
//! parameter values and the robot model to a [`Task`]. The BT bridge turns each type into a
//! Non-Blocking and a Blocking node.
//!
//! ```
//! use sot_core::registry::{Params, ParamValue, Registry};
//! # fn demo(robot: &dyn sot_core::RobotModel) -> Result<(), Box<dyn std::error::Error>> {
//! let reg = Registry::with_linked();
//! let plane = reg.task_type("Plane").unwrap();
//! let mut p = Params::default();
//! p.set("normal", ParamValue::Vector(vec![0.0, 0.0, 1.0]));
//! let task = (plane.build)(&p.with_defaults(plane)?, robot, plane.default_gain)?;
//! # Ok(()) }
//! ```

use crate::error::TaskError;
use crate::robot::RobotModel;
use crate::task::{Task, TaskKind};
use crate::tasks::{
    FrameLine, FrameOrientation, FramePlane, FramePose, FramePosition, Group, JointPositionLimits,
    JointVelocityLimits, Posture,
};

/// The type of a task parameter.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum ParamType {
    /// A number.
    Number,
    /// A vector of numbers (`"x;y;z"` in XML), of a fixed length or any length.
    Vector(Option<usize>),
    /// Text, such as a frame name.
    Text,
}

/// One declared parameter.
#[derive(Debug, Clone, PartialEq)]
pub struct ParamDecl {
    /// Name (the XML attribute).
    pub name: &'static str,
    /// Type.
    pub ty: ParamType,
    /// Default, as text; `None` makes it required.
    pub default: Option<&'static str>,
    /// For users and TreeNodesModel.
    pub description: &'static str,
}

/// A parameter value.
#[derive(Debug, Clone, PartialEq)]
pub enum ParamValue {
    /// A number.
    Number(f64),
    /// Numbers.
    Vector(Vec<f64>),
    /// Text.
    Text(String),
}

impl ParamValue {
    /// Parses text as a value of `ty` (`"x;y;z"` for vectors).
    pub fn parse(ty: ParamType, text: &str) -> Result<Self, String> {
        match ty {
            ParamType::Text => Ok(ParamValue::Text(text.to_owned())),
            ParamType::Number => text
                .trim()
                .parse::<f64>()
                .map(ParamValue::Number)
                .map_err(|_| format!("`{}` is not a number", crate::task::clip(text, 80))),
            ParamType::Vector(len) => {
                let v = text
                    .split(';')
                    .map(|p| {
                        p.trim().parse::<f64>().map_err(|_| {
                            format!(
                                "`{}` in `{}` is not a number",
                                crate::task::clip(p, 40),
                                crate::task::clip(text, 80)
                            )
                        })
                    })
                    .collect::<Result<Vec<_>, _>>()?;
                match len {
                    Some(n) if v.len() != n => Err(format!(
                        "needs {n} numbers separated by ';', got {}",
                        v.len()
                    )),
                    _ => Ok(ParamValue::Vector(v)),
                }
            }
        }
    }
}

/// Parameter values by name.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Params {
    values: Vec<(String, ParamValue)>,
}

fn missing(name: &str) -> TaskError {
    TaskError::Invalid {
        param: "params",
        reason: format!("parameter `{name}` is missing"),
    }
}

impl Params {
    /// Sets a value.
    pub fn set(&mut self, name: &str, value: ParamValue) {
        match self.values.iter_mut().find(|(n, _)| n == name) {
            Some(slot) => slot.1 = value,
            None => self.values.push((name.to_owned(), value)),
        }
    }
    /// A value.
    pub fn get(&self, name: &str) -> Option<&ParamValue> {
        self.values.iter().find(|(n, _)| n == name).map(|(_, v)| v)
    }
    /// A number.
    pub fn number(&self, name: &str) -> Result<f64, TaskError> {
        match self.get(name) {
            Some(ParamValue::Number(x)) => Ok(*x),
            Some(_) => Err(TaskError::Invalid {
                param: "params",
                reason: format!("parameter `{name}` is not a number"),
            }),
            None => Err(missing(name)),
        }
    }
    /// A vector of exactly `N` numbers.
    pub fn array<const N: usize>(&self, name: &str) -> Result<[f64; N], TaskError> {
        let v = self.vector(name)?;
        v.try_into().map_err(|v: Vec<f64>| TaskError::Invalid {
            param: "params",
            reason: format!("parameter `{name}` needs {N} numbers, got {}", v.len()),
        })
    }
    /// A vector.
    pub fn vector(&self, name: &str) -> Result<Vec<f64>, TaskError> {
        match self.get(name) {
            Some(ParamValue::Vector(v)) => Ok(v.clone()),
            Some(ParamValue::Number(x)) => Ok(vec![*x]),
            Some(ParamValue::Text(_)) => Err(TaskError::Invalid {
                param: "params",
                reason: format!("parameter `{name}` is not a vector"),
            }),
            None => Err(missing(name)),
        }
    }
    /// Text.
    pub fn text(&self, name: &str) -> Result<&str, TaskError> {
        match self.get(name) {
            Some(ParamValue::Text(s)) => Ok(s),
            Some(_) => Err(TaskError::Invalid {
                param: "params",
                reason: format!("parameter `{name}` is not text"),
            }),
            None => Err(missing(name)),
        }
    }
    /// These values completed with the type's defaults; fails naming the first required
    /// parameter that is missing or a default that does not parse.
    pub fn with_defaults(&self, ty: &TaskTypeDecl) -> Result<Params, TaskError> {
        let mut out = self.clone();
        for p in &ty.params {
            if out.get(p.name).is_some() {
                continue;
            }
            let Some(d) = p.default else {
                return Err(missing(p.name));
            };
            let v = ParamValue::parse(p.ty, d).map_err(|reason| TaskError::Invalid {
                param: "params",
                reason: format!("default of `{}`: {reason}", p.name),
            })?;
            out.set(p.name, v);
        }
        Ok(out)
    }
}

/// Builds a task from parameters, the robot and the gain.
pub type TaskBuilder = std::sync::Arc<
    dyn Fn(&Params, &dyn RobotModel, f64) -> Result<Box<dyn Task>, TaskError> + Send + Sync,
>;

/// A [`TaskBuilder`] from a plain function or closure.
pub fn builder(
    f: impl Fn(&Params, &dyn RobotModel, f64) -> Result<Box<dyn Task>, TaskError>
    + Send
    + Sync
    + 'static,
) -> TaskBuilder {
    std::sync::Arc::new(f)
}

/// A task type.
#[derive(Clone)]
pub struct TaskTypeDecl {
    /// Name; the bridge's Non-Blocking node ID (`<Name>`), Blocking is `<NameBlocking>`.
    pub name: &'static str,
    /// Motion or constraint.
    pub kind: TaskKind,
    /// Default priority (1 = highest).
    pub default_priority: u32,
    /// Default gain.
    pub default_gain: f64,
    /// Parameters besides priority and gain.
    pub params: Vec<ParamDecl>,
    /// Builder.
    pub build: TaskBuilder,
}

impl std::fmt::Debug for TaskTypeDecl {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("TaskTypeDecl")
            .field("name", &self.name)
            .field("kind", &self.kind)
            .field("default_priority", &self.default_priority)
            .field("default_gain", &self.default_gain)
            .field("params", &self.params)
            .finish_non_exhaustive()
    }
}

/// A robot type, built from an argument (for example a URDF path).
#[derive(Debug, Clone)]
pub struct RobotTypeDecl {
    /// Name.
    pub name: &'static str,
    /// Builder.
    pub build: fn(&str) -> Result<Box<dyn RobotModel>, String>,
}

/// A registration made by a crate linked into the binary:
/// `inventory::submit! { TaskTypeRegistration(my_decl) }`.
pub struct TaskTypeRegistration(pub fn() -> TaskTypeDecl);
inventory::collect!(TaskTypeRegistration);

/// A robot registration made by a linked crate.
pub struct RobotTypeRegistration(pub fn() -> RobotTypeDecl);
inventory::collect!(RobotTypeRegistration);

/// Why a registration was refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum RegistryError {
    /// The name is taken.
    #[error("a task or robot type named `{0}` is already registered")]
    Duplicate(String),
}

/// Task and robot types by name.
#[derive(Debug, Clone, Default)]
pub struct Registry {
    tasks: Vec<TaskTypeDecl>,
    robots: Vec<RobotTypeDecl>,
}

const FRAME: ParamDecl = ParamDecl {
    name: "frame",
    ty: ParamType::Text,
    default: Some("tcp"),
    description: "frame of the robot model",
};

impl Registry {
    /// No types at all.
    pub fn empty() -> Self {
        Self::default()
    }

    /// The built-in task types of sot-core.
    pub fn with_builtins() -> Self {
        let mut r = Self::empty();
        for t in builtin_task_types() {
            // Built-in names are distinct by construction.
            let _ = r.register_task_type(t);
        }
        r
    }

    /// The built-ins plus every type registered through `inventory` by linked crates.
    /// (A crate that nothing references may be dropped by the linker; reference it.)
    pub fn with_linked() -> Self {
        let mut r = Self::with_builtins();
        for reg in inventory::iter::<TaskTypeRegistration> {
            let _ = r.register_task_type((reg.0)());
        }
        for reg in inventory::iter::<RobotTypeRegistration> {
            let _ = r.register_robot_type((reg.0)());
        }
        r
    }

    /// Adds a task type.
    pub fn register_task_type(&mut self, t: TaskTypeDecl) -> Result<(), RegistryError> {
        if self.task_type(t.name).is_some() {
            return Err(RegistryError::Duplicate(t.name.to_owned()));
        }
        self.tasks.push(t);
        Ok(())
    }

    /// Adds a robot type.
    pub fn register_robot_type(&mut self, r: RobotTypeDecl) -> Result<(), RegistryError> {
        if self.robot_type(r.name).is_some() {
            return Err(RegistryError::Duplicate(r.name.to_owned()));
        }
        self.robots.push(r);
        Ok(())
    }

    /// A task type by name.
    pub fn task_type(&self, name: &str) -> Option<&TaskTypeDecl> {
        self.tasks.iter().find(|t| t.name == name)
    }

    /// A robot type by name.
    pub fn robot_type(&self, name: &str) -> Option<&RobotTypeDecl> {
        self.robots.iter().find(|r| r.name == name)
    }

    /// All task types, in registration order.
    pub fn task_types(&self) -> &[TaskTypeDecl] {
        &self.tasks
    }

    /// All robot types.
    pub fn robot_types(&self) -> &[RobotTypeDecl] {
        &self.robots
    }
}

fn p(
    name: &'static str,
    ty: ParamType,
    default: Option<&'static str>,
    description: &'static str,
) -> ParamDecl {
    ParamDecl {
        name,
        ty,
        default,
        description,
    }
}

/// Wraps `task` so that it reports `name` (for example the BT node that set it) in tables and
/// error messages.
pub fn named(task: Box<dyn Task>, name: &str) -> Box<dyn Task> {
    Box::new(Named {
        name: name.to_owned(),
        task,
    })
}

struct Named {
    name: String,
    task: Box<dyn Task>,
}

impl Task for Named {
    fn name(&self) -> &str {
        &self.name
    }
    fn dim(&self) -> usize {
        self.task.dim()
    }
    fn row_kind(&self, row: usize) -> crate::task::RowKind {
        self.task.row_kind(row)
    }
    fn kind(&self) -> TaskKind {
        self.task.kind()
    }
    fn update(
        &mut self,
        ctx: &mut crate::task::TaskContext<'_>,
        rows: &mut crate::task::TaskRows<'_>,
    ) -> Result<(), TaskError> {
        self.task.update(ctx, rows)
    }
    fn error_norm(&self) -> f64 {
        self.task.error_norm()
    }
    fn margin(&self) -> Option<f64> {
        self.task.margin()
    }
}

/// One task per frame of a `frame="tcp;link7"` list: the task itself for one frame, a
/// [`Group`] of them (one row block per frame, in list order) for several.
///
/// ```
/// # use sot_core::registry::per_frame;
/// # use sot_core::tasks::LinearTask;
/// let t = per_frame("a; b", "both", |f| {
///     LinearTask::new(f, 1, vec![1.0], vec![0.0], vec![0.0])
/// })
/// .unwrap();
/// assert_eq!(t.dim(), 2);
/// ```
pub fn per_frame<T: Task>(
    frames: &str,
    name: &str,
    mut build: impl FnMut(&str) -> Result<T, TaskError>,
) -> Result<Box<dyn Task>, TaskError> {
    let mut each = frames
        .split(';')
        .map(|f| build(f.trim()))
        .collect::<Result<Vec<_>, _>>()?;
    Ok(if each.len() == 1 {
        Box::new(each.remove(0))
    } else {
        Box::new(Group::new(name, each))
    })
}

/// The built-in task types.
pub fn builtin_task_types() -> Vec<TaskTypeDecl> {
    use ParamType::{Number, Text, Vector};
    vec![
        TaskTypeDecl {
            name: "Position",
            kind: TaskKind::Motion,
            default_priority: 3,
            default_gain: 2.0,
            params: vec![
                FRAME,
                p("target", Vector(Some(3)), None, "goal position x;y;z (m)"),
            ],
            build: builder(|p, robot, gain| {
                Ok(Box::new(FramePosition::new(
                    robot,
                    p.text("frame")?,
                    p.array("target")?,
                    gain,
                )?))
            }),
        },
        TaskTypeDecl {
            name: "Orientation",
            kind: TaskKind::Motion,
            default_priority: 4,
            default_gain: 2.0,
            params: vec![
                FRAME,
                p("target", Vector(Some(4)), None, "goal quaternion w;x;y;z"),
            ],
            build: builder(|p, robot, gain| {
                Ok(Box::new(FrameOrientation::new(
                    robot,
                    p.text("frame")?,
                    p.array("target")?,
                    gain,
                )?))
            }),
        },
        TaskTypeDecl {
            name: "Pose",
            kind: TaskKind::Motion,
            default_priority: 3,
            default_gain: 2.0,
            params: vec![
                FRAME,
                p("position", Vector(Some(3)), None, "goal position x;y;z (m)"),
                p(
                    "orientation",
                    Vector(Some(4)),
                    None,
                    "goal quaternion w;x;y;z",
                ),
            ],
            build: builder(|p, robot, gain| {
                Ok(Box::new(FramePose::new(
                    robot,
                    p.text("frame")?,
                    p.array("position")?,
                    p.array("orientation")?,
                    gain,
                )?))
            }),
        },
        TaskTypeDecl {
            name: "Plane",
            kind: TaskKind::Constraint,
            default_priority: 1,
            default_gain: 5.0,
            params: vec![
                p(
                    "frame",
                    Text,
                    Some("tcp"),
                    "frame(s) of the robot model: tcp;link7",
                ),
                p(
                    "normal",
                    Vector(Some(3)),
                    None,
                    "normal x;y;z, towards the allowed side",
                ),
                p("offset", Number, Some("0"), "keep normal·p ≥ offset (m)"),
            ],
            build: builder(|p, robot, gain| {
                let normal = p.array("normal")?;
                let offset = p.number("offset")?;
                per_frame(p.text("frame")?, "plane", |f| {
                    FramePlane::new(robot, f, normal, offset, gain)
                })
            }),
        },
        TaskTypeDecl {
            name: "Line",
            kind: TaskKind::Constraint,
            default_priority: 2,
            default_gain: 5.0,
            params: vec![
                FRAME,
                p(
                    "point",
                    Vector(Some(3)),
                    None,
                    "a point of the line x;y;z (m)",
                ),
                p(
                    "direction",
                    Vector(Some(3)),
                    None,
                    "direction of the line x;y;z",
                ),
            ],
            build: builder(|p, robot, gain| {
                Ok(Box::new(FrameLine::new(
                    robot,
                    p.text("frame")?,
                    p.array("point")?,
                    p.array("direction")?,
                    gain,
                )?))
            }),
        },
        TaskTypeDecl {
            name: "Posture",
            kind: TaskKind::Motion,
            default_priority: 5,
            default_gain: 1.0,
            params: vec![p(
                "q_ref",
                Vector(None),
                None,
                "reference configuration q1;q2;...",
            )],
            build: builder(|p, robot, gain| {
                let q = p.vector("q_ref")?;
                crate::task::check_len("q_ref", &q, robot.dof())?;
                Ok(Box::new(Posture::new(q, gain)?))
            }),
        },
        TaskTypeDecl {
            name: "JointVelocityLimits",
            kind: TaskKind::Constraint,
            default_priority: 1,
            default_gain: 1.0,
            params: vec![p(
                "scale",
                Number,
                Some("1"),
                "fraction of the robot's limits",
            )],
            build: builder(|p, robot, _| {
                Ok(Box::new(JointVelocityLimits::new(
                    robot,
                    p.number("scale")?,
                )?))
            }),
        },
        TaskTypeDecl {
            name: "JointPositionLimits",
            kind: TaskKind::Constraint,
            default_priority: 1,
            default_gain: 5.0,
            params: vec![p(
                "margin",
                Number,
                Some("0.05"),
                "distance kept from the limits (rad)",
            )],
            build: builder(|p, robot, gain| {
                Ok(Box::new(JointPositionLimits::new(
                    robot,
                    p.number("margin")?,
                    gain,
                )?))
            }),
        },
    ]
}
