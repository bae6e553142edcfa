//! The scene file: geometry and physical parameters of the world, JSON, with an embedded
//! default ([`Scene::default`], `robots/sim/scene.json`). Every field has a default, unknown
//! fields are errors, and an error names the field (`ramp.angle_deg: ...`).

use serde::Deserialize;

/// The embedded default scene.
pub const DEFAULT_SCENE: &str = include_str!("../scene.json");

/// A bad scene file.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{source_name}: {}{message}", if field.is_empty() { String::new() } else { format!("{field}: ") })]
pub struct SceneError {
    /// The file (or `<embedded>`).
    pub source_name: String,
    /// The field, as a path (`cube.start_positions[2]`); empty for the whole document.
    pub field: String,
    /// What is wrong with it.
    pub message: String,
}

/// Physics settings.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Physics {
    /// Step, seconds.
    pub dt: f64,
    /// Gravity along z, m/s².
    pub gravity: f64,
    /// Substeps per step (rapier's `num_solver_iterations`): each one reassembles the arm's
    /// mass matrix, the largest cost of a step.
    pub solver_iterations: usize,
    /// Constraint-solver (PGS) iterations in each substep.
    pub pgs_iterations: usize,
    /// Contact stiffness as a natural frequency, Hz (dynamic–dynamic contacts).
    pub contact_hz: f64,
    /// Contact stiffness against fixed bodies, Hz.
    pub static_contact_hz: f64,
    /// Contact damping ratio.
    pub contact_damping_ratio: f64,
}

impl Default for Physics {
    fn default() -> Self {
        Self {
            dt: 1e-3,
            gravity: -9.81,
            solver_iterations: 1,
            pgs_iterations: 4,
            contact_hz: 600.0,
            static_contact_hz: 600.0,
            contact_damping_ratio: 1.0,
        }
    }
}

/// The arm.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Robot {
    /// Start configuration (7 joints), within the joint limits.
    pub q0: Vec<f64>,
    /// Joint motor stiffness (N·m/rad) toward the integrated command.
    pub motor_stiffness: f64,
    /// Joint motor damping (N·m·s/rad) toward the commanded velocity.
    pub motor_damping: f64,
    /// The integrated command is kept within this of the measured joint (rad), so that an
    /// arm held back by contact does not wind up and jump when it is freed.
    pub max_tracking_lag_rad: f64,
    /// Scales every joint's torque limit (1 = Franka's 87 / 12 N·m); for weaker robots and
    /// tests.
    pub torque_scale: f64,
}

impl Default for Robot {
    fn default() -> Self {
        Self {
            q0: vec![0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785],
            motor_stiffness: 1e5,
            motor_damping: 1e3,
            max_tracking_lag_rad: 0.05,
            torque_scale: 1.0,
        }
    }
}

/// The Franka Hand.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GripperParams {
    /// Full opening, m (Franka Hand: 0.08).
    pub max_width: f64,
    /// Default grasp force per finger, N.
    pub force: f64,
    /// The largest grasp force a command may ask for, N (Franka Hand: 70 continuous).
    pub max_force: f64,
    /// Finger speed, m/s.
    pub speed: f64,
    /// Pad friction coefficient (combined with the other body's by taking the larger).
    pub pad_friction: f64,
    /// Finger motor damping: large, so that a stalled finger presses with its force cap.
    pub motor_damping: f64,
}

impl Default for GripperParams {
    fn default() -> Self {
        Self {
            max_width: 0.08,
            force: 20.0,
            max_force: 70.0,
            speed: 0.05,
            pad_friction: 1.0,
            motor_damping: 1e6,
        }
    }
}

/// The table (a box whose top face is at `top_z`).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Table {
    /// Height of the top face, m.
    pub top_z: f64,
    /// Centre of the top face (x, y), m.
    pub center: [f64; 2],
    /// Size (x, y), m.
    pub size: [f64; 2],
    /// Friction coefficient.
    pub friction: f64,
}

impl Default for Table {
    fn default() -> Self {
        Self {
            top_z: 0.0,
            center: [0.45, 0.0],
            size: [1.0, 1.2],
            friction: 0.5,
        }
    }
}

/// The ramp (one wedge) and the platform at its top.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Ramp {
    /// Where the slope starts on the table (x, y), m: the middle of its lower edge.
    pub foot: [f64; 2],
    /// Uphill direction in the table plane, degrees from +x.
    pub direction_deg: f64,
    /// Slope, degrees.
    pub angle_deg: f64,
    /// Length of the slope along the table, m.
    pub length: f64,
    /// Width across the slope, m.
    pub width: f64,
    /// How far the wedge is sunk into the table, m, so that no seam catches a cube's edge.
    pub sink: f64,
    /// Length of the flat platform after the slope, m.
    pub platform_length: f64,
    /// Friction coefficient.
    pub friction: f64,
}

impl Default for Ramp {
    fn default() -> Self {
        Self {
            foot: [0.62, -0.06],
            direction_deg: 90.0,
            angle_deg: 17.0,
            length: 0.19,
            width: 0.14,
            sink: 0.002,
            platform_length: 0.14,
            friction: 0.5,
        }
    }
}

impl Ramp {
    /// The platform's height above the table, m.
    pub fn height(&self) -> f64 {
        self.length * self.angle_deg.to_radians().tan()
    }
    /// Unit uphill direction in the table plane.
    pub fn dir(&self) -> [f64; 2] {
        let a = self.direction_deg.to_radians();
        [a.cos(), a.sin()]
    }
    /// Whether the point (x, y) is over the platform.
    pub fn over_platform(&self, x: f64, y: f64) -> bool {
        let (s, c) = self.local(x, y);
        s >= self.length && s <= self.length + self.platform_length && c.abs() <= self.width / 2.0
    }
    /// Whether the point (x, y) is over the ramp or the platform.
    pub fn over_ramp(&self, x: f64, y: f64) -> bool {
        let (s, c) = self.local(x, y);
        s >= 0.0 && s <= self.length + self.platform_length && c.abs() <= self.width / 2.0
    }
    /// (along the slope from the foot, across), m.
    pub fn local(&self, x: f64, y: f64) -> (f64, f64) {
        let d = self.dir();
        let (dx, dy) = (x - self.foot[0], y - self.foot[1]);
        (dx * d[0] + dy * d[1], -dx * d[1] + dy * d[0])
    }
}

/// The cube.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Cube {
    /// Edge, m.
    pub size: f64,
    /// Mass, kg.
    pub mass: f64,
    /// Friction coefficient.
    pub friction: f64,
    /// Where it starts: x, y (on the table), yaw (rad).
    pub start: [f64; 3],
    /// The fixed start positions of the robustness protocol: x, y, yaw.
    pub start_positions: Vec<[f64; 3]>,
}

impl Default for Cube {
    fn default() -> Self {
        Self {
            size: 0.04,
            mass: 0.05,
            friction: 0.5,
            start: [0.45, -0.25, 0.0],
            start_positions: vec![
                [0.40, -0.30, 0.0],
                [0.50, -0.30, 0.3],
                [0.45, -0.20, -0.2],
                [0.35, -0.20, 0.5],
                [0.55, -0.22, 0.0],
            ],
        }
    }
}

/// The camera and its marker tracker.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Camera {
    /// Optical centre, m.
    pub position: [f64; 3],
    /// The point it looks at, m.
    pub look_at: [f64; 3],
    /// Frames per second.
    pub rate_hz: f64,
    /// From exposure to publication, s.
    pub latency_s: f64,
    /// Position noise per axis (Gaussian σ), m.
    pub position_sigma_m: f64,
    /// Orientation noise per axis (Gaussian σ of a small rotation vector), rad.
    pub orientation_sigma_rad: f64,
    /// Probability that a frame's estimate is an outlier.
    pub outlier_probability: f64,
    /// Position σ of an outlier, m.
    pub outlier_sigma_m: f64,
    /// A constant error added to every position estimate (a miscalibrated camera), m.
    pub bias_m: [f64; 3],
    /// The noise model: `realistic` (a time-of-flight camera's, [`RealisticCamera`]) or
    /// `ideal` (independent Gaussian noise per frame from the σ fields above).
    pub model: CameraModel,
    /// The realistic model's figures.
    pub realistic: RealisticCamera,
}

/// Which camera noise model a scene uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum CameraModel {
    /// Depth-dependent, anisotropic, temporally correlated noise with a per-trial bias,
    /// bursts, dropouts at occlusion edges and latency jitter ([`RealisticCamera`]).
    #[default]
    Realistic,
    /// Independent, isotropic Gaussian noise per frame with single-frame outliers.
    Ideal,
}

impl CameraModel {
    /// Its name in scene files and on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Self::Realistic => "realistic",
            Self::Ideal => "ideal",
        }
    }
}

/// A time-of-flight RGB-D camera (a Kinect V2) with a marker tracker on a cube.
///
/// The figures follow the Kinect V2 literature:
/// - axial (depth) noise grows with distance, roughly as `a + b·d²`: 1–2 mm at 1 m and
///   2–4 mm at 1.5–2 m (Fankhauser et al., "Kinect v2 for mobile robot navigation:
///   evaluation and modeling", ICAR 2015; Corti et al., "A metrological characterization of
///   the Kinect V2 time-of-flight camera", RAS 2016), while lateral noise is smaller
///   (Fankhauser et al.: about a third to a half of the axial);
/// - the error is correlated from frame to frame (multipath and the temperature drift of a
///   ToF sensor, and a marker detector's corner jitter over similar images): an AR(1)
///   process with a correlation time of a few tenths of a second;
/// - each setup has its own calibration error: a bias drawn once per trial (extrinsic
///   calibration of a few mm, larger along the depth axis);
/// - a marker's orientation gets worse as it is seen at a grazing angle (the error of a
///   planar pose estimate grows roughly as 1 / cos θ);
/// - bad detections come in bursts of several frames (a reflection, a half-hidden marker),
///   and frames drop near occlusion edges.
///
/// Every figure is a field of the scene file; `sotbt experiment --noise-mm` scales the σ's.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RealisticCamera {
    /// Axial σ = `axial_sigma_m[0] + axial_sigma_m[1]·d²` (m, d in m).
    pub axial_sigma_m: [f64; 2],
    /// Lateral σ as a share of the axial σ.
    pub lateral_ratio: f64,
    /// Correlation time of the AR(1) part of the noise, s.
    pub correlation_time_s: f64,
    /// Share of the noise's variance that is correlated (the rest is white), 0–1.
    pub correlated_share: f64,
    /// σ of the per-trial bias, m: `[lateral, axial]`, in the camera's frame.
    pub bias_sigma_m: [f64; 2],
    /// Orientation σ per axis for a marker seen face on, rad.
    pub orientation_sigma_rad: f64,
    /// The orientation σ is divided by `max(cos θ, min_cos)`, θ the viewing angle of the
    /// marker face seen best.
    pub min_cos: f64,
    /// Bursts of bad estimates start at this rate, 1/s.
    pub burst_rate_hz: f64,
    /// A burst lasts between these, s.
    pub burst_duration_s: [f64; 2],
    /// A burst's offset: σ per axis, m (one offset for the whole burst, plus the usual noise).
    pub burst_sigma_m: f64,
    /// A frame whose line of sight passes this close (m) to an occluder's edge is near it.
    pub edge_margin_m: f64,
    /// Probability that a frame near an occlusion edge is dropped.
    pub edge_dropout_probability: f64,
    /// Latency jitter: each estimate is published `latency_s + U(0, jitter)` after its frame.
    pub latency_jitter_s: f64,
    /// The depth at which `--noise-mm` is the axial σ, m.
    pub reference_depth_m: f64,
}

impl Default for RealisticCamera {
    fn default() -> Self {
        Self {
            axial_sigma_m: [0.0008, 0.001],
            lateral_ratio: 0.5,
            correlation_time_s: 0.4,
            correlated_share: 0.6,
            bias_sigma_m: [0.0015, 0.003],
            orientation_sigma_rad: 0.01,
            min_cos: 0.25,
            burst_rate_hz: 0.1,
            burst_duration_s: [0.1, 0.3],
            burst_sigma_m: 0.03,
            edge_margin_m: 0.015,
            edge_dropout_probability: 0.5,
            latency_jitter_s: 0.02,
            reference_depth_m: 1.5,
        }
    }
}

impl RealisticCamera {
    /// Axial σ at depth `d`, m.
    pub fn axial_sigma(&self, d: f64) -> f64 {
        self.axial_sigma_m[0] + self.axial_sigma_m[1] * d * d
    }
    /// Scales every noise σ (axial, lateral through it, orientation) so that the axial σ at
    /// the reference depth is `sigma_m`; bias and bursts are left alone.
    pub fn scale_to(&mut self, sigma_m: f64) {
        let now = self.axial_sigma(self.reference_depth_m);
        let k = if now > 0.0 { sigma_m / now } else { 0.0 };
        self.axial_sigma_m = self.axial_sigma_m.map(|v| v * k);
        self.orientation_sigma_rad *= k;
    }
    /// No noise of any kind: the true pose (after the latency), for tests.
    pub fn noiseless() -> Self {
        Self {
            axial_sigma_m: [0.0, 0.0],
            bias_sigma_m: [0.0, 0.0],
            orientation_sigma_rad: 0.0,
            burst_rate_hz: 0.0,
            edge_dropout_probability: 0.0,
            latency_jitter_s: 0.0,
            ..Self::default()
        }
    }
}

/// The perception filter between the camera and the controller
/// ([`sot_core::perception::EstimateFilter`]).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Perception {
    /// Whether the camera's estimates are filtered before they reach the controller.
    pub filter: bool,
    /// Measurement σ for estimates without a covariance, m.
    pub measurement_sigma_m: f64,
    /// Multiplies the camera's reported covariance (its error is correlated over frames).
    pub covariance_inflation: f64,
    /// Acceleration noise density, m²/s³.
    pub acceleration_noise: f64,
    /// Velocity damping, 1/s.
    pub velocity_damping: f64,
    /// Innovation gate (squared Mahalanobis distance, 3 degrees of freedom).
    pub gate: f64,
    /// Estimates closer than this to the prediction are never held out, m.
    pub min_gate_m: f64,
    /// Held-out estimates that agree this long (s) are a real move.
    pub reset_after_s: f64,
    /// ... when within this of one another, m.
    pub jump_agreement_m: f64,
    /// Share of the way the orientation moves per accepted estimate.
    pub orientation_gain: f64,
    /// Orientation gate, rad.
    pub max_rotation_jump_rad: f64,
}

impl Default for Perception {
    fn default() -> Self {
        let f = sot_core::perception::FilterSettings::default();
        Self {
            filter: true,
            measurement_sigma_m: f.measurement_sigma_m,
            covariance_inflation: f.covariance_inflation,
            acceleration_noise: f.acceleration_noise,
            velocity_damping: f.velocity_damping,
            gate: f.gate,
            min_gate_m: f.min_gate_m,
            reset_after_s: f.reset_after_s,
            jump_agreement_m: f.jump_agreement_m,
            orientation_gain: f.orientation_gain,
            max_rotation_jump_rad: f.max_rotation_jump_rad,
        }
    }
}

impl Perception {
    /// The filter's settings.
    pub fn settings(&self) -> sot_core::perception::FilterSettings {
        sot_core::perception::FilterSettings {
            measurement_sigma_m: self.measurement_sigma_m,
            covariance_inflation: self.covariance_inflation,
            acceleration_noise: self.acceleration_noise,
            velocity_damping: self.velocity_damping,
            gate: self.gate,
            min_gate_m: self.min_gate_m,
            reset_after_s: self.reset_after_s,
            jump_agreement_m: self.jump_agreement_m,
            orientation_gain: self.orientation_gain,
            max_rotation_jump_rad: self.max_rotation_jump_rad,
        }
    }
}

impl Default for Camera {
    fn default() -> Self {
        Self {
            position: [0.6, 1.0, 0.9],
            look_at: [0.55, -0.1, 0.0],
            rate_hz: 30.0,
            latency_s: 0.05,
            position_sigma_m: 0.002,
            orientation_sigma_rad: 0.01,
            outlier_probability: 0.01,
            outlier_sigma_m: 0.03,
            bias_m: [0.0; 3],
            model: CameraModel::Realistic,
            realistic: RealisticCamera::default(),
        }
    }
}

/// Everything in the world.
#[derive(Debug, Clone, PartialEq, Deserialize, Default)]
#[serde(deny_unknown_fields, default)]
pub struct Scene {
    /// Physics settings.
    pub physics: Physics,
    /// The arm.
    pub robot: Robot,
    /// The hand.
    pub gripper: GripperParams,
    /// The table.
    pub table: Table,
    /// The ramp and platform.
    pub ramp: Ramp,
    /// The cube.
    pub cube: Cube,
    /// The camera.
    pub camera: Camera,
    /// The filter between the camera and the controller.
    pub perception: Perception,
}

impl Scene {
    /// The embedded default scene.
    pub fn embedded() -> Self {
        // The embedded file is checked by a test; falling back to the built-in defaults keeps
        // this infallible.
        Self::parse(DEFAULT_SCENE, "<embedded>").unwrap_or_default()
    }

    /// Reads a scene file.
    pub fn from_file(path: &std::path::Path) -> Result<Self, SceneError> {
        let name = path.display().to_string();
        let text = sot_core::files::read_text(path, sot_core::files::CONFIG_MAX_BYTES).map_err(
            |message| SceneError {
                source_name: name.clone(),
                field: String::new(),
                message,
            },
        )?;
        Self::parse(&text, &name)
    }

    /// Parses and checks a scene; errors name `source_name` and the field.
    pub fn parse(text: &str, source_name: &str) -> Result<Self, SceneError> {
        let de = &mut serde_json::Deserializer::from_str(text);
        let scene: Scene = serde_path_to_error::deserialize(de).map_err(|e| SceneError {
            source_name: source_name.to_owned(),
            field: e.path().to_string(),
            message: e.inner().to_string(),
        })?;
        scene.check().map_err(|(field, message)| SceneError {
            source_name: source_name.to_owned(),
            field,
            message,
        })?;
        Ok(scene)
    }

    /// Checks every value's range; the error is (field, message).
    pub fn check(&self) -> Result<(), (String, String)> {
        // A value as the user would write it: 1e-300, not three hundred zeros.
        fn num(v: f64) -> String {
            if v != 0.0 && v.is_finite() && !(1e-4..1e7).contains(&v.abs()) {
                format!("{v:e}")
            } else {
                format!("{v}")
            }
        }
        fn pos(field: &str, v: f64) -> Result<(), (String, String)> {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err((
                    field.into(),
                    format!("must be a positive number, found {}", num(v)),
                ))
            }
        }
        fn nonneg(field: &str, v: f64) -> Result<(), (String, String)> {
            if v.is_finite() && v >= 0.0 {
                Ok(())
            } else {
                Err((field.into(), format!("must be ≥ 0, found {}", num(v))))
            }
        }
        fn finite(field: &str, v: &[f64]) -> Result<(), (String, String)> {
            match v.iter().find(|x| !x.is_finite()) {
                None => Ok(()),
                Some(x) => Err((field.into(), format!("must be finite, found {x}"))),
            }
        }
        // Physical ranges, wide enough for any real robot cell, narrow enough that the
        // physics world neither overflows nor takes hours per simulated second.
        fn within(field: &str, v: f64, lo: f64, hi: f64) -> Result<(), (String, String)> {
            if v.is_finite() && (lo..=hi).contains(&v) {
                Ok(())
            } else {
                Err((
                    field.into(),
                    format!("must be between {lo} and {hi}, found {}", num(v)),
                ))
            }
        }
        fn each_within(field: &str, v: &[f64], lo: f64, hi: f64) -> Result<(), (String, String)> {
            for (i, x) in v.iter().enumerate() {
                within(&format!("{field}[{i}]"), *x, lo, hi)?;
            }
            Ok(())
        }
        let p = &self.physics;
        pos("physics.dt", p.dt)?;
        if p.dt < 1e-5 {
            return Err((
                "physics.dt".into(),
                format!(
                    "{} s is finer than 1e-5 s: a simulated second would take 100,000 steps or more",
                    num(p.dt)
                ),
            ));
        }
        within("physics.gravity", p.gravity, -100.0, 100.0)?;
        within("physics.contact_hz", p.contact_hz, 1e-3, 1e5)?;
        within("physics.static_contact_hz", p.static_contact_hz, 1e-3, 1e5)?;
        within(
            "physics.contact_damping_ratio",
            p.contact_damping_ratio,
            1e-6,
            100.0,
        )?;
        let r = &self.robot;
        within("robot.motor_stiffness", r.motor_stiffness, 1e-6, 1e9)?;
        within("robot.motor_damping", r.motor_damping, 1e-6, 1e8)?;
        within(
            "robot.max_tracking_lag_rad",
            r.max_tracking_lag_rad,
            1e-6,
            std::f64::consts::PI,
        )?;
        within("robot.torque_scale", r.torque_scale, 1e-6, 100.0)?;
        let g = &self.gripper;
        within("gripper.max_force", g.max_force, 1e-6, 1e4)?;
        within("gripper.speed", g.speed, 1e-6, 10.0)?;
        within("gripper.pad_friction", g.pad_friction, 0.0, 10.0)?;
        within("gripper.motor_damping", g.motor_damping, 1e-6, 1e10)?;
        let t = &self.table;
        within("table.top_z", t.top_z, -2.0, 2.0)?;
        each_within("table.center", &t.center, -10.0, 10.0)?;
        each_within("table.size", &t.size, 1e-3, 20.0)?;
        within("table.friction", t.friction, 0.0, 10.0)?;
        let ra = &self.ramp;
        each_within("ramp.foot", &ra.foot, -10.0, 10.0)?;
        within("ramp.length", ra.length, 1e-3, 10.0)?;
        within("ramp.width", ra.width, 1e-3, 10.0)?;
        within("ramp.sink", ra.sink, 0.0, 0.1)?;
        within("ramp.platform_length", ra.platform_length, 1e-3, 10.0)?;
        within("ramp.friction", ra.friction, 0.0, 10.0)?;
        let c = &self.cube;
        within("cube.size", c.size, 5e-3, 1.0)?;
        within("cube.mass", c.mass, 1e-3, 100.0)?;
        within("cube.friction", c.friction, 0.0, 10.0)?;
        let cam = &self.camera;
        each_within("camera.position", &cam.position, -50.0, 50.0)?;
        each_within("camera.look_at", &cam.look_at, -50.0, 50.0)?;
        within("camera.rate_hz", cam.rate_hz, 1e-3, 1e4)?;
        within("camera.latency_s", cam.latency_s, 0.0, 10.0)?;
        if p.dt > 0.01 {
            return Err((
                "physics.dt".into(),
                format!("{} s is too coarse for grasping (at most 0.01)", p.dt),
            ));
        }
        finite("physics.gravity", &[p.gravity])?;
        if p.solver_iterations == 0 || p.solver_iterations > 64 {
            return Err((
                "physics.solver_iterations".into(),
                format!("must be 1 to 64, found {}", p.solver_iterations),
            ));
        }
        if p.pgs_iterations == 0 || p.pgs_iterations > 64 {
            return Err((
                "physics.pgs_iterations".into(),
                format!("must be 1 to 64, found {}", p.pgs_iterations),
            ));
        }
        pos("physics.contact_hz", p.contact_hz)?;
        pos("physics.static_contact_hz", p.static_contact_hz)?;
        pos("physics.contact_damping_ratio", p.contact_damping_ratio)?;
        let r = &self.robot;
        if r.q0.len() != 7 {
            return Err((
                "robot.q0".into(),
                format!("needs 7 joint values, found {}", r.q0.len()),
            ));
        }
        finite("robot.q0", &r.q0)?;
        let limits = sot_core::RobotModel::limits(&sot_panda::Panda::new()).clone();
        for (i, q) in r.q0.iter().enumerate() {
            if *q < limits.q_min[i] || *q > limits.q_max[i] {
                return Err((
                    format!("robot.q0[{i}]"),
                    format!(
                        "{q} is outside joint {}'s limits [{}, {}]",
                        i + 1,
                        limits.q_min[i],
                        limits.q_max[i]
                    ),
                ));
            }
        }
        pos("robot.motor_stiffness", r.motor_stiffness)?;
        pos("robot.motor_damping", r.motor_damping)?;
        pos("robot.max_tracking_lag_rad", r.max_tracking_lag_rad)?;
        pos("robot.torque_scale", r.torque_scale)?;
        let g = &self.gripper;
        pos("gripper.max_width", g.max_width)?;
        if g.max_width > 0.2 {
            return Err((
                "gripper.max_width".into(),
                format!(
                    "{} m is wider than any parallel gripper (at most 0.2)",
                    g.max_width
                ),
            ));
        }
        pos("gripper.max_force", g.max_force)?;
        pos("gripper.force", g.force)?;
        if g.force > g.max_force {
            return Err((
                "gripper.force".into(),
                format!(
                    "{} N is above gripper.max_force ({} N)",
                    g.force, g.max_force
                ),
            ));
        }
        pos("gripper.speed", g.speed)?;
        nonneg("gripper.pad_friction", g.pad_friction)?;
        pos("gripper.motor_damping", g.motor_damping)?;
        let t = &self.table;
        finite("table.top_z", &[t.top_z])?;
        finite("table.center", &t.center)?;
        pos("table.size[0]", t.size[0])?;
        pos("table.size[1]", t.size[1])?;
        nonneg("table.friction", t.friction)?;
        let ra = &self.ramp;
        finite("ramp.foot", &ra.foot)?;
        finite("ramp.direction_deg", &[ra.direction_deg])?;
        if !(ra.angle_deg > 0.0 && ra.angle_deg < 45.0) {
            return Err((
                "ramp.angle_deg".into(),
                format!("must be between 0 and 45 degrees, found {}", ra.angle_deg),
            ));
        }
        pos("ramp.length", ra.length)?;
        pos("ramp.width", ra.width)?;
        nonneg("ramp.sink", ra.sink)?;
        pos("ramp.platform_length", ra.platform_length)?;
        nonneg("ramp.friction", ra.friction)?;
        let c = &self.cube;
        pos("cube.size", c.size)?;
        if c.size >= g.max_width {
            return Err((
                "cube.size".into(),
                format!(
                    "a {} m cube does not fit in a {} m gripper",
                    c.size, g.max_width
                ),
            ));
        }
        pos("cube.mass", c.mass)?;
        nonneg("cube.friction", c.friction)?;
        self.check_cube_start("cube.start", c.start)?;
        for (i, s) in c.start_positions.iter().enumerate() {
            self.check_cube_start(&format!("cube.start_positions[{i}]"), *s)?;
        }
        let cam = &self.camera;
        finite("camera.position", &cam.position)?;
        finite("camera.look_at", &cam.look_at)?;
        let d: f64 = (0..3)
            .map(|i| (cam.look_at[i] - cam.position[i]).powi(2))
            .sum();
        if d < 1e-6 {
            return Err((
                "camera.look_at".into(),
                "must differ from camera.position".into(),
            ));
        }
        pos("camera.rate_hz", cam.rate_hz)?;
        nonneg("camera.latency_s", cam.latency_s)?;
        nonneg("camera.position_sigma_m", cam.position_sigma_m)?;
        nonneg("camera.orientation_sigma_rad", cam.orientation_sigma_rad)?;
        if !(0.0..=1.0).contains(&cam.outlier_probability) {
            return Err((
                "camera.outlier_probability".into(),
                format!("must be in [0, 1], found {}", cam.outlier_probability),
            ));
        }
        nonneg("camera.outlier_sigma_m", cam.outlier_sigma_m)?;
        finite("camera.bias_m", &cam.bias_m)?;
        let rc = &cam.realistic;
        for (i, v) in rc.axial_sigma_m.iter().enumerate() {
            nonneg(&format!("camera.realistic.axial_sigma_m[{i}]"), *v)?;
        }
        nonneg("camera.realistic.lateral_ratio", rc.lateral_ratio)?;
        pos("camera.realistic.correlation_time_s", rc.correlation_time_s)?;
        if !(0.0..=1.0).contains(&rc.correlated_share) {
            return Err((
                "camera.realistic.correlated_share".into(),
                format!("must be in [0, 1], found {}", rc.correlated_share),
            ));
        }
        for (i, v) in rc.bias_sigma_m.iter().enumerate() {
            nonneg(&format!("camera.realistic.bias_sigma_m[{i}]"), *v)?;
        }
        nonneg(
            "camera.realistic.orientation_sigma_rad",
            rc.orientation_sigma_rad,
        )?;
        if !(rc.min_cos > 0.0 && rc.min_cos <= 1.0) {
            return Err((
                "camera.realistic.min_cos".into(),
                format!("must be in (0, 1], found {}", rc.min_cos),
            ));
        }
        nonneg("camera.realistic.burst_rate_hz", rc.burst_rate_hz)?;
        let [d0, d1] = rc.burst_duration_s;
        if !(d0.is_finite() && d1.is_finite() && d0 >= 0.0 && d1 >= d0) {
            return Err((
                "camera.realistic.burst_duration_s".into(),
                format!(
                    "must be [shortest, longest] with 0 ≤ shortest ≤ longest, found [{d0}, {d1}]"
                ),
            ));
        }
        nonneg("camera.realistic.burst_sigma_m", rc.burst_sigma_m)?;
        nonneg("camera.realistic.edge_margin_m", rc.edge_margin_m)?;
        if !(0.0..=1.0).contains(&rc.edge_dropout_probability) {
            return Err((
                "camera.realistic.edge_dropout_probability".into(),
                format!("must be in [0, 1], found {}", rc.edge_dropout_probability),
            ));
        }
        nonneg("camera.realistic.latency_jitter_s", rc.latency_jitter_s)?;
        pos("camera.realistic.reference_depth_m", rc.reference_depth_m)?;
        let pe = &self.perception;
        pos("perception.measurement_sigma_m", pe.measurement_sigma_m)?;
        pos("perception.covariance_inflation", pe.covariance_inflation)?;
        nonneg("perception.acceleration_noise", pe.acceleration_noise)?;
        nonneg("perception.velocity_damping", pe.velocity_damping)?;
        pos("perception.gate", pe.gate)?;
        nonneg("perception.min_gate_m", pe.min_gate_m)?;
        nonneg("perception.reset_after_s", pe.reset_after_s)?;
        pos("perception.jump_agreement_m", pe.jump_agreement_m)?;
        if !(pe.orientation_gain > 0.0 && pe.orientation_gain <= 1.0) {
            return Err((
                "perception.orientation_gain".into(),
                format!("must be in (0, 1], found {}", pe.orientation_gain),
            ));
        }
        pos("perception.max_rotation_jump_rad", pe.max_rotation_jump_rad)?;
        Ok(())
    }

    /// A cube start must be finite, on the table, and clear of the ramp (a cube spawned
    /// inside another body would be thrown out of it by the contact solver).
    pub fn check_cube_start(&self, field: &str, s: [f64; 3]) -> Result<(), (String, String)> {
        if s.iter().any(|v| !v.is_finite()) {
            return Err((field.into(), "must be finite".into()));
        }
        let t = &self.table;
        let h = self.cube.size / 2.0;
        let inside = (s[0] - t.center[0]).abs() <= t.size[0] / 2.0 - h
            && (s[1] - t.center[1]).abs() <= t.size[1] / 2.0 - h;
        if !inside {
            return Err((
                field.into(),
                format!("({}, {}) is not on the table", s[0], s[1]),
            ));
        }
        // The cube's footprint (its circumscribed circle) against the ramp's.
        let r = h * std::f64::consts::SQRT_2;
        let ra = &self.ramp;
        let (along, across) = ra.local(s[0], s[1]);
        if along > -r
            && along < ra.length + ra.platform_length + r
            && across.abs() < ra.width / 2.0 + r
        {
            return Err((
                field.into(),
                format!(
                    "({}, {}) overlaps the ramp; a cube starts on the table",
                    s[0], s[1]
                ),
            ));
        }
        // Clear of the robot's base (a 0.12 m radius column at the origin).
        if (s[0] * s[0] + s[1] * s[1]).sqrt() < 0.12 + r {
            return Err((
                field.into(),
                format!("({}, {}) is inside the robot's base", s[0], s[1]),
            ));
        }
        Ok(())
    }
}
