//! Exact closest points between a segment and an axis-aligned box, in the box's frame
//! ([`closest`]), and the penetration of a segment into the box ([`penetration`]).
//!
//! parry answers this pair with GJK, whose distance is accurate to about 1e-8 but whose
//! witness points are not: when the segment is close to parallel to a face, the distance is
//! flat along the segment and GJK can stop millimetres away from the true witness. The
//! distance row `n·J_w` depends on the witness through the lever arm, so that error reached
//! 7e-4 in a row entry. The squared distance from a point moving along the segment to the box
//! is convex and piecewise quadratic in the segment parameter, with at most six breakpoints
//! (where the point crosses a face plane), so the exact minimum costs a handful of flops and
//! no allocation. In penetration, parry's EPA allocated on every call, which the control loop
//! must not; the separating-axis answer here is exact and allocation-free too.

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
        // Inside every slab for the whole interval: its middle is strictly inside, where the
        // distance is exactly 0 (an end may be off by rounding).
        let t = if qa > 0.0 {
            (-qb / qa).clamp(t0, t1)
        } else {
            0.5 * (t0 + t1)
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

/// How a segment that touches or enters the box `|x_i| ≤ half_i` is pushed out: the minimum
/// translation (penetration depth), its direction, and the segment point that touches the box
/// once pushed out.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Penetration {
    /// The penetration depth: the length of the shortest translation that separates them.
    pub depth: f64,
    /// The unit direction of that translation (from the box towards the segment).
    pub direction: Vector3<f64>,
    /// The segment point that touches the box after the translation: the contact point,
    /// whose velocity along `direction` is the rate at which the depth shrinks.
    pub contact: Vector3<f64>,
}

/// The penetration of a segment into the box, by the separating-axis theorem: the candidate
/// axes are the three face normals and the three cross products of the segment with the box
/// edges; along a unit axis `s` the segment must move `Σ half_k·|s_k| − min(s·a, s·b)`.
/// Six axes, two signs, no iteration and no allocation (parry's EPA, which answered this
/// before, allocated 18 times per call). Continuous with [`closest`]: the depth is 0 when
/// the segment only touches the box.
///
/// ```
/// use nalgebra::Vector3;
/// use sot_geometry::segment_box::penetration;
/// // A segment lying 0.25 under the top face of a unit box: pushed up by 0.25.
/// let p = penetration(&Vector3::new(-0.5, 0.0, 0.75), &Vector3::new(0.5, 0.0, 0.75), &Vector3::new(1.0, 1.0, 1.0));
/// assert!((p.depth - 0.25).abs() < 1e-12);
/// assert_eq!(p.direction, Vector3::new(0.0, 0.0, 1.0));
/// ```
pub fn penetration(a: &Vector3<f64>, b: &Vector3<f64>, half: &Vector3<f64>) -> Penetration {
    let d = b - a;
    let support = |s: &Vector3<f64>| half.x * s.x.abs() + half.y * s.y.abs() + half.z * s.z.abs();
    // (depth, direction, Some(edge axis) for a cross-product axis)
    let mut best = (f64::INFINITY, Vector3::z(), None);
    let mut try_axis = |n: Vector3<f64>, edge: Option<usize>| {
        for s in [n, -n] {
            let depth = support(&s) - s.dot(a).min(s.dot(b));
            if depth < best.0 {
                best = (depth, s, edge);
            }
        }
    };
    for i in 0..3 {
        let mut e = Vector3::zeros();
        e[i] = 1.0;
        try_axis(e, None);
    }
    for i in 0..3 {
        let mut e = Vector3::zeros();
        e[i] = 1.0;
        let n = d.cross(&e);
        let len = n.norm();
        if len > 1e-9 * d.norm().max(1e-300) {
            try_axis(n / len, Some(i));
        }
    }
    let (depth, s, edge) = best;
    let contact = match edge {
        None => {
            // A face: the segment's end deepest along `s` touches it. A segment parallel to
            // the face touches it along the part within the face's extent: take its middle.
            let (pa, pb) = (s.dot(a), s.dot(b));
            if (pa - pb).abs() <= 1e-12 * (1.0 + pa.abs()) {
                let (mut lo, mut hi) = (0.0f64, 1.0f64);
                for k in 0..3 {
                    if s[k] != 0.0 {
                        continue;
                    }
                    if d[k].abs() > 1e-300 {
                        let (t1, t2) = ((-half[k] - a[k]) / d[k], (half[k] - a[k]) / d[k]);
                        lo = lo.max(t1.min(t2));
                        hi = hi.min(t1.max(t2));
                    }
                }
                let t = if lo <= hi { 0.5 * (lo + hi) } else { 0.5 };
                a + d * t
            } else if pa < pb {
                *a
            } else {
                *b
            }
        }
        Some(i) => {
            // An edge along axis i, at the box's support along `s`: the contact is the
            // segment point nearest the edge's line.
            let mut c = Vector3::zeros();
            for k in 0..3 {
                if k != i {
                    c[k] = if s[k] >= 0.0 { half[k] } else { -half[k] };
                }
            }
            let mut e = Vector3::zeros();
            e[i] = 1.0;
            // Closest points of the lines a + t·d and c + u·e.
            let w = a - c;
            let (dd, de, ee) = (d.dot(&d), d.dot(&e), 1.0);
            let (dw, ew) = (d.dot(&w), e.dot(&w));
            let den = dd * ee - de * de;
            let t = if den > 1e-300 {
                ((de * ew - ee * dw) / den).clamp(0.0, 1.0)
            } else {
                0.5
            };
            a + d * t
        }
    };
    Penetration {
        depth,
        direction: s,
        contact,
    }
}
