//! The bridge for Python: a behaviour tree driving the Stack-of-Tasks on a simulated robot
//! (kinematic, or the physics world), as `sotbt run` does it, stepped or run from Python.

use std::sync::{Arc, Mutex};

use bt_sot_bridge::example::{self, Session as RustSession};
use bt_sot_bridge::runner::Lockstep;
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};
use sot_core::RobotModel;

use crate::bt::BtError;

/// A tree, its controller and a simulated robot: `Session()` is the paper's framework
/// example on the kinematic Panda.
#[pyclass(module = "sot_bt")]
pub struct Session {
    inner: Mutex<RustSession>,
    dof: usize,
}

fn status_str(s: Option<bt_core::NodeStatus>) -> Option<&'static str> {
    s.map(bt_core::NodeStatus::as_str)
}

#[pymethods]
impl Session {
    /// `xml`: a tree's XML text (the framework example when `None`); `physics=True` runs the
    /// Panda in the physics world (its embedded scene, camera noise from `seed`) instead of
    /// the kinematic robot; `q0`: the start configuration (the robot's neutral one when
    /// `None`).
    #[new]
    #[pyo3(signature = (xml = None, physics = false, seed = 1, q0 = None))]
    fn new(xml: Option<&str>, physics: bool, seed: u64, q0: Option<Vec<f64>>) -> PyResult<Self> {
        let xml = xml.unwrap_or(example::FRAMEWORK_EXAMPLE);
        let file = std::path::Path::new("<python>");
        let panda = sot_panda::Panda::new();
        let q0 = q0.unwrap_or_else(|| sot_panda::Panda::NEUTRAL.to_vec());
        if q0.len() != panda.dof() {
            return Err(PyValueError::new_err(format!(
                "q0 has {} entries; the Panda has 7 joints",
                q0.len()
            )));
        }
        let robot: Arc<dyn RobotModel> = Arc::new(panda);
        bt_sot_bridge::link_types();
        let registry = sot_core::registry::Registry::with_linked();
        let (session, scene) = if physics {
            let mut sc = sot_sim::Scene::embedded();
            sc.robot.q0 = q0.clone();
            sc.check()
                .map_err(|(field, msg)| PyValueError::new_err(format!("q0: {field}: {msg}")))?;
            let world =
                sot_sim::SimWorld::new(sc, seed).map_err(|e| BtError::new_err(e.to_string()))?;
            let scene = world.scene().clone();
            let s = RustSession::with_driver(xml, file, robot, Box::new(world), registry)
                .map_err(BtError::new_err)?;
            (s, scene)
        } else {
            let s = RustSession::with_registry(xml, file, robot, &q0, registry)
                .map_err(BtError::new_err)?;
            (s, sot_sim::Scene::embedded())
        };
        // The scene's geometry on the blackboard, for trees that read it, as `sotbt run`.
        bt_sot_bridge::experiment::write_scene(&session.tree, &scene);
        Ok(Self {
            dof: 7,
            inner: Mutex::new(session),
        })
    }

    /// Runs in lockstep (control every `dt` s, the tree every `bt_every` cycles) until the
    /// root completes or `max_time` simulated seconds pass. Returns the report as a dict:
    /// `status`, `end` ("completed", "time limit", "interrupted"), `time`, `ticks`,
    /// `solve_failures`, `phases` (each `t`, `tick`, `tasks` and `statuses`), `goals`, and
    /// `errors` (`(t, label, ‖e‖)` every `sample_every` cycles). `mcap`: record the run to
    /// this MCAP file as `sotbt run --mcap` does (`sotbt replay`, Foxglove, rosbags). The GIL
    /// is released.
    #[pyo3(signature = (max_time = 60.0, dt = 1e-3, bt_every = 10, sample_every = 10, mcap = None))]
    fn run<'py>(
        &self,
        py: Python<'py>,
        max_time: f64,
        dt: f64,
        bt_every: usize,
        sample_every: u64,
        mcap: Option<std::path::PathBuf>,
    ) -> PyResult<Bound<'py, PyDict>> {
        if !(dt.is_finite() && dt > 0.0 && dt <= 1.0) {
            return Err(PyValueError::new_err("dt must be within (0, 1] s"));
        }
        if !(max_time.is_finite() && max_time > 0.0) {
            return Err(PyValueError::new_err(
                "max_time must be a positive number of s",
            ));
        }
        if bt_every == 0 || sample_every == 0 {
            return Err(PyValueError::new_err(
                "bt_every and sample_every must be ≥ 1",
            ));
        }
        let cfg = Lockstep {
            dt,
            bt_every,
            max_time,
            settle_time: 0.0,
            stop: None,
            realtime: false,
        };
        let report = py
            .detach(|| {
                let mut s = self.inner.lock().unwrap_or_else(|p| p.into_inner());
                if let Some(path) = mcap {
                    let setup = bt_sot_bridge::mcap_log::McapSetup::new(
                        s.controller.robot_arc(),
                        bt_sot_bridge::mcap_log::panda_urdf(),
                        bt_sot_bridge::mcap_log::sim_world(&*s.robot),
                    )?;
                    s.mcap = Some((path, setup));
                }
                example::run(&mut s, cfg, sample_every)
            })
            .map_err(BtError::new_err)?;
        let d = PyDict::new(py);
        d.set_item("status", status_str(report.status))?;
        d.set_item(
            "end",
            report.end.map(|e| match e {
                bt_sot_bridge::runner::RunEnd::Completed => "completed",
                bt_sot_bridge::runner::RunEnd::TimeLimit => "time limit",
                bt_sot_bridge::runner::RunEnd::Interrupted => "interrupted",
            }),
        )?;
        d.set_item("time", report.time)?;
        d.set_item("ticks", report.ticks)?;
        d.set_item("solve_failures", report.solve_failures)?;
        let phases = PyList::empty(py);
        for p in &report.phases {
            let pd = PyDict::new(py);
            pd.set_item("t", p.t)?;
            pd.set_item("tick", p.tick)?;
            let tasks = PyList::empty(py);
            for t in &p.tasks {
                let td = PyDict::new(py);
                td.set_item("label", &t.label)?;
                td.set_item("type", t.kind)?;
                td.set_item("priority", t.priority)?;
                td.set_item("error", t.error)?;
                td.set_item("constraint", t.constraint)?;
                tasks.append(td)?;
            }
            pd.set_item("tasks", tasks)?;
            let st: Vec<(String, &str)> = p
                .statuses
                .iter()
                .map(|(n, s)| (n.clone(), s.as_str()))
                .collect();
            pd.set_item("statuses", st)?;
            phases.append(pd)?;
        }
        d.set_item("phases", phases)?;
        let goals = PyDict::new(py);
        for (label, g) in &report.goals {
            let gd = PyDict::new(py);
            gd.set_item("error", g.error)?;
            gd.set_item("threshold", g.threshold)?;
            gd.set_item("reached", g.reached())?;
            goals.set_item(label, gd)?;
        }
        d.set_item("goals", goals)?;
        d.set_item("errors", report.errors.clone())?;
        Ok(d)
    }

    /// One BT tick at simulated time `t` (the lockstep runner's step); returns the root's
    /// status.
    fn tick(&self, t: f64) -> PyResult<&'static str> {
        let mut s = self.inner.lock().unwrap_or_else(|p| p.into_inner());
        s.tick_at(t)
            .map(bt_core::NodeStatus::as_str)
            .map_err(BtError::new_err)
    }

    /// One control cycle from `t` to `t + dt`: read the joints, solve, command.
    fn control_cycle(&self, t: f64, dt: f64) {
        let mut s = self.inner.lock().unwrap_or_else(|p| p.into_inner());
        s.control_cycle(t, dt);
    }

    /// The robot's joint positions now.
    #[getter]
    fn q(&self) -> Vec<f64> {
        let mut s = self.inner.lock().unwrap_or_else(|p| p.into_inner());
        let mut q = vec![0.0; self.dof];
        s.robot.read_q(&mut q);
        q
    }

    /// A main-tree blackboard entry, as text (`None` when absent or unset).
    fn get(&self, key: &str) -> Option<String> {
        let s = self.inner.lock().unwrap_or_else(|p| p.into_inner());
        let bbs = s.tree.blackboards();
        bbs.get(0, key)
            .and_then(|e| e.value.as_ref().map(bt_core::Value::to_text))
    }
}

/// The paper's experiment from Python: `trials` trials of `protocol` ("robustness", "local"
/// or "global") on the physics world with the embedded scene, from `seed`, on `jobs`
/// threads. Returns one dict per trial with the columns of `sotbt experiment`'s
/// `trials.csv` (numbers as numbers). The GIL is released while the trials run.
#[pyfunction]
#[pyo3(signature = (protocol = "robustness", trials = 10, seed = 1, jobs = 1))]
pub fn experiment<'py>(
    py: Python<'py>,
    protocol: &str,
    trials: usize,
    seed: u64,
    jobs: usize,
) -> PyResult<Bound<'py, PyList>> {
    use bt_sot_bridge::experiment as ex;
    let protocol = match protocol {
        "robustness" => ex::Protocol::Robustness,
        "local" => ex::Protocol::Local,
        "global" => ex::Protocol::Global,
        other => {
            return Err(PyValueError::new_err(format!(
                "protocol `{other}`: expected robustness, local or global"
            )));
        }
    };
    if !(1..=100_000).contains(&trials) || !(1..=64).contains(&jobs) {
        return Err(PyValueError::new_err(
            "trials must be within 1..100000 and jobs within 1..64",
        ));
    }
    let template = ex::TrialSpec::new(protocol, 0, seed);
    let specs = ex::protocol_trials(protocol, trials, seed, &template);
    let results = py
        .detach(|| ex::run_trials(&specs, jobs, None, |_| {}))
        .map_err(BtError::new_err)?;
    let header: Vec<&str> = ex::CSV_HEADER.trim_end().split(',').collect();
    let out = PyList::empty(py);
    for r in &results {
        let row = ex::csv_row(r);
        let d = PyDict::new(py);
        for (k, v) in header.iter().zip(ex::csv_fields(row.trim_end())) {
            if let Ok(i) = v.parse::<i64>() {
                d.set_item(k, i)?;
            } else if let Ok(x) = v.parse::<f64>() {
                d.set_item(k, x)?;
            } else {
                d.set_item(k, v)?;
            }
        }
        out.append(d)?;
    }
    Ok(out)
}
