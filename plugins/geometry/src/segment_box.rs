//! Exact closest points between a segment and an axis-aligned box, in the box's frame.
//!
//! parry answers this pair with GJK, whose distance is accurate to about 1e-8 but whose
//! witness points are not: when the segment is close to parallel to a face, the distance is
//! flat along the segment and GJK can stop millimetres away from the true witness. The
//! distance row `n·J_w` depends on the witness through the lever arm, so that error reached
//! 7e-4 in a row entry. The squared distance from a point moving along the segment to the box
//! is convex and piecewise quadratic in the segment parameter, with at most six breakpoints
//! (where the point crosses a face plane), so the exact minimum costs a handful of flops and
//! no allocation.

use nalgebra::Vector3;

/// The closest pair between the segment `a → b` and the box `|x_i| ≤ half_i`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SegmentBox {
    /// Segment parameter of the witness, in `[0, 1]`.
    pub t: f64,
    /// Witness on the segment.
    pub on_segment: Vector3<f64>,
    /// Witness on the box (the segment witness clamped into the box).
    pub on_box: Vector3<f64>,
    /// Squared distance; 0 when the segment touches or enters the box.
    pub dist_sq: f64,
}

/// Closest points between the segment `a → b` and the centred box of half extents `half`.
///
/// ```
/// use nalgebra::Vector3;
/// use sot_geometry::segment_box::closest;
/// let c = closest(&Vector3::new(2.0, -1.0, 0.0), &Vector3::new(2.0, 1.0, 0.0), &Vector3::new(1.0, 1.0, 1.0));
/// assert!((c.dist_sq - 1.0).abs() < 1e-15);
/// assert_eq!(c.on_box, Vector3::new(1.0, c.on_segment.y, 0.0));
/// ```
pub fn closest(a: &Vector3<f64>, b: &Vector3<f64>, half: &Vector3<f64>) -> SegmentBox {
    let d = b - a;
    // Breakpoints: where a coordinate of a + t·d crosses ±half; with the ends, at most 8.
    let mut ts = [0.0f64; 8];
    let mut n = 0;
    ts[n] = 0.0;
    n += 1;
    for i in 0..3 {
        if d[i] != 0.0 {
            for plane in [-half[i], half[i]] {
                let t = (plane - a[i]) / d[i];
                if t > 0.0 && t < 1.0 {
                    ts[n] = t;
                    n += 1;
                }
            }
        }
    }
    ts[n] = 1.0;
    n += 1;
    ts[..n].sort_unstable_by(f64::total_cmp);

    let mut best = at(a, &d, half, 0.0);
    for w in ts[..n].windows(2) {
        let (t0, t1) = (w[0], w[1]);
        if t1 <= t0 {
            continue;
        }
        // On (t0, t1) each coordinate is either inside its slab or past one face for the
        // whole interval, so g(t) = Σ (a_i + t d_i − f_i)² over the coordinates outside.
        let mid = a + d * (0.5 * (t0 + t1));
        let (mut qa, mut qb) = (0.0, 0.0);
        for i in 0..3 {
            let face = if mid[i] > half[i] {
                half[i]
            } else if mid[i] < -half[i] {
                -half[i]
            } else {
                continue;
            };
            qa += d[i] * d[i];
            qb += d[i] * (a[i] - face);
        }
        let t = if qa > 0.0 {
            (-qb / qa).clamp(t0, t1)
        } else {
            t0
        };
        let c = at(a, &d, half, t);
        if c.dist_sq < best.dist_sq {
            best = c;
        }
        let c = at(a, &d, half, t1);
        if c.dist_sq < best.dist_sq {
            best = c;
        }
    }
    best
}

fn at(a: &Vector3<f64>, d: &Vector3<f64>, half: &Vector3<f64>, t: f64) -> SegmentBox {
    let p = a + d * t;
    let q = Vector3::new(
        p.x.clamp(-half.x, half.x),
        p.y.clamp(-half.y, half.y),
        p.z.clamp(-half.z, half.z),
    );
    SegmentBox {
        t,
        on_segment: p,
        on_box: q,
        dist_sq: (p - q).norm_squared(),
    }
}
