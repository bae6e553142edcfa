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

use std::fmt::Write as _;
use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Instant;

use bt_core::NodeStatus;
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use sot_core::RobotModel;
use sot_panda::Panda;
use sot_sim::{Scene, SimWorld};

use crate::bench::Rng;
use crate::example::Session;

/// The experiment's tree, embedded.
pub const PICK_PLACE_PUSH: &str = include_str!("../../examples/pick-place-push/tree.xml");

/// A contact force above this (N) between a robot link other than the fingers and the table or
/// the ramp is a collision.
pub const COLLISION_N: f64 = 10.0;

/// Which protocol a trial follows.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Protocol {
    /// Fixed start positions, no disturbance.
    Robustness,
    /// The cube moved on the table while the arm reaches for it.
    Local,
    /// The cube moved from the ramp to the table during the push.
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

/// Why a trial failed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Cause {
    /// The grasp was placed from a wrong estimate (the camera's error at the grasp was large).
    Perception,
    /// The cube left the closed fingers.
    Slip,
    /// A robot link other than the fingers hit the table or the ramp.
    Collision,
    /// The cube fell off the table.
    CubeFell,
    /// Time ran out (or the tree gave up) with none of the above.
    Timeout,
}

impl Cause {
    /// Its name in the files.
    pub fn name(self) -> &'static str {
        match self {
            Self::Perception => "perception",
            Self::Slip => "slip",
            Self::Collision => "collision",
            Self::CubeFell => "cube_fell",
            Self::Timeout => "timeout",
        }
    }
}

/// One trial to run.
#[derive(Debug, Clone, PartialEq)]
pub struct TrialSpec {
    /// The protocol.
    pub protocol: Protocol,
    /// Index of the fixed start position (0-based).
    pub position: usize,
    /// The trial's seed (camera noise, disturbance times and places).
    pub seed: u64,
    /// Perception noise σ per axis (m); outliers scale with it.
    pub noise_m: f64,
    /// A fixed error added to every estimate (m): to test what a biased tracker does.
    pub bias_m: [f64; 3],
    /// BT rate (Hz).
    pub bt_hz: f64,
    /// SoT rate (Hz); the physics step stays 1 ms.
    pub sot_hz: f64,
    /// Time limit, simulated seconds.
    pub time_limit: f64,
}

impl TrialSpec {
    /// A trial of `protocol` from start `position` with `seed`, with the scene's noise.
    pub fn new(protocol: Protocol, position: usize, seed: u64) -> Self {
        Self {
            protocol,
            position,
            seed,
            noise_m: Scene::embedded().camera.position_sigma_m,
            bias_m: [0.0; 3],
            bt_hz: 100.0,
            sot_hz: 1000.0,
            time_limit: 90.0,
        }
    }
}

/// A disturbance that was applied.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Disturbance {
    /// When (s).
    pub t: f64,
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
}

/// What a trial did.
#[derive(Debug, Clone)]
pub struct TrialResult {
    /// What was run.
    pub spec: TrialSpec,
    /// Whether it succeeded.
    pub success: bool,
    /// Attempts the BT made (1 = first try).
    pub attempts: u32,
    /// Why it failed.
    pub cause: Option<Cause>,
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
    /// Key moments.
    pub snapshots: Vec<Snapshot>,
    /// Wall time (s).
    pub wall_s: f64,
}

fn node_running(s: &Session, name: &str) -> bool {
    s.tree
        .nodes()
        .any(|n| n.name == name && n.status == NodeStatus::Running)
}

fn bb_vec(s: &Session, key: &str) -> Option<Vec<f64>> {
    s.tree
        .blackboards()
        .get_as::<Vec<f64>>(0, key)
        .ok()
        .flatten()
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

/// Tries random places until one is free; returns where the cube went.
fn teleport(
    w: &mut SimWorld,
    rng: &mut Rng,
    mut pick: impl FnMut(&mut Rng) -> [f64; 3],
) -> Option<[f64; 3]> {
    let top = w.scene().table.top_z;
    let h = w.scene().cube.size / 2.0;
    for _ in 0..50 {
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
        if w.set_cube_pose(&pose).is_ok() {
            return Some([x, y, top + h]);
        }
    }
    None
}

/// Runs one trial.
pub fn run_trial(spec: &TrialSpec, btlog: Option<&Path>) -> Result<TrialResult, String> {
    crate::link_types();
    let wall = Instant::now();
    let mut scene = Scene::embedded();
    let start = *scene
        .cube
        .start_positions
        .get(spec.position)
        .ok_or_else(|| format!("no start position {}", spec.position + 1))?;
    scene.cube.start = start;
    let base_sigma = scene.camera.position_sigma_m;
    let ratio = if base_sigma > 0.0 {
        spec.noise_m / base_sigma
    } else {
        0.0
    };
    let rot = scene.camera.orientation_sigma_rad * ratio;
    let outliers = if spec.noise_m > 0.0 {
        scene.camera.outlier_probability
    } else {
        0.0
    };
    scene.camera.position_sigma_m = spec.noise_m;
    scene.camera.orientation_sigma_rad = rot;
    scene.camera.outlier_probability = outliers;
    scene.camera.bias_m = spec.bias_m;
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
    let leaves: Vec<Option<String>> = s
        .tree
        .nodes()
        .map(|n| leaf_types.contains(n.type_id).then(|| n.name.to_owned()))
        .collect();
    let failed_node: Arc<std::sync::Mutex<Option<String>>> = Arc::default();
    {
        let failed_node = failed_node.clone();
        s.tree.observe(move |ev| {
            if let bt_core::Event::Status {
                uid,
                status: NodeStatus::Failure,
                ..
            } = ev
                && let Some(Some(name)) = leaves.get(*uid as usize - 1)
                && let Ok(mut f) = failed_node.lock()
            {
                *f = Some(name.clone());
            }
        });
    }
    let dt = 1.0 / spec.sot_hz;
    let substeps = (dt / 1e-3).round().max(1.0);
    let dt = substeps * 1e-3;
    let bt_every = (spec.sot_hz / spec.bt_hz).round().max(1.0) as u64;
    let mut rng = Rng::new(spec.seed ^ 0xd157_0b5e);
    let mut status = NodeStatus::Running;
    let mut k = 0u64;
    let mut ticks = 0u64;
    let mut disturb_at: Option<f64> = None;
    let mut disturbance = None;
    let mut cause = None;
    let mut grasp_goal = None;
    let mut grasp_err: f64 = 0.0;
    let mut was_grasping = false;
    let mut held = false;
    let mut slipped = false;
    let mut on_ramp = false;
    let mut fell_from_ramp = false;
    let mut snapshots = Vec::new();
    let mut last_phase = String::new();
    let snap = |s: &mut Session, label: &str, t: f64, out: &mut Vec<Snapshot>| {
        if let Ok(w) = world(s) {
            out.push(Snapshot {
                label: label.to_owned(),
                t,
                q: w.q(),
                width: sot_core::driver::Gripper::width(w),
                cube: w.cube_pose(),
            });
        }
    };
    snap(&mut s, "start", 0.0, &mut snapshots);
    loop {
        let t = k as f64 * dt;
        if k.is_multiple_of(bt_every) {
            status = s.tick_at(t)?;
            ticks += 1;
            // Disturbances, at a random moment of the phase they belong to.
            let phase = match spec.protocol {
                Protocol::Local => "Above Cube",
                Protocol::Global => "Slope Top",
                Protocol::Robustness => "",
            };
            if disturbance.is_none() && !phase.is_empty() && node_running(&s, phase) {
                let delay = match spec.protocol {
                    Protocol::Local => rng.range(0.2, 0.8),
                    _ => rng.range(0.5, 2.0),
                };
                let at = *disturb_at.get_or_insert(t + delay);
                if t >= at {
                    let w = world(&mut s)?;
                    let from = w.cube_pose().translation.vector;
                    let from = [from.x, from.y, from.z];
                    let to = match spec.protocol {
                        Protocol::Local => teleport(w, &mut rng, |r| {
                            let (d, a) = (r.range(0.03, 0.10), r.range(0.0, std::f64::consts::TAU));
                            [
                                from[0] + d * a.cos(),
                                from[1] + d * a.sin(),
                                r.range(-0.3, 0.3),
                            ]
                        }),
                        _ => teleport(w, &mut rng, |r| {
                            [
                                r.range(0.33, 0.55),
                                r.range(-0.35, -0.15),
                                r.range(-0.4, 0.4),
                            ]
                        }),
                    };
                    if let Some(to) = to {
                        disturbance = Some(Disturbance { t, from, to });
                        snap(&mut s, "disturbance", t, &mut snapshots);
                    }
                }
            }
            // The grasp goal and the estimate's error at the grasp.
            if node_running(&s, "Above Cube")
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
                snap(&mut s, "grasp", t, &mut snapshots);
            }
            was_grasping = grasping;
            for (node, label) in [
                ("At Ramp Foot", "place"),
                ("Slope Top", "push"),
                ("Platform Middle", "platform"),
            ] {
                if node_running(&s, node) && last_phase != label {
                    last_phase = label.to_owned();
                    snap(&mut s, label, t, &mut snapshots);
                }
            }
            if status != NodeStatus::Running {
                break;
            }
        }
        s.control_cycle(t, dt);
        k += 1;
        if k.is_multiple_of(10) {
            let w = world(&mut s)?;
            if w.env_contacts()
                .iter()
                .any(|c| !c.finger && c.force > COLLISION_N)
            {
                cause = Some(Cause::Collision);
                break;
            }
            let c = w.cube_pose().translation.vector;
            let tb = &w.scene().table;
            if c.z < tb.top_z - 0.05
                || (c.x - tb.center[0]).abs() > tb.size[0] / 2.0
                || (c.y - tb.center[1]).abs() > tb.size[1] / 2.0
            {
                cause = Some(Cause::CubeFell);
                break;
            }
            // Slip: the fingers were closed on the cube, and it is no longer between them.
            let in_fingers = w.cube_in_fingers();
            let width = sot_core::driver::Gripper::width(w);
            // Closed pads pushing the cube also touch it: only an open-enough grasp holds it.
            if in_fingers && width >= 0.03 {
                held = true;
            } else if held && width < 0.03 {
                slipped = true;
                held = false;
            } else if width > 0.06 {
                held = false;
            }
            let over = w.scene().ramp.over_ramp(c.x, c.y);
            if over && c.z > w.scene().table.top_z + 0.03 {
                on_ramp = true;
            } else if on_ramp && !over && !in_fingers {
                fell_from_ramp = disturbance.is_none();
                on_ramp = false;
            }
        }
        if t > spec.time_limit {
            cause = Some(Cause::Timeout);
            break;
        }
    }
    if let Some(l) = &logger {
        let _ = l.flush();
    }
    let t_end = k as f64 * dt;
    let w = world(&mut s)?;
    let c = w.cube_pose().translation.vector;
    let ra = &w.scene().ramp;
    let on_platform = ra.over_platform(c.x, c.y)
        && (c.z - (w.scene().table.top_z + ra.height() + w.scene().cube.size / 2.0)).abs() < 0.005;
    let success = cause.is_none() && status == NodeStatus::Success && on_platform;
    let label = if success { "success" } else { "failure" };
    snap(&mut s, label, t_end, &mut snapshots);
    let attempts = s
        .tree
        .blackboards()
        .get_as::<i64>(0, "attempt")
        .ok()
        .flatten()
        .unwrap_or(1)
        .max(1) as u32;
    let failed_node = failed_node.lock().ok().and_then(|f| f.clone());
    // Goals and conditions that follow the camera: failing there means the estimate never
    // settled enough (or lost the cube) for the tree to go on.
    let camera_driven = failed_node.as_deref().is_some_and(|n| {
        matches!(
            n,
            "Find Cube" | "Above Cube" | "At Cube" | "Above Behind Cube" | "Behind Cube"
        )
    });
    let cause = if success {
        None
    } else {
        Some(cause.unwrap_or(if grasp_err > 0.008 || camera_driven {
            Cause::Perception
        } else if slipped {
            Cause::Slip
        } else if fell_from_ramp {
            Cause::CubeFell
        } else {
            Cause::Timeout
        }))
    };
    Ok(TrialResult {
        spec: spec.clone(),
        success,
        attempts,
        cause,
        duration: t_end,
        bt_rate: ticks as f64 / t_end.max(1e-9),
        sot_rate: k as f64 / t_end.max(1e-9),
        disturbance,
        grasp_goal,
        grasp_estimate_error: grasp_err,
        failed_node,
        snapshots,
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
    // A shared index over the trials and scoped threads: the trials are long and few, so a
    // work-stealing pool (rayon) would add a dependency for nothing.
    let next = AtomicUsize::new(0);
    let results: Vec<std::sync::Mutex<Option<Result<TrialResult, String>>>> =
        specs.iter().map(|_| std::sync::Mutex::new(None)).collect();
    std::thread::scope(|scope| {
        for _ in 0..jobs.max(1).min(specs.len().max(1)) {
            scope.spawn(|| {
                loop {
                    let i = next.fetch_add(1, Ordering::Relaxed);
                    let Some(spec) = specs.get(i) else { break };
                    let log = btlog_dir.map(|d| {
                        d.join(format!(
                            "{}-p{}-s{}.btlog",
                            spec.protocol.name(),
                            spec.position + 1,
                            spec.seed
                        ))
                    });
                    let r = run_trial(spec, log.as_deref());
                    if let Ok(r) = &r {
                        progress(r);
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
    results
        .into_iter()
        .map(|m| {
            m.into_inner()
                .ok()
                .flatten()
                .unwrap_or_else(|| Err("a trial did not run".into()))
        })
        .collect()
}

/// The trials of a protocol: robustness is `per_position` trials at each start position; the
/// disturbance protocols spread `trials` over the positions.
pub fn protocol_trials(
    protocol: Protocol,
    trials: usize,
    seed: u64,
    noise_m: f64,
) -> Vec<TrialSpec> {
    let positions = Scene::embedded().cube.start_positions.len().max(1);
    (0..trials)
        .map(|i| {
            let position = match protocol {
                Protocol::Robustness => i / (trials / positions).max(1) % positions,
                _ => i % positions,
            };
            let mut t = TrialSpec::new(
                protocol,
                position,
                seed.wrapping_mul(1000).wrapping_add(i as u64 + 1),
            );
            t.noise_m = noise_m;
            t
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
    let mut s = String::from(
        "protocol,position,seed,noise_mm,outcome,attempts,cause,failed_node,duration_s,bt_hz,sot_hz,disturbed_at_s,grasp_estimate_error_mm,wall_s\n",
    );
    for r in results {
        let _ = writeln!(
            s,
            "{},{},{},{:.1},{},{},{},{},{:.3},{:.1},{:.1},{},{:.2},{:.3}",
            r.spec.protocol.name(),
            r.spec.position + 1,
            r.spec.seed,
            r.spec.noise_m * 1e3,
            if r.success { "success" } else { "failure" },
            r.attempts,
            r.cause.map_or("", Cause::name),
            r.failed_node.as_deref().unwrap_or(""),
            r.duration,
            r.bt_rate,
            r.sot_rate,
            r.disturbance
                .map_or(String::new(), |d| format!("{:.3}", d.t)),
            r.grasp_estimate_error * 1e3,
            r.wall_s
        );
    }
    s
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
        let first = rs.iter().filter(|r| r.success && r.attempts == 1).count();
        serde_json::json!({
            "trials": rs.len(),
            "success": ok,
            "success_pct": if rs.is_empty() { serde_json::Value::Null } else { (100.0 * ok as f64 / rs.len() as f64).into() },
            "first_attempt": first,
        })
    };
    serde_json::json!({
        "experiment": name,
        "trials": results.len(),
        "robustness": by(Protocol::Robustness),
        "local": by(Protocol::Local),
        "global": by(Protocol::Global),
        "failures": failure_counts(results),
        "wall_s": wall_s,
        "simulated_s": results.iter().map(|r| r.duration).sum::<f64>(),
    })
}

/// A storyboard of a trial: the side, front and top views of the robot, the cube and the ramp
/// at its key moments (start, disturbance, grasp, place, push, platform, end), one row each.
pub fn storyboard_svg(r: &TrialResult) -> Result<String, String> {
    let mut scene = Scene::embedded();
    if let Some(p) = scene.cube.start_positions.get(r.spec.position) {
        scene.cube.start = *p;
    }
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
        rows.push(sot_sim::draw::scene_svg(&w, &title));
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

/// The noise sweep as an SVG plot: success rate (%) against the perception noise σ (mm).
pub fn sweep_svg(points: &[(f64, f64)], trials: usize) -> String {
    let (w, h, l, r, t, b) = (640.0, 380.0, 70.0, 30.0, 50.0, 60.0);
    let x_max = points.iter().map(|p| p.0).fold(1.0, f64::max);
    let x = |v: f64| l + (w - l - r) * v / x_max;
    let y = |v: f64| t + (h - t - b) * (1.0 - v / 100.0);
    let mut s = format!(
        "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{w}\" height=\"{h}\" font-family=\"sans-serif\" font-size=\"13\">\n\
         <rect width=\"100%\" height=\"100%\" fill=\"white\"/>\n\
         <text x=\"{l}\" y=\"28\" font-size=\"15\">Success rate against perception noise ({trials} trials per point)</text>\n"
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
    for (sigma, _) in points {
        let _ = writeln!(
            s,
            "<line x1=\"{0:.1}\" y1=\"{1}\" x2=\"{0:.1}\" y2=\"{2}\" stroke=\"#ddd\"/><text x=\"{0:.1}\" y=\"{3}\" text-anchor=\"middle\">{sigma}</text>",
            x(*sigma),
            t,
            h - b,
            h - b + 18.0
        );
    }
    let _ = writeln!(
        s,
        "<text x=\"{:.1}\" y=\"{}\" text-anchor=\"middle\">σ per axis of the camera's position estimate (mm); 1 % outliers</text>",
        (l + w - r) / 2.0,
        h - 18.0
    );
    let _ = writeln!(
        s,
        "<line x1=\"{l}\" y1=\"{0:.1}\" x2=\"{1}\" y2=\"{0:.1}\" stroke=\"#d62728\" stroke-dasharray=\"5 4\"/><text x=\"{2}\" y=\"{3:.1}\" fill=\"#d62728\" text-anchor=\"end\">paper: 94 %</text>",
        y(94.0),
        w - r,
        w - r - 4.0,
        y(94.0) - 6.0
    );
    let path: Vec<String> = points
        .iter()
        .map(|(sx, sy)| format!("{:.1},{:.1}", x(*sx), y(*sy)))
        .collect();
    let _ = writeln!(
        s,
        "<polyline points=\"{}\" fill=\"none\" stroke=\"#1f77b4\" stroke-width=\"2\"/>",
        path.join(" ")
    );
    for (sx, sy) in points {
        let _ = writeln!(
            s,
            "<circle cx=\"{:.1}\" cy=\"{:.1}\" r=\"4\" fill=\"#1f77b4\"/><text x=\"{:.1}\" y=\"{:.1}\">{sy:.0} %</text>",
            x(*sx),
            y(*sy),
            x(*sx) + 6.0,
            y(*sy) - 6.0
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
