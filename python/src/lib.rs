//! `sot_bt._native`: sot-core, bt-core (`bt.rs`) and the bridge (`session.rs`) for Python. The Python package (`pysrc/sot_bt`) re-exports it
//! with type stubs; the names and their documentation are there.
//!
//! Robots and task types come from the same registry as `sotbt`: the Panda, `planar:N`,
//! `urdf:PATH;BASE;TIP`, every built-in and linked task type, and plugins loaded by path.
//! A solve releases the GIL; its `q` is read in place when it is a contiguous float64 array.

mod bt;
mod session;

use std::sync::{Arc, Mutex, MutexGuard, OnceLock};

use numpy::{PyArray1, PyArrayMethods, PyUntypedArrayMethods};
use pyo3::exceptions::{PyKeyError, PyRuntimeError, PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};
use sot_core::registry::{ParamType, ParamValue, Params, Registry};
use sot_core::tasks::{FrameOrientation, FramePose, FramePosition, LinearTask};
use sot_core::{FreezeRule, HierarchicalSolver, RobotModel, SolveError, SolverSettings, Task};

// Linked for their task types (inventory registrations), as in `sotbt`.
use sot_geometry as _;
use sot_motion as _;
use sot_planar as _;
use sot_urdf as _;

pyo3::create_exception!(
    sot_bt,
    SotError,
    PyRuntimeError,
    "An error of the solver: a level that cannot be solved, a task whose rows are wrong. \
     `task` and `level` name where, when known."
);
pyo3::create_exception!(
    sot_bt,
    TaskError,
    PyValueError,
    "A task that cannot be made: a parameter missing, of the wrong kind or out of range."
);

/// The registry every call shares: linked types, then plugins as they are loaded.
fn registry() -> MutexGuard<'static, Registry> {
    static REGISTRY: OnceLock<Mutex<Registry>> = OnceLock::new();
    let m = REGISTRY.get_or_init(|| Mutex::new(Registry::with_linked()));
    // A panic while holding it cannot leave the registry half-changed: each change is one
    // push. So a poisoned lock is still a good registry.
    m.lock().unwrap_or_else(|p| p.into_inner())
}

fn solve_error(py: Python<'_>, e: &SolveError) -> PyErr {
    let (task, level): (Option<String>, Option<u32>) = match e {
        SolveError::Task { task, level, .. }
        | SolveError::Qp { task, level, .. }
        | SolveError::CrossedBounds { task, level, .. }
        | SolveError::NonFiniteRows { task, level, .. }
        | SolveError::TooManyRows { task, level, .. } => (Some(task.to_string()), Some(*level)),
        _ => (None, None),
    };
    let err = SotError::new_err(e.to_string());
    let value = err.value(py);
    // Attributes on the exception: `except SotError as e: e.task, e.level`.
    let _ = value.setattr("task", task);
    let _ = value.setattr("level", level);
    err
}

/// A robot model: `Robot("panda")`, `Robot("planar:30")`, `Robot("urdf:arm.urdf;base;tool0")`,
/// or a plugin's type.
#[pyclass(module = "sot_bt", frozen)]
struct Robot {
    model: Arc<dyn RobotModel>,
    spec: String,
}

#[pymethods]
impl Robot {
    #[new]
    fn new(spec: &str) -> PyResult<Self> {
        let model: Arc<dyn RobotModel> = if spec == "panda" {
            Arc::new(sot_panda::Panda::new())
        } else {
            let (name, arg) = spec.split_once(':').ok_or_else(|| {
                PyValueError::new_err(format!(
                    "robot `{spec}`: expected `panda` or TYPE:ARG (planar:7, urdf:PATH;BASE;TIP)"
                ))
            })?;
            let build = {
                let reg = registry();
                let ty = reg.robot_type(name).ok_or_else(|| {
                    let known: Vec<&str> = reg.robot_types().iter().map(|r| r.name).collect();
                    PyValueError::new_err(format!(
                        "robot `{spec}`: unknown robot type `{name}` (known: panda, {})",
                        known.join(", ")
                    ))
                })?;
                ty.build
            };
            Arc::from(
                build(arg).map_err(|e| PyValueError::new_err(format!("robot `{spec}`: {e}")))?,
            )
        };
        Ok(Self {
            model,
            spec: spec.to_owned(),
        })
    }

    /// Number of joints.
    #[getter]
    fn dof(&self) -> usize {
        self.model.dof()
    }

    /// The robot's frame names.
    #[getter]
    fn frames(&self) -> Vec<String> {
        (0..self.model.frame_count())
            .filter_map(|i| self.model.frame_name(i).map(str::to_owned))
            .collect()
    }

    /// `{"q_min", "q_max", "qd_max"}` as arrays.
    #[getter]
    fn limits<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let l = self.model.limits();
        let d = PyDict::new(py);
        d.set_item("q_min", PyArray1::from_slice(py, &l.q_min))?;
        d.set_item("q_max", PyArray1::from_slice(py, &l.q_max))?;
        d.set_item("qd_max", PyArray1::from_slice(py, &l.qd_max))?;
        Ok(d)
    }

    /// The 4×4 pose of `frame` at `q` (row-major), and with `jacobian=True` its 6×dof
    /// Jacobian (rows `[v; ω]`, base frame).
    #[pyo3(signature = (q, frame, jacobian = false))]
    fn kinematics<'py>(
        &self,
        py: Python<'py>,
        q: Bound<'py, PyAny>,
        frame: &str,
        jacobian: bool,
    ) -> PyResult<Bound<'py, PyAny>> {
        let q = vector(&q, "q")?;
        let id = self
            .model
            .frame_id(frame)
            .ok_or_else(|| PyKeyError::new_err(format!("no frame `{frame}` on {}", self.spec)))?;
        let mut pose = nalgebra::Isometry3::identity();
        let mut jac = nalgebra::Matrix6xX::zeros(self.model.dof());
        self.model
            .frame_kinematics(&q, id, &mut pose, jacobian.then_some(&mut jac))
            .map_err(|e| PyValueError::new_err(e.to_string()))?;
        let m = pose.to_homogeneous();
        let rows: Vec<Vec<f64>> = (0..4)
            .map(|i| (0..4).map(|j| m[(i, j)]).collect())
            .collect();
        let pose = numpy::PyArray2::from_vec2(py, &rows)?.into_any();
        if !jacobian {
            return Ok(pose);
        }
        let jrows: Vec<Vec<f64>> = (0..6)
            .map(|i| (0..jac.ncols()).map(|j| jac[(i, j)]).collect())
            .collect();
        let j = numpy::PyArray2::from_vec2(py, &jrows)?;
        Ok((pose, j).into_pyobject(py)?.into_any())
    }

    fn __repr__(&self) -> String {
        format!("Robot({:?})", self.spec)
    }
}

/// A task, made for a robot; adding it to a solver hands it over.
#[pyclass(module = "sot_bt")]
struct TaskHandle {
    task: Mutex<Option<Box<dyn Task>>>,
    name: String,
}

impl TaskHandle {
    fn wrap(task: Box<dyn Task>) -> Self {
        let name = task.name().to_owned();
        Self {
            task: Mutex::new(Some(task)),
            name,
        }
    }
}

#[pymethods]
impl TaskHandle {
    /// The task's name (its solver errors name it).
    #[getter]
    fn name(&self) -> &str {
        &self.name
    }

    /// Rows of the task.
    #[getter]
    fn dim(&self) -> PyResult<usize> {
        let t = self.task.lock().unwrap_or_else(|p| p.into_inner());
        t.as_ref().map(|t| t.dim()).ok_or_else(|| {
            PyRuntimeError::new_err(format!("task `{}` was added to a solver", self.name))
        })
    }

    fn __repr__(&self) -> String {
        format!("Task({:?})", self.name)
    }
}

fn vector(v: &Bound<'_, PyAny>, what: &str) -> PyResult<Vec<f64>> {
    if let Ok(a) = v.cast::<PyArray1<f64>>() {
        let a = a.readonly();
        return Ok(a.as_array().iter().copied().collect());
    }
    v.extract::<Vec<f64>>()
        .map_err(|_| PyTypeError::new_err(format!("{what}: expected a sequence of numbers")))
}

fn param_value(name: &str, ty: ParamType, v: &Bound<'_, PyAny>) -> PyResult<ParamValue> {
    Ok(match ty {
        ParamType::Number => {
            ParamValue::Number(v.extract::<f64>().map_err(|_| {
                PyTypeError::new_err(format!("parameter `{name}`: expected a number"))
            })?)
        }
        ParamType::Vector(len) => {
            let x = vector(v, &format!("parameter `{name}`"))?;
            if let Some(n) = len
                && x.len() != n
            {
                return Err(PyValueError::new_err(format!(
                    "parameter `{name}`: expected {n} numbers, got {}",
                    x.len()
                )));
            }
            ParamValue::Vector(x)
        }
        ParamType::Text => ParamValue::Text(
            v.extract::<String>()
                .map_err(|_| PyTypeError::new_err(format!("parameter `{name}`: expected text")))?,
        ),
    })
}

/// `task(robot, type_name, gain=None, **params)`: a task of any registered type.
#[pyfunction]
#[pyo3(signature = (robot, type_name, gain = None, **params))]
fn task(
    robot: &Robot,
    type_name: &str,
    gain: Option<f64>,
    params: Option<&Bound<'_, PyDict>>,
) -> PyResult<TaskHandle> {
    let ty = {
        // One guard for both lookups: the registry's lock is not reentrant.
        let reg = registry();
        reg.task_type(type_name).cloned().ok_or_else(|| {
            let known: Vec<&str> = reg.task_types().iter().map(|t| t.name).collect();
            PyKeyError::new_err(format!(
                "unknown task type `{type_name}` (known: {})",
                known.join(", ")
            ))
        })?
    };
    let mut p = Params::default();
    if let Some(params) = params {
        for (k, v) in params.iter() {
            let k: String = k.extract()?;
            let decl = ty.params.iter().find(|d| d.name == k).ok_or_else(|| {
                let names: Vec<&str> = ty.params.iter().map(|d| d.name).collect();
                PyTypeError::new_err(format!(
                    "{type_name} has no parameter `{k}` (its parameters: {})",
                    names.join(", ")
                ))
            })?;
            p.set(decl.name, param_value(decl.name, decl.ty, &v)?);
        }
    }
    let p = p
        .with_defaults(&ty)
        .map_err(|e| TaskError::new_err(format!("{type_name}: {e}")))?;
    let gain = gain.unwrap_or(ty.default_gain);
    let t = (ty.build)(&p, &*robot.model, gain)
        .map_err(|e| TaskError::new_err(format!("{type_name}: {e}")))?;
    Ok(TaskHandle::wrap(t))
}

/// `linear(A, lb, ub, name="linear")`: constant rows `lb ≤ A·qdot ≤ ub` (±inf for one side;
/// crossed soft bounds are met in the middle).
#[pyfunction]
#[pyo3(signature = (a, lb, ub, name = "linear"))]
fn linear(
    a: Bound<'_, PyAny>,
    lb: Bound<'_, PyAny>,
    ub: Bound<'_, PyAny>,
    name: &str,
) -> PyResult<TaskHandle> {
    let (flat, cols) = if let Ok(m) = a.cast::<numpy::PyArray2<f64>>() {
        let m = m.readonly();
        let shape = m.shape().to_vec();
        (m.as_array().iter().copied().collect::<Vec<f64>>(), shape[1])
    } else {
        let rows: Vec<Vec<f64>> = a
            .extract()
            .map_err(|_| PyTypeError::new_err("A: expected a 2-D array or a list of rows"))?;
        let cols = rows.first().map_or(0, Vec::len);
        if rows.iter().any(|r| r.len() != cols) {
            return Err(PyValueError::new_err("A: rows of different lengths"));
        }
        (rows.concat(), cols)
    };
    let t = LinearTask::new(name, cols, flat, vector(&lb, "lb")?, vector(&ub, "ub")?)
        .map_err(|e| TaskError::new_err(format!("linear `{name}`: {e}")))?;
    Ok(TaskHandle::wrap(Box::new(t)))
}

/// Task types: `[{"name", "kind", "default_priority", "default_gain", "params": [...]}]`.
#[pyfunction]
fn task_types(py: Python<'_>) -> PyResult<Bound<'_, PyList>> {
    let out = PyList::empty(py);
    for t in registry().task_types() {
        let d = PyDict::new(py);
        d.set_item("name", t.name)?;
        d.set_item("kind", format!("{:?}", t.kind).to_lowercase())?;
        d.set_item("default_priority", t.default_priority)?;
        d.set_item("default_gain", t.default_gain)?;
        let ps = PyList::empty(py);
        for p in &t.params {
            let pd = PyDict::new(py);
            pd.set_item("name", p.name)?;
            pd.set_item(
                "type",
                match p.ty {
                    ParamType::Number => "number".to_owned(),
                    ParamType::Vector(Some(n)) => format!("vector[{n}]"),
                    ParamType::Vector(None) => "vector".to_owned(),
                    ParamType::Text => "text".to_owned(),
                },
            )?;
            pd.set_item("default", p.default)?;
            pd.set_item("description", p.description)?;
            ps.append(pd)?;
        }
        d.set_item("params", ps)?;
        out.append(d)?;
    }
    Ok(out)
}

/// Loads task and robot types from a plugin shared library; returns what it registered.
#[pyfunction]
fn load_plugin(path: std::path::PathBuf) -> PyResult<Vec<String>> {
    let info = registry()
        .load_plugin(&path)
        .map_err(|e| PyRuntimeError::new_err(e.to_string()))?;
    let mut names: Vec<String> = info
        .task_types
        .iter()
        .map(|t| format!("task {t}"))
        .collect();
    names.extend(info.robot_types.iter().map(|r| format!("robot {r}")));
    Ok(names)
}

/// The strict-priority solver for one robot.
#[pyclass(module = "sot_bt")]
struct Solver {
    solver: Mutex<HierarchicalSolver>,
    robot: Arc<dyn RobotModel>,
    ids: Mutex<Vec<(u64, sot_core::TaskId)>>,
    next: Mutex<u64>,
}

impl Solver {
    fn lock(&self) -> MutexGuard<'_, HierarchicalSolver> {
        self.solver.lock().unwrap_or_else(|p| p.into_inner())
    }
    fn id(&self, handle: u64) -> PyResult<sot_core::TaskId> {
        let ids = self.ids.lock().unwrap_or_else(|p| p.into_inner());
        ids.iter()
            .find(|(h, _)| *h == handle)
            .map(|(_, id)| *id)
            .ok_or_else(|| PyKeyError::new_err(format!("no task {handle} on this solver")))
    }
}

#[pymethods]
impl Solver {
    #[new]
    #[pyo3(signature = (robot, eps = 1e-6, freeze_tol = 1e-9, freeze_rule = "reference"))]
    fn new(robot: &Robot, eps: f64, freeze_tol: f64, freeze_rule: &str) -> PyResult<Self> {
        let freeze_rule = match freeze_rule {
            "reference" => FreezeRule::Reference,
            "bounded" => FreezeRule::Bounded,
            other => {
                return Err(PyValueError::new_err(format!(
                    "freeze_rule `{other}`: expected `reference` or `bounded`"
                )));
            }
        };
        if !(sot_core::MIN_EPS..=sot_core::MAX_EPS).contains(&eps) {
            return Err(PyValueError::new_err(format!(
                "eps {eps}: expected a number within [1e-12, 1]"
            )));
        }
        if !(0.0..=1e-3).contains(&freeze_tol) {
            return Err(PyValueError::new_err(format!(
                "freeze_tol {freeze_tol}: expected a number within [0, 1e-3]"
            )));
        }
        let settings = SolverSettings {
            eps,
            freeze_tol,
            freeze_rule,
            ..Default::default()
        };
        Ok(Self {
            solver: Mutex::new(HierarchicalSolver::with_backend(
                Default::default(),
                settings,
            )),
            robot: robot.model.clone(),
            ids: Mutex::new(Vec::new()),
            next: Mutex::new(1),
        })
    }

    /// Adds `task` at `priority` (1 = highest); `hard=True` gives its rows no slack. The
    /// task is the solver's from then on. Returns its id.
    #[pyo3(signature = (task, priority, hard = false))]
    fn add(&self, task: &TaskHandle, priority: u32, hard: bool) -> PyResult<u64> {
        if priority == 0 {
            return Err(PyValueError::new_err("priority 0: levels count from 1"));
        }
        let t = task
            .task
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .take()
            .ok_or_else(|| {
                PyRuntimeError::new_err(format!("task `{}` is already on a solver", task.name))
            })?;
        let id = if hard {
            self.lock().add_hard_task(priority, t)
        } else {
            self.lock().add_task(priority, t)
        };
        let mut next = self.next.lock().unwrap_or_else(|p| p.into_inner());
        let handle = *next;
        *next += 1;
        self.ids
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .push((handle, id));
        Ok(handle)
    }

    /// Removes a task.
    fn remove(&self, id: u64) -> PyResult<()> {
        let tid = self.id(id)?;
        self.lock().remove_task(tid);
        self.ids
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .retain(|(h, _)| *h != id);
        Ok(())
    }

    /// Moves a task to another priority.
    fn set_priority(&self, id: u64, priority: u32) -> PyResult<()> {
        if priority == 0 {
            return Err(PyValueError::new_err("priority 0: levels count from 1"));
        }
        let tid = self.id(id)?;
        self.lock().set_priority(tid, priority);
        Ok(())
    }

    /// A new goal for a position, orientation or pose task: 3 numbers, 4 (w, x, y, z), or 7.
    fn set_target(&self, id: u64, target: Bound<'_, PyAny>) -> PyResult<()> {
        let tid = self.id(id)?;
        let v = vector(&target, "target")?;
        let mut s = self.lock();
        let bad = |e: sot_core::TaskError| TaskError::new_err(e.to_string());
        match v.len() {
            3 => {
                if let Some(t) = s.task_as_mut::<FramePosition>(tid) {
                    return t.set_target([v[0], v[1], v[2]]).map_err(bad);
                }
            }
            4 => {
                if let Some(t) = s.task_as_mut::<FrameOrientation>(tid) {
                    return t.set_target([v[0], v[1], v[2], v[3]]).map_err(bad);
                }
            }
            7 => {
                if let Some(t) = s.task_as_mut::<FramePose>(tid) {
                    return t
                        .set_target([v[0], v[1], v[2]], [v[3], v[4], v[5], v[6]])
                        .map_err(bad);
                }
            }
            _ => {}
        }
        Err(PyTypeError::new_err(format!(
            "task {id} takes no target of {} numbers (position: 3, orientation: 4, pose: 7)",
            v.len()
        )))
    }

    /// Number of tasks.
    fn __len__(&self) -> usize {
        self.lock().len()
    }

    /// ‖e‖ of a task as of the last solve.
    fn error_norm(&self, id: u64) -> PyResult<Option<f64>> {
        let tid = self.id(id)?;
        Ok(self.lock().error_norm(tid))
    }

    /// One control cycle at `q` (and `time`, s): returns qdot as a new array, or writes it
    /// into `out` (a float64 array of dof entries) and returns that. On error qdot is zero
    /// and `SotError` names the task and level. The GIL is released while it solves.
    #[pyo3(signature = (q, time = 0.0, out = None))]
    fn solve<'py>(
        &self,
        py: Python<'py>,
        q: Bound<'py, PyAny>,
        time: f64,
        out: Option<Bound<'py, PyArray1<f64>>>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let n = self.robot.dof();
        // In place when q is a contiguous float64 array; copied otherwise.
        let owned;
        let view;
        let q: &[f64] = if let Ok(a) = q.cast::<PyArray1<f64>>() {
            view = a.readonly();
            match view.as_slice() {
                Ok(s) => s,
                Err(_) => {
                    owned = view.as_array().to_vec();
                    &owned
                }
            }
        } else {
            owned = vector(&q, "q")?;
            &owned
        };
        if q.len() != n {
            return Err(PyValueError::new_err(format!(
                "q has {} entries; the robot has {n} joints",
                q.len()
            )));
        }
        let robot = &*self.robot;
        let mut qdot = Vec::with_capacity(n);
        let result = py.detach(|| {
            let mut s = self.lock();
            match s.solve(robot, q, time) {
                Ok(x) => {
                    qdot.extend_from_slice(x);
                    Ok(())
                }
                Err(e) => Err(e),
            }
        });
        if let Err(e) = result {
            return Err(solve_error(py, &e));
        }
        match out {
            Some(o) => {
                {
                    let mut w = o.readwrite();
                    let s = w.as_slice_mut().map_err(|_| {
                        PyValueError::new_err("out: expected a contiguous float64 array")
                    })?;
                    if s.len() != n {
                        return Err(PyValueError::new_err(format!(
                            "out has {} entries; the robot has {n} joints",
                            s.len()
                        )));
                    }
                    s.copy_from_slice(&qdot);
                }
                Ok(o)
            }
            None => Ok(PyArray1::from_vec(py, qdot)),
        }
    }

    /// What each level achieved in the last solve: `[{"priority", "residual_norm",
    /// "slacks", "qdot", "qp_solved"}]`.
    fn levels<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyList>> {
        let s = self.lock();
        let out = PyList::empty(py);
        for l in s.levels() {
            let d = PyDict::new(py);
            d.set_item("priority", l.priority)?;
            d.set_item("residual_norm", l.residual_norm)?;
            d.set_item("slacks", PyArray1::from_slice(py, l.slacks))?;
            d.set_item("qdot", PyArray1::from_slice(py, l.qdot))?;
            d.set_item("qp_solved", l.qp_solved)?;
            out.append(d)?;
        }
        Ok(out)
    }

    /// For benchmarks: `repeats` solves at `q` timed one by one inside Rust (no Python
    /// between them), in seconds each: the baseline against which a call from Python is
    /// measured in the same process (`python/bench.py`).
    fn time_native(&self, py: Python<'_>, q: Vec<f64>, repeats: usize) -> PyResult<Vec<f64>> {
        if q.len() != self.robot.dof() {
            return Err(PyValueError::new_err("q has the wrong length"));
        }
        let robot = &*self.robot;
        py.detach(|| {
            let mut s = self.lock();
            let mut times = Vec::with_capacity(repeats);
            for _ in 0..repeats {
                let t0 = std::time::Instant::now();
                let ok = s.solve(robot, &q, 0.0).is_ok();
                times.push(t0.elapsed().as_secs_f64());
                if !ok {
                    return Err(PyRuntimeError::new_err("a timed solve failed"));
                }
            }
            Ok(times)
        })
    }

    /// `[(id, priority, name)]` in stack order.
    fn tasks(&self) -> Vec<(u64, u32, String)> {
        let s = self.lock();
        let ids = self.ids.lock().unwrap_or_else(|p| p.into_inner());
        ids.iter()
            .filter_map(|(h, id)| {
                let p = s.priority(*id)?;
                let name = s.task(*id)?.name().to_owned();
                Some((*h, p, name))
            })
            .collect()
    }
}

#[pymodule]
fn _native(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<Robot>()?;
    m.add_class::<TaskHandle>()?;
    m.add_class::<Solver>()?;
    m.add_function(wrap_pyfunction!(task, m)?)?;
    m.add_function(wrap_pyfunction!(linear, m)?)?;
    m.add_function(wrap_pyfunction!(task_types, m)?)?;
    m.add_function(wrap_pyfunction!(load_plugin, m)?)?;
    m.add("SotError", m.py().get_type::<SotError>())?;
    m.add("TaskError", m.py().get_type::<TaskError>())?;
    bt::add(m)?;
    m.add_class::<session::Session>()?;
    m.add_function(wrap_pyfunction!(session::experiment, m)?)?;
    Ok(())
}
