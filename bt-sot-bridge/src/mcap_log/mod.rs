//! A run recorded as MCAP, for Foxglove, Rerun, `ros2 bag` and `sotbt replay`.
//!
//! ROS 2 messages as CDR with their `.msg` definitions (profile `ros2`, so that every ROS 2
//! tool reads the file), and JSON for what has no ROS 2 type. The JSON channels have no
//! schema record (MCAP allows that for JSON), because rosbags, and with it the tools built
//! on it, refuses a whole file that holds a `jsonschema` one; their JSON schema is in the
//! channel's metadata under `json_schema`. The scene is a ROS 2 `MarkerArray` rather than
//! `foxglove.SceneUpdate` for the same reason (Foxglove's 3D panel and RViz both draw it):
//!
//! | topic | type | what |
//! |---|---|---|
//! | `/robot_description` | `std_msgs/msg/String` | the URDF, once |
//! | `/tf` | `tf2_msgs/msg/TFMessage` | every link in `world` |
//! | `/joint_states` | `sensor_msgs/msg/JointState` | measured positions |
//! | `/joint_commands` | `sensor_msgs/msg/JointState` | the commanded velocities |
//! | `/cube/pose` | `geometry_msgs/msg/PoseStamped` | the cube's true pose (physics world) |
//! | `/cube/estimate` | `geometry_msgs/msg/PoseWithCovarianceStamped` | the camera's, per frame |
//! | `/sot/tasks` | JSON `sot_bt.Tasks` | per active task: name, priority, type, ‖e‖, goal |
//! | `/bt/tree` | JSON | the instantiated tree's XML (as a `.btlog`'s header), once |
//! | `/bt/transitions` | JSON `sot_bt.BtTransition` | node uid, path, status, time |
//! | `/scene` | `visualization_msgs/msg/MarkerArray` | table, ramp, cube and estimate, goals (axes), constraint planes |
//!
//! Times are the run's clock (simulated time in lockstep) as log time and header stamps. The
//! file is written as the run goes, in chunks closed at least every [`FLUSH_PERIOD`] of wall
//! time and every [`CHUNK_RUN_TIME_S`] of run time: a killed run leaves every closed chunk readable (a streaming reader reads up to the
//! cut; `mcap recover` rewrites it whole).

pub mod replay;
mod robot;
mod schemas;
mod urdf_tf;

pub use robot::{Outcome, RecordingRobot};
pub use urdf_tf::{UrdfTf, UrdfTfError};

use std::collections::BTreeMap;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use nalgebra::{Isometry3, UnitQuaternion, Vector3};
use serde_json::{Value, json};
use sot_core::driver::ObjectEstimate;
use sot_zenoh::cdr::{
    Header, JointState, Marker, MarkerArray, Message as _, PoseStamped, PoseWithCovarianceStamped,
    StringMsg, TfMessage, Time, TransformStamped,
};

/// How often a chunk is closed and written out at the latest (wall time).
pub const FLUSH_PERIOD: std::time::Duration = std::time::Duration::from_millis(250);

/// How much run time a chunk spans at most: a fast lockstep run, killed, loses at most this
/// much of the end.
pub const CHUNK_RUN_TIME_S: f64 = 1.0;

/// The frame every pose is in.
pub const WORLD: &str = "world";

/// The physics world behind a driver, if it is one: where a recording finds the cube's true
/// pose and the scene.
pub fn sim_world(robot: &dyn sot_core::driver::RobotInterface) -> Option<&sot_sim::SimWorld> {
    robot
        .as_any()
        .and_then(|a| a.downcast_ref::<sot_sim::SimWorld>())
}

/// The Panda's URDF and the link its model's chain ends at, as [`McapSetup::new`] takes them.
pub fn panda_urdf() -> Option<(String, Option<String>)> {
    Some((sot_panda::URDF.to_owned(), Some("panda_tcp".to_owned())))
}

/// The fixed scene, for the viewer: what the physics world holds besides the robot.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct SceneShapes {
    /// The table top: centre of the box and its full size, m.
    pub table: Option<([f64; 3], [f64; 3])>,
    /// The ramp's surface as triangles: vertices (world frame) and indices.
    pub ramp: Option<sot_sim::world::TriangleMesh>,
    /// The cube's edge, m.
    pub cube_size: Option<f64>,
}

/// What the file describes, known before the first cycle.
pub struct McapSetup {
    /// The robot model the controller drives.
    pub model: std::sync::Arc<dyn sot_core::RobotModel>,
    /// The robot's URDF, when it has one: `/robot_description`, and `/tf` for every link.
    /// Without it `/tf` holds the model's frames.
    pub urdf: Option<String>,
    /// The URDF link where the model's chain ends (its joints take the model's positions).
    pub tip: Option<String>,
    /// Joint names for `/joint_states` (the URDF's movable joints on the chain, or
    /// `joint1`…).
    pub joint_names: Vec<String>,
    /// The scene.
    pub scene: SceneShapes,
    /// Free-form facts about the run (tree file, seed, robot), as an MCAP metadata record
    /// named `run`.
    pub metadata: BTreeMap<String, String>,
}

/// One control cycle's state.
#[derive(Debug, Clone, Copy)]
pub struct StateSample<'a> {
    /// Run time, s.
    pub t: f64,
    /// Measured joint positions.
    pub q: &'a [f64],
    /// The commanded joint velocities.
    pub qdot: Option<&'a [f64]>,
    /// The gripper's opening, m.
    pub gripper_width: Option<f64>,
    /// The cube's true pose (a simulated world knows it).
    pub cube: Option<Isometry3<f64>>,
    /// The tracker's latest estimate of the cube.
    pub estimate: Option<ObjectEstimate>,
}

/// One active task after a cycle.
#[derive(Debug, Clone, Copy)]
pub struct TaskRecord<'a> {
    /// The node that set it.
    pub name: &'a str,
    /// Priority, 1 = highest.
    pub priority: u32,
    /// Task type.
    pub kind: &'a str,
    /// ‖e‖ after the solve.
    pub error: f64,
    /// Whether it is an inequality.
    pub constraint: bool,
    /// A constraint's margin; NaN when none.
    pub margin: f64,
    /// Its parameters (goal, plane), when known.
    pub spec: Option<&'a crate::spec::TaskSpec>,
}

struct Channels {
    description: u16,
    tf: u16,
    joints: u16,
    commands: u16,
    cube: u16,
    estimate: u16,
    tasks: u16,
    bt: u16,
    tree: u16,
    scene: u16,
}

/// The recording of a run: one [`state`](Self::state) and [`tasks`](Self::tasks) per
/// sample, [`transition`](Self::transition) per status change, then
/// [`finish`](Self::finish).
///
/// ```
/// use std::sync::Arc;
/// use bt_sot_bridge::mcap_log::{McapLog, McapSetup, StateSample, replay};
/// let path = std::env::temp_dir().join(format!("doc-{}.mcap", std::process::id()));
/// let panda = Arc::new(sot_panda::Panda::new());
/// let setup = McapSetup::new(panda, bt_sot_bridge::mcap_log::panda_urdf(), None).unwrap();
/// let mut log = McapLog::create(&path, setup).unwrap();
/// let q = sot_panda::Panda::NEUTRAL;
/// for k in 0..5 {
///     let t = 0.01 * k as f64;
///     log.state(&StateSample { t, q: &q, qdot: None, gripper_width: None, cube: None, estimate: None });
///     log.tasks(t, &[]);
/// }
/// log.finish().unwrap();
/// let data = replay::read(&std::fs::read(&path).unwrap()).unwrap();
/// assert_eq!(data.samples, 5);
/// # std::fs::remove_file(&path).unwrap();
/// ```
pub struct McapLog {
    w: mcap::Writer<BufWriter<std::fs::File>>,
    path: PathBuf,
    ch: Channels,
    seq: u32,
    flushed: std::time::Instant,
    chunk_start: f64,
    failed: Option<String>,
    model: std::sync::Arc<dyn sot_core::RobotModel>,
    tf: Option<UrdfTf>,
    tf_names: Vec<String>,
    joint_names: Vec<String>,
    poses: Vec<Isometry3<f64>>,
    scene: SceneShapes,
    last_estimate: f64,
    last_static: f64,
    last_scene: f64,
    // The goals and planes drawn last, so that the ones that went are deleted.
    drawn: Vec<(&'static str, i32)>,
    task_ids: BTreeMap<String, i32>,
    cube_now: Option<Isometry3<f64>>,
    estimate_now: Option<ObjectEstimate>,
}

fn stamp(t: f64) -> Time {
    let t = t.max(0.0);
    let sec = t.floor();
    Time {
        sec: sec.min(f64::from(i32::MAX)) as i32,
        nanosec: (((t - sec) * 1e9).round() as u32).min(999_999_999),
    }
}

fn nanos(t: f64) -> u64 {
    (t.max(0.0) * 1e9).round() as u64
}

fn header(t: f64) -> Header {
    Header {
        stamp: stamp(t),
        frame_id: WORLD.to_owned(),
    }
}

fn quat_xyzw(q: &UnitQuaternion<f64>) -> [f64; 4] {
    [q.i, q.j, q.k, q.w]
}

fn num(x: f64) -> Value {
    if x.is_finite() { json!(x) } else { Value::Null }
}

/// Where a task's goal is: position and, for a pose, orientation (`w, x, y, z` in the spec).
pub fn task_goal(spec: &crate::spec::TaskSpec) -> Option<([f64; 3], Option<UnitQuaternion<f64>>)> {
    let ps = &spec.params;
    if let Ok(p) = ps.array::<3>("target") {
        return Some((p, None));
    }
    let p = ps.array::<3>("position").ok()?;
    let q = ps
        .array::<4>("orientation")
        .ok()
        .map(|[w, x, y, z]| UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(w, x, y, z)));
    Some((p, q))
}

/// A plane task's normal and offset (`n·p ≥ offset`).
pub fn task_plane(spec: &crate::spec::TaskSpec) -> Option<([f64; 3], f64)> {
    let ps = &spec.params;
    Some((ps.array::<3>("normal").ok()?, ps.number("offset").ok()?))
}

impl McapSetup {
    /// The setup for `model`, with its URDF and the link where its chain ends when it has
    /// one, and the scene of `world` when it is the physics world. Joint names come from
    /// the URDF's chain (`joint1`… without one).
    pub fn new(
        model: std::sync::Arc<dyn sot_core::RobotModel>,
        urdf: Option<(String, Option<String>)>,
        world: Option<&sot_sim::SimWorld>,
    ) -> Result<Self, String> {
        let (urdf, tip) = match urdf {
            Some((u, t)) => (Some(u), t),
            None => (None, None),
        };
        let joint_names = match &urdf {
            Some(u) => UrdfTf::parse(u, tip.as_deref(), model.dof())
                .map_err(|e| e.to_string())?
                .joint_names(),
            None => Vec::new(),
        };
        let scene = match world {
            Some(w) => {
                let sc = w.scene();
                let t = &sc.table;
                SceneShapes {
                    table: Some((
                        [t.center[0], t.center[1], t.top_z - 0.025],
                        [t.size[0], t.size[1], 0.05],
                    )),
                    ramp: w.ramp_mesh(),
                    cube_size: Some(sc.cube.size),
                }
            }
            None => SceneShapes::default(),
        };
        let mut metadata = BTreeMap::new();
        metadata.insert("robot".to_owned(), model.name().to_owned());
        Ok(Self {
            model,
            urdf,
            tip,
            joint_names,
            scene,
            metadata,
        })
    }
}

impl McapLog {
    /// Creates `path` and writes what is known before the run: the schemas and channels,
    /// the URDF, the run's metadata and the fixed scene.
    pub fn create(path: &Path, setup: McapSetup) -> Result<Self, String> {
        let err = |e: &dyn std::fmt::Display| format!("{}: {e}", path.display());
        let tf = match &setup.urdf {
            Some(u) => Some(
                UrdfTf::parse(u, setup.tip.as_deref(), setup.model.dof()).map_err(|e| err(&e))?,
            ),
            None => None,
        };
        let f = std::fs::File::create(path).map_err(|e| err(&e))?;
        let opts = mcap::WriteOptions::new()
            .profile("ros2")
            .library(concat!("sot-bt ", env!("CARGO_PKG_VERSION")))
            .compression(Some(mcap::Compression::Lz4))
            .chunk_size(Some(1 << 20));
        let mut w = opts.create(BufWriter::new(f)).map_err(|e| err(&e))?;
        let no_meta = BTreeMap::new();
        let ros = |w: &mut mcap::Writer<_>, topic: &str, ty: &str, def: String| {
            let s = w.add_schema(ty, "ros2msg", def.as_bytes())?;
            w.add_channel(s, topic, "cdr", &no_meta)
        };
        let description = ros(
            &mut w,
            "/robot_description",
            "std_msgs/msg/String",
            schemas::string(),
        );
        let tf_ch = ros(
            &mut w,
            "/tf",
            "tf2_msgs/msg/TFMessage",
            schemas::tf_message(),
        );
        let joints = ros(
            &mut w,
            "/joint_states",
            "sensor_msgs/msg/JointState",
            schemas::joint_state(),
        );
        let commands = ros(
            &mut w,
            "/joint_commands",
            "sensor_msgs/msg/JointState",
            schemas::joint_state(),
        );
        let cube = ros(
            &mut w,
            "/cube/pose",
            "geometry_msgs/msg/PoseStamped",
            schemas::pose_stamped(),
        );
        let estimate = ros(
            &mut w,
            "/cube/estimate",
            "geometry_msgs/msg/PoseWithCovarianceStamped",
            schemas::pose_with_covariance_stamped(),
        );
        // Schemaless JSON (valid MCAP for `json`): a `jsonschema` schema record makes
        // rosbags refuse the whole file, so the JSON schema rides in the channel's metadata.
        let js = |w: &mut mcap::Writer<_>, topic: &str, def: String| {
            let meta = BTreeMap::from([("json_schema".to_owned(), def)]);
            w.add_channel(0, topic, "json", &meta)
        };
        let tasks = js(&mut w, "/sot/tasks", schemas::tasks());
        let bt = js(&mut w, "/bt/transitions", schemas::transition());
        let tree = js(&mut w, "/bt/tree", schemas::tree());
        let scene = ros(
            &mut w,
            "/scene",
            "visualization_msgs/msg/MarkerArray",
            schemas::marker_array(),
        );
        let ch = Channels {
            description: description.map_err(|e| err(&e))?,
            tf: tf_ch.map_err(|e| err(&e))?,
            joints: joints.map_err(|e| err(&e))?,
            commands: commands.map_err(|e| err(&e))?,
            cube: cube.map_err(|e| err(&e))?,
            estimate: estimate.map_err(|e| err(&e))?,
            tasks: tasks.map_err(|e| err(&e))?,
            bt: bt.map_err(|e| err(&e))?,
            tree: tree.map_err(|e| err(&e))?,
            scene: scene.map_err(|e| err(&e))?,
        };
        w.write_metadata(&mcap::records::Metadata {
            name: "run".into(),
            metadata: setup.metadata.clone(),
        })
        .map_err(|e| err(&e))?;
        let model = setup.model.clone();
        let tf_names = match &tf {
            Some(tf) => tf.names().map(str::to_owned).collect(),
            None => (0..model.frame_count())
                .filter_map(|i| model.frame_name(i).map(str::to_owned))
                .collect(),
        };
        let mut log = Self {
            w,
            path: path.to_owned(),
            ch,
            seq: 0,
            flushed: std::time::Instant::now(),
            chunk_start: 0.0,
            failed: None,
            model,
            tf,
            tf_names,
            joint_names: setup.joint_names,
            poses: Vec::new(),
            scene: setup.scene,
            last_estimate: f64::NEG_INFINITY,
            last_static: f64::NEG_INFINITY,
            last_scene: f64::NEG_INFINITY,
            drawn: Vec::new(),
            task_ids: BTreeMap::new(),
            cube_now: None,
            estimate_now: None,
        };
        if let Some(u) = &setup.urdf {
            let m = StringMsg { data: u.clone() }.to_cdr();
            log.put(log.ch.description, 0.0, &m);
        }
        // The header, the schemas and the URDF are on disk before the first cycle.
        log.flush();
        log.failed.take().map_or(Ok(log), Err)
    }

    fn put(&mut self, channel: u16, t: f64, data: &[u8]) {
        if self.failed.is_some() {
            return;
        }
        self.seq = self.seq.wrapping_add(1);
        let h = mcap::records::MessageHeader {
            channel_id: channel,
            sequence: self.seq,
            log_time: nanos(t),
            publish_time: nanos(t),
        };
        if let Err(e) = self.w.write_to_known_channel(&h, data) {
            self.failed = Some(e.to_string());
        }
    }

    fn put_json(&mut self, channel: u16, t: f64, v: &Value) {
        let bytes = v.to_string().into_bytes();
        self.put(channel, t, &bytes);
    }

    fn flush(&mut self) {
        if self.failed.is_none()
            && let Err(e) = self.w.flush()
        {
            self.failed = Some(e.to_string());
        }
        self.flushed = std::time::Instant::now();
    }

    fn maybe_flush(&mut self, t: f64) {
        if self.flushed.elapsed() >= FLUSH_PERIOD || t - self.chunk_start >= CHUNK_RUN_TIME_S {
            self.flush();
            self.chunk_start = t;
        }
    }

    /// The robot's and the cube's state after a cycle: `/joint_states`, `/joint_commands`,
    /// `/tf`, `/cube/pose`, `/cube/estimate` (when the estimate is new).
    pub fn state(&mut self, s: &StateSample<'_>) {
        let names: Vec<String> = (0..s.q.len())
            .map(|i| {
                self.joint_names
                    .get(i)
                    .cloned()
                    .unwrap_or_else(|| format!("joint{}", i + 1))
            })
            .collect();
        let js = JointState {
            header: header(s.t),
            name: names.clone(),
            position: s.q.to_vec(),
            velocity: Vec::new(),
            effort: Vec::new(),
        };
        self.put(self.ch.joints, s.t, &js.to_cdr());
        if let Some(qd) = s.qdot {
            let js = JointState {
                header: header(s.t),
                name: names,
                position: Vec::new(),
                velocity: qd.to_vec(),
                effort: Vec::new(),
            };
            self.put(self.ch.commands, s.t, &js.to_cdr());
        }
        let mut poses = std::mem::take(&mut self.poses);
        match &self.tf {
            Some(tf) => tf.poses(s.q, s.gripper_width, &mut poses),
            None => {
                poses.clear();
                for i in 0..self.model.frame_count() {
                    let mut p = Isometry3::identity();
                    if self.model.frame_kinematics(s.q, i, &mut p, None).is_err() {
                        p = Isometry3::identity();
                    }
                    poses.push(p);
                }
            }
        }
        let tf = TfMessage {
            transforms: poses
                .iter()
                .zip(&self.tf_names)
                .map(|(p, n)| TransformStamped {
                    header: header(s.t),
                    child_frame_id: n.clone(),
                    translation: p.translation.vector.into(),
                    rotation: quat_xyzw(&p.rotation),
                })
                .collect(),
        };
        self.poses = poses;
        self.put(self.ch.tf, s.t, &tf.to_cdr());
        if let Some(c) = &s.cube {
            let m = PoseStamped {
                header: header(s.t),
                position: c.translation.vector.into(),
                orientation: quat_xyzw(&c.rotation),
            };
            self.put(self.ch.cube, s.t, &m.to_cdr());
        }
        self.cube_now = s.cube;
        if let Some(e) = &s.estimate
            && e.stamp != self.last_estimate
        {
            self.last_estimate = e.stamp;
            let [w, x, y, z] = e.orientation;
            let mut cov = [0.0; 36];
            match e.position_covariance {
                Some([xx, xy, xz, yy, yz, zz]) => {
                    for (r, c, v) in [
                        (0, 0, xx),
                        (0, 1, xy),
                        (0, 2, xz),
                        (1, 0, xy),
                        (1, 1, yy),
                        (1, 2, yz),
                        (2, 0, xz),
                        (2, 1, yz),
                        (2, 2, zz),
                    ] {
                        cov[r * 6 + c] = v;
                    }
                    // Orientation unknown: REP 145's convention for a value not given.
                    for i in 3..6 {
                        cov[i * 6 + i] = -1.0;
                    }
                }
                // No covariance at all: the first element −1 says so (REP 145).
                None => cov[0] = -1.0,
            }
            let m = PoseWithCovarianceStamped {
                header: header(e.stamp),
                position: e.position,
                orientation: [x, y, z, w],
                covariance: cov,
            };
            self.put(self.ch.estimate, s.t, &m.to_cdr());
        }
        if s.estimate.is_some() {
            self.estimate_now = s.estimate;
        }
        self.maybe_flush(s.t);
    }

    /// The active tasks after a cycle (`/sot/tasks`), and, at 20 Hz, the scene with their
    /// goals and planes (`/scene`).
    pub fn tasks(&mut self, t: f64, tasks: &[TaskRecord<'_>]) {
        let rows: Vec<Value> = tasks
            .iter()
            .map(|k| {
                let goal = k
                    .spec
                    .and_then(task_goal)
                    .map(|(p, q)| json!({"position": p, "orientation": q.map(|q| quat_xyzw(&q))}));
                let plane = k
                    .spec
                    .and_then(task_plane)
                    .map(|(n, o)| json!({"normal": n, "offset": o}));
                let frame = k
                    .spec
                    .and_then(|s| s.params.text("frame").ok())
                    .map(str::to_owned);
                json!({
                    "name": k.name, "priority": k.priority, "type": k.kind,
                    "error": num(k.error), "constraint": k.constraint, "margin": num(k.margin),
                    "frame": frame, "goal": goal, "plane": plane
                })
            })
            .collect();
        self.put_json(self.ch.tasks, t, &json!({"t": t, "tasks": rows}));
        if t - self.last_scene >= 0.05 {
            self.last_scene = t;
            self.scene_update(t, tasks);
        }
        self.maybe_flush(t);
    }

    fn marker(&self, t: f64, ns: &str, id: i32, kind: i32, pose: &Isometry3<f64>) -> Marker {
        Marker {
            header: header(t),
            ns: ns.to_owned(),
            id,
            kind,
            position: pose.translation.vector.into(),
            orientation: quat_xyzw(&pose.rotation),
            ..Marker::default()
        }
    }

    /// The id of the marker drawn for task `name` (stable over the run).
    fn task_id(&mut self, name: &str) -> i32 {
        let n = self.task_ids.len() as i32;
        *self.task_ids.entry(name.to_owned()).or_insert(n)
    }

    fn scene_update(&mut self, t: f64, tasks: &[TaskRecord<'_>]) {
        let mut markers = Vec::new();
        // The fixed scene once a second: a viewer that seeks finds it near any time.
        if t - self.last_static >= 1.0 {
            self.last_static = t;
            if let Some((c, size)) = self.scene.table {
                let mut m = self.marker(
                    t,
                    "scene",
                    0,
                    Marker::CUBE,
                    &Isometry3::translation(c[0], c[1], c[2]),
                );
                m.scale = size;
                m.color = [0.91, 0.86, 0.78, 1.0];
                markers.push(m);
            }
            if let Some((v, idx)) = &self.scene.ramp {
                let mut m =
                    self.marker(t, "scene", 1, Marker::TRIANGLE_LIST, &Isometry3::identity());
                m.scale = [1.0; 3];
                m.points = idx
                    .iter()
                    .flatten()
                    .filter_map(|&i| v.get(i as usize).copied())
                    .collect();
                m.color = [0.79, 0.84, 0.91, 1.0];
                markers.push(m);
            }
        }
        let size = self.scene.cube_size.unwrap_or(0.04);
        if let Some(c) = self.cube_now {
            let mut m = self.marker(t, "cube", 0, Marker::CUBE, &c);
            m.scale = [size; 3];
            m.color = [0.94, 0.63, 0.13, 1.0];
            markers.push(m);
        }
        if let Some(e) = self.estimate_now {
            let [w, x, y, z] = e.orientation;
            let pose = Isometry3::from_parts(
                nalgebra::Translation3::from(Vector3::from(e.position)),
                UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(w, x, y, z)),
            );
            let mut m = self.marker(t, "cube", 1, Marker::CUBE, &pose);
            m.scale = [size; 3];
            m.color = [0.13, 0.5, 0.82, 0.45];
            markers.push(m);
        }
        let mut drawn = Vec::new();
        for k in tasks {
            let Some(spec) = k.spec else { continue };
            let id = self.task_id(k.name);
            if let Some((p, q)) = task_goal(spec) {
                match q {
                    // Axes, 10 cm: x red, y green, z blue (an arrow points along its x).
                    Some(q) => {
                        for (axis, r, colour) in [
                            (0, UnitQuaternion::identity(), [0.9, 0.1, 0.1, 1.0]),
                            (
                                1,
                                UnitQuaternion::from_euler_angles(
                                    0.0,
                                    0.0,
                                    std::f64::consts::FRAC_PI_2,
                                ),
                                [0.1, 0.8, 0.1, 1.0],
                            ),
                            (
                                2,
                                UnitQuaternion::from_euler_angles(
                                    0.0,
                                    -std::f64::consts::FRAC_PI_2,
                                    0.0,
                                ),
                                [0.1, 0.3, 0.9, 1.0],
                            ),
                        ] {
                            let pose = Isometry3::from_parts(
                                nalgebra::Translation3::from(Vector3::from(p)),
                                q * r,
                            );
                            let mut m = self.marker(t, "goal", id * 3 + axis, Marker::ARROW, &pose);
                            m.scale = [0.1, 0.006, 0.014];
                            m.color = colour;
                            m.text = k.name.to_owned();
                            drawn.push(("goal", id * 3 + axis));
                            markers.push(m);
                        }
                    }
                    None => {
                        let mut m = self.marker(
                            t,
                            "goal",
                            id * 3,
                            Marker::SPHERE,
                            &Isometry3::translation(p[0], p[1], p[2]),
                        );
                        m.scale = [0.02; 3];
                        m.color = [0.2, 0.8, 0.3, 0.8];
                        m.text = k.name.to_owned();
                        drawn.push(("goal", id * 3));
                        markers.push(m);
                    }
                }
            } else if let Some((n, offset)) = task_plane(spec) {
                let n = Vector3::from(n);
                let Some(u) = nalgebra::Unit::try_new(n, 1e-12) else {
                    continue;
                };
                // A 1 m square, 4 mm thick, just behind the bound (n·p = offset).
                let centre = u.into_inner() * (offset / n.norm() - 0.002);
                let rot =
                    UnitQuaternion::rotation_between(&Vector3::z(), &u).unwrap_or_else(|| {
                        UnitQuaternion::from_euler_angles(std::f64::consts::PI, 0.0, 0.0)
                    });
                let pose = Isometry3::from_parts(nalgebra::Translation3::from(centre), rot);
                let mut m = self.marker(t, "plane", id, Marker::CUBE, &pose);
                m.scale = [1.0, 1.0, 0.004];
                m.color = [0.85, 0.2, 0.2, 0.25];
                m.text = k.name.to_owned();
                drawn.push(("plane", id));
                markers.push(m);
            }
        }
        for (ns, id) in std::mem::take(&mut self.drawn) {
            if !drawn.contains(&(ns, id)) {
                let mut m = self.marker(t, ns, id, Marker::CUBE, &Isometry3::identity());
                m.action = Marker::DELETE;
                markers.push(m);
            }
        }
        self.drawn = drawn;
        let bytes = MarkerArray { markers }.to_cdr();
        self.put(self.ch.scene, t, &bytes);
    }

    /// The tree as instantiated (`/bt/tree`, once, at `t`): the XML a `.btlog` starts with,
    /// every node with its `_uid`.
    pub fn tree(&mut self, t: f64, instance_xml: &str) {
        self.put_json(self.ch.tree, t, &json!({"xml": instance_xml}));
    }

    /// A node's status changed (`/bt/transitions`).
    pub fn transition(
        &mut self,
        t: f64,
        uid: u32,
        path: &str,
        name: &str,
        prev: bt_core::NodeStatus,
        status: bt_core::NodeStatus,
    ) {
        let v = json!({"t": t, "uid": uid, "path": path, "name": name,
            "prev": prev.to_string(), "status": status.to_string()});
        self.put_json(self.ch.bt, t, &v);
        self.maybe_flush(t);
    }

    /// Closes the file (summary, indexes, footer); the first error of the run, if any,
    /// naming the file.
    pub fn finish(mut self) -> Result<PathBuf, String> {
        if self.failed.is_none()
            && let Err(e) = self.w.finish()
        {
            self.failed = Some(e.to_string());
        }
        match self.failed.take() {
            Some(e) => Err(format!("{}: {e}", self.path.display())),
            None => Ok(self.path.clone()),
        }
    }

    /// The file being written.
    pub fn path(&self) -> &Path {
        &self.path
    }
}
