//! The simulated camera with a fiducial-marker tracker: frames at a fixed rate, each estimate
//! published after a latency. Two noise models ([`CameraModel`]):
//!
//! - **realistic** (the default): a time-of-flight camera's error, as
//!   [`RealisticCamera`] describes it: axial σ growing with depth and a smaller lateral σ,
//!   correlated from frame to frame (AR(1)), a bias drawn once per trial, orientation error
//!   growing at grazing angles, multi-frame bursts, frames dropped near occlusion edges and
//!   latency jitter. Each estimate carries the covariance of its nominal (white + correlated)
//!   noise, as a tracker with a depth model would report it.
//! - **ideal**: independent isotropic Gaussian noise per frame and single-frame outliers.
//!
//! Either way there is no estimate while the line of sight to the cube is blocked.

use nalgebra::{Isometry3, Matrix3, UnitQuaternion, Vector3};
use rand::rngs::StdRng;
use rand::{RngExt, SeedableRng};
use rand_distr::StandardNormal;
use sot_core::driver::ObjectEstimate;

use crate::scene::{Camera, CameraModel, RealisticCamera};

/// What the world saw of the cube when a frame was due.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Sight {
    /// The line of sight to the cube's centre is clear.
    pub visible: bool,
    /// ... and passes within the edge margin of an occluder.
    pub near_edge: bool,
}

/// An orthonormal frame whose third axis looks from `eye` to `p`: (lateral 1, lateral 2,
/// axial).
pub fn view_axes(eye: &Vector3<f64>, p: &Vector3<f64>) -> [Vector3<f64>; 3] {
    let z = (p - eye).try_normalize(1e-12).unwrap_or_else(Vector3::z);
    let helper = if z.z.abs() < 0.9 {
        Vector3::z()
    } else {
        Vector3::x()
    };
    let x = helper.cross(&z).normalize();
    let y = z.cross(&x);
    [x, y, z]
}

/// Pending estimates are kept in a fixed ring: at 30 Hz and 50 ms latency two are in flight,
/// and the ring never allocates after construction.
const RING: usize = 64;

/// What the camera did with one frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct CameraStats {
    /// Frames taken.
    pub frames: u64,
    /// Frames with the cube hidden (no estimate).
    pub occluded: u64,
    /// Estimates that were outliers (ideal model) or in a burst (realistic model).
    pub outliers: u64,
    /// Frames dropped near an occlusion edge.
    pub edge_dropouts: u64,
    /// Bursts started.
    pub bursts: u64,
}

/// A marker tracker on a fixed camera.
#[derive(Debug)]
pub struct MarkerTracker {
    cfg: Camera,
    rng: StdRng,
    next_frame: f64,
    ring: [Option<(f64, ObjectEstimate)>; RING],
    head: usize,
    published: Option<ObjectEstimate>,
    stats: CameraStats,
    visible: bool,
    // The realistic model's state: the AR(1) noise (unit variance, camera axes), the
    // trial's bias (world), the current burst (until, offset).
    ar: Vector3<f64>,
    last_frame: f64,
    bias: Vector3<f64>,
    burst: Option<(f64, Vector3<f64>)>,
}

impl MarkerTracker {
    /// A tracker with the camera settings `cfg`; `seed` fixes its noise.
    pub fn new(cfg: Camera, seed: u64) -> Self {
        let mut t = Self {
            cfg,
            rng: StdRng::seed_from_u64(seed ^ 0x5eed_ca3e_7a11_0001),
            next_frame: 0.0,
            ring: [None; RING],
            head: 0,
            published: None,
            stats: CameraStats::default(),
            visible: false,
            ar: Vector3::zeros(),
            last_frame: f64::NEG_INFINITY,
            bias: Vector3::zeros(),
            burst: None,
        };
        t.draw_bias();
        // The AR(1) state starts in its stationary distribution.
        t.ar = Vector3::new(t.normal(1.0), t.normal(1.0), t.normal(1.0));
        t
    }

    /// The trial's bias: drawn in the camera's frame (looking at `look_at`), kept in the
    /// world's.
    fn draw_bias(&mut self) {
        let [bl, ba] = self.cfg.realistic.bias_sigma_m;
        let eye = Vector3::from(self.cfg.position);
        let [x, y, z] = view_axes(&eye, &Vector3::from(self.cfg.look_at));
        let (a, b, c) = (self.normal(bl), self.normal(bl), self.normal(ba));
        self.bias = x * a + y * b + z * c;
    }

    /// The bias this trial's camera adds to every estimate (world frame, m), beside the fixed
    /// `bias_m`.
    pub fn trial_bias(&self) -> [f64; 3] {
        match self.cfg.model {
            CameraModel::Realistic => [self.bias.x, self.bias.y, self.bias.z],
            CameraModel::Ideal => [0.0; 3],
        }
    }

    /// Replaces the realistic model's figures (and draws the trial's bias again).
    pub fn set_realistic(&mut self, r: RealisticCamera) {
        self.cfg.realistic = r;
        self.draw_bias();
    }

    /// The settings.
    pub fn config(&self) -> &Camera {
        &self.cfg
    }

    /// Replaces the noise figures (σ, outliers) and keeps the rest.
    pub fn set_noise(&mut self, position_sigma_m: f64, orientation_sigma_rad: f64, outliers: f64) {
        self.cfg.position_sigma_m = position_sigma_m.max(0.0);
        self.cfg.orientation_sigma_rad = orientation_sigma_rad.max(0.0);
        self.cfg.outlier_probability = outliers.clamp(0.0, 1.0);
    }

    /// Counters.
    pub fn stats(&self) -> CameraStats {
        self.stats
    }

    /// Whether the last frame saw the cube.
    pub fn visible(&self) -> bool {
        self.visible
    }

    fn normal(&mut self, sigma: f64) -> f64 {
        if sigma == 0.0 {
            return 0.0;
        }
        let z: f64 = self.rng.sample(StandardNormal);
        sigma * z
    }

    /// Whether [`step`](Self::step) at time `t` takes a frame (so the caller need only test
    /// the line of sight then).
    pub fn frame_due(&self, t: f64) -> bool {
        t + 1e-12 >= self.next_frame
    }

    /// Advances to time `t` with the cube at `truth`; `visible` says whether the line of
    /// sight is clear. Takes a frame when one is due, and publishes what is past its latency.
    pub fn step(&mut self, t: f64, truth: &Isometry3<f64>, visible: bool) {
        self.step_with(
            t,
            truth,
            Sight {
                visible,
                near_edge: false,
            },
        );
    }

    /// [`step`](Self::step) with what the world saw: whether the line of sight is clear, and
    /// whether it passes near an occluder's edge.
    pub fn step_with(&mut self, t: f64, truth: &Isometry3<f64>, sight: Sight) {
        let period = 1.0 / self.cfg.rate_hz;
        if self.frame_due(t) {
            self.next_frame += period;
            if self.next_frame <= t {
                // After a long jump in time, resume the schedule from now.
                self.next_frame = t + period;
            }
            self.stats.frames += 1;
            self.visible = sight.visible;
            let frame = if !sight.visible {
                self.stats.occluded += 1;
                None
            } else {
                match self.cfg.model {
                    CameraModel::Ideal => Some(self.ideal_frame(t, truth)),
                    CameraModel::Realistic => self.realistic_frame(t, truth, sight),
                }
            };
            if let Some((at, est)) = frame {
                self.ring[self.head] = Some((at, est));
                self.head = (self.head + 1) % RING;
            }
        }
        // Publish every estimate whose latency has passed, newest stamp kept.
        for i in 0..RING {
            let k = (self.head + i) % RING;
            if let Some((at, est)) = self.ring[k]
                && at <= t + 1e-12
            {
                if self.published.is_none_or(|p| p.stamp <= est.stamp) {
                    self.published = Some(est);
                }
                self.ring[k] = None;
            }
        }
    }

    fn ideal_frame(&mut self, t: f64, truth: &Isometry3<f64>) -> (f64, ObjectEstimate) {
        let outlier = self.cfg.outlier_probability > 0.0
            && self.rng.random::<f64>() < self.cfg.outlier_probability;
        let sigma = if outlier {
            self.stats.outliers += 1;
            self.cfg.outlier_sigma_m
        } else {
            self.cfg.position_sigma_m
        };
        let p = truth.translation.vector
            + Vector3::from(self.cfg.bias_m)
            + Vector3::new(self.normal(sigma), self.normal(sigma), self.normal(sigma));
        let rs = self.cfg.orientation_sigma_rad;
        let w = Vector3::new(self.normal(rs), self.normal(rs), self.normal(rs));
        let r = UnitQuaternion::from_scaled_axis(w) * truth.rotation;
        let q = r.quaternion();
        let est = ObjectEstimate {
            stamp: t,
            position: [p.x, p.y, p.z],
            orientation: [q.w, q.i, q.j, q.k],
            position_covariance: None,
        };
        (t + self.cfg.latency_s, est)
    }

    /// The realistic model's frame, or `None` when it is dropped near an occlusion edge.
    fn realistic_frame(
        &mut self,
        t: f64,
        truth: &Isometry3<f64>,
        sight: Sight,
    ) -> Option<(f64, ObjectEstimate)> {
        let rc = self.cfg.realistic.clone();
        if sight.near_edge
            && rc.edge_dropout_probability > 0.0
            && self.rng.random::<f64>() < rc.edge_dropout_probability
        {
            self.stats.edge_dropouts += 1;
            return None;
        }
        let eye = Vector3::from(self.cfg.position);
        let p_true = truth.translation.vector;
        let depth = (p_true - eye).norm();
        let axes = view_axes(&eye, &p_true);
        let s_ax = rc.axial_sigma(depth);
        let s_lat = s_ax * rc.lateral_ratio;
        let sig = [s_lat, s_lat, s_ax];
        // AR(1): φ from the time since the last frame (a gap decorrelates more).
        let dt = (t - self.last_frame).max(0.0);
        self.last_frame = t;
        let phi = (-dt / rc.correlation_time_s).exp();
        let innov = (1.0 - phi * phi).max(0.0).sqrt();
        for i in 0..3 {
            let n = self.normal(1.0);
            self.ar[i] = phi * self.ar[i] + innov * n;
        }
        let (sc, sw) = (
            rc.correlated_share.sqrt(),
            (1.0 - rc.correlated_share).sqrt(),
        );
        let mut err = Vector3::zeros();
        let mut cov = Matrix3::zeros();
        for i in 0..3 {
            let white = self.normal(1.0);
            err += axes[i] * (sig[i] * (sc * self.ar[i] + sw * white));
            cov += axes[i] * axes[i].transpose() * (sig[i] * sig[i]);
        }
        // Bursts: one offset for the whole burst.
        if let Some((until, _)) = self.burst
            && t >= until
        {
            self.burst = None;
        }
        if self.burst.is_none()
            && rc.burst_rate_hz > 0.0
            && self.rng.random::<f64>() < rc.burst_rate_hz / self.cfg.rate_hz
        {
            let [d0, d1] = rc.burst_duration_s;
            let d = d0 + (d1 - d0) * self.rng.random::<f64>();
            let bs = rc.burst_sigma_m;
            let off = Vector3::new(self.normal(bs), self.normal(bs), self.normal(bs));
            self.burst = Some((t + d, off));
            self.stats.bursts += 1;
        }
        if let Some((_, off)) = self.burst {
            err += off;
            self.stats.outliers += 1;
        }
        let p = p_true + self.bias + Vector3::from(self.cfg.bias_m) + err;
        // Orientation: the best-seen face's viewing angle.
        let view = (eye - p_true)
            .try_normalize(1e-12)
            .unwrap_or_else(Vector3::z);
        let cos = (0..3)
            .map(|i| {
                let mut a = Vector3::zeros();
                a[i] = 1.0;
                (truth.rotation * a).dot(&view).abs()
            })
            .fold(0.0, f64::max);
        let rs = rc.orientation_sigma_rad / cos.max(rc.min_cos);
        let w = Vector3::new(self.normal(rs), self.normal(rs), self.normal(rs));
        let q = (UnitQuaternion::from_scaled_axis(w) * truth.rotation).into_inner();
        let jitter = rc.latency_jitter_s * self.rng.random::<f64>();
        let est = ObjectEstimate {
            stamp: t,
            position: [p.x, p.y, p.z],
            orientation: [q.w, q.i, q.j, q.k],
            position_covariance: Some([
                cov[(0, 0)],
                cov[(0, 1)],
                cov[(0, 2)],
                cov[(1, 1)],
                cov[(1, 2)],
                cov[(2, 2)],
            ]),
        };
        Some((t + self.cfg.latency_s + jitter, est))
    }

    /// The newest estimate published at or before `t`.
    pub fn published(&self, t: f64) -> Option<ObjectEstimate> {
        self.published
            .filter(|e| e.stamp + self.cfg.latency_s <= t + 1e-9)
    }

    /// The noise model.
    pub fn model(&self) -> CameraModel {
        self.cfg.model
    }
}
