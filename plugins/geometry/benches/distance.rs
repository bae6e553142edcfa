//! The geometry kernel under `Distance`, against parry's GJK `contact` on the same poses:
//! a capsule (the hand) against a box, and against another capsule.

use criterion::{Criterion, criterion_group, criterion_main};
use nalgebra::Vector3;
use parry3d_f64::math::{Pose, Rotation, Vector};
use parry3d_f64::query;
use parry3d_f64::shape::{Capsule, Cuboid, Segment};
use sot_geometry::segment_box;

/// Deterministic capsule poses around a box at the origin (SplitMix64).
fn poses(n: usize) -> Vec<(Vector3<f64>, Vector3<f64>)> {
    let mut s = 0x9E37_79B9_7F4A_7C15u64;
    let mut next = move || {
        s = s.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = s;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
    };
    (0..n)
        .map(|_| {
            let c = Vector3::new(next(), next(), next()) * 0.4;
            let d = Vector3::new(next(), next(), next()).normalize() * 0.05;
            (c - d, c + d)
        })
        .collect()
}

fn kernels(c: &mut Criterion) {
    let ps = poses(256);
    let half = Vector3::new(0.1, 0.15, 0.05);
    let cuboid = Cuboid::new(Vector::new(half.x, half.y, half.z));
    let obstacle = Capsule::new(
        Vector::new(0.0, 0.0, -0.1),
        Vector::new(0.0, 0.0, 0.1),
        0.05,
    );
    let id = Pose::from_parts(Vector::ZERO, Rotation::IDENTITY);
    let v = |p: &Vector3<f64>| Vector::new(p.x, p.y, p.z);
    let mut g = c.benchmark_group("capsule_distance");
    let mut i = 0;
    g.bench_function("box/closed_form", |b| {
        b.iter(|| {
            i = (i + 1) % ps.len();
            let (a, e) = &ps[i];
            std::hint::black_box(segment_box::closest(a, e, &half).dist_sq)
        })
    });
    g.bench_function("box/parry_contact", |b| {
        b.iter(|| {
            i = (i + 1) % ps.len();
            let (a, e) = &ps[i];
            let hand = Capsule::new(v(a), v(e), 0.04);
            std::hint::black_box(query::contact(&id, &hand, &id, &cuboid, 1.0).ok().flatten())
        })
    });
    g.bench_function("capsule/closed_form", |b| {
        b.iter(|| {
            i = (i + 1) % ps.len();
            let (a, e) = &ps[i];
            let locs = query::details::closest_points_segment_segment_with_locations_nD(
                (&v(a), &v(e)),
                (&obstacle.segment.a, &obstacle.segment.b),
            );
            let p1 = Segment::new(v(a), v(e)).point_at(&locs.0);
            std::hint::black_box(p1)
        })
    });
    g.bench_function("capsule/parry_contact", |b| {
        b.iter(|| {
            i = (i + 1) % ps.len();
            let (a, e) = &ps[i];
            let hand = Capsule::new(v(a), v(e), 0.04);
            std::hint::black_box(
                query::contact(&id, &hand, &id, &obstacle, 1.0)
                    .ok()
                    .flatten(),
            )
        })
    });
    g.finish();
}

criterion_group!(benches, kernels);
criterion_main!(benches);
