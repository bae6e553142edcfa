//! Running a tree on the simulated robot and reporting what happened: the phases (each change
//! of the active task set) with the BT statuses and the task table, ‖e‖ over time (CSV and
//! SVG), and the constraint margins. `sotbt run` and the example's integration test use it.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex, PoisonError};

use bt_core::{Factory, NodeStatus, Tree};
use nalgebra::{Isometry3, Vector3};
use sot_core::RobotModel;

use crate::controller::{BaseTasks, Controller};
use crate::nodes::{Bridge, BtClock, register};
use crate::runner::{Lockstep, RobotInterface, SimulatedRobot, run_lockstep};
use crate::spec::TaskSpec;
use crate::stack::SharedStack;

/// The paper's framework example, embedded so that `sotbt run` works with no file.
pub const FRAMEWORK_EXAMPLE: &str = include_str!("../../examples/framework-example/tree.xml");

/// What a [`Session`] takes beyond its tree, robot and task types.
#[derive(Default)]
pub struct SessionOptions {
    /// Limits of the tree (`sotbt run --max-nodes`); the factory's defaults when `None`.
    pub limits: Option<bt_core::Limits>,
    /// Node types from plugins ([`crate::plugins::load`]): the file and what it registers,
    /// put on the factory after the framework's own nodes.
    pub node_plugins: Vec<(std::path::PathBuf, bt_core::plugin::NodeRegistrar)>,
}

/// A tree, its factory, and everything the run needs.
pub struct Session {
    /// The node registry (for the `.btlog` header).
    pub factory: Factory,
    /// The tree.
    pub tree: Tree,
    /// The shared stack.
    pub stack: Arc<SharedStack>,
    /// BT time.
    pub clock: Arc<BtClock>,
    /// The controller.
    pub controller: Controller,
    /// The robot driver: the kinematic [`SimulatedRobot`] by default, or any other
    /// ([`Session::with_driver`]), the physics world for one.
    pub robot: Box<dyn RobotInterface>,
    /// Why nodes failed ([`crate::diagnostics`]), from the tree's creation on.
    pub failures: Arc<Mutex<crate::diagnostics::FailureLog>>,
    /// Where the ‖e‖ samples go as the run goes ([`ErrorsCsv`]), if anywhere: the runs
    /// below write them there, flushed at least every 100 ms, so a killed run leaves them.
    pub errors_csv: Option<PathBuf>,
    /// Where the run is recorded as MCAP ([`crate::mcap_log`]), if anywhere: written as the
    /// run goes, so a killed run leaves a readable file.
    pub mcap: Option<(PathBuf, crate::mcap_log::McapSetup)>,
    q: Vec<f64>,
}

impl Session {
    /// Loads `xml` (errors name `file`), for `robot` starting at `q0`, with the built-in and
    /// linked task types.
    pub fn new(
        xml: &str,
        file: &Path,
        robot: Arc<dyn RobotModel>,
        q0: &[f64],
    ) -> Result<Self, String> {
        crate::link_types();
        Self::with_registry(
            xml,
            file,
            robot,
            q0,
            sot_core::registry::Registry::with_linked(),
        )
    }

    /// [`Session::new`] with the task types of `registry` (for example with plugins loaded).
    pub fn with_registry(
        xml: &str,
        file: &Path,
        robot: Arc<dyn RobotModel>,
        q0: &[f64],
        registry: sot_core::registry::Registry,
    ) -> Result<Self, String> {
        let sim = SimulatedRobot::new(&*robot, q0);
        Self::with_driver(xml, file, robot, Box::new(sim), registry)
    }

    /// A session that drives `driver` (a physics world, a real robot) whose kinematics are
    /// `robot`. The driver's gripper and tracker, if it has them, are connected: the gripper
    /// nodes reach the gripper, and the tracker's estimates reach the blackboard.
    pub fn with_driver(
        xml: &str,
        file: &Path,
        robot: Arc<dyn RobotModel>,
        driver: Box<dyn RobotInterface>,
        registry: sot_core::registry::Registry,
    ) -> Result<Self, String> {
        Self::with_options(
            xml,
            file,
            robot,
            driver,
            registry,
            SessionOptions::default(),
        )
    }

    /// [`Session::with_driver`] with `options`: node types from plugins, the tree's limits.
    pub fn with_options(
        xml: &str,
        file: &Path,
        robot: Arc<dyn RobotModel>,
        mut driver: Box<dyn RobotInterface>,
        registry: sot_core::registry::Registry,
        options: SessionOptions,
    ) -> Result<Self, String> {
        // Tasks are built at commit on the BT side: the controller never allocates for them.
        let stack = SharedStack::with_robot(robot.clone());
        let clock = BtClock::new();
        let bridge = Bridge {
            stack: stack.clone(),
            robot: robot.clone(),
            clock: clock.clone(),
            registry: Arc::new(registry),
        };
        let mut factory = Factory::new();
        if let Some(limits) = options.limits {
            factory.set_limits(limits);
        }
        register(&mut factory, &bridge).map_err(|e| e.message)?;
        let hw = crate::hardware::Hardware::for_robot(&mut *driver);
        crate::hardware::register(&mut factory, &hw, &clock).map_err(|e| e.message)?;
        crate::objects::register(&mut factory, &robot, &hw, &clock).map_err(|e| e.message)?;
        // After the framework's own nodes: a plugin cannot take one of their names.
        for (path, nodes) in options.node_plugins {
            factory
                .add_plugin(nodes, &path)
                .map_err(|e| e.to_string())?;
        }
        factory.load_text_at(xml, file).map_err(|e| e.message)?;
        let mut tree = factory.create_tree(None).map_err(|e| e.message)?;
        tree.set_clock(clock.clone());
        let failures = crate::diagnostics::FailureLog::attach(&mut tree, &clock);
        let mut controller = Controller::new(robot.clone(), stack.clone(), BaseTasks::default());
        controller.set_hardware(hw);
        Ok(Self {
            factory,
            tree,
            stack,
            clock,
            q: vec![0.0; controller.dof()],
            controller,
            robot: driver,
            failures,
            errors_csv: None,
            mcap: None,
        })
    }
}

impl Session {
    /// One BT tick at simulated time `t`, as the lockstep runner does it: the clock, the
    /// tracker's estimate onto the blackboard, the tick, the stack snapshot.
    pub fn tick_at(&mut self, t: f64) -> Result<NodeStatus, String> {
        self.clock.set(t);
        if let Some(hw) = self.controller.hardware() {
            hw.publish(&self.tree, t);
        }
        let status = self
            .tree
            .tick(bt_core::TickMode::ExactlyOnce)
            .map_err(|e| e.0)?;
        self.stack.commit();
        Ok(status)
    }

    /// The joint positions the last [`control_cycle`](Self::control_cycle) read.
    pub fn measured_q(&self) -> &[f64] {
        &self.q
    }

    /// One control cycle from `t` to `t + dt`: read the joints, solve, command, sync the
    /// devices (for loops that step the world themselves, such as benches and experiments).
    pub fn control_cycle(&mut self, t: f64, dt: f64) {
        self.robot.read_q(&mut self.q);
        let health = self.robot.health();
        let (qd, _) = self.controller.cycle(&self.q, t, health);
        self.robot.command(qd, dt);
        if let Some(hw) = self.controller.hardware() {
            hw.sync(&mut self.robot, &self.q, t + dt);
        }
    }
}

/// One row of a phase's task table.
#[derive(Debug, Clone, PartialEq)]
pub struct TaskRow {
    /// The node that set it.
    pub label: String,
    /// Task type.
    pub kind: &'static str,
    /// Priority.
    pub priority: u32,
    /// ‖e‖ when the phase began.
    pub error: f64,
    /// Whether it is a constraint (an inequality task), by the task's own kind.
    pub constraint: bool,
}

/// A task a Blocking node set, as the run left it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Goal {
    /// Task type.
    pub kind: &'static str,
    /// ‖e‖ in the last control cycle the task was active.
    pub error: f64,
    /// The node's `threshold` port as it last read it.
    pub threshold: f64,
}

impl Goal {
    /// Whether the last ‖e‖ was within the node's threshold.
    pub fn reached(&self) -> bool {
        self.error <= self.threshold
    }
}

/// A stretch of the run with one set of active tasks.
#[derive(Debug, Clone, PartialEq)]
pub struct Phase {
    /// When it began (s).
    pub t: f64,
    /// The BT tick that began it.
    pub tick: u64,
    /// Active tasks (the paper's table).
    pub tasks: Vec<TaskRow>,
    /// The BT nodes' statuses right after that tick: (name, status).
    pub statuses: Vec<(String, NodeStatus)>,
}

/// Everything a run reports.
#[derive(Debug, Clone, Default)]
pub struct Report {
    /// The phases, in order.
    pub phases: Vec<Phase>,
    /// The final root status.
    pub status: Option<NodeStatus>,
    /// How the run ended (`None` before it ran).
    pub end: Option<crate::runner::RunEnd>,
    /// Simulated time (s).
    pub time: f64,
    /// Per plane task label: the smallest signed distance `n·p − offset` while it was active.
    pub plane_min: BTreeMap<String, f64>,
    /// Per line task label: the largest distance from the line while it was active.
    pub line_max: BTreeMap<String, f64>,
    /// Per label of any other constraint (Distance, AxisCone, LinkPlane, a plugin's): the
    /// largest violation, its ‖e‖, seen in a control cycle while it was active.
    pub violation_max: BTreeMap<String, f64>,
    /// Per blocking position label: the TCP distance to its target when the task was removed
    /// (or at the end).
    pub goal_error: BTreeMap<String, f64>,
    /// Per label of a task a Blocking node set: its last ‖e‖ and the node's own threshold,
    /// so that "reached" means what the tree meant by it.
    pub goals: BTreeMap<String, Goal>,
    /// Constraint margins to their bound ([`sot_core::Task::margin`], m or rad, negative when
    /// violated): (t, label, margin), sampled as `errors`.
    pub margins: Vec<(f64, String, f64)>,
    /// The two parts of a Pose task's error, sampled as `errors`: (t, label, position error
    /// in m, orientation error in rad). ‖e‖ mixes the units; the plot draws them apart.
    pub pose_parts: Vec<(f64, String, f64, f64)>,
    /// Median and p99 of the control-cycle computation time (µs).
    pub cycle_us: (f64, f64),
    /// Median and p99 of the BT tick time (µs).
    pub tick_us: (f64, f64),
    /// Control periods in which no cycle started on time (threaded runs; 0 in lockstep).
    pub deadline_misses: u64,
    /// The longest time between two control-cycle starts, µs.
    pub max_gap_us: f64,
    /// Cycle samples the report missed because the BT thread was busy (threaded runs).
    pub dropped_samples: u64,
    /// Solve failures (zero velocity commanded).
    pub solve_failures: u64,
    /// BT ticks.
    pub ticks: u64,
    /// TCP position after every cycle: (t, position).
    pub tcp: Vec<(f64, [f64; 3])>,
    /// Joint positions after every cycle.
    pub q: Vec<Vec<f64>>,
    /// ‖e‖ samples: (t, label, ‖e‖), every `sample_every` cycles.
    pub errors: Vec<(f64, String, f64)>,
}

fn frame_pos(robot: &dyn RobotModel, q: &[f64], frame: &str) -> Option<Vector3<f64>> {
    let id = robot.frame_id(frame)?;
    let mut pose = Isometry3::identity();
    robot.frame_kinematics(q, id, &mut pose, None).ok()?;
    Some(pose.translation.vector)
}

/// A Pose task's position error (m) and orientation error (rad, the angle of the rotation
/// from the frame to its goal), from the configuration and the task's parameters.
fn pose_parts(robot: &dyn RobotModel, q: &[f64], spec: &TaskSpec) -> Option<(f64, f64)> {
    let ps = &spec.params;
    let position = Vector3::from(ps.array::<3>("position").ok()?);
    let [w, x, y, z] = ps.array::<4>("orientation").ok()?;
    let goal = nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(w, x, y, z));
    let id = robot.frame_id(ps.text("frame").unwrap_or("tcp"))?;
    let mut pose = Isometry3::identity();
    robot.frame_kinematics(q, id, &mut pose, None).ok()?;
    Some((
        (pose.translation.vector - position).norm(),
        pose.rotation.angle_to(&goal),
    ))
}

/// Joints a [`CycleSample`] holds.
pub const SAMPLE_DOF: usize = 16;
/// Active tasks a [`CycleSample`] holds (more are left out of the report, not of control).
pub const SAMPLE_TASKS: usize = 16;

/// One active task in one control cycle, as the report needs it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TaskSample {
    /// The node's key.
    pub key: crate::stack::TaskKey,
    /// Task type.
    pub kind: &'static str,
    /// Priority.
    pub priority: u32,
    /// ‖e‖ after the cycle's solve.
    pub error: f64,
    /// Whether it is a constraint (an inequality task).
    pub constraint: bool,
    /// A constraint's margin to its bound ([`sot_core::Task::margin`]); NaN when it has none.
    pub margin: f64,
}

/// What one control cycle leaves for the report: fixed size and `Copy`, so that the control
/// thread of a threaded run hands it over without allocating.
#[derive(Debug, Clone, Copy)]
pub struct CycleSample {
    /// Time after the cycle, s.
    pub t: f64,
    q: [f64; SAMPLE_DOF],
    qdot: [f64; SAMPLE_DOF],
    dof: usize,
    /// The gripper's opening, m (NaN without a gripper).
    pub gripper_width: f64,
    /// The tracked object's true pose, when the robot is a simulated world that knows it.
    pub truth: Option<Isometry3<f64>>,
    /// The tracker's latest estimate, when there is a tracker and it has seen the object.
    pub estimate: Option<sot_core::driver::ObjectEstimate>,
    tasks: [TaskSample; SAMPLE_TASKS],
    ntasks: usize,
}

impl CycleSample {
    /// The state after a cycle.
    pub fn capture(t: f64, q: &[f64], controller: &Controller) -> Self {
        let hw = controller.hardware();
        let gripper = hw.map(|h| h.gripper.state());
        let mut s = Self {
            t,
            q: [0.0; SAMPLE_DOF],
            qdot: [0.0; SAMPLE_DOF],
            dof: q.len().min(SAMPLE_DOF),
            gripper_width: match gripper {
                Some(g) if g.present => g.width,
                _ => f64::NAN,
            },
            truth: None,
            estimate: hw.and_then(|h| h.tracker.as_ref()).and_then(|l| l.latest()),
            tasks: [TaskSample {
                key: 0,
                kind: "",
                priority: 0,
                error: f64::NAN,
                constraint: false,
                margin: f64::NAN,
            }; SAMPLE_TASKS],
            ntasks: 0,
        };
        s.q[..s.dof].copy_from_slice(&q[..s.dof]);
        let qd = controller.qdot();
        let n = qd.len().min(s.dof);
        s.qdot[..n].copy_from_slice(&qd[..n]);
        for (key, kind, priority, error) in controller.active_tasks().take(SAMPLE_TASKS) {
            s.tasks[s.ntasks] = TaskSample {
                key,
                kind,
                priority,
                error,
                constraint: controller.is_constraint(key) == Some(true),
                margin: controller.margin(key).unwrap_or(f64::NAN),
            };
            s.ntasks += 1;
        }
        s
    }
    /// [`capture`](Self::capture), with the ground truth of a simulated world (the physics
    /// world's cube). Does not allocate.
    pub fn capture_with(
        t: f64,
        q: &[f64],
        controller: &Controller,
        robot: &dyn RobotInterface,
    ) -> Self {
        let mut s = Self::capture(t, q, controller);
        s.truth = crate::mcap_log::sim_world(robot).map(sot_sim::SimWorld::cube_pose);
        s
    }
    /// Joint positions.
    pub fn q(&self) -> &[f64] {
        &self.q[..self.dof]
    }
    /// The commanded joint velocities of the cycle.
    pub fn qdot(&self) -> &[f64] {
        &self.qdot[..self.dof]
    }
    /// Active tasks.
    pub fn tasks(&self) -> &[TaskSample] {
        &self.tasks[..self.ntasks]
    }
}

/// What the recorder keeps of a stack entry it has seen.
struct Known {
    label: String,
    spec: TaskSpec,
    feedback: Arc<crate::stack::Feedback>,
}

/// Builds a [`Report`] from cycle samples: the same for lockstep and threaded runs.
struct Recorder {
    report: Report,
    robot: Arc<dyn RobotModel>,
    stack: Arc<SharedStack>,
    statuses: Arc<Mutex<Vec<(String, NodeStatus)>>>,
    last_keys: Vec<u32>,
    keys: Vec<u32>,
    specs: BTreeMap<u32, Known>,
    cycle: u64,
    ticks: u64,
    stride: u64,
    sample_every: u64,
    pending_phase: bool,
    stream: Option<ErrorsCsv>,
    mcap: Option<McapTap>,
}

/// Status changes (time, uid, previous, new) that the tree's observer left for the recorder.
type Transitions = Arc<Mutex<Vec<(f64, u32, NodeStatus, NodeStatus)>>>;

/// Records a session as MCAP ([`crate::mcap_log`]) from its cycle samples: for loops that
/// step a session themselves (the experiment's trials); the runners here do it when
/// [`Session::mcap`] is set.
pub struct McapTap {
    log: crate::mcap_log::McapLog,
    nodes: Vec<(String, String)>,
    transitions: Transitions,
    cycle: u64,
    sample_every: u64,
}

impl McapTap {
    /// Creates the file and starts watching the session's tree. Every `sample_every`-th
    /// [`record`](Self::record) is written.
    pub fn attach(
        session: &mut Session,
        path: &Path,
        setup: crate::mcap_log::McapSetup,
        sample_every: u64,
    ) -> Result<Self, String> {
        let mut log = crate::mcap_log::McapLog::create(path, setup)?;
        log.tree(0.0, &session.tree.instance_xml());
        let nodes = session
            .tree
            .nodes()
            .map(|n| (n.path.to_owned(), n.name.to_owned()))
            .collect();
        let transitions: Transitions = Arc::new(Mutex::new(Vec::new()));
        let sink = transitions.clone();
        // The tree's clock, as the .btlog's: simulated time in lockstep.
        let clock = session.tree.clock();
        session.tree.observe(move |ev| {
            if let bt_core::Event::Status {
                uid, prev, status, ..
            } = ev
            {
                let t = clock.now().as_secs_f64();
                sink.lock()
                    .unwrap_or_else(PoisonError::into_inner)
                    .push((t, *uid, *prev, *status));
            }
        });
        Ok(Self {
            log,
            nodes,
            transitions,
            cycle: 0,
            sample_every: sample_every.max(1),
        })
    }

    fn drain(&mut self) {
        let batch = std::mem::take(
            &mut *self
                .transitions
                .lock()
                .unwrap_or_else(PoisonError::into_inner),
        );
        for (t, uid, prev, status) in batch {
            let (path, name) = self
                .nodes
                .get((uid as usize).wrapping_sub(1))
                .map_or(("", ""), |(p, n)| (p.as_str(), n.as_str()));
            self.log.transition(t, uid, path, name, prev, status);
        }
    }

    /// One cycle: the tree's status changes since the last, then, every `sample_every`-th
    /// cycle, the state and the active tasks (names and goals from `snap`, the stack).
    pub fn record(&mut self, v: &CycleSample, snap: &crate::stack::Snapshot) {
        self.drain();
        self.cycle += 1;
        if !self.cycle.is_multiple_of(self.sample_every) {
            return;
        }
        self.log.state(&crate::mcap_log::StateSample {
            t: v.t,
            q: v.q(),
            qdot: Some(v.qdot()),
            gripper_width: v.gripper_width.is_finite().then_some(v.gripper_width),
            cube: v.truth,
            estimate: v.estimate,
        });
        let records: Vec<crate::mcap_log::TaskRecord<'_>> = v
            .tasks()
            .iter()
            .map(|t| {
                let entry = snap.tasks.iter().find(|e| e.key == t.key);
                crate::mcap_log::TaskRecord {
                    name: entry.map_or(t.kind, |e| e.label.as_str()),
                    priority: t.priority,
                    kind: t.kind,
                    error: t.error,
                    constraint: t.constraint,
                    margin: t.margin,
                    spec: entry.map(|e| &e.spec),
                }
            })
            .collect();
        self.log.tasks(v.t, &records);
    }

    /// Writes what is left and closes the file.
    pub fn finish(mut self) -> Result<PathBuf, String> {
        self.drain();
        self.log.finish()
    }
}

/// The ‖e‖ samples of a run as CSV, written as they come: one row per task and sample,
/// `t,task,error` (long form: tasks come and go during a run, so no header could name them
/// all up front), flushed at least every [`FLUSH_PERIOD`] by the thread that records them,
/// never the control thread. After a kill the file holds every flushed row, and at most its
/// last line is cut.
///
/// ```
/// let p = std::env::temp_dir().join(format!("errors-doc-{}.csv", std::process::id()));
/// let mut w = bt_sot_bridge::example::ErrorsCsv::create(&p).unwrap();
/// w.row(0.5, "Reach, left", 0.25);
/// w.finish().unwrap();
/// let text = std::fs::read_to_string(&p).unwrap();
/// assert_eq!(text, "t,task,error\n0.500000,\"Reach, left\",0.250000\n");
/// # std::fs::remove_file(&p).unwrap();
/// ```
pub struct ErrorsCsv {
    path: PathBuf,
    out: std::io::BufWriter<std::fs::File>,
    flushed: std::time::Instant,
    failed: Option<String>,
}

/// How often [`ErrorsCsv`] reaches the disk, at least.
pub const FLUSH_PERIOD: std::time::Duration = std::time::Duration::from_millis(100);

impl ErrorsCsv {
    /// Creates (or truncates) `path` and writes the header.
    pub fn create(path: &Path) -> Result<Self, String> {
        use std::io::Write as _;
        let f = std::fs::File::create(path).map_err(|e| format!("{}: {e}", path.display()))?;
        let mut out = std::io::BufWriter::new(f);
        out.write_all(b"t,task,error\n")
            .and_then(|()| out.flush())
            .map_err(|e| format!("{}: {e}", path.display()))?;
        Ok(Self {
            path: path.to_owned(),
            out,
            flushed: std::time::Instant::now(),
            failed: None,
        })
    }

    /// One sample; the file is flushed when the last flush is [`FLUSH_PERIOD`] old. A write
    /// error is kept for [`finish`](Self::finish), not raised mid-run.
    pub fn row(&mut self, t: f64, task: &str, error: f64) {
        use std::io::Write as _;
        if self.failed.is_some() {
            return;
        }
        let quoted;
        let task = if task.contains([',', '"', '\n']) {
            quoted = format!("\"{}\"", task.replace('"', "\"\""));
            quoted.as_str()
        } else {
            task
        };
        let r = if error.is_finite() {
            writeln!(self.out, "{t:.6},{task},{error:.6}")
        } else {
            writeln!(self.out, "{t:.6},{task},")
        };
        if let Err(e) = r {
            self.failed = Some(e.to_string());
            return;
        }
        if self.flushed.elapsed() >= FLUSH_PERIOD {
            self.flush();
        }
    }

    fn flush(&mut self) {
        use std::io::Write as _;
        if let Err(e) = self.out.flush() {
            self.failed = Some(e.to_string());
        }
        self.flushed = std::time::Instant::now();
    }

    /// Flushes what is left; the first write error of the run, if any, naming the file.
    pub fn finish(mut self) -> Result<(), String> {
        self.flush();
        match self.failed {
            Some(e) => Err(format!("{}: {e}", self.path.display())),
            None => Ok(()),
        }
    }
}

impl Recorder {
    fn new(session: &mut Session, sample_every: u64) -> Result<Self, String> {
        // The latest status of every node, kept by an observer, copied when a phase begins.
        let statuses: Arc<Mutex<Vec<(String, NodeStatus)>>> = Arc::new(Mutex::new(
            session
                .tree
                .nodes()
                .map(|n| (n.name.to_owned(), n.status))
                .collect(),
        ));
        {
            let statuses = statuses.clone();
            session.tree.observe(move |ev| {
                if let bt_core::Event::Status { uid, status, .. } = ev {
                    let mut g = statuses.lock().unwrap_or_else(PoisonError::into_inner);
                    if let Some(slot) = g.get_mut(*uid as usize - 1) {
                        slot.1 = *status;
                    }
                }
            });
        }
        Ok(Self {
            report: Report::default(),
            robot: session.controller.robot_arc(),
            stack: session.stack.clone(),
            statuses,
            last_keys: Vec::new(),
            keys: Vec::new(),
            specs: BTreeMap::new(),
            cycle: 0,
            ticks: 0,
            stride: 1,
            sample_every: sample_every.max(1),
            pending_phase: false,
            stream: match &session.errors_csv {
                Some(p) => Some(ErrorsCsv::create(p)?),
                None => None,
            },
            mcap: match session.mcap.take() {
                Some((path, setup)) => Some(McapTap::attach(session, &path, setup, sample_every)?),
                None => None,
            },
        })
    }

    /// A BT tick happened (before the next sample).
    fn ticked(&mut self) {
        self.ticks += 1;
        if self.ticks == 1 {
            self.pending_phase = true;
        }
    }

    fn record(&mut self, v: &CycleSample) {
        self.cycle += 1;
        let q = v.q();
        self.keys.clear();
        self.keys.extend(v.tasks().iter().map(|t| t.key));
        if self.keys != self.last_keys {
            std::mem::swap(&mut self.keys, &mut self.last_keys);
            self.pending_phase = true;
        }
        let snap = self.stack.load();
        for e in &snap.tasks {
            if !self.specs.contains_key(&e.key) || self.pending_phase {
                self.specs.insert(
                    e.key,
                    Known {
                        label: e.label.clone(),
                        spec: e.spec.clone(),
                        feedback: e.feedback.clone(),
                    },
                );
            }
        }
        if let Some(tap) = &mut self.mcap {
            tap.record(v, &snap);
        }
        let robot = &*self.robot;
        let report = &mut self.report;
        if self.cycle.is_multiple_of(self.stride) {
            if let Some(p) = frame_pos(robot, q, "tcp") {
                report.tcp.push((v.t, [p.x, p.y, p.z]));
            }
            report.q.push(q.to_vec());
            // Memory stays bounded on runs of any length: past the cap, every other
            // sample goes and the stride doubles.
            if report.q.len() >= MAX_SAMPLES {
                thin(&mut report.q);
                thin(&mut report.tcp);
                thin_by_time(&mut report.errors, |s| s.0);
                thin_by_time(&mut report.margins, |s| s.0);
                thin_by_time(&mut report.pose_parts, |s| s.0);
                self.stride *= 2;
            }
        }
        for t in v.tasks() {
            let Some(Known {
                label,
                spec,
                feedback,
            }) = self.specs.get(&t.key)
            else {
                continue;
            };
            if let Some(threshold) = feedback.threshold() {
                let goal = Goal {
                    kind: t.kind,
                    error: t.error,
                    threshold,
                };
                match report.goals.get_mut(label) {
                    Some(g) => *g = goal,
                    None => {
                        report.goals.insert(label.clone(), goal);
                    }
                }
            }
            let ps = &spec.params;
            let frames = ps.text("frame").unwrap_or("tcp");
            match t.kind {
                "Plane" => {
                    let (Ok(normal), Ok(offset)) = (ps.array::<3>("normal"), ps.number("offset"))
                    else {
                        continue;
                    };
                    let n = Vector3::from(normal).normalize();
                    for f in frames.split(';') {
                        if let Some(p) = frame_pos(robot, q, f.trim()) {
                            let d = n.dot(&p) - offset;
                            let m = report.plane_min.entry(label.clone()).or_insert(d);
                            *m = m.min(d);
                        }
                    }
                }
                "Line" => {
                    let (Ok(point), Ok(direction)) =
                        (ps.array::<3>("point"), ps.array::<3>("direction"))
                    else {
                        continue;
                    };
                    if let Some(p) = frame_pos(robot, q, frames) {
                        let dir = Vector3::from(direction).normalize();
                        let r = p - Vector3::from(point);
                        let d = (r - dir * dir.dot(&r)).norm();
                        let m = report.line_max.entry(label.clone()).or_insert(d);
                        *m = m.max(d);
                    }
                }
                "Position" => {
                    if let (Ok(target), Some(p)) =
                        (ps.array::<3>("target"), frame_pos(robot, q, frames))
                    {
                        report
                            .goal_error
                            .insert(label.clone(), (p - Vector3::from(target)).norm());
                    }
                }
                _ => {
                    if t.constraint {
                        let m = report.violation_max.entry(label.clone()).or_insert(t.error);
                        *m = m.max(t.error);
                    }
                }
            }
        }
        if self.cycle.is_multiple_of(self.sample_every * self.stride) {
            for t in v.tasks() {
                if let Some(Known { label, spec, .. }) = self.specs.get(&t.key) {
                    if let Some(w) = &mut self.stream {
                        w.row(v.t, label, t.error);
                    }
                    report.errors.push((v.t, label.clone(), t.error));
                    if t.margin.is_finite() {
                        report.margins.push((v.t, label.clone(), t.margin));
                    }
                    if t.kind == "Pose"
                        && let Some((lin, ang)) = pose_parts(robot, q, spec)
                    {
                        report.pose_parts.push((v.t, label.clone(), lin, ang));
                    }
                }
            }
        }
        if self.pending_phase {
            self.pending_phase = false;
            let tasks = v
                .tasks()
                .iter()
                .filter_map(|t| {
                    self.specs.get(&t.key).map(|k| TaskRow {
                        label: k.label.clone(),
                        kind: t.kind,
                        priority: t.priority,
                        error: t.error,
                        constraint: t.constraint,
                    })
                })
                .collect();
            report.phases.push(Phase {
                t: v.t,
                tick: self.ticks,
                tasks,
                statuses: self
                    .statuses
                    .lock()
                    .unwrap_or_else(PoisonError::into_inner)
                    .clone(),
            });
        }
    }

    fn finish(mut self, result: &crate::runner::RunResult) -> Result<Report, String> {
        if let Some(w) = self.stream.take() {
            w.finish()?;
        }
        if let Some(tap) = self.mcap.take() {
            tap.finish()?;
        }
        self.report.status = Some(result.status);
        self.report.end = Some(result.end);
        self.report.time = result.time;
        self.report.cycle_us = (result.cycle_median_us, result.cycle_p99_us);
        self.report.tick_us = (result.tick_median_us, result.tick_p99_us);
        self.report.solve_failures = result.solve_failures;
        self.report.ticks = result.ticks;
        self.report.deadline_misses = result.deadline_misses;
        self.report.max_gap_us = result.max_gap_us;
        Ok(self.report)
    }
}

/// Runs a session in lockstep and builds the report. `sample_every` thins the ‖e‖ samples.
pub fn run(session: &mut Session, cfg: Lockstep, sample_every: u64) -> Result<Report, String> {
    run_with_progress(session, cfg, sample_every, |_, _| {})
}

/// [`run`], calling `progress(simulated seconds, BT ticks)` once per simulated second.
pub fn run_with_progress(
    session: &mut Session,
    cfg: Lockstep,
    sample_every: u64,
    mut progress: impl FnMut(f64, u64),
) -> Result<Report, String> {
    let mut rec = Recorder::new(session, sample_every)?;
    let per_second = (1.0 / cfg.dt).round().max(1.0) as u64;
    let Session {
        tree,
        stack,
        clock,
        controller,
        robot,
        ..
    } = session;
    let result = run_lockstep(tree, stack, clock, controller, robot, cfg, |v| {
        if v.ticked.is_some() {
            rec.ticked();
        }
        rec.record(&CycleSample::capture_with(v.t, v.q, v.controller, v.robot));
        if rec.cycle.is_multiple_of(per_second) {
            progress(v.t, rec.ticks);
        }
    })
    .map_err(|e| e.0)?;
    rec.finish(&result)
}

/// Capacity of each sample buffer: the BT thread drains at least every 50 ms.
const QUEUE: usize = 4096;

/// Runs a session on two threads in real time ([`crate::runner::run_threaded`]) and builds
/// the same report as a lockstep run: phases, ‖e‖ over time, constraint margins. The control
/// thread only copies a fixed-size sample per cycle; the report is built on the BT thread.
/// Returns the session (its controller and robot come back from the control thread).
pub fn run_threaded_report(
    session: Session,
    cfg: crate::runner::Threaded,
    sample_every: u64,
    mut progress: impl FnMut(f64, u64),
) -> Result<(Report, Session), String> {
    let mut session = session;
    let mut rec = Recorder::new(&mut session, sample_every)?;
    let queue = Arc::new(crate::runner::SampleQueue::<CycleSample>::new(QUEUE));
    let Session {
        factory,
        mut tree,
        stack,
        clock,
        controller,
        robot,
        failures,
        errors_csv,
        mcap,
        q,
    } = session;
    let on_cycle = {
        let queue = queue.clone();
        #[allow(clippy::borrowed_box)] // the runner's robot type is this box
        move |c: &Controller, q: &[f64], t: f64, r: &Box<dyn RobotInterface>| {
            queue.push(CycleSample::capture_with(t, q, c, &**r))
        }
    };
    let mut spare: Vec<CycleSample> = Vec::with_capacity(QUEUE);
    let mut last_progress = 0.0;
    let mut drain = |rec: &mut Recorder, ticked: bool| {
        queue.drain_into(&mut spare);
        for s in &spare {
            rec.record(s);
        }
        if ticked {
            rec.ticked();
        }
        if let Some(s) = spare.last()
            && s.t - last_progress >= 1.0
        {
            last_progress = s.t;
            progress(s.t, rec.ticks);
        }
    };
    let (result, controller, robot) = crate::runner::run_threaded_with(
        &mut tree,
        stack.clone(),
        clock.clone(),
        controller,
        robot,
        cfg,
        on_cycle,
        |ticked| drain(&mut rec, ticked),
    )
    .map_err(|e| e.0)?;
    drain(&mut rec, false);
    let mut report = rec.finish(&result)?;
    report.dropped_samples = queue.dropped();
    Ok((
        report,
        Session {
            factory,
            tree,
            stack,
            clock,
            controller,
            robot,
            failures,
            errors_csv,
            mcap,
            q,
        },
    ))
}

/// Samples of q and TCP kept per run before thinning (about 30 MB for a 7-DOF arm).
const MAX_SAMPLES: usize = 1 << 18;

/// Keeps every other element.
fn thin<T>(v: &mut Vec<T>) {
    let mut i = 0;
    v.retain(|_| {
        i += 1;
        i % 2 == 1
    });
}

/// Keeps the samples of every other sampling time.
fn thin_by_time<T>(v: &mut Vec<T>, time: impl Fn(&T) -> f64) {
    let mut times = 0usize;
    let mut last = f64::NAN;
    v.retain(|s| {
        let t = time(s);
        if t != last {
            last = t;
            times += 1;
        }
        times % 2 == 1
    });
}

/// A phase's lines as a person reads them.
pub fn describe_phase(i: usize, p: &Phase) -> String {
    describe_phase_in(i, p, None, None)
}

/// The phases of a report as a person reads them: [`describe_phase`] with what changed
/// since the previous phase (the nodes that went back to IDLE), and the tree's end status
/// on the last phase, where BehaviorTree.CPP has already reset every node to IDLE.
pub fn describe_phases(report: &Report) -> Vec<String> {
    let n = report.phases.len();
    report
        .phases
        .iter()
        .enumerate()
        .map(|(i, p)| {
            let prev = i.checked_sub(1).map(|j| &report.phases[j]);
            let end = if i + 1 == n {
                report.status.map(|st| (st, report.time))
            } else {
                None
            };
            describe_phase_in(i, p, prev, end)
        })
        .collect()
}

fn describe_phase_in(
    i: usize,
    p: &Phase,
    prev: Option<&Phase>,
    end: Option<(NodeStatus, f64)>,
) -> String {
    let mut s = format!(
        "== phase {} at t = {:.3} s (BT tick {})\n",
        i + 1,
        p.t,
        p.tick
    );
    if !p.statuses.is_empty() {
        // The nodes at work: a large tree's IDLE nodes would bury them (and an IDLE node is
        // idle whether it ran before or not).
        let busy: Vec<_> = p
            .statuses
            .iter()
            .filter(|(_, st)| *st != NodeStatus::Idle)
            .collect();
        let idle = p.statuses.len() - busy.len();
        if busy.is_empty() {
            match end {
                Some((st, _)) if st.is_completed() => {
                    let _ = writeln!(
                        s,
                        "   BT: the tree ended in {st} (its nodes are IDLE again)"
                    );
                }
                _ => s.push_str("   BT: every node IDLE (the tree has ended, or not started)\n"),
            }
        } else {
            s.push_str("   BT:");
            for (name, st) in busy {
                let _ = write!(s, " [{name}: {st}]");
            }
            if idle > 0 {
                let _ = write!(s, " (+{idle} IDLE)");
            }
            s.push('\n');
            // The last phase began before the end: say when and how the tree ended.
            if let Some((st, t)) = end.filter(|(st, _)| st.is_completed()) {
                let _ = writeln!(s, "   then the tree ended in {st} at t = {t:.3} s");
            }
        }
        // What finished since the last phase: busy then, IDLE now. Matched by position, as
        // the statuses come in the tree's order and names may repeat.
        if let Some(prev) = prev.filter(|q| q.statuses.len() == p.statuses.len()) {
            let done: Vec<&str> = prev
                .statuses
                .iter()
                .zip(&p.statuses)
                .filter(|((_, a), (_, b))| *a != NodeStatus::Idle && *b == NodeStatus::Idle)
                .map(|((name, _), _)| name.as_str())
                .collect();
            if !done.is_empty() {
                let _ = writeln!(s, "   done since phase {}: {}", i, done.join(", "));
            }
        }
    }
    if p.tasks.is_empty() {
        s.push_str("   active tasks: none\n");
    } else {
        let _ = writeln!(
            s,
            "   {:<24} {:>8} {:<12} {:>10}",
            "task", "priority", "type", "‖e‖"
        );
        for t in &p.tasks {
            let _ = writeln!(
                s,
                "   {:<24} {:>8} {:<12} {:>10.4}",
                t.label, t.priority, t.kind, t.error
            );
        }
    }
    s
}

/// The errors plot of a run; see [`crate::plot`].
pub use crate::plot::errors_svg;
