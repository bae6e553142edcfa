//! Perception a controller can trust: a filter between an [`ObjectTracker`] and whoever reads
//! its estimates (a behaviour tree's blackboard, a goal).
//!
//! A camera's estimate of an object is noisy frame to frame, occasionally wrong for a few
//! frames in a row (a reflection, a half-hidden marker), and sometimes right about a real,
//! sudden move (a person picked the object up and put it elsewhere). A goal that follows the
//! raw estimate never settles; a goal that ignores jumps never follows a moved object.
//! [`EstimateFilter`] tells the two apart:
//!
//! - a constant-velocity Kalman filter on the position (state: position and velocity, world
//!   frame), with the measurement covariance the tracker reports (or a configured σ);
//! - **innovation gating**: an estimate whose Mahalanobis distance to the prediction is above
//!   [`FilterSettings::gate`] is held out;
//! - **reset on a persistent jump**: held-out estimates that agree with one another for
//!   [`FilterSettings::reset_after_s`] are real motion, and the filter restarts from them;
//! - orientation smoothed toward each accepted estimate (a fixed share per update), gated by
//!   angle like the position.
//!
//! It publishes the estimate with its position covariance
//! ([`ObjectEstimate::position_covariance`]), so a goal can widen its threshold with the
//! uncertainty. [`FilteredTracker`] wraps any tracker with it. Everything is fixed-size
//! arithmetic: no allocation, so it can run in the control loop.
//!
//! ```
//! use sot_core::driver::ObjectEstimate;
//! use sot_core::perception::{EstimateFilter, FilterSettings};
//! let mut f = EstimateFilter::new(FilterSettings::default());
//! for k in 0..30 {
//!     let wobble = if k % 2 == 0 { 0.003 } else { -0.003 };
//!     f.update(&ObjectEstimate::at(k as f64 / 30.0, [0.5 + wobble, 0.0, 0.02]));
//! }
//! let e = f.estimate().unwrap();
//! assert!((e.position[0] - 0.5).abs() < 0.002);
//! // One frame 5 cm away is held out...
//! f.update(&ObjectEstimate::at(1.0, [0.55, 0.0, 0.02]));
//! assert!((f.estimate().unwrap().position[0] - 0.5).abs() < 0.002);
//! ```

use nalgebra::{Matrix3, SMatrix, SVector, UnitQuaternion, Vector3};

use crate::driver::{ObjectEstimate, ObjectTracker};

/// The filter's settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FilterSettings {
    /// Measurement σ per axis (m) for estimates that carry no covariance.
    pub measurement_sigma_m: f64,
    /// The measurement covariance the tracker reports is multiplied by this. A camera's error
    /// is correlated over frames, so successive estimates are worth less than independent ones;
    /// inflating their covariance keeps the filter from becoming overconfident.
    pub covariance_inflation: f64,
    /// Spectral density of the object's acceleration (white-noise acceleration model),
    /// m²/s³: how quickly it may start to move. Large enough to follow a pushed object; small
    /// enough that a resting object's estimate stays put.
    pub acceleration_noise: f64,
    /// Velocity damping rate (1/s): a tracked object's velocity decays toward zero between
    /// estimates, so a short burst of bad frames does not leave it drifting.
    pub velocity_damping: f64,
    /// Innovation gate: squared Mahalanobis distance (3 degrees of freedom) above which an
    /// estimate is held out. 16.27 is the χ² 99.9 % quantile.
    pub gate: f64,
    /// ... but an estimate within this distance (m) of the prediction is never held out: a
    /// confident filter would otherwise refuse an object that starts to move.
    pub min_gate_m: f64,
    /// Held-out estimates that agree with one another for this long (s) are a real move: the
    /// filter restarts from them.
    pub reset_after_s: f64,
    /// Held-out estimates agree when each is within this distance (m) of the one before it:
    /// an object that was moved and put down, or one that keeps moving, gives such a run; a
    /// burst of bad estimates gives one shorter than the reset time.
    pub jump_agreement_m: f64,
    /// Share of the way the orientation moves toward each accepted estimate (0–1].
    pub orientation_gain: f64,
    /// An orientation further than this (rad) from the filtered one is held out like a
    /// position outside the gate.
    pub max_rotation_jump_rad: f64,
}

impl Default for FilterSettings {
    fn default() -> Self {
        Self {
            measurement_sigma_m: 0.004,
            covariance_inflation: 4.0,
            acceleration_noise: 0.002,
            velocity_damping: 0.5,
            gate: 16.27,
            min_gate_m: 0.015,
            reset_after_s: 0.4,
            jump_agreement_m: 0.025,
            orientation_gain: 0.15,
            max_rotation_jump_rad: 0.35,
        }
    }
}

/// What the filter did with one estimate.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Update {
    /// The first estimate: the filter started from it.
    Started,
    /// Inside the gate: fused.
    Accepted,
    /// Outside the gate: held out.
    HeldOut,
    /// Held-out estimates persisted: the filter restarted from them (a real move).
    Reset,
    /// Not newer than the last estimate, or not finite: ignored.
    Ignored,
}

/// Counters of what the filter did.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct FilterStats {
    /// Estimates fused.
    pub accepted: u64,
    /// Estimates held out.
    pub held_out: u64,
    /// Restarts on a persistent jump.
    pub resets: u64,
}

type V6 = SVector<f64, 6>;
type M6 = SMatrix<f64, 6, 6>;

#[derive(Debug, Clone, Copy)]
struct Jump {
    since: f64,
    first: Vector3<f64>,
    last: ObjectEstimate,
    count: u32,
}

/// A Kalman filter with innovation gating and reset on persistent jumps; see the
/// [module](self).
#[derive(Debug, Clone)]
pub struct EstimateFilter {
    cfg: FilterSettings,
    x: V6,
    p: M6,
    rotation: UnitQuaternion<f64>,
    stamp: f64,
    // The stamp of the newest estimate the filter took (not held out): what it publishes, so
    // that while it holds estimates out its estimate ages, and a reader that needs a fresh
    // estimate waits.
    believed: f64,
    started: bool,
    jump: Option<Jump>,
    stats: FilterStats,
}

impl EstimateFilter {
    /// A filter with `settings`, empty until its first estimate.
    pub fn new(settings: FilterSettings) -> Self {
        Self {
            cfg: settings,
            x: V6::zeros(),
            p: M6::identity(),
            rotation: UnitQuaternion::identity(),
            stamp: f64::NEG_INFINITY,
            believed: f64::NEG_INFINITY,
            started: false,
            jump: None,
            stats: FilterStats::default(),
        }
    }

    /// The settings.
    pub fn settings(&self) -> &FilterSettings {
        &self.cfg
    }

    /// Counters.
    pub fn stats(&self) -> FilterStats {
        self.stats
    }

    /// Forgets everything: the next estimate starts the filter again.
    pub fn clear(&mut self) {
        self.started = false;
        self.jump = None;
        self.stamp = f64::NEG_INFINITY;
    }

    fn measurement_cov(&self, e: &ObjectEstimate) -> Matrix3<f64> {
        match e.position_covariance {
            Some(c) if c.iter().all(|v| v.is_finite()) => {
                let m = Matrix3::new(c[0], c[1], c[2], c[1], c[3], c[4], c[2], c[4], c[5]);
                // A floor of 1 mm per axis: a tracker that reports (nearly) zero is not
                // believed to be perfect, or the gate would hold out a moving object's every
                // estimate.
                m * self.cfg.covariance_inflation.max(1e-9) + Matrix3::identity() * 1e-6
            }
            _ => Matrix3::identity() * self.cfg.measurement_sigma_m.powi(2),
        }
    }

    fn start(&mut self, e: &ObjectEstimate) {
        let r = self.measurement_cov(e);
        self.x = V6::zeros();
        self.x
            .fixed_rows_mut::<3>(0)
            .copy_from(&Vector3::from(e.position));
        self.p = M6::zeros();
        self.p.fixed_view_mut::<3, 3>(0, 0).copy_from(&r);
        // A new track starts at rest, with a velocity uncertainty of a hand-moved object.
        self.p
            .fixed_view_mut::<3, 3>(3, 3)
            .copy_from(&(Matrix3::identity() * 0.05f64.powi(2)));
        self.rotation = quat(&e.orientation);
        self.stamp = e.stamp;
        self.believed = e.stamp;
        self.started = true;
        self.jump = None;
    }

    fn predict(&mut self, dt: f64) {
        if dt <= 0.0 {
            return;
        }
        let decay = (-self.cfg.velocity_damping.max(0.0) * dt).exp();
        let mut f = M6::identity();
        for i in 0..3 {
            f[(i, i + 3)] = dt;
            f[(i + 3, i + 3)] = decay;
        }
        let q = self.cfg.acceleration_noise.max(0.0);
        let mut qm = M6::zeros();
        for i in 0..3 {
            qm[(i, i)] = q * dt.powi(3) / 3.0;
            qm[(i, i + 3)] = q * dt.powi(2) / 2.0;
            qm[(i + 3, i)] = q * dt.powi(2) / 2.0;
            qm[(i + 3, i + 3)] = q * dt;
        }
        self.x = f * self.x;
        self.p = f * self.p * f.transpose() + qm;
    }

    /// Feeds one estimate; returns what was done with it.
    pub fn update(&mut self, e: &ObjectEstimate) -> Update {
        let finite = e.stamp.is_finite()
            && e.position.iter().all(|v| v.is_finite())
            && e.orientation.iter().all(|v| v.is_finite());
        if !finite || (self.started && e.stamp <= self.stamp) {
            return Update::Ignored;
        }
        if !self.started {
            self.start(e);
            self.stats.accepted += 1;
            return Update::Started;
        }
        self.predict(e.stamp - self.stamp);
        self.stamp = e.stamp;
        let z = Vector3::from(e.position);
        let r = self.measurement_cov(e);
        let p_pos: Matrix3<f64> = self.p.fixed_view::<3, 3>(0, 0).into_owned();
        let s = p_pos + r;
        let nu = z - self.x.fixed_rows::<3>(0);
        let Some(s_inv) = s.try_inverse() else {
            return Update::Ignored;
        };
        let d2 = (nu.transpose() * s_inv * nu)[(0, 0)];
        let q_meas = quat(&e.orientation);
        let rot_jump = self.rotation.angle_to(&q_meas) > self.cfg.max_rotation_jump_rad;
        if (d2 > self.cfg.gate && nu.norm() > self.cfg.min_gate_m) || rot_jump {
            self.stats.held_out += 1;
            let agrees = self.jump.is_some_and(|j| {
                (z - Vector3::from(j.last.position)).norm() <= self.cfg.jump_agreement_m
            });
            match &mut self.jump {
                Some(j) if agrees => {
                    j.last = *e;
                    j.count += 1;
                }
                _ => {
                    self.jump = Some(Jump {
                        since: e.stamp,
                        first: z,
                        last: *e,
                        count: 1,
                    });
                }
            }
            if let Some(j) = self.jump
                && j.count >= 3
                && e.stamp - j.since >= self.cfg.reset_after_s
            {
                // Restart from the run, with its mean velocity: an object that keeps moving is
                // followed from the start.
                let v = (Vector3::from(j.last.position) - j.first) / (e.stamp - j.since);
                self.start(&j.last);
                self.x.fixed_rows_mut::<3>(3).copy_from(&v);
                self.stats.resets += 1;
                return Update::Reset;
            }
            return Update::HeldOut;
        }
        self.jump = None;
        self.believed = e.stamp;
        // K = P Hᵀ S⁻¹, with H = [I 0].
        let ph: SMatrix<f64, 6, 3> = self.p.fixed_view::<6, 3>(0, 0).into_owned();
        let k = ph * s_inv;
        self.x += k * nu;
        // Joseph form keeps P symmetric and positive.
        let mut ikh = M6::identity();
        let left = ikh.fixed_view::<6, 3>(0, 0) - k;
        ikh.fixed_view_mut::<6, 3>(0, 0).copy_from(&left);
        self.p = ikh * self.p * ikh.transpose() + k * r * k.transpose();
        let g = self.cfg.orientation_gain.clamp(1e-6, 1.0);
        self.rotation = self.rotation.try_slerp(&q_meas, g, 1e-9).unwrap_or(q_meas);
        self.stats.accepted += 1;
        Update::Accepted
    }

    /// The filtered estimate (`None` before the first). Its stamp is that of the newest
    /// estimate the filter took: while it holds estimates out (a burst, or a move it has not
    /// yet accepted), its estimate ages. Its
    /// [`position_covariance`](ObjectEstimate::position_covariance) is the filter's.
    pub fn estimate(&self) -> Option<ObjectEstimate> {
        if !self.started {
            return None;
        }
        let p = &self.p;
        let q = self.rotation.quaternion();
        Some(ObjectEstimate {
            stamp: self.believed,
            position: [self.x[0], self.x[1], self.x[2]],
            orientation: [q.w, q.i, q.j, q.k],
            position_covariance: Some([
                p[(0, 0)],
                p[(0, 1)],
                p[(0, 2)],
                p[(1, 1)],
                p[(1, 2)],
                p[(2, 2)],
            ]),
        })
    }

    /// The filtered velocity (m/s).
    pub fn velocity(&self) -> [f64; 3] {
        [self.x[3], self.x[4], self.x[5]]
    }
}

fn quat(q: &[f64; 4]) -> UnitQuaternion<f64> {
    UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(q[0], q[1], q[2], q[3]))
}

/// The square root of the largest eigenvalue of a covariance `[xx, xy, xz, yy, yz, zz]`: the
/// σ of the estimate along its least certain direction (m).
pub fn worst_sigma(c: &[f64; 6]) -> f64 {
    let m = Matrix3::new(c[0], c[1], c[2], c[1], c[3], c[4], c[2], c[4], c[5]);
    m.symmetric_eigenvalues().max().max(0.0).sqrt()
}

/// Any tracker, filtered: [`latest`](ObjectTracker::latest) gives [`EstimateFilter`]'s
/// estimate, fed by [`poll`](ObjectTracker::poll) with each new estimate of the inner tracker.
///
/// ```
/// use sot_core::driver::{ObjectEstimate, ObjectTracker};
/// use sot_core::perception::{FilterSettings, FilteredTracker};
/// struct Fixed(ObjectEstimate);
/// impl ObjectTracker for Fixed {
///     fn object(&self) -> &str { "cube" }
///     fn latest(&self, _t: f64) -> Option<ObjectEstimate> { Some(self.0) }
/// }
/// let mut t = FilteredTracker::new(Fixed(ObjectEstimate::at(0.0, [0.4, 0.1, 0.02])),
///                                  FilterSettings::default());
/// t.poll(0.1);
/// let e = t.latest(0.1).unwrap();
/// assert_eq!(e.position, [0.4, 0.1, 0.02]);
/// assert!(e.position_covariance.is_some());
/// ```
#[derive(Debug, Clone)]
pub struct FilteredTracker<T> {
    inner: T,
    filter: EstimateFilter,
    enabled: bool,
}

impl<T: ObjectTracker> FilteredTracker<T> {
    /// `inner`, filtered with `settings`.
    pub fn new(inner: T, settings: FilterSettings) -> Self {
        Self {
            inner,
            filter: EstimateFilter::new(settings),
            enabled: true,
        }
    }
    /// Whether estimates are filtered; when not, the inner tracker's pass through unchanged.
    pub fn set_enabled(&mut self, on: bool) {
        self.enabled = on;
    }
    /// Whether estimates are filtered.
    pub fn enabled(&self) -> bool {
        self.enabled
    }
    /// The inner tracker.
    pub fn inner(&self) -> &T {
        &self.inner
    }
    /// The inner tracker, mutable.
    pub fn inner_mut(&mut self) -> &mut T {
        &mut self.inner
    }
    /// The filter.
    pub fn filter(&self) -> &EstimateFilter {
        &self.filter
    }
    /// The filter, mutable (to clear it, say).
    pub fn filter_mut(&mut self) -> &mut EstimateFilter {
        &mut self.filter
    }
}

impl<T: ObjectTracker> ObjectTracker for FilteredTracker<T> {
    fn object(&self) -> &str {
        self.inner.object()
    }
    fn poll(&mut self, t: f64) {
        self.inner.poll(t);
        if let Some(e) = self.inner.latest(t) {
            self.filter.update(&e);
        }
    }
    fn latest(&self, t: f64) -> Option<ObjectEstimate> {
        if self.enabled {
            self.filter.estimate()
        } else {
            self.inner.latest(t)
        }
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use proptest::prelude::*;

    /// A small deterministic generator (the crate has no rand dependency).
    struct Lcg(u64);
    impl Lcg {
        fn uniform(&mut self) -> f64 {
            self.0 = self
                .0
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((self.0 >> 11) as f64 + 0.5) / (1u64 << 53) as f64
        }
        fn normal(&mut self) -> f64 {
            let (u, v) = (self.uniform(), self.uniform());
            (-2.0 * u.ln()).sqrt() * (std::f64::consts::TAU * v).cos()
        }
    }

    fn noisy(rng: &mut Lcg, t: f64, p: [f64; 3], sigma: f64) -> ObjectEstimate {
        ObjectEstimate::at(
            t,
            [
                p[0] + sigma * rng.normal(),
                p[1] + sigma * rng.normal(),
                p[2] + sigma * rng.normal(),
            ],
        )
    }

    #[test]
    fn converges_under_noise() {
        let mut rng = Lcg(3);
        let mut f = EstimateFilter::new(FilterSettings::default());
        let truth = [0.45, -0.25, 0.02];
        let mut worst_late = 0.0f64;
        let mut raw_sq = 0.0;
        let mut filt_sq = 0.0;
        for k in 0..300 {
            let e = noisy(&mut rng, k as f64 / 30.0, truth, 0.004);
            f.update(&e);
            if k >= 60 {
                let p = f.estimate().unwrap().position;
                let err = (Vector3::from(p) - Vector3::from(truth)).norm();
                worst_late = worst_late.max(err);
                filt_sq += err * err;
                raw_sq += (Vector3::from(e.position) - Vector3::from(truth)).norm_squared();
            }
        }
        // Raw σ 4 mm per axis (7 mm in 3-D); the filtered error is less than half of it.
        let (raw, filt) = ((raw_sq / 240.0f64).sqrt(), (filt_sq / 240.0f64).sqrt());
        assert!(filt < raw / 2.0, "filtered rms {filt} against raw {raw}");
        // Once settled, no filtered estimate is much further off than a typical raw one (raw
        // estimates reach 2.5× their rms: 17 mm).
        assert!(
            worst_late < 1.2 * raw,
            "worst filtered error {worst_late}, raw rms {raw}"
        );
        let c = f.estimate().unwrap().position_covariance.unwrap();
        assert!(
            worst_sigma(&c) < 0.004,
            "covariance shrinks: {}",
            worst_sigma(&c)
        );
    }

    #[test]
    fn rejects_a_burst_shorter_than_the_reset_time() {
        let mut rng = Lcg(5);
        let mut f = EstimateFilter::new(FilterSettings::default());
        let truth = [0.4, 0.0, 0.02];
        let mut k = 0;
        while k < 60 {
            f.update(&noisy(&mut rng, k as f64 / 30.0, truth, 0.002));
            k += 1;
        }
        // 0.3 s of frames that agree with one another, 4 cm off.
        let off = [0.44, 0.01, 0.02];
        for _ in 0..9 {
            let u = f.update(&noisy(&mut rng, k as f64 / 30.0, off, 0.002));
            assert_eq!(u, Update::HeldOut);
            k += 1;
        }
        // While it held them out, its estimate aged: it is as old as the last one it took.
        assert!((f.estimate().unwrap().stamp - 59.0 / 30.0).abs() < 1e-12);
        for _ in 0..30 {
            f.update(&noisy(&mut rng, k as f64 / 30.0, truth, 0.002));
            let p = f.estimate().unwrap().position;
            assert!((Vector3::from(p) - Vector3::from(truth)).norm() < 0.004);
            k += 1;
        }
        assert_eq!(f.stats().resets, 0);
    }

    #[test]
    fn follows_a_real_move_within_the_reset_time() {
        let mut rng = Lcg(9);
        let s = FilterSettings::default();
        let mut f = EstimateFilter::new(s);
        let mut k = 0;
        while k < 60 {
            f.update(&noisy(&mut rng, k as f64 / 30.0, [0.4, 0.0, 0.02], 0.002));
            k += 1;
        }
        let moved_at = k as f64 / 30.0;
        let to = [0.5, -0.1, 0.02];
        let mut followed_at = None;
        while k < 120 {
            let t = k as f64 / 30.0;
            f.update(&noisy(&mut rng, t, to, 0.002));
            let p = f.estimate().unwrap().position;
            if followed_at.is_none() && (Vector3::from(p) - Vector3::from(to)).norm() < 0.006 {
                followed_at = Some(t);
            }
            k += 1;
        }
        let lag = followed_at.unwrap() - moved_at;
        // The reset time and at most two frames.
        assert!(lag <= s.reset_after_s + 2.0 / 30.0 + 1e-9, "lag {lag}");
        assert_eq!(f.stats().resets, 1);
    }

    #[test]
    fn follows_a_pushed_object() {
        // 5 cm/s along y, as the push up the ramp: no reset, and the estimate keeps up.
        let mut rng = Lcg(11);
        let mut f = EstimateFilter::new(FilterSettings::default());
        let mut worst = 0.0f64;
        for k in 0..150 {
            let t = k as f64 / 30.0;
            let y = if t < 1.0 { 0.0 } else { 0.05 * (t - 1.0) };
            f.update(&noisy(&mut rng, t, [0.6, y, 0.03], 0.002));
            if t > 2.0 {
                let p = f.estimate().unwrap().position;
                worst = worst.max((p[1] - y).abs());
            }
        }
        assert_eq!(f.stats().resets, 0);
        assert!(worst < 0.008, "lag behind the pushed object: {worst}");
    }

    #[test]
    fn ignores_stale_and_non_finite_estimates() {
        let mut f = EstimateFilter::new(FilterSettings::default());
        assert_eq!(
            f.update(&ObjectEstimate::at(1.0, [0.0, 0.0, 0.0])),
            Update::Started
        );
        assert_eq!(
            f.update(&ObjectEstimate::at(1.0, [0.1, 0.0, 0.0])),
            Update::Ignored
        );
        assert_eq!(
            f.update(&ObjectEstimate::at(2.0, [f64::NAN, 0.0, 0.0])),
            Update::Ignored
        );
        assert_eq!(f.estimate().unwrap().position, [0.0, 0.0, 0.0]);
    }

    proptest! {
        /// Whatever the object does (rest, a push at up to 10 cm/s, a sudden move of up to
        /// 30 cm), the filtered estimate ends within a few σ of the truth once the object has
        /// been still for a second, and its covariance stays symmetric positive definite.
        #[test]
        fn the_estimate_settles_on_the_truth_after_any_motion(
            seed in 0u64..10_000,
            speed in 0.0f64..0.10,
            jump in prop::collection::vec(-0.3f64..0.3, 3),
            sigma in 0.0005f64..0.006,
        ) {
            let mut rng = Lcg(seed);
            let mut f = EstimateFilter::new(FilterSettings::default());
            let start = Vector3::new(0.4, -0.2, 0.02);
            let push_end = start + Vector3::new(0.0, speed * 1.0, 0.0);
            let moved = push_end + Vector3::new(jump[0], jump[1], 0.0);
            for k in 0..180 {
                let t = k as f64 / 30.0;
                let truth = if t < 1.0 {
                    start
                } else if t < 2.0 {
                    start + Vector3::new(0.0, speed * (t - 1.0), 0.0)
                } else if t < 3.0 {
                    push_end
                } else {
                    moved
                };
                f.update(&noisy(&mut rng, t, [truth.x, truth.y, truth.z], sigma));
                let e = f.estimate().unwrap();
                let c = e.position_covariance.unwrap();
                let m = Matrix3::new(c[0], c[1], c[2], c[1], c[3], c[4], c[2], c[4], c[5]);
                prop_assert!(m.symmetric_eigenvalues().min() > 0.0);
            }
            let p = Vector3::from(f.estimate().unwrap().position);
            prop_assert!((p - moved).norm() < 4.0 * sigma + 0.002, "{} from {}", p, moved);
        }
    }
}
