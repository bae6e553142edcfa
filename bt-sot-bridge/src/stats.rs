//! Timing statistics for runs of any length: a fixed-size log histogram, and the deadline
//! accounting of a periodic loop.
//!
//! Written here rather than taken from `hdrhistogram`: the loop needs only record and
//! quantile, with memory fixed at creation and no allocation when recording, and the whole
//! thing is a few dozen lines.

/// Relative width of a bucket: quantiles are exact to within 1 %.
const GROWTH: f64 = 1.01;
/// The smallest value told apart from zero, µs.
const FLOOR_US: f64 = 0.01;
/// Buckets: from 0.01 µs to about 10⁴ s at 1 %, beyond that everything falls in the last.
const BUCKETS: usize = 2800;

/// A histogram of durations in µs with 1 % buckets on a log scale, over any number of
/// samples (counts are `u64`). Recording never allocates.
///
/// ```
/// use bt_sot_bridge::stats::Histogram;
/// let mut h = Histogram::new();
/// for i in 1..=1000 {
///     h.record(i as f64);
/// }
/// assert!((h.quantile(0.5) - 500.0).abs() <= 5.0);
/// assert_eq!(h.count(), 1000);
/// assert_eq!(h.max(), 1000.0);
/// ```
#[derive(Clone)]
pub struct Histogram {
    counts: Box<[u64]>,
    total: u64,
    max: f64,
    min: f64,
}

impl std::fmt::Debug for Histogram {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Histogram")
            .field("count", &self.total)
            .field("min", &self.min)
            .field("max", &self.max)
            .finish_non_exhaustive()
    }
}

impl Default for Histogram {
    fn default() -> Self {
        Self::new()
    }
}

impl Histogram {
    /// An empty histogram (allocates its buckets once, here).
    pub fn new() -> Self {
        Self {
            counts: vec![0; BUCKETS].into_boxed_slice(),
            total: 0,
            max: f64::NAN,
            min: f64::NAN,
        }
    }

    fn bucket(v: f64) -> usize {
        if v.is_nan() || v <= FLOOR_US {
            return 0;
        }
        let b = ((v / FLOOR_US).ln() / GROWTH.ln()).floor() as usize + 1;
        b.min(BUCKETS - 1)
    }

    /// Adds one sample (µs). NaN and negative values count as zero.
    pub fn record(&mut self, us: f64) {
        let v = if us.is_nan() { 0.0 } else { us.max(0.0) };
        self.counts[Self::bucket(v)] += 1;
        self.total += 1;
        self.max = if self.max.is_nan() {
            v
        } else {
            self.max.max(v)
        };
        self.min = if self.min.is_nan() {
            v
        } else {
            self.min.min(v)
        };
    }

    /// Samples recorded.
    pub fn count(&self) -> u64 {
        self.total
    }

    /// The largest sample (NaN when empty).
    pub fn max(&self) -> f64 {
        self.max
    }

    /// The value below which a fraction `p` of the samples lie, to within 1 % (NaN when
    /// empty). The extremes are exact: `quantile(0)` is the minimum and `quantile(1)` the
    /// maximum.
    pub fn quantile(&self, p: f64) -> f64 {
        if self.total == 0 {
            return f64::NAN;
        }
        let p = p.clamp(0.0, 1.0);
        // The same rank as a sorted-array percentile: round((n − 1)·p), from 0.
        let rank = ((self.total - 1) as f64 * p).round() as u64;
        if rank == 0 {
            return self.min;
        }
        if rank == self.total - 1 {
            return self.max;
        }
        let mut seen = 0u64;
        for (b, &c) in self.counts.iter().enumerate() {
            seen += c;
            if seen > rank {
                let v = if b == 0 {
                    0.0
                } else {
                    // The geometric middle of the bucket.
                    FLOOR_US * GROWTH.powf(b as f64 - 0.5)
                };
                return v.clamp(self.min, self.max);
            }
        }
        self.max
    }
}

/// Deadline accounting for a loop that should start a cycle every `period`.
///
/// A cycle is due at `start + k·period`. One that starts more than a period after it was due
/// is late, and every period it skipped is a missed deadline, whatever the cycle's own
/// compute time. The schedule then resumes from the late start (the loop does not burst to
/// catch up: for a robot, commands in a burst are worse than a skipped one).
#[derive(Debug, Clone)]
pub struct Deadlines {
    period_us: f64,
    next_due_us: f64,
    last_start_us: Option<f64>,
    misses: u64,
    max_gap_us: f64,
}

impl Deadlines {
    /// A loop of period `period_us` whose first cycle is due at `first_due_us`.
    pub fn new(period_us: f64, first_due_us: f64) -> Self {
        Self {
            period_us,
            next_due_us: first_due_us,
            last_start_us: None,
            misses: 0,
            max_gap_us: 0.0,
        }
    }

    /// A cycle started at `now_us`. Returns when the next one is due.
    pub fn started(&mut self, now_us: f64) -> f64 {
        if let Some(last) = self.last_start_us {
            self.max_gap_us = self.max_gap_us.max(now_us - last);
        }
        self.last_start_us = Some(now_us);
        let late = now_us - self.next_due_us;
        if late > self.period_us {
            let skipped = (late / self.period_us).floor();
            self.misses += skipped as u64;
            self.next_due_us = now_us + self.period_us;
        } else {
            self.next_due_us += self.period_us;
        }
        self.next_due_us
    }

    /// Deadlines missed so far: the periods in which no cycle started.
    pub fn misses(&self) -> u64 {
        self.misses
    }

    /// The longest time between two cycle starts, µs.
    pub fn max_gap_us(&self) -> f64 {
        self.max_gap_us
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantiles_are_within_one_percent_of_the_sorted_samples() {
        let mut h = Histogram::new();
        let mut v: Vec<f64> = (0..10_000)
            .map(|i| 0.5 + (i as f64 * 0.618_033).fract() * 200.0)
            .collect();
        for x in &v {
            h.record(*x);
        }
        v.sort_by(f64::total_cmp);
        for p in [0.0, 0.1, 0.5, 0.9, 0.99, 1.0] {
            let exact = v[((v.len() - 1) as f64 * p).round() as usize];
            let got = h.quantile(p);
            assert!(
                (got - exact).abs() <= 0.011 * exact,
                "p {p}: {got} vs {exact}"
            );
        }
    }

    #[test]
    fn counts_go_past_65536_samples() {
        let mut h = Histogram::new();
        for _ in 0..70_000 {
            h.record(10.0);
        }
        h.record(5000.0);
        assert_eq!(h.count(), 70_001);
        assert_eq!(h.max(), 5000.0);
        assert_eq!(h.quantile(1.0), 5000.0);
    }

    #[test]
    fn a_late_start_counts_every_skipped_period() {
        let mut d = Deadlines::new(1000.0, 0.0);
        assert_eq!(d.started(0.0), 1000.0);
        assert_eq!(d.started(1000.0), 2000.0);
        // Woke up 3.5 periods after it was due: periods 2, 3 and 4 had no cycle.
        d.started(5500.0);
        assert_eq!(d.misses(), 3);
        assert_eq!(d.max_gap_us(), 4500.0);
        // Back on time from the late start.
        d.started(6500.0);
        assert_eq!(d.misses(), 3);
    }

    #[test]
    fn a_start_late_by_less_than_a_period_is_no_miss() {
        let mut d = Deadlines::new(1000.0, 0.0);
        d.started(0.0);
        d.started(1900.0);
        d.started(2100.0);
        assert_eq!(d.misses(), 0);
    }
}

/// A small deterministic generator (SplitMix64), so that every run times the same states and every trial draws the same disturbances.
#[derive(Debug, Clone)]
pub struct Rng(u64);

impl Rng {
    /// Seeds the generator.
    pub fn new(seed: u64) -> Self {
        Self(seed)
    }
    /// Uniform in [0, 1).
    pub fn unit(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^= z >> 31;
        (z >> 11) as f64 / (1u64 << 53) as f64
    }
    /// Uniform in [lo, hi).
    pub fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.unit()
    }
}
