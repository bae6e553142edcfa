//! The paper's experiment on the physics world: pick a cube, place it at the foot of the ramp,
//! push it up onto the platform (`examples/pick-place-push/tree.xml`), under three protocols:
//!
//! - **robustness**: the five fixed start positions, ten trials each;
//! - **local** disturbance: while the arm approaches the cube, the cube is moved 3–10 cm on
//!   the table (the SoT goal follows the camera's estimate);
//! - **global** disturbance: during the push, the cube is moved from the ramp to a random free
//!   place on the table ("cube in front" fails, the BT starts again from Pick).
//!
//! A trial succeeds when the tree returns SUCCESS with the cube resting on the platform within
//! the time limit. It fails on a collision of a robot link other than the fingers with the
//! table or the ramp (over [`COLLISION_N`]), on the cube leaving the table, or at the time
//! limit. Each failure gets a cause: perception, slip, collision, cube fell, timeout.

use std::collections::HashMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::time::Instant;

use bt_core::NodeStatus;
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use sot_core::RobotModel;
use sot_panda::Panda;
use sot_sim::scene::CameraModel;
use sot_sim::{Scene, SimWorld};

use crate::example::{CycleSample, Session};
use crate::stats::Rng;

/// The experiment's tree, embedded.
pub const PICK_PLACE_PUSH: &str = include_str!("../../examples/pick-place-push/tree.xml");

/// A contact force above this (N) between a robot link other than the fingers and the table,
/// the ramp or the cube is a collision (the cube weighs 0.49 N; a finger may touch anything).
pub const COLLISION_N: f64 = 5.0;

/// A joint whose motor stays at its torque limit this long (s) without a break is pushing
/// against something it cannot move: a failure.
pub const TORQUE_LIMIT_S: f64 = 1.0;

/// While the cube is placed, a support force above this (N) on the held cube, in three checks
/// 10 ms apart, is a strike (the arm presses it into the table or the ramp: 10× its weight).
pub const PLACE_STRIKE_N: f64 = 5.0;

/// While the cube is placed, the held cube coming down faster than this (m/s) within 5 mm of
/// the table is a strike (a careful placing arrives at a few cm/s).
pub const PLACE_STRIKE_M_S: f64 = 0.1;

/// While the cube is placed, falling faster than this (m/s) after it left the fingers is a
/// drop (a free fall of 13 mm: a robot that releases a cube a few mm above the table places
/// it; one that lets it fall from higher drops it).
pub const PLACE_DROP_M_S: f64 = 0.5;

/// The cube is at rest when it moves slower than this (m/s).
pub const REST_M_S: f64 = 0.01;

/// Which protocol a trial follows.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Protocol {
    /// Fixed start positions, no disturbance.
    Robustness,
    /// The cube moved 3–10 cm while the arm reaches for it or while the fingers close.
    Local,
    /// The cube carried anywhere free on the table during the grasp, the transport or the push.
    Global,
}

impl Protocol {
    /// Its name on the command line and in the files.
    pub fn name(self) -> &'static str {
        match self {
            Self::Robustness => "robustness",
            Self::Local => "local",
            Self::Global => "global",
        }
    }
}

/// Why a trial failed, judged from the physics world's true state.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Cause {
    /// The tree gave up on goals that follow the camera (the estimate never settled, or lost
    /// the cube), or the grasp was placed from an estimate far from the truth.
    Perception,
    /// The cube left the closed fingers.
    Slip,
    /// A robot link other than the fingers touched the table, the ramp or the cube above
    /// [`COLLISION_N`].
    Collision,
    /// The cube was struck against the table or the ramp, or dropped, while it was placed.
    PlaceStrike,
    /// The cube fell off the ramp or the platform, or off the table.
    CubeFell,
    /// A joint stayed at its torque limit longer than [`TORQUE_LIMIT_S`].
    TorqueLimit,
    /// The tree ended in SUCCESS but the cube is not at rest on the platform, inside its
    /// footprint (the tree was wrong about the world).
    FalseSuccess,
    /// The tree gave up (its last branch ran out of attempts) with none of the above.
    GaveUp,
    /// The trial's time limit.
    Timeout,
}

impl Cause {
    /// Every cause.
    pub const ALL: [Cause; 9] = [
        Self::Perception,
        Self::Slip,
        Self::Collision,
        Self::PlaceStrike,
        Self::CubeFell,
        Self::TorqueLimit,
        Self::FalseSuccess,
        Self::GaveUp,
        Self::Timeout,
    ];

    /// The cause named `name` in the files.
    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|c| c.name() == name)
    }

    /// Its name in the files.
    pub fn name(self) -> &'static str {
        match self {
            Self::Perception => "perception",
            Self::Slip => "slip",
            Self::Collision => "collision",
            Self::PlaceStrike => "place_strike",
            Self::CubeFell => "cube_fell",
            Self::TorqueLimit => "torque_limit",
            Self::FalseSuccess => "false_success",
            Self::GaveUp => "gave_up",
            Self::Timeout => "timeout",
        }
    }
}

/// One trial to run.
#[derive(Debug, Clone, PartialEq)]
pub struct TrialSpec {
    /// The protocol.
    pub protocol: Protocol,
    /// Index of the scene's start position (0-based).
    pub position: usize,
    /// The trial's seed (camera noise and bias, disturbance times and places).
    pub seed: u64,
    /// The world (its start positions, its camera).
    pub scene: Arc<Scene>,
    /// The scene's name in tables and files (`embedded`, a file, a variant).
    pub scene_name: String,
    /// The camera's noise model.
    pub camera: CameraModel,
    /// Perception noise: the realistic model's axial σ at its reference depth, or the ideal
    /// model's σ per axis (m). `None`: the scene's.
    pub noise_m: Option<f64>,
    /// The realistic model's per-trial bias σ, lateral and axial alike (m). `None`: the
    /// scene's.
    pub bias_sigma_m: Option<f64>,
    /// A fixed error added to every estimate (m): to test what a biased tracker does.
    pub bias_m: [f64; 3],
    /// Whether the camera's estimates are filtered (the scene's `perception.filter`).
    pub filter: bool,
    /// Where the global disturbance may put the cube: `[x_min, x_max, y_min, y_max]` (m).
    /// `None`: anywhere free on the table within the arm's reach.
    pub disturbance_region: Option<[f64; 4]>,
    /// BT rate (Hz).
    pub bt_hz: f64,
    /// SoT rate (Hz); the physics step stays 1 ms.
    pub sot_hz: f64,
    /// Time limit, simulated seconds.
    pub time_limit: f64,
    /// Record a [`TimelineRow`] every 0.1 s of simulated time (`sotbt experiment --trial`).
    pub trace: bool,
}

impl TrialSpec {
    /// A trial of `protocol` from start `position` with `seed`, on the embedded scene.
    pub fn new(protocol: Protocol, position: usize, seed: u64) -> Self {
        Self::on(
            Arc::new(Scene::embedded()),
            "embedded",
            protocol,
            position,
            seed,
        )
    }
    /// A trial on `scene`.
    pub fn on(
        scene: Arc<Scene>,
        scene_name: &str,
        protocol: Protocol,
        position: usize,
        seed: u64,
    ) -> Self {
        Self {
            protocol,
            position,
            seed,
            camera: scene.camera.model,
            filter: scene.perception.filter,
            scene,
            scene_name: scene_name.to_owned(),
            noise_m: None,
            bias_sigma_m: None,
            bias_m: [0.0; 3],
            disturbance_region: None,
            bt_hz: 100.0,
            sot_hz: 1000.0,
            time_limit: 90.0,
            trace: false,
        }
    }
    /// The scene this trial runs on: the start position, the camera's model, noise and
    /// bias, and the filter applied.
    pub fn world_scene(&self) -> Result<Scene, String> {
        let mut scene = (*self.scene).clone();
        let start = *scene
            .cube
            .start_positions
            .get(self.position)
            .ok_or_else(|| format!("no start position {}", self.position + 1))?;
        scene.cube.start = start;
        let cam = &mut scene.camera;
        cam.model = self.camera;
        match self.camera {
            CameraModel::Ideal => {
                if let Some(n) = self.noise_m {
                    let base = cam.position_sigma_m;
                    let ratio = if base > 0.0 { n / base } else { 0.0 };
                    cam.orientation_sigma_rad *= ratio;
                    if n == 0.0 {
                        cam.outlier_probability = 0.0;
                    }
                    cam.position_sigma_m = n;
                }
            }
            CameraModel::Realistic => {
                if let Some(n) = self.noise_m {
                    if n == 0.0 {
                        // Noise-free truth: no noise, bursts, dropouts or jitter either.
                        let bias = cam.realistic.bias_sigma_m;
                        cam.realistic = sot_sim::scene::RealisticCamera::noiseless();
                        if self.bias_sigma_m.is_none() {
                            cam.realistic.bias_sigma_m = [0.0; 2];
                        } else {
                            cam.realistic.bias_sigma_m = bias;
                        }
                    } else {
                        cam.realistic.scale_to(n);
                    }
                }
                if let Some(b) = self.bias_sigma_m {
                    cam.realistic.bias_sigma_m = [b, b];
                }
            }
        }
        for i in 0..3 {
            cam.bias_m[i] += self.bias_m[i];
        }
        scene.perception.filter = self.filter;
        scene
            .check()
            .map_err(|(f, m)| format!("{}: {f}: {m}", self.scene_name))?;
        Ok(scene)
    }
}

/// A disturbance that was applied: a hand carried the cube.
#[derive(Debug, Clone, PartialEq)]
pub struct Disturbance {
    /// When it started (s).
    pub t: f64,
    /// How long the carry took (s).
    pub duration: f64,
    /// The node that was running then (the phase it disturbed).
    pub during: String,
    /// Where the cube was.
    pub from: [f64; 3],
    /// Where it was put.
    pub to: [f64; 3],
}

/// A moment of the trial, for the storyboard.
#[derive(Debug, Clone)]
pub struct Snapshot {
    /// What happened.
    pub label: String,
    /// When (s).
    pub t: f64,
    /// The arm's joints.
    pub q: [f64; 7],
    /// The gripper's opening (m).
    pub width: f64,
    /// The cube's pose.
    pub cube: Isometry3<f64>,
    /// The camera's estimate then (what the tree saw), with its σ (m) if it has one.
    pub estimate: Option<([f64; 3], Option<f64>)>,
    /// The goal the arm was sent to then, if one was running.
    pub goal: Option<[f64; 3]>,
    /// The attempt (1 = first).
    pub attempt: u32,
    /// The tasks on the stack then.
    pub tasks: Vec<String>,
    /// The last leaf that had failed by then.
    pub failed: Option<String>,
    /// Where the cube was before a disturbance (for its arrow).
    pub moved_from: Option<[f64; 3]>,
}

/// What a trial did.
#[derive(Debug, Clone)]
pub struct TrialResult {
    /// What was run.
    pub spec: TrialSpec,
    /// The physics world's verdict: the tree ended in SUCCESS, no failure happened, and the
    /// cube is at rest on the platform, inside its footprint.
    pub success: bool,
    /// Whether the tree ended in SUCCESS (its own claim).
    pub tree_success: bool,
    /// Attempts the BT made (1 = first try).
    pub attempts: u32,
    /// Why it failed.
    pub cause: Option<Cause>,
    /// The attempt in which the failure happened.
    pub failed_attempt: Option<u32>,
    /// The branch (`Pick`, `Place`, `Push`, or the final check) whose failure ended the
    /// trial, or in which it was running when the trial was stopped.
    pub branch: Option<String>,
    /// Simulated duration (s).
    pub duration: f64,
    /// BT ticks per simulated second.
    pub bt_rate: f64,
    /// Control cycles per simulated second.
    pub sot_rate: f64,
    /// The disturbance, if one was applied.
    pub disturbance: Option<Disturbance>,
    /// The grasp goal ({pre_grasp}) as last set, and the cube's true position then.
    pub grasp_goal: Option<([f64; 3], [f64; 3])>,
    /// Largest distance between the estimate and the truth at a grasp (m).
    pub grasp_estimate_error: f64,
    /// The last leaf node (a goal, a condition, a gripper action) that returned FAILURE; in a
    /// trial that succeeded after a retry, what made the earlier attempt fail.
    pub failed_node: Option<String>,
    /// The cube's true pose at the end: x, y, z (m), yaw (rad).
    pub cube_end: [f64; 4],
    /// The largest contact force between a non-finger link and the table, ramp or cube (N).
    pub max_link_force: f64,
    /// The longest time a joint stayed at its torque limit (s).
    pub max_saturation_s: f64,
    /// Key moments.
    pub snapshots: Vec<Snapshot>,
    /// The trial every 0.1 s, when [`TrialSpec::trace`] is set (empty otherwise).
    pub timeline: Vec<TimelineRow>,
    /// Wall time (s).
    pub wall_s: f64,
}

/// The state of a traced trial at one moment: what the world did beside what the tree saw.
#[derive(Debug, Clone)]
pub struct TimelineRow {
    /// Simulated time (s).
    pub t: f64,
    /// The attempt (1 = first).
    pub attempt: u32,
    /// The cube's true position (m).
    pub cube: [f64; 3],
    /// The filtered estimate on the blackboard, if there is one (m).
    pub estimate: Option<[f64; 3]>,
    /// The estimate's σ (m), if the filter publishes it.
    pub sigma: Option<f64>,
    /// The hand's tool point (m).
    pub tcp: [f64; 3],
    /// The gripper's opening (m).
    pub width: f64,
    /// The arm's joints (rad).
    pub q: [f64; 7],
    /// Whether a hand (a disturbance) is carrying the cube.
    pub carried: bool,
    /// The leaves (actions and conditions) running then, by name.
    pub running: Vec<String>,
    /// The tasks on the stack then, as `label (p<priority>)`.
    pub tasks: Vec<String>,
}

/// A trial's timeline as CSV (`t,attempt,cube_x,…,running`).
pub fn timeline_csv(rows: &[TimelineRow]) -> String {
    let mut out = String::from(
        "t,attempt,cube_x,cube_y,cube_z,est_x,est_y,est_z,sigma_mm,tcp_x,tcp_y,tcp_z,width_mm,q1,q2,q3,q4,q5,q6,q7,carried,running,tasks\n",
    );
    for r in rows {
        let est = r.estimate.map_or(",,".to_owned(), |e| {
            format!("{:.4},{:.4},{:.4}", e[0], e[1], e[2])
        });
        let _ = writeln!(
            out,
            "{:.2},{},{:.4},{:.4},{:.4},{est},{},{:.4},{:.4},{:.4},{:.1},{},{},\"{}\",\"{}\"",
            r.t,
            r.attempt,
            r.cube[0],
            r.cube[1],
            r.cube[2],
            r.sigma.map_or(String::new(), |s| format!("{:.2}", s * 1e3)),
            r.tcp[0],
            r.tcp[1],
            r.tcp[2],
            r.width * 1e3,
            r.q.map(|v| format!("{v:.3}")).join(","),
            r.carried,
            r.running.join("; ").replace('"', "'"),
            r.tasks.join("; ").replace('"', "'"),
        );
    }
    out
}

fn node_running(s: &Session, name: &str) -> bool {
    s.tree
        .nodes()
        .any(|n| n.name == name && n.status == NodeStatus::Running)
}

/// The tasks on the stack, as `label (p<priority>)` (storyboards and traces).
fn stack_labels(s: &Session) -> Vec<String> {
    s.stack
        .load()
        .tasks
        .iter()
        .map(|t| format!("{} (p{})", t.label, t.priority))
        .collect()
}

fn bb_vec(s: &Session, key: &str) -> Option<Vec<f64>> {
    s.tree
        .blackboards()
        .get_as::<Vec<f64>>(0, key)
        .ok()
        .flatten()
}

fn bb_f64(s: &Session, key: &str) -> Option<f64> {
    s.tree.blackboards().get_as::<f64>(0, key).ok().flatten()
}

fn world(s: &mut Session) -> Result<&mut SimWorld, String> {
    s.robot
        .as_any_mut()
        .and_then(|a| a.downcast_mut::<SimWorld>())
        .ok_or_else(|| "the session's robot is not the physics world".to_owned())
}

/// The scene's geometry as blackboard entries, for trees that build their goals from the
/// scene instead of literals (`examples/pick-place-push/tree.xml`): vectors as `x;y;z`,
/// numbers as doubles, in metres and radians, robot base frame.
///
/// | entry | what |
/// |---|---|
/// | `table_z` | the table top's height |
/// | `cube_size` | the cube's edge |
/// | `ramp_foot` | the middle of the slope's lower edge, on the table |
/// | `ramp_direction` | uphill, horizontal unit vector |
/// | `ramp_angle` | the slope (rad) |
/// | `ramp_length`, `ramp_slope_length` | the slope's length along the table, and along itself |
/// | `ramp_width` | across the slope |
/// | `ramp_top` | the middle of the slope's upper edge (where the platform starts) |
/// | `platform_height`, `platform_length`, `platform_width` | the platform above the table |
/// | `ramp_box_center`, `ramp_box_half_extents`, `ramp_box_rpy` | a box around ramp and platform (for `Distance`) |
pub fn scene_entries(scene: &Scene) -> Vec<(&'static str, bt_core::Value)> {
    use bt_core::Value;
    let v = |p: Vector3<f64>| Value::Str(format!("{};{};{}", p.x, p.y, p.z));
    let r = &scene.ramp;
    let z0 = scene.table.top_z;
    let [dx, dy] = r.dir();
    let dir = Vector3::new(dx, dy, 0.0);
    let foot = Vector3::new(r.foot[0], r.foot[1], z0);
    let h = r.height();
    let top = foot + dir * r.length + Vector3::new(0.0, 0.0, h);
    let along = r.length + r.platform_length;
    let box_center = foot + dir * (along / 2.0) + Vector3::new(0.0, 0.0, h / 2.0);
    vec![
        ("table_z", Value::Double(z0)),
        ("cube_size", Value::Double(scene.cube.size)),
        ("ramp_foot", v(foot)),
        ("ramp_direction", v(dir)),
        ("ramp_angle", Value::Double(r.angle_deg.to_radians())),
        ("ramp_length", Value::Double(r.length)),
        (
            "ramp_slope_length",
            Value::Double(r.length / r.angle_deg.to_radians().cos()),
        ),
        ("ramp_width", Value::Double(r.width)),
        ("ramp_top", v(top)),
        ("platform_height", Value::Double(h)),
        ("platform_length", Value::Double(r.platform_length)),
        ("platform_width", Value::Double(r.width)),
        ("ramp_box_center", v(box_center)),
        (
            "ramp_box_half_extents",
            v(Vector3::new(along / 2.0, r.width / 2.0, h / 2.0)),
        ),
        (
            "ramp_box_rpy",
            v(Vector3::new(0.0, 0.0, r.direction_deg.to_radians())),
        ),
    ]
}

/// Writes [`scene_entries`] to the root blackboard of `tree`.
pub fn write_scene(tree: &bt_core::Tree, scene: &Scene) {
    let mut bbs = tree.blackboards();
    for (k, val) in scene_entries(scene) {
        let _ = bbs.set(0, k, val);
    }
}

/// Finds a free place for the cube among `pick`'s proposals (x, y, yaw), on the table and
/// clear of the ramp, the robot and its base.
fn free_place(
    w: &SimWorld,
    rng: &mut Rng,
    mut pick: impl FnMut(&mut Rng) -> [f64; 3],
) -> Option<Isometry3<f64>> {
    let top = w.scene().table.top_z;
    let h = w.scene().cube.size / 2.0;
    for _ in 0..200 {
        let [x, y, yaw] = pick(rng);
        if w.scene()
            .check_cube_start("disturbance", [x, y, yaw])
            .is_err()
        {
            continue;
        }
        let pose = Isometry3::from_parts(
            Translation3::new(x, y, top + h + 1e-4),
            UnitQuaternion::from_euler_angles(0.0, 0.0, yaw),
        );
        if w.check_cube_free(&pose).is_ok() {
            return Some(pose);
        }
    }
    None
}

/// The default region of the global disturbance: the table less 3 cm at its edges, from
/// 0.30 m to 0.72 m of the robot's base (close to the limit of what it reaches with the tool
/// pointing down).
fn in_default_region(scene: &Scene, x: f64, y: f64) -> bool {
    let r = (x * x + y * y).sqrt();
    let t = &scene.table;
    (0.30..=0.72).contains(&r)
        && (x - t.center[0]).abs() <= t.size[0] / 2.0 - 0.03 - scene.cube.size / 2.0
        && (y - t.center[1]).abs() <= t.size[1] / 2.0 - 0.03 - scene.cube.size / 2.0
}

/// The branch of the paper's tree a node belongs to, from its path.
fn branch_of(path: &str) -> Option<&'static str> {
    ["Pick", "Place", "Push", "Cube On Platform"]
        .into_iter()
        .find(|b| {
            path.split('/')
                .any(|seg| seg == *b || seg.starts_with(&format!("{b}:")))
        })
}

/// The nodes whose running marks a phase a disturbance may hit, and how long after they start
/// it comes (s).
fn disturbance_phase(protocol: Protocol, rng: &mut Rng) -> Option<(&'static str, f64, f64)> {
    match protocol {
        Protocol::Robustness => None,
        Protocol::Local => Some(if rng.unit() < 0.65 {
            ("Above Cube", 0.2, 0.8)
        } else {
            ("Grasp", 0.05, 0.3)
        }),
        Protocol::Global => Some(match (rng.unit() * 3.0) as u32 {
            0 => ("Grasp", 0.05, 0.3),
            1 => ("Above Ramp Foot", 0.3, 1.5),
            _ => ("Slope Top", 0.5, 2.0),
        }),
    }
}

/// The strict rules of a trial, checked on the physics world's true state (every 10 ms in a
/// trial). It remembers what it needs between checks: whether the cube was held, whether it
/// lay on the ramp, how long the held cube has been pressed down.
#[derive(Debug, Clone, Default)]
pub struct Referee {
    held: bool,
    on_ramp: bool,
    pressed: u32,
    /// The cube left closed fingers at some point (a slip).
    pub slipped: bool,
    /// The largest contact force between a non-finger link and the table, ramp or cube (N).
    pub max_link_force: f64,
    /// The longest time a joint stayed at its torque limit, stalled (s).
    pub max_saturation_s: f64,
}

impl Referee {
    /// Checks the world now; `lowering`: the held cube is being put down; `placing`: from
    /// then until the arm has left it. Returns the failure, if one happened.
    pub fn check(&mut self, w: &SimWorld, lowering: bool, placing: bool) -> Option<Cause> {
        let mut cause = None;
        let carrying = w.carry().is_some();
        for c in w.env_contacts().iter().filter(|c| !c.finger) {
            // The hand that carries the cube may push it through the arm: not the arm's
            // doing.
            if carrying && c.other == "cube" {
                continue;
            }
            self.max_link_force = self.max_link_force.max(c.force);
            if c.force > COLLISION_N {
                cause = Some(Cause::Collision);
            }
        }
        let sat = w.saturated_for().iter().fold(0.0f64, |a, b| a.max(*b));
        self.max_saturation_s = self.max_saturation_s.max(sat);
        if sat > TORQUE_LIMIT_S {
            cause = cause.or(Some(Cause::TorqueLimit));
        }
        let sc = w.scene();
        let c = w.cube_pose().translation.vector;
        let tb = &sc.table;
        if c.z < tb.top_z - 0.05
            || (c.x - tb.center[0]).abs() > tb.size[0] / 2.0
            || (c.y - tb.center[1]).abs() > tb.size[1] / 2.0
        {
            cause = cause.or(Some(Cause::CubeFell));
        }
        let in_fingers = w.cube_in_fingers();
        if placing && !carrying {
            let vz = w.cube_velocity().z;
            let gap = c.z - sc.cube.size / 2.0 - tb.top_z;
            if lowering && in_fingers && w.cube_support_force() > PLACE_STRIKE_N {
                self.pressed += 1;
            } else {
                self.pressed = 0;
            }
            if self.pressed >= 3
                || (lowering && in_fingers && gap < 0.005 && vz < -PLACE_STRIKE_M_S)
            {
                cause = cause.or(Some(Cause::PlaceStrike));
            }
            if !in_fingers && vz < -PLACE_DROP_M_S {
                cause = cause.or(Some(Cause::PlaceStrike));
            }
        }
        // Slip: the fingers were closed on the cube, and it is no longer between them.
        let width = sot_core::driver::Gripper::width(w);
        // Closed pads pushing the cube also touch it: only an open-enough grasp holds it.
        if carrying {
            self.held = false;
        } else if in_fingers && width >= 0.03 {
            self.held = true;
        } else if self.held && width < 0.03 {
            self.slipped = true;
            self.held = false;
        } else if width > 0.06 {
            self.held = false;
        }
        // Off the ramp or the platform: it lay up there, and it is on the table again without
        // the hand or the fingers having taken it.
        let ra = &sc.ramp;
        let over = ra.over_ramp(c.x, c.y);
        // Lying on the slope or the platform (not held above it): its centre within 15 mm of
        // where a cube lying there would be.
        let (along, _) = ra.local(c.x, c.y);
        let surface = tb.top_z + along.clamp(0.0, ra.length) * ra.angle_deg.to_radians().tan();
        let lying = over
            && !in_fingers
            && c.z > tb.top_z + 0.03
            && (c.z - surface - sc.cube.size / 2.0).abs() < 0.015;
        if carrying || in_fingers {
            self.on_ramp = false;
        } else if lying {
            self.on_ramp = true;
        } else if self.on_ramp && !over && c.z < tb.top_z + 0.03 {
            cause = cause.or(Some(Cause::CubeFell));
        }
        cause
    }
}

/// The physics world's verdict at the end of a trial: the cube at rest (slower than
/// [`REST_M_S`]), lying flat on the platform at its height, with its four bottom corners
/// inside the platform's footprint.
pub fn cube_on_platform(w: &SimWorld) -> bool {
    let pose = w.cube_pose();
    let c = pose.translation.vector;
    let sc = w.scene();
    let ra = &sc.ramp;
    let h = sc.cube.size / 2.0;
    let inside = [(-h, -h), (-h, h), (h, -h), (h, h)].iter().all(|(dx, dy)| {
        let p = pose * nalgebra::Point3::new(*dx, *dy, -h);
        ra.over_platform(p.x, p.y)
    });
    // Flat: one of its axes vertical.
    let flat = [Vector3::x(), Vector3::y(), Vector3::z()]
        .iter()
        .any(|a| (pose.rotation * a).z.abs() > 0.99);
    inside
        && flat
        && (c.z - (sc.table.top_z + ra.height() + h)).abs() < 0.005
        && w.cube_velocity().norm() < REST_M_S
}

/// The node during which `spec`'s disturbance will come (`None` for robustness trials): drawn
/// from the trial's seed, as [`run_trial`] draws it.
pub fn planned_disturbance(spec: &TrialSpec) -> Option<&'static str> {
    let mut rng = Rng::new(spec.seed ^ 0xd157_0b5e);
    disturbance_phase(spec.protocol, &mut rng).map(|p| p.0)
}

/// Runs one trial.
pub fn run_trial(spec: &TrialSpec, btlog: Option<&Path>) -> Result<TrialResult, String> {
    run_trial_recorded(spec, btlog, None)
}

/// [`run_trial`], recorded as MCAP to `mcap` ([`crate::mcap_log`]) when given, at 100 Hz.
pub fn run_trial_recorded(
    spec: &TrialSpec,
    btlog: Option<&Path>,
    mcap: Option<&Path>,
) -> Result<TrialResult, String> {
    crate::link_types();
    let wall = Instant::now();
    let scene = spec.world_scene()?;
    let scene_copy = scene.clone();
    let sim = SimWorld::new(scene, spec.seed).map_err(|e| e.to_string())?;
    let robot: Arc<dyn RobotModel> = Arc::new(Panda::new());
    let mut s = Session::with_driver(
        PICK_PLACE_PUSH,
        Path::new("examples/pick-place-push/tree.xml"),
        robot,
        Box::new(sim),
        sot_core::registry::Registry::with_linked(),
    )?;
    write_scene(&s.tree, &scene_copy);
    let logger = match btlog {
        Some(p) => Some(
            bt_core::log::FileLogger2::attach(p, &mut s.tree, &s.factory)
                .map_err(|e| format!("{}: {e}", p.display()))?,
        ),
        None => None,
    };
    let mut tap = match mcap {
        Some(p) => {
            let robot = s.controller.robot_arc();
            let mut setup = crate::mcap_log::McapSetup::new(
                robot,
                crate::mcap_log::panda_urdf(),
                Some(world(&mut s)?),
            )?;
            for (k, v) in [
                ("protocol", spec.protocol.name().to_owned()),
                ("position", (spec.position + 1).to_string()),
                ("seed", spec.seed.to_string()),
                ("scene", spec.scene_name.clone()),
                ("tree", "examples/pick-place-push/tree.xml".to_owned()),
            ] {
                setup.metadata.insert(k.to_owned(), v);
            }
            let every = (0.01 * spec.sot_hz).round().max(1.0) as u64;
            Some(crate::example::McapTap::attach(&mut s, p, setup, every)?)
        }
        None => None,
    };
    // The last leaf (action or condition) that failed, from the tree's status events.
    let leaf_types: std::collections::HashSet<String> = s
        .factory
        .manifests()
        .filter(|m| {
            matches!(
                m.kind,
                bt_core::NodeKind::Action | bt_core::NodeKind::Condition
            )
        })
        .map(|m| m.id.clone())
        .collect();
    let leaves: Vec<Option<(String, String)>> = s
        .tree
        .nodes()
        .map(|n| {
            leaf_types
                .contains(n.type_id)
                .then(|| (n.name.to_owned(), n.path.to_owned()))
        })
        .collect();
    let failed_uid: Arc<std::sync::Mutex<(u64, u32)>> = Arc::default();
    {
        let failed_uid = failed_uid.clone();
        let is_leaf: Vec<bool> = leaves.iter().map(Option::is_some).collect();
        s.tree.observe(move |ev| {
            if let bt_core::Event::Status {
                uid,
                status: NodeStatus::Failure,
                ..
            } = ev
                && is_leaf.get(*uid as usize - 1) == Some(&true)
                && let Ok(mut f) = failed_uid.lock()
            {
                *f = (f.0 + 1, *uid);
            }
        });
    }
    let dt = 1.0 / spec.sot_hz;
    let substeps = (dt / 1e-3).round().max(1.0);
    let dt = substeps * 1e-3;
    let bt_every = (spec.sot_hz / spec.bt_hz).round().max(1.0) as u64;
    let mut rng = Rng::new(spec.seed ^ 0xd157_0b5e);
    let phase = disturbance_phase(spec.protocol, &mut rng);
    let mut status = NodeStatus::Running;
    let mut k = 0u64;
    let mut ticks = 0u64;
    let mut disturb_at: Option<f64> = None;
    let mut disturbance: Option<Disturbance> = None;
    let mut cause = None;
    let mut failed_attempt = None;
    let mut grasp_goal = None;
    let mut grasp_err: f64 = 0.0;
    let mut was_grasping = false;
    let mut referee = Referee::default();
    let mut snapshots = Vec::new();
    let mut last_phase = String::new();
    let mut seen_failures = 0u64;
    let mut failed: Option<(String, String, u32)> = None;
    let mut branch_now: Option<&'static str> = None;
    let attempt_of = |s: &Session| {
        s.tree
            .blackboards()
            .get_as::<i64>(0, "attempt")
            .ok()
            .flatten()
            .unwrap_or(1)
            .max(1) as u32
    };
    let snap = |s: &mut Session,
                label: &str,
                t: f64,
                failed: &Option<(String, String, u32)>,
                moved_from: Option<[f64; 3]>,
                out: &mut Vec<Snapshot>| {
        let estimate = bb_vec(s, "cube_position")
            .filter(|e| e.len() == 3)
            .map(|e| ([e[0], e[1], e[2]], bb_f64(s, "cube_sigma")));
        let goal = {
            ["pre_grasp", "pre_grasp", "grasp", "above_behind", "behind"]
                .iter()
                .zip([
                    "Above Cube",
                    "Over Cube",
                    "At Cube",
                    "Above Behind Cube",
                    "Behind Cube",
                ])
                .find(|(_, n)| node_running(s, n))
                .and_then(|(k, _)| bb_vec(s, k))
                .filter(|g| g.len() == 3)
                .map(|g| [g[0], g[1], g[2]])
        };
        let tasks = stack_labels(s);
        let attempt = attempt_of(s);
        if let Ok(w) = world(s) {
            out.push(Snapshot {
                label: label.to_owned(),
                t,
                q: w.q(),
                width: sot_core::driver::Gripper::width(w),
                cube: w.cube_pose(),
                estimate,
                goal,
                attempt,
                tasks,
                failed: failed.as_ref().map(|f| f.0.clone()),
                moved_from,
            });
        }
    };
    snap(&mut s, "start", 0.0, &failed, None, &mut snapshots);
    let mut timeline = Vec::new();
    let trace_every = (0.1 / dt).round().max(1.0) as u64;
    'run: loop {
        let t = k as f64 * dt;
        if k.is_multiple_of(bt_every) {
            status = s.tick_at(t)?;
            ticks += 1;
            if let Ok(f) = failed_uid.lock()
                && f.0 != seen_failures
            {
                seen_failures = f.0;
                if let Some(Some((name, path))) = leaves.get(f.1 as usize - 1) {
                    failed = Some((name.clone(), path.clone(), attempt_of(&s)));
                }
            }
            for b in ["Pick", "Place", "Push"] {
                if node_running(&s, b) {
                    branch_now = Some(b);
                }
            }
            // The disturbance, at a random moment of the phase it belongs to: a hand takes the
            // cube and puts it elsewhere, hiding it from the camera on the way.
            if let Some((node, d0, d1)) = phase
                && disturbance.is_none()
                && node_running(&s, node)
            {
                let at = *disturb_at.get_or_insert(t + rng.range(d0, d1));
                if t >= at {
                    let region = spec.disturbance_region;
                    let w = world(&mut s)?;
                    let from_pose = w.cube_pose();
                    let from = from_pose.translation.vector;
                    let scene = w.scene().clone();
                    let target = match spec.protocol {
                        Protocol::Local => free_place(w, &mut rng, |r| {
                            let (d, a) = (r.range(0.03, 0.10), r.range(0.0, std::f64::consts::TAU));
                            [
                                from.x + d * a.cos(),
                                from.y + d * a.sin(),
                                r.range(-0.4, 0.4),
                            ]
                        }),
                        _ => free_place(w, &mut rng, |r| {
                            loop {
                                let t = &scene.table;
                                let (x, y) = match region {
                                    Some([x0, x1, y0, y1]) => (r.range(x0, x1), r.range(y0, y1)),
                                    None => (
                                        r.range(
                                            t.center[0] - t.size[0] / 2.0,
                                            t.center[0] + t.size[0] / 2.0,
                                        ),
                                        r.range(
                                            t.center[1] - t.size[1] / 2.0,
                                            t.center[1] + t.size[1] / 2.0,
                                        ),
                                    ),
                                };
                                let far = (x - from.x).hypot(y - from.y) > 0.05;
                                if far && (region.is_some() || in_default_region(&scene, x, y)) {
                                    break [x, y, r.range(-0.6, 0.6)];
                                }
                            }
                        }),
                    };
                    let (dur, lift) = match spec.protocol {
                        Protocol::Local => (rng.range(0.5, 1.0), 0.03),
                        _ => (rng.range(1.0, 2.0), 0.08),
                    };
                    if let Some(to) = target {
                        w.start_carry(&to, dur, lift).map_err(|e| e.to_string())?;
                        let to = to.translation.vector;
                        let from = [from.x, from.y, from.z];
                        disturbance = Some(Disturbance {
                            t,
                            duration: dur,
                            during: node.to_owned(),
                            from,
                            to: [to.x, to.y, to.z - 1e-4],
                        });
                        snap(
                            &mut s,
                            "disturbance",
                            t,
                            &failed,
                            Some(from),
                            &mut snapshots,
                        );
                    }
                }
            }
            // The grasp goal and the estimate's error at the grasp.
            if (node_running(&s, "Above Cube") || node_running(&s, "Over Cube"))
                && let Some(g) = bb_vec(&s, "pre_grasp")
                && g.len() == 3
            {
                let c = world(&mut s)?.cube_pose().translation.vector;
                grasp_goal = Some(([g[0], g[1], g[2]], [c.x, c.y, c.z]));
            }
            let grasping = node_running(&s, "Grasp");
            if grasping
                && !was_grasping
                && let Some(e) = bb_vec(&s, "cube_position")
                && e.len() == 3
            {
                let c = world(&mut s)?.cube_pose().translation.vector;
                grasp_err = grasp_err.max((Vector3::new(e[0], e[1], e[2]) - c).norm());
                snap(&mut s, "grasp", t, &failed, None, &mut snapshots);
            }
            was_grasping = grasping;
            for (node, label) in [
                ("At Ramp Foot", "place"),
                ("Slope Top", "push"),
                ("Platform Middle", "platform"),
            ] {
                if node_running(&s, node) && last_phase != label {
                    last_phase = label.to_owned();
                    snap(&mut s, label, t, &failed, None, &mut snapshots);
                }
            }
            if spec.trace && k.is_multiple_of(trace_every) {
                let running: Vec<String> = s
                    .tree
                    .nodes()
                    .enumerate()
                    .filter(|(i, n)| {
                        n.status == NodeStatus::Running
                            && leaves.get(*i).is_some_and(Option::is_some)
                    })
                    .map(|(_, n)| n.name.to_owned())
                    .collect();
                let estimate = bb_vec(&s, "cube_position")
                    .filter(|e| e.len() == 3)
                    .map(|e| [e[0], e[1], e[2]]);
                let sigma = bb_f64(&s, "cube_sigma");
                let attempt = attempt_of(&s);
                let tasks = stack_labels(&s);
                let w = world(&mut s)?;
                let c = w.cube_pose().translation.vector;
                let tcp = w.tcp_pose().map_or([f64::NAN; 3], |p| {
                    let v = p.translation.vector;
                    [v.x, v.y, v.z]
                });
                timeline.push(TimelineRow {
                    t,
                    attempt,
                    cube: [c.x, c.y, c.z],
                    estimate,
                    sigma,
                    tcp,
                    width: sot_core::driver::Gripper::width(w),
                    q: w.q(),
                    carried: w.carry().is_some(),
                    running,
                    tasks,
                });
            }
            if status != NodeStatus::Running {
                break;
            }
        }
        s.control_cycle(t, dt);
        if let Some(tap) = &mut tap {
            let v = CycleSample::capture_with(t, s.measured_q(), &s.controller, &*s.robot);
            tap.record(&v, &s.stack.load());
        }
        k += 1;
        if k.is_multiple_of(10) {
            // Lowering the held cube, then letting it go.
            let lowering = node_running(&s, "At Ramp Foot");
            let placing =
                lowering || node_running(&s, "Release") || node_running(&s, "Up From Cube");
            let w = world(&mut s)?;
            cause = referee.check(w, lowering, placing);
            if cause.is_some() {
                failed_attempt = Some(attempt_of(&s));
                break 'run;
            }
        }
        if t > spec.time_limit {
            cause = Some(Cause::Timeout);
            failed_attempt = Some(attempt_of(&s));
            break;
        }
    }
    if let Some(l) = &logger {
        let _ = l.flush();
    }
    if let Some(tap) = tap.take() {
        tap.finish()?;
    }
    let t_end = k as f64 * dt;
    // Let the world settle for 0.5 s with the arm still, so that "at rest" is about the cube,
    // not about the last push.
    let w = world(&mut s)?;
    if cause.is_none() {
        w.idle(0.5);
    }
    let on_platform = cube_on_platform(w);
    let pose = w.cube_pose();
    let c = pose.translation.vector;
    let x_axis = pose.rotation * Vector3::x();
    let cube_end = [c.x, c.y, c.z, x_axis.y.atan2(x_axis.x)];
    let tree_success = status == NodeStatus::Success;
    let success = cause.is_none() && tree_success && on_platform;
    let label = if success { "success" } else { "failure" };
    snap(&mut s, label, t_end, &failed, None, &mut snapshots);
    let attempts = attempt_of(&s);
    let failed_node = failed.as_ref().map(|f| f.0.clone());
    // Goals and conditions that follow the camera: failing there means the estimate never
    // settled enough (or lost the cube) for the tree to go on.
    let camera_driven = failed_node.as_deref().is_some_and(|n| {
        matches!(
            n,
            "Find Cube"
                | "Above Cube"
                | "Over Cube"
                | "Cube Seen Again"
                | "At Cube"
                | "Above Behind Cube"
                | "Behind Cube"
        )
    });
    let cause = if success {
        None
    } else {
        Some(cause.unwrap_or(if tree_success {
            Cause::FalseSuccess
        } else if grasp_err > 0.008 || camera_driven {
            Cause::Perception
        } else if referee.slipped {
            Cause::Slip
        } else {
            Cause::GaveUp
        }))
    };
    let failed_attempt = if success {
        None
    } else {
        failed_attempt.or(Some(failed.as_ref().map_or(attempts, |f| f.2)))
    };
    // The branch: where the failure was when the trial was stopped, or the branch of the last
    // failed leaf when the tree gave up.
    let branch = if success {
        None
    } else {
        match cause {
            Some(Cause::GaveUp | Cause::Perception | Cause::Slip) => {
                failed.as_ref().and_then(|f| branch_of(&f.1)).or(branch_now)
            }
            Some(Cause::FalseSuccess) => Some("Cube On Platform"),
            _ => branch_now,
        }
        .map(str::to_owned)
    };
    Ok(TrialResult {
        spec: spec.clone(),
        success,
        tree_success,
        attempts,
        cause,
        failed_attempt,
        branch,
        duration: t_end,
        bt_rate: ticks as f64 / t_end.max(1e-9),
        sot_rate: k as f64 / t_end.max(1e-9),
        disturbance,
        grasp_goal,
        grasp_estimate_error: grasp_err,
        failed_node,
        cube_end,
        max_link_force: referee.max_link_force,
        max_saturation_s: referee.max_saturation_s,
        snapshots,
        timeline,
        wall_s: wall.elapsed().as_secs_f64(),
    })
}
/// Runs `specs` on `jobs` threads (each trial is independent and deterministic from its seed),
/// calling `progress` after each; results come back in the order of `specs`.
pub fn run_trials(
    specs: &[TrialSpec],
    jobs: usize,
    btlog_dir: Option<&Path>,
    progress: impl Fn(&TrialResult) + Sync,
) -> Result<Vec<TrialResult>, String> {
    run_trials_until(specs, jobs, btlog_dir, &AtomicBool::new(false), progress)
}

/// [`run_trials`] that starts no new trial once `stop` is set (a signal): the trials under
/// way finish (each is bounded by its time limit), and the results are those that ran, in the
/// order of `specs`.
pub fn run_trials_until(
    specs: &[TrialSpec],
    jobs: usize,
    btlog_dir: Option<&Path>,
    stop: &AtomicBool,
    progress: impl Fn(&TrialResult) + Sync,
) -> Result<Vec<TrialResult>, String> {
    run_trials_recorded(specs, jobs, btlog_dir, None, stop, progress)
}

/// The file names of a trial's recordings, without the extension.
pub fn trial_stem(spec: &TrialSpec) -> String {
    format!(
        "{}-p{}-s{}",
        spec.protocol.name(),
        spec.position + 1,
        spec.seed
    )
}

/// [`run_trials_until`], also recording trials as MCAP into `mcap_dir`: every failed trial
/// and, per protocol, the first successful one in the order of `specs` (the same file
/// whatever the number of jobs), as `PROTOCOL-pPOSITION-sSEED.mcap`.
pub fn run_trials_recorded(
    specs: &[TrialSpec],
    jobs: usize,
    btlog_dir: Option<&Path>,
    mcap_dir: Option<&Path>,
    stop: &AtomicBool,
    progress: impl Fn(&TrialResult) + Sync,
) -> Result<Vec<TrialResult>, String> {
    // The successful recording kept so far, per protocol: its index in `specs` and file.
    let first_success: std::sync::Mutex<HashMap<&'static str, (usize, PathBuf)>> =
        std::sync::Mutex::new(HashMap::new());
    // A shared index over the trials and scoped threads: the trials are long and few, so a
    // work-stealing pool (rayon) would add a dependency for nothing.
    let next = AtomicUsize::new(0);
    let results: Vec<std::sync::Mutex<Option<Result<TrialResult, String>>>> =
        specs.iter().map(|_| std::sync::Mutex::new(None)).collect();
    std::thread::scope(|scope| {
        for _ in 0..jobs.max(1).min(specs.len().max(1)) {
            scope.spawn(|| {
                loop {
                    if stop.load(Ordering::Relaxed) {
                        break;
                    }
                    let i = next.fetch_add(1, Ordering::Relaxed);
                    let Some(spec) = specs.get(i) else { break };
                    let log = btlog_dir.map(|d| d.join(format!("{}.btlog", trial_stem(spec))));
                    let rec = mcap_dir.map(|d| d.join(format!("{}.mcap", trial_stem(spec))));
                    let r = run_trial_recorded(spec, log.as_deref(), rec.as_deref());
                    if let Ok(r) = &r {
                        progress(r);
                        if r.success
                            && let Some(path) = &rec
                        {
                            let mut kept = first_success
                                .lock()
                                .unwrap_or_else(std::sync::PoisonError::into_inner);
                            let name = spec.protocol.name();
                            match kept.get(name) {
                                Some((j, _)) if *j < i => {
                                    let _ = std::fs::remove_file(path);
                                }
                                _ => {
                                    if let Some((_, old)) = kept.insert(name, (i, path.clone())) {
                                        let _ = std::fs::remove_file(old);
                                    }
                                }
                            }
                        }
                        // Keep the replay of failures only.
                        if r.success
                            && let Some(l) = &log
                        {
                            let _ = std::fs::remove_file(l);
                        }
                    }
                    if let Ok(mut slot) = results[i].lock() {
                        *slot = Some(r);
                    }
                }
            });
        }
    });
    let stopped = stop.load(Ordering::Relaxed);
    results
        .into_iter()
        .filter_map(|m| match m.into_inner().ok().flatten() {
            Some(r) => Some(r),
            // Not started because of the stop: not a result, not an error.
            None if stopped => None,
            None => Some(Err("a trial did not run".into())),
        })
        .collect()
}

/// The trials of a protocol, each a copy of `template` (scene, camera, noise, rates) with
/// its own position and seed: robustness is `trials / positions` trials at each of the
/// scene's start positions; the disturbance protocols spread `trials` over the positions.
pub fn protocol_trials(
    protocol: Protocol,
    trials: usize,
    seed: u64,
    template: &TrialSpec,
) -> Vec<TrialSpec> {
    let positions = template.scene.cube.start_positions.len().max(1);
    (0..trials)
        .map(|i| {
            let position = match protocol {
                Protocol::Robustness => i / (trials / positions).max(1) % positions,
                _ => i % positions,
            };
            let mut t = template.clone();
            t.protocol = protocol;
            t.position = position;
            t.seed = seed.wrapping_mul(1000).wrapping_add(i as u64 + 1);
            t
        })
        .collect()
}

/// Scene variants for the `scenes` protocol: the embedded scene with its ramp at `angle_deg`,
/// its foot moved by `foot_shift` (m), turned to `direction_deg`, and a platform
/// `platform_length` long; start positions that the new ramp covers are moved clear of it.
pub fn scene_variant(
    angle_deg: f64,
    foot_shift: [f64; 2],
    direction_deg: f64,
    platform_length: f64,
) -> Result<Scene, String> {
    let mut sc = Scene::embedded();
    sc.ramp.angle_deg = angle_deg;
    sc.ramp.foot = [
        sc.ramp.foot[0] + foot_shift[0],
        sc.ramp.foot[1] + foot_shift[1],
    ];
    sc.ramp.direction_deg = direction_deg;
    sc.ramp.platform_length = platform_length;
    // A start position under the new ramp moves away from it, along the downhill side.
    let d = sc.ramp.dir();
    let starts = sc.cube.start_positions.clone();
    let mut fixed = Vec::new();
    for s0 in starts {
        let mut s1 = s0;
        for _ in 0..40 {
            if sc.check_cube_start("start", s1).is_ok() {
                break;
            }
            s1 = [s1[0] - 0.02 * d[0], s1[1] - 0.02 * d[1], s1[2]];
        }
        fixed.push(s1);
    }
    sc.cube.start_positions = fixed;
    sc.check()
        .map_err(|(f, m)| format!("scene variant: {f}: {m}"))?;
    Ok(sc)
}

/// The `scenes` protocol's variants: ramps from 10° to 25°, feet moved and turned, short and
/// long platforms. (name, scene).
pub fn scene_variants() -> Result<Vec<(String, Scene)>, String> {
    let list: [(f64, [f64; 2], f64, f64); 6] = [
        (10.0, [0.0, 0.0], 90.0, 0.14),
        (13.0, [0.0, 0.0], 90.0, 0.14),
        (25.0, [0.0, 0.0], 90.0, 0.14),
        (17.0, [-0.06, 0.04], 90.0, 0.14),
        (20.0, [0.0, 0.0], 75.0, 0.12),
        (15.0, [0.03, -0.02], 105.0, 0.18),
    ];
    list.iter()
        .map(|&(a, f, d, l)| {
            let name = format!(
                "ramp {a:.0}° foot {:+.0},{:+.0} mm dir {d:.0}° platform {:.0} mm",
                f[0] * 1e3,
                f[1] * 1e3,
                l * 1e3
            );
            scene_variant(a, f, d, l).map(|s| (name, s))
        })
        .collect()
}

fn pct(n: usize, d: usize) -> String {
    if d == 0 {
        "-".into()
    } else {
        format!("{:.0}%", 100.0 * n as f64 / d as f64)
    }
}

/// The paper's Table I (per start position) beside the measured one.
pub fn table_one(results: &[TrialResult]) -> String {
    let paper = [
        ("90%", "80%", "100%"),
        ("100%", "90%", "100%"),
        ("80%", "80%", "-"),
        ("100%", "100%", "-"),
        ("100%", "100%", "-"),
    ];
    let mut s = String::from(
        "Table I (robustness)      measured                              paper\n\
         position  trials  overall  attempt 1  attempt 2     overall  attempt 1  attempt 2\n",
    );
    let rob: Vec<&TrialResult> = results
        .iter()
        .filter(|r| r.spec.protocol == Protocol::Robustness)
        .collect();
    let row = |rs: &[&TrialResult]| {
        let n = rs.len();
        let ok = rs.iter().filter(|r| r.success).count();
        let first = rs.iter().filter(|r| r.success && r.attempts == 1).count();
        let retried: Vec<_> = rs.iter().filter(|r| r.attempts >= 2).collect();
        let second = retried
            .iter()
            .filter(|r| r.success && r.attempts == 2)
            .count();
        (n, pct(ok, n), pct(first, n), pct(second, retried.len()))
    };
    for (p, paper_row) in paper.iter().enumerate() {
        let rs: Vec<&TrialResult> = rob
            .iter()
            .copied()
            .filter(|r| r.spec.position == p)
            .collect();
        let (n, o, a1, a2) = row(&rs);
        let _ = writeln!(
            s,
            "{:>8}  {n:>6}  {o:>7}  {a1:>9}  {a2:>9}     {:>7}  {:>9}  {:>9}",
            p + 1,
            paper_row.0,
            paper_row.1,
            paper_row.2
        );
    }
    let (n, o, a1, a2) = row(&rob);
    let _ = writeln!(
        s,
        "{:>8}  {n:>6}  {o:>7}  {a1:>9}  {a2:>9}     {:>7}  {:>9}  {:>9}",
        "total", "94%", "90%", "100%"
    );
    s
}

/// The paper's Table II (disturbances) beside the measured one.
pub fn table_two(results: &[TrialResult]) -> String {
    let mut s = String::from(
        "Table II (reactivity)     measured            paper\n\
         disturbance  trials  success       trials  success\n",
    );
    for (p, paper) in [(Protocol::Local, "92%"), (Protocol::Global, "88%")] {
        let rs: Vec<_> = results.iter().filter(|r| r.spec.protocol == p).collect();
        let ok = rs.iter().filter(|r| r.success).count();
        let _ = writeln!(
            s,
            "{:>11}  {:>6}  {:>7}       {:>6}  {paper:>7}",
            p.name(),
            rs.len(),
            pct(ok, rs.len()),
            25
        );
    }
    s
}

/// One CSV line per trial.
pub fn csv(results: &[TrialResult]) -> String {
    let mut s = String::from(CSV_HEADER);
    for r in results {
        s += &csv_row(r);
    }
    s
}

/// The header line of [`csv`] (with its newline).
pub const CSV_HEADER: &str = "protocol,scene,position,seed,camera,noise_mm,filter,outcome,tree_outcome,attempts,cause,failed_attempt,branch,failed_node,duration_s,bt_hz,sot_hz,disturbed_during,disturbed_at_s,disturbed_from,disturbed_to,cube_end_x,cube_end_y,cube_end_z,cube_end_yaw,grasp_estimate_error_mm,max_link_force_n,max_saturation_s,wall_s\n";

/// What names a trial in [`csv`]: protocol, scene, position (1-based), seed, camera, noise
/// and filter, as written there.
fn row_key(spec: &TrialSpec) -> [String; 7] {
    [
        spec.protocol.name().to_owned(),
        spec.scene_name.replace('"', "'"),
        (spec.position + 1).to_string(),
        spec.seed.to_string(),
        spec.camera.name().to_owned(),
        spec.noise_m
            .map_or("scene".to_owned(), |n| format!("{:.1}", n * 1e3)),
        spec.filter.to_string(),
    ]
}

/// The fields of one [`csv`] line: commas split them except inside double quotes (the scene's
/// name), which are removed.
pub fn csv_fields(line: &str) -> Vec<String> {
    let mut fields = vec![String::new()];
    let mut quoted = false;
    for c in line.chars() {
        match c {
            '"' => quoted = !quoted,
            ',' if !quoted => fields.push(String::new()),
            c => {
                if let Some(f) = fields.last_mut() {
                    f.push(c);
                }
            }
        }
    }
    fields
}

/// For `sotbt experiment --resume`: the results already in a `trials.csv` (`text`, from
/// `source` for errors) for each of `specs`, `None` for those still to run. A row matches a
/// spec when its protocol, scene, position, seed, camera, noise and filter are the spec's
/// (the trial is deterministic from them and the rates). Rows that match no spec are left
/// alone; a row that cannot be read is an error naming its line. The results carry what the
/// file has: no snapshots, no timeline.
pub fn resumed_results(
    text: &str,
    source: &str,
    specs: &[TrialSpec],
) -> Result<Vec<Option<TrialResult>>, String> {
    let mut lines = text.lines().enumerate();
    match lines.next() {
        Some((_, h)) if h.trim_end() == CSV_HEADER.trim_end() => {}
        _ => {
            return Err(format!(
                "{source}: line 1: not the header of an experiment's trials.csv"
            ));
        }
    }
    let keys: std::collections::HashMap<[String; 7], usize> = specs
        .iter()
        .enumerate()
        .map(|(i, s)| (row_key(s), i))
        .collect();
    let mut out: Vec<Option<TrialResult>> = vec![None; specs.len()];
    for (n, line) in lines {
        if line.trim().is_empty() {
            continue;
        }
        let bad = |what: &str| format!("{source}: line {}: {what}", n + 1);
        let f = csv_fields(line);
        if f.len() != 29 {
            // A row cut short by a kill is the last one: it is run again.
            if n + 1 == text.lines().count() {
                continue;
            }
            return Err(bad(&format!("{} fields, not 29", f.len())));
        }
        let key: [String; 7] = std::array::from_fn(|i| f[i].clone());
        let Some(&i) = keys.get(&key) else { continue };
        let num = |k: usize| -> Result<f64, String> {
            f[k].parse::<f64>()
                .map_err(|_| bad(&format!("field {}: `{}` is not a number", k + 1, f[k])))
        };
        let point = |k: usize| -> Result<[f64; 3], String> {
            let v: Vec<f64> = f[k].split(';').filter_map(|x| x.parse().ok()).collect();
            <[f64; 3]>::try_from(v).map_err(|_| bad(&format!("field {}: not x;y;z", k + 1)))
        };
        let opt = |k: usize| (!f[k].is_empty()).then(|| f[k].clone());
        let cause = match f[10].as_str() {
            "" => None,
            c => Some(Cause::from_name(c).ok_or_else(|| bad(&format!("unknown cause `{c}`")))?),
        };
        let disturbance = match opt(17) {
            Some(during) => Some(Disturbance {
                t: num(18)?,
                duration: 0.0,
                during,
                from: point(19)?,
                to: point(20)?,
            }),
            None => None,
        };
        out[i] = Some(TrialResult {
            spec: specs[i].clone(),
            success: f[7] == "success",
            tree_success: f[8] == "success",
            attempts: num(9)? as u32,
            cause,
            failed_attempt: opt(11).and_then(|a| a.parse().ok()),
            branch: opt(12),
            duration: num(14)?,
            bt_rate: num(15)?,
            sot_rate: num(16)?,
            disturbance,
            grasp_goal: None,
            grasp_estimate_error: num(25)? * 1e-3,
            failed_node: opt(13),
            cube_end: [num(21)?, num(22)?, num(23)?, num(24)?],
            max_link_force: num(26)?,
            max_saturation_s: num(27)?,
            snapshots: Vec::new(),
            timeline: Vec::new(),
            wall_s: num(28)?,
        });
    }
    Ok(out)
}

/// One trial's line of [`csv`] (with its newline): written as soon as the trial ends, so
/// that an interrupted run keeps every finished trial.
pub fn csv_row(r: &TrialResult) -> String {
    let mut s = String::new();
    let k = row_key(&r.spec);
    let xyz = |p: &[f64; 3]| format!("{:.4};{:.4};{:.4}", p[0], p[1], p[2]);
    {
        let d = r.disturbance.as_ref();
        let _ = writeln!(
            s,
            "{},\"{}\",{},{},{},{},{},{},{},{},{},{},{},{},{:.3},{:.1},{:.1},{},{},{},{},{:.4},{:.4},{:.4},{:.3},{:.2},{:.2},{:.3},{:.3}",
            k[0],
            k[1],
            k[2],
            k[3],
            k[4],
            k[5],
            k[6],
            if r.success { "success" } else { "failure" },
            if r.tree_success { "success" } else { "failure" },
            r.attempts,
            r.cause.map_or("", Cause::name),
            r.failed_attempt.map_or(String::new(), |a| a.to_string()),
            r.branch.as_deref().unwrap_or(""),
            r.failed_node.as_deref().unwrap_or(""),
            r.duration,
            r.bt_rate,
            r.sot_rate,
            d.map_or("", |d| d.during.as_str()),
            d.map_or(String::new(), |d| format!("{:.3}", d.t)),
            d.map_or(String::new(), |d| xyz(&d.from)),
            d.map_or(String::new(), |d| xyz(&d.to)),
            r.cube_end[0],
            r.cube_end[1],
            r.cube_end[2],
            r.cube_end[3],
            r.grasp_estimate_error * 1e3,
            r.max_link_force,
            r.max_saturation_s,
            r.wall_s
        );
    }
    s
}

/// Success per scene (the `scenes` protocol): one row per scene name, in first-seen order.
pub fn table_scenes(results: &[TrialResult]) -> String {
    let mut names: Vec<&str> = Vec::new();
    for r in results {
        if !names.contains(&r.spec.scene_name.as_str()) {
            names.push(&r.spec.scene_name);
        }
    }
    let mut s = String::from(
        "Scenes (robustness protocol on each)\n\
         trials  success  attempt 1  scene\n",
    );
    for n in names {
        let rs: Vec<_> = results.iter().filter(|r| r.spec.scene_name == n).collect();
        let ok = rs.iter().filter(|r| r.success).count();
        let first = rs.iter().filter(|r| r.success && r.attempts == 1).count();
        let _ = writeln!(
            s,
            "{:>6}  {:>7}  {:>9}  {n}",
            rs.len(),
            pct(ok, rs.len()),
            pct(first, rs.len())
        );
    }
    s
}

/// One line per failed trial: its cause, the attempt and branch it happened in, the last
/// failed node, and where the cube truly ended.
pub fn failure_lines(results: &[TrialResult]) -> Vec<String> {
    results
        .iter()
        .filter(|r| !r.success)
        .map(|r| {
            format!(
                "failure: {} {} position {} seed {}: {} in attempt {} (branch {}; last failed node: {}) after {:.1} s; cube ended at ({:.3}, {:.3}, {:.3}){}",
                r.spec.protocol.name(),
                r.spec.scene_name,
                r.spec.position + 1,
                r.spec.seed,
                r.cause.map_or("?", |c| c.name()),
                r.failed_attempt.unwrap_or(r.attempts),
                r.branch.as_deref().unwrap_or("none"),
                r.failed_node.as_deref().unwrap_or("none"),
                r.duration,
                r.cube_end[0],
                r.cube_end[1],
                r.cube_end[2],
                r.disturbance.as_ref().map_or(String::new(), |d| format!(
                    "; disturbed during {} at {:.1} s, from ({:.3}, {:.3}) to ({:.3}, {:.3})",
                    d.during, d.t, d.from[0], d.from[1], d.to[0], d.to[1]
                ))
            )
        })
        .collect()
}

/// Counts of failure causes, `cause:n,...` (empty if none failed).
pub fn failure_counts(results: &[TrialResult]) -> String {
    let mut counts: std::collections::BTreeMap<Cause, usize> = Default::default();
    for r in results {
        if let Some(c) = r.cause {
            *counts.entry(c).or_default() += 1;
        }
    }
    counts
        .iter()
        .map(|(c, n)| format!("{}:{n}", c.name()))
        .collect::<Vec<_>>()
        .join(",")
}

/// A JSON summary of the results.
pub fn summary_json(results: &[TrialResult], name: &str, wall_s: f64) -> serde_json::Value {
    let by = |p: Protocol| {
        let rs: Vec<_> = results.iter().filter(|r| r.spec.protocol == p).collect();
        let ok = rs.iter().filter(|r| r.success).count();
        let tree = rs.iter().filter(|r| r.tree_success).count();
        let first = rs.iter().filter(|r| r.success && r.attempts == 1).count();
        let pct = |n: usize| {
            if rs.is_empty() {
                serde_json::Value::Null
            } else {
                (100.0 * n as f64 / rs.len() as f64).into()
            }
        };
        serde_json::json!({
            "trials": rs.len(),
            "success": ok,
            "success_pct": pct(ok),
            "tree_success": tree,
            "tree_success_pct": pct(tree),
            "first_attempt": first,
        })
    };
    let camera = results.first().map_or("", |r| r.spec.camera.name());
    serde_json::json!({
        "experiment": name,
        "camera": camera,
        "trials": results.len(),
        "robustness": by(Protocol::Robustness),
        "local": by(Protocol::Local),
        "global": by(Protocol::Global),
        "failures": failure_counts(results),
        "failure_lines": failure_lines(results),
        "wall_s": wall_s,
        "simulated_s": results.iter().map(|r| r.duration).sum::<f64>(),
    })
}

/// A storyboard of a trial: the side, front and top views of the robot, the cube and the ramp
/// at its key moments (start, disturbance, grasp, place, push, platform, end), one row each.
pub fn storyboard_svg(r: &TrialResult) -> Result<String, String> {
    let scene = r.spec.world_scene()?;
    let mut w = SimWorld::new(scene, 0).map_err(|e| e.to_string())?;
    let mut rows = Vec::new();
    for s in &r.snapshots {
        w.show(&s.q, s.width, &s.cube).map_err(|e| e.to_string())?;
        let title = format!(
            "{} position {} seed {}: {} at t = {:.2} s{}",
            r.spec.protocol.name(),
            r.spec.position + 1,
            r.spec.seed,
            s.label,
            s.t,
            match (s.label.as_str(), r.cause) {
                ("failure", Some(c)) => format!(" ({})", c.name()),
                _ => String::new(),
            }
        );
        let mut lines = vec![format!("attempt {}", s.attempt)];
        if !s.tasks.is_empty() {
            lines.push(format!("tasks: {}", s.tasks.join(", ")));
        }
        if let Some(f) = &s.failed {
            lines.push(format!("last failed node: {f}"));
        }
        if let Some((_, sigma)) = &s.estimate {
            lines.push(format!(
                "estimate (blue, circle 2σ){}; goal (green)",
                sigma.map_or(String::new(), |v| format!(" σ {:.1} mm", v * 1e3))
            ));
        }
        let overlay = sot_sim::draw::Overlay {
            estimate: s.estimate,
            goal: s.goal,
            moved_from: s.moved_from,
            lines,
        };
        rows.push(sot_sim::draw::scene_svg_with(&w, &title, &overlay));
    }
    // Each view is a whole SVG document; nest them one under the other.
    let height = |svg: &str| -> f64 {
        svg.split("height=\"")
            .nth(1)
            .and_then(|r| r.split('"').next())
            .and_then(|h| h.parse().ok())
            .unwrap_or(480.0)
    };
    let total: f64 = rows.iter().map(|s| height(s)).sum();
    let mut out =
        format!("<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"1460\" height=\"{total}\">\n");
    let mut y = 0.0;
    for row in &rows {
        let h = height(row);
        out += &row.replacen("<svg ", &format!("<svg y=\"{y}\" "), 1);
        y += h;
    }
    out += "</svg>\n";
    Ok(out)
}

/// One point of the noise sweep.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SweepPoint {
    /// The noise (mm).
    pub noise_mm: f64,
    /// Trials run.
    pub trials: usize,
    /// Trials that succeeded (the physics world's verdict).
    pub success: usize,
    /// ... at the first attempt.
    pub first_attempt: usize,
}

/// The Wilson score interval of `k` successes in `n` trials at 95 %, as percentages.
pub fn wilson_95(k: usize, n: usize) -> (f64, f64) {
    if n == 0 {
        return (0.0, 100.0);
    }
    let (k, n, z) = (k as f64, n as f64, 1.959_963_985);
    let p = k / n;
    let d = 1.0 + z * z / n;
    let c = (p + z * z / (2.0 * n)) / d;
    let h = z * (p * (1.0 - p) / n + z * z / (4.0 * n * n)).sqrt() / d;
    (100.0 * (c - h).max(0.0), 100.0 * (c + h).min(1.0))
}

/// The noise sweep as an SVG plot: success rate (%) overall and at the first attempt, with
/// their 95 % intervals (Wilson), against the perception noise (mm).
pub fn sweep_svg(points: &[SweepPoint], camera: &str) -> String {
    let (w, h, l, r, t, b) = (700.0, 420.0, 70.0, 30.0, 60.0, 70.0);
    let x_max = points.iter().map(|p| p.noise_mm).fold(1.0, f64::max);
    let x = |v: f64| l + (w - l - r) * v / x_max;
    let y = |v: f64| t + (h - t - b) * (1.0 - v / 100.0);
    let trials = points.first().map_or(0, |p| p.trials);
    let mut s = format!(
        "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{w}\" height=\"{h}\" font-family=\"sans-serif\" font-size=\"13\">\n\
         <rect width=\"100%\" height=\"100%\" fill=\"white\"/>\n\
         <text x=\"{l}\" y=\"24\" font-size=\"15\">Success against perception noise ({camera} camera, {trials} trials per point)</text>\n\
         <text x=\"{l}\" y=\"44\" fill=\"#555\">physics world's verdict; bars: 95 % intervals (Wilson)</text>\n"
    );
    for pct in [0.0, 25.0, 50.0, 75.0, 100.0] {
        let _ = writeln!(
            s,
            "<line x1=\"{l}\" y1=\"{0:.1}\" x2=\"{1}\" y2=\"{0:.1}\" stroke=\"#ddd\"/><text x=\"{2}\" y=\"{3:.1}\" text-anchor=\"end\">{pct:.0} %</text>",
            y(pct),
            w - r,
            l - 8.0,
            y(pct) + 4.0
        );
    }
    for p in points {
        let _ = writeln!(
            s,
            "<line x1=\"{0:.1}\" y1=\"{1}\" x2=\"{0:.1}\" y2=\"{2}\" stroke=\"#eee\"/><text x=\"{0:.1}\" y=\"{3}\" text-anchor=\"middle\">{4}</text>",
            x(p.noise_mm),
            t,
            h - b,
            h - b + 18.0,
            p.noise_mm
        );
    }
    let _ = writeln!(
        s,
        "<text x=\"{:.1}\" y=\"{}\" text-anchor=\"middle\">perception noise (mm): the realistic model's axial σ at 1.5 m, or the ideal model's σ per axis</text>",
        (l + w - r) / 2.0,
        h - 22.0
    );
    let _ = writeln!(
        s,
        "<line x1=\"{l}\" y1=\"{0:.1}\" x2=\"{1}\" y2=\"{0:.1}\" stroke=\"#d62728\" stroke-dasharray=\"5 4\"/><text x=\"{2}\" y=\"{3:.1}\" fill=\"#d62728\" text-anchor=\"end\">paper: 94 %</text>",
        y(94.0),
        w - r,
        w - r - 4.0,
        y(94.0) + 16.0
    );
    for (key, color, dx, label) in [
        (0usize, "#1f77b4", -2.0, "overall"),
        (1usize, "#ff7f0e", 2.0, "first attempt"),
    ] {
        let val = |p: &SweepPoint| if key == 0 { p.success } else { p.first_attempt };
        let path: Vec<String> = points
            .iter()
            .map(|p| {
                format!(
                    "{:.1},{:.1}",
                    x(p.noise_mm) + dx,
                    y(100.0 * val(p) as f64 / p.trials.max(1) as f64)
                )
            })
            .collect();
        let _ = writeln!(
            s,
            "<polyline points=\"{}\" fill=\"none\" stroke=\"{color}\" stroke-width=\"2\"/>",
            path.join(" ")
        );
        for p in points {
            let (lo, hi) = wilson_95(val(p), p.trials);
            let (cx, cy) = (
                x(p.noise_mm) + dx,
                y(100.0 * val(p) as f64 / p.trials.max(1) as f64),
            );
            let _ = writeln!(
                s,
                "<line x1=\"{cx:.1}\" y1=\"{:.1}\" x2=\"{cx:.1}\" y2=\"{:.1}\" stroke=\"{color}\" stroke-width=\"1\"/><circle cx=\"{cx:.1}\" cy=\"{cy:.1}\" r=\"3.5\" fill=\"{color}\"/>",
                y(lo),
                y(hi)
            );
        }
        let ly = h - b + 40.0;
        let lx = if key == 0 { l } else { l + 120.0 };
        let _ = writeln!(
            s,
            "<line x1=\"{lx}\" y1=\"{ly}\" x2=\"{}\" y2=\"{ly}\" stroke=\"{color}\" stroke-width=\"2\"/><text x=\"{}\" y=\"{}\">{label}</text>",
            lx + 20.0,
            lx + 26.0,
            ly + 4.0
        );
    }
    let _ = writeln!(
        s,
        "<line x1=\"{l}\" y1=\"{t}\" x2=\"{l}\" y2=\"{0}\" stroke=\"black\"/><line x1=\"{l}\" y1=\"{0}\" x2=\"{1}\" y2=\"{0}\" stroke=\"black\"/>",
        h - b,
        w - r
    );
    s.push_str("</svg>\n");
    s
}
