//! The JSON task-stack format of `sotbt solve` and of the golden data.
//!
//! ```json
//! {"ee": "tcp", "eps": 1e-6, "levels": [
//!   {"name": "L1", "tasks": [{"type": "joint_velocity_limits", "scale": 1.0},
//!                            {"type": "plane_z_min", "z_min": 0.0, "gain": 5.0}]},
//!   {"name": "L2", "tasks": [{"type": "ee_position", "target": [0.5, 0, 0.3], "gain": 5.0}]}]}
//! ```
//!
//! Task types: `joint_velocity_limits {scale}`, `plane_z_min {z_min, gain}`,
//! `ee_position {target[3], gain}`, `ee_orientation {target_quat_wxyz[4], gain}`,
//! `posture {q_ref[dof], gain}`, `linear {A, lb, ub}` (null bounds mean ∓∞).
//! Level `k` (0-based) of the file is priority `k + 1`.
//!
//! Parsing is separate from building: [`StackSpec::parse`] checks the document, and
//! [`StackSpec::build`] turns it into tasks for a robot. Every error names the field by its
//! path, such as `levels[1].tasks[0].target`.

use serde_json::{Map, Value};

use crate::error::TaskError;
use crate::hierarchy::{HierarchicalSolver, SolverSettings};
use crate::qp::QpBackend;
use crate::robot::RobotModel;
use crate::task::Task;
use crate::tasks::{
    FrameOrientation, FramePlane, FramePosition, JointVelocityLimits, LinearTask, Posture,
};

/// An error in a stack document, naming the field.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{path}: {message}")]
pub struct SpecError {
    /// Where: `levels[1].tasks[0].gain`, or `line 3 column 5` for JSON syntax errors.
    pub path: String,
    /// What is wrong.
    pub message: String,
}

fn err(path: &str, message: impl Into<String>) -> SpecError {
    SpecError {
        path: path.to_owned(),
        message: message.into(),
    }
}

/// A built task with its priority (1 = highest).
pub type PrioritisedTask = (u32, Box<dyn Task>);

/// One task of the document.
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
pub enum TaskSpec {
    /// `|qdot_i| ≤ scale·qd_max_i`.
    JointVelocityLimits {
        /// Fraction of the robot's velocity limits.
        scale: f64,
    },
    /// `−J_z·qdot ≤ gain·(z − z_min)` for the end effector.
    PlaneZMin {
        /// The plane's height.
        z_min: f64,
        /// Damper gain.
        gain: f64,
    },
    /// End-effector position goal.
    EePosition {
        /// Goal position in the base frame.
        target: [f64; 3],
        /// Gain.
        gain: f64,
    },
    /// End-effector orientation goal.
    EeOrientation {
        /// Goal orientation, quaternion `[w, x, y, z]`.
        target_quat_wxyz: [f64; 4],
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
    /// Constant rows.
    Linear {
        /// Rows of A.
        a: Vec<Vec<f64>>,
        /// Lower bounds, `None` for −∞.
        lb: Vec<Option<f64>>,
        /// Upper bounds, `None` for +∞.
        ub: Vec<Option<f64>>,
    },
}

/// One level of the document.
#[derive(Debug, Clone, PartialEq)]
pub struct LevelSpec {
    /// A label for reports.
    pub name: String,
    /// Its tasks.
    pub tasks: Vec<TaskSpec>,
    /// Per task: `"hard": true` (no slack: the level fails rather than relax it).
    pub hard: Vec<bool>,
}

/// A whole stack document.
#[derive(Debug, Clone, PartialEq)]
pub struct StackSpec {
    /// The end-effector frame name (`tcp` or `flange` for the Panda).
    pub ee: String,
    /// ε of the cascade.
    pub eps: f64,
    /// Levels, highest priority first.
    pub levels: Vec<LevelSpec>,
}

fn number(v: &Value, path: &str) -> Result<f64, SpecError> {
    let x = v
        .as_f64()
        .ok_or_else(|| err(path, format!("expected a number, found {}", kind(v))))?;
    if !x.is_finite() {
        return Err(err(path, "must be finite"));
    }
    Ok(x)
}

fn kind(v: &Value) -> &'static str {
    match v {
        Value::Null => "null",
        Value::Bool(_) => "a boolean",
        Value::Number(_) => "a number",
        Value::String(_) => "a string",
        Value::Array(_) => "an array",
        Value::Object(_) => "an object",
    }
}

fn field<'a>(obj: &'a Map<String, Value>, name: &str, path: &str) -> Result<&'a Value, SpecError> {
    obj.get(name)
        .ok_or_else(|| err(&format!("{path}.{name}"), "missing field"))
}

fn num_field(obj: &Map<String, Value>, name: &str, path: &str) -> Result<f64, SpecError> {
    number(field(obj, name, path)?, &format!("{path}.{name}"))
}

fn vec_field(
    obj: &Map<String, Value>,
    name: &str,
    path: &str,
    len: Option<usize>,
) -> Result<Vec<f64>, SpecError> {
    let p = format!("{path}.{name}");
    let arr = field(obj, name, path)?
        .as_array()
        .ok_or_else(|| err(&p, "expected an array of numbers"))?;
    if let Some(len) = len
        && arr.len() != len
    {
        return Err(err(
            &p,
            format!("expected {len} numbers, found {}", arr.len()),
        ));
    }
    arr.iter()
        .enumerate()
        .map(|(i, v)| number(v, &format!("{p}[{i}]")))
        .collect()
}

fn bounds_field(
    obj: &Map<String, Value>,
    name: &str,
    path: &str,
) -> Result<Vec<Option<f64>>, SpecError> {
    let p = format!("{path}.{name}");
    let arr = field(obj, name, path)?
        .as_array()
        .ok_or_else(|| err(&p, "expected an array of numbers or nulls"))?;
    arr.iter()
        .enumerate()
        .map(|(i, v)| {
            if v.is_null() {
                Ok(None)
            } else {
                number(v, &format!("{p}[{i}]")).map(Some)
            }
        })
        .collect()
}

fn check_keys(obj: &Map<String, Value>, allowed: &[&str], path: &str) -> Result<(), SpecError> {
    // Every task may say `"hard": true`.
    let task = allowed.first() == Some(&"type");
    for k in obj.keys() {
        if !(allowed.contains(&k.as_str()) || (task && k == "hard")) {
            return Err(err(
                &format!("{path}.{k}"),
                format!("unknown field; expected one of: {}", allowed.join(", ")),
            ));
        }
    }
    Ok(())
}

impl TaskSpec {
    fn parse(v: &Value, path: &str) -> Result<Self, SpecError> {
        let obj = v
            .as_object()
            .ok_or_else(|| err(path, format!("expected an object, found {}", kind(v))))?;
        let ty = field(obj, "type", path)?
            .as_str()
            .ok_or_else(|| err(&format!("{path}.type"), "expected a string"))?;
        let spec = match ty {
            "joint_velocity_limits" => {
                check_keys(obj, &["type", "scale"], path)?;
                TaskSpec::JointVelocityLimits {
                    scale: match obj.get("scale") {
                        Some(v) => number(v, &format!("{path}.scale"))?,
                        None => 1.0,
                    },
                }
            }
            "plane_z_min" => {
                check_keys(obj, &["type", "z_min", "gain"], path)?;
                TaskSpec::PlaneZMin {
                    z_min: num_field(obj, "z_min", path)?,
                    gain: num_field(obj, "gain", path)?,
                }
            }
            "ee_position" => {
                check_keys(obj, &["type", "target", "gain"], path)?;
                let t = vec_field(obj, "target", path, Some(3))?;
                TaskSpec::EePosition {
                    target: [t[0], t[1], t[2]],
                    gain: num_field(obj, "gain", path)?,
                }
            }
            "ee_orientation" => {
                check_keys(obj, &["type", "target_quat_wxyz", "gain"], path)?;
                let t = vec_field(obj, "target_quat_wxyz", path, Some(4))?;
                TaskSpec::EeOrientation {
                    target_quat_wxyz: [t[0], t[1], t[2], t[3]],
                    gain: num_field(obj, "gain", path)?,
                }
            }
            "posture" => {
                check_keys(obj, &["type", "q_ref", "gain"], path)?;
                TaskSpec::Posture {
                    q_ref: vec_field(obj, "q_ref", path, None)?,
                    gain: num_field(obj, "gain", path)?,
                }
            }
            "linear" => {
                check_keys(obj, &["type", "A", "lb", "ub"], path)?;
                let pa = format!("{path}.A");
                let rows = field(obj, "A", path)?
                    .as_array()
                    .ok_or_else(|| err(&pa, "expected an array of rows"))?;
                let mut a = Vec::with_capacity(rows.len());
                for (i, row) in rows.iter().enumerate() {
                    let pr = format!("{pa}[{i}]");
                    let row = row
                        .as_array()
                        .ok_or_else(|| err(&pr, "expected an array of numbers"))?;
                    a.push(
                        row.iter()
                            .enumerate()
                            .map(|(j, v)| number(v, &format!("{pr}[{j}]")))
                            .collect::<Result<Vec<_>, _>>()?,
                    );
                }
                let lb = bounds_field(obj, "lb", path)?;
                let ub = bounds_field(obj, "ub", path)?;
                for (name, len) in [("lb", lb.len()), ("ub", ub.len())] {
                    if len != a.len() {
                        return Err(err(
                            &format!("{path}.{name}"),
                            format!("has {len} entries but A has {} rows", a.len()),
                        ));
                    }
                }
                TaskSpec::Linear { a, lb, ub }
            }
            other => {
                return Err(err(
                    &format!("{path}.type"),
                    format!(
                        "unknown task type `{other}`; expected joint_velocity_limits, \
                         plane_z_min, ee_position, ee_orientation, posture or linear"
                    ),
                ));
            }
        };
        Ok(spec)
    }

    /// Builds the task for `robot`, with `ee` as the end-effector frame.
    pub fn build(&self, robot: &dyn RobotModel, ee: &str) -> Result<Box<dyn Task>, TaskError> {
        Ok(match self {
            TaskSpec::JointVelocityLimits { scale } => {
                Box::new(JointVelocityLimits::new(robot, *scale)?)
            }
            TaskSpec::PlaneZMin { z_min, gain } => {
                Box::new(FramePlane::z_min(robot, ee, *z_min, *gain)?.with_name("plane_z_min"))
            }
            TaskSpec::EePosition { target, gain } => {
                Box::new(FramePosition::new(robot, ee, *target, *gain)?.with_name("ee_position"))
            }
            TaskSpec::EeOrientation {
                target_quat_wxyz,
                gain,
            } => Box::new(
                FrameOrientation::new(robot, ee, *target_quat_wxyz, *gain)?
                    .with_name("ee_orientation"),
            ),
            TaskSpec::Posture { q_ref, gain } => {
                crate::task::check_len("q_ref", q_ref, robot.dof())?;
                Box::new(Posture::new(q_ref.clone(), *gain)?)
            }
            TaskSpec::Linear { a, lb, ub } => {
                let n = robot.dof();
                let mut flat = Vec::with_capacity(a.len() * n);
                for row in a {
                    crate::task::check_len("A", row, n)?;
                    flat.extend_from_slice(row);
                }
                let lb = lb.iter().map(|v| v.unwrap_or(f64::NEG_INFINITY)).collect();
                let ub = ub.iter().map(|v| v.unwrap_or(f64::INFINITY)).collect();
                Box::new(LinearTask::new("linear", n, flat, lb, ub)?)
            }
        })
    }
}

impl StackSpec {
    /// Parses and checks a JSON document.
    pub fn parse(json: &str) -> Result<Self, SpecError> {
        let v: Value = serde_json::from_str(json).map_err(|e| {
            err(
                &format!("line {} column {}", e.line(), e.column()),
                e.to_string(),
            )
        })?;
        Self::from_value(&v)
    }

    /// Checks an already parsed JSON value.
    pub fn from_value(v: &Value) -> Result<Self, SpecError> {
        let obj = v
            .as_object()
            .ok_or_else(|| err("(root)", format!("expected an object, found {}", kind(v))))?;
        check_keys(obj, &["ee", "eps", "levels"], "(root)")?;
        let ee = match obj.get("ee") {
            None => "tcp".to_owned(),
            Some(v) => v
                .as_str()
                .ok_or_else(|| err("ee", "expected a frame name"))?
                .to_owned(),
        };
        let eps = match obj.get("eps") {
            None => SolverSettings::default().eps,
            Some(v) => number(v, "eps")?,
        };
        if !(crate::MIN_EPS..=crate::MAX_EPS).contains(&eps) {
            return Err(err(
                "eps",
                format!(
                    "must be within [{:e}, {}], got {eps}",
                    crate::MIN_EPS,
                    crate::MAX_EPS
                ),
            ));
        }
        let levels_v = obj
            .get("levels")
            .ok_or_else(|| err("levels", "missing field"))?
            .as_array()
            .ok_or_else(|| err("levels", "expected an array of levels"))?;
        if levels_v.is_empty() {
            return Err(err("levels", "the stack is empty"));
        }
        let mut levels = Vec::with_capacity(levels_v.len());
        for (k, lv) in levels_v.iter().enumerate() {
            let path = format!("levels[{k}]");
            let lobj = lv
                .as_object()
                .ok_or_else(|| err(&path, format!("expected an object, found {}", kind(lv))))?;
            check_keys(lobj, &["name", "tasks"], &path)?;
            let name = match lobj.get("name") {
                None => format!("L{}", k + 1),
                Some(v) => v
                    .as_str()
                    .ok_or_else(|| err(&format!("{path}.name"), "expected a string"))?
                    .to_owned(),
            };
            let tv = field(lobj, "tasks", &path)?
                .as_array()
                .ok_or_else(|| err(&format!("{path}.tasks"), "expected an array of tasks"))?;
            if tv.is_empty() {
                return Err(err(
                    &format!("{path}.tasks"),
                    "a level needs at least one task",
                ));
            }
            let tasks = tv
                .iter()
                .enumerate()
                .map(|(i, t)| TaskSpec::parse(t, &format!("{path}.tasks[{i}]")))
                .collect::<Result<Vec<_>, _>>()?;
            let hard = tv
                .iter()
                .enumerate()
                .map(|(i, t)| match t.get("hard") {
                    None => Ok(false),
                    Some(Value::Bool(b)) => Ok(*b),
                    Some(v) => Err(err(
                        &format!("{path}.tasks[{i}].hard"),
                        format!("expected true or false, found {}", kind(v)),
                    )),
                })
                .collect::<Result<Vec<_>, _>>()?;
            // Bounds are known here: a hard row that no qdot can meet is refused at once,
            // naming task and level. A soft one is allowed: its violation is minimised.
            for (i, (task, hard)) in tasks.iter().zip(&hard).enumerate() {
                if let (TaskSpec::Linear { lb, ub, .. }, true) = (task, hard) {
                    for (r, (l, u)) in lb.iter().zip(ub).enumerate() {
                        if let (Some(l), Some(u)) = (l, u)
                            && l > u
                        {
                            return Err(err(
                                &format!("{path}.tasks[{i}].lb[{r}]"),
                                format!(
                                    "lb {l} > ub {u} in a hard task (level {}): no qdot meets \
                                     it; a soft task meets crossed bounds in the middle",
                                    k + 1
                                ),
                            ));
                        }
                    }
                }
            }
            levels.push(LevelSpec { name, tasks, hard });
        }
        Ok(Self { ee, eps, levels })
    }

    /// The solver settings the document asks for.
    pub fn settings(&self) -> SolverSettings {
        SolverSettings {
            eps: self.eps,
            ..SolverSettings::default()
        }
    }

    /// Builds every task: `(priority, task)`, priority 1 first. (Whether a task is hard is in
    /// [`LevelSpec::hard`]; [`StackSpec::solver`] uses it.)
    pub fn build(&self, robot: &dyn RobotModel) -> Result<Vec<PrioritisedTask>, SpecError> {
        let mut out = Vec::new();
        for (k, lv) in self.levels.iter().enumerate() {
            for (i, t) in lv.tasks.iter().enumerate() {
                let task = t.build(robot, &self.ee).map_err(|e| {
                    let path = format!("levels[{k}].tasks[{i}]");
                    match &e {
                        TaskError::UnknownFrame { .. } => err("ee", e.to_string()),
                        TaskError::NonFinite { param }
                        | TaskError::Dimension { param, .. }
                        | TaskError::Invalid { param, .. } => {
                            err(&format!("{path}.{}", json_name(t, param)), e.to_string())
                        }
                        _ => err(&path, e.to_string()),
                    }
                })?;
                out.push((k as u32 + 1, task));
            }
        }
        Ok(out)
    }

    /// A solver holding this stack, with the given backend.
    pub fn solver<B: QpBackend>(
        &self,
        robot: &dyn RobotModel,
        backend: B,
    ) -> Result<HierarchicalSolver<B>, SpecError> {
        let mut s = HierarchicalSolver::with_backend(backend, self.settings());
        let hard = self.levels.iter().flat_map(|l| l.hard.iter().copied());
        for ((p, t), hard) in self.build(robot)?.into_iter().zip(hard) {
            if hard {
                s.add_hard_task(p, t);
            } else {
                s.add_task(p, t);
            }
        }
        Ok(s)
    }
}

/// Maps a task constructor's parameter name back to the JSON field.
fn json_name<'a>(spec: &TaskSpec, param: &'a str) -> &'a str {
    match (spec, param) {
        (TaskSpec::EeOrientation { .. }, "target") => "target_quat_wxyz",
        (TaskSpec::PlaneZMin { .. }, "normal" | "offset") => "z_min",
        _ => param,
    }
}
