//! The geometric task types: rows against finite differences, constraints in closed loop, the
//! registry, and bad parameters.
#![allow(clippy::unwrap_used)] // a failed unwrap is a failed test

use nalgebra::{UnitQuaternion, Vector3};
use proptest::prelude::*;
use sot_core::tasks::{FramePosition, JointVelocityLimits};
use sot_core::{HierarchicalSolver, KinematicsCache, RobotModel, Task, TaskContext, TaskRows};
use sot_geometry::LinkShape;
use sot_geometry::distance::{Distance, Obstacle};
use sot_geometry::link_plane::LinkPlane;
use sot_panda::Panda;

/// (row A, upper bound) of a one-row task at q.
fn row(task: &mut dyn Task, robot: &dyn RobotModel, q: &[f64]) -> (Vec<f64>, f64) {
    let r = sot_core::rows_at(task, robot, q, 0.0).unwrap();
    (r.a, r.ub[0])
}

fn capsule() -> LinkShape {
    LinkShape::new(0.04, 0.05, [0.0, 0.0, -0.05]).unwrap()
}

/// Checks a Distance row against central differences of the signed distance at `q`.
fn check_distance_gradient(
    panda: &Panda,
    q: &[f64],
    mk: impl Fn() -> Distance,
) -> Result<(), TestCaseError> {
    let mut t = mk();
    let (a, _) = row(&mut t, panda, q);
    let d0 = t.distance();
    prop_assume!(d0.is_finite() && d0 > 0.01);
    let h = 1e-6;
    for j in 0..7 {
        let (mut qp, mut qm) = (q.to_vec(), q.to_vec());
        qp[j] += h;
        qm[j] -= h;
        let (mut tp, mut tm) = (mk(), mk());
        row(&mut tp, panda, &qp);
        row(&mut tm, panda, &qm);
        let (dp, dm) = (tp.distance(), tm.distance());
        // d is not differentiable where the closest pair jumps (a segment parallel to a
        // face); one-sided quotients that disagree by far more than curvature·h mark a kink.
        prop_assume!(((dp - d0) / h - (d0 - dm) / h).abs() < 1e-3);
        let grad = (dp - dm) / (2.0 * h);
        prop_assert!(
            (a[j] + grad).abs() < 1e-7,
            "joint {}: row {} vs −∂d/∂q {}",
            j,
            a[j],
            -grad
        );
    }
    Ok(())
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    /// Distance: the row is −∂d/∂q, checked by central differences of the signed distance.
    #[test]
    fn distance_row_is_minus_the_distance_gradient(
        dq in prop::collection::vec(-0.4f64..0.4, 7),
        cx in 0.45f64..0.7,
    ) {
        let panda = Panda::new();
        let q: Vec<f64> = Panda::NEUTRAL.iter().zip(&dq).map(|(a, b)| a + b).collect();
        let mk = || Distance::new(&panda, "flange", capsule(), [cx, 0.1, 0.3], [0.05, 0.1, 0.1], 0.02, 2.0, 1.0).unwrap();
        check_distance_gradient(&panda, &q, mk)?;
    }

    /// The same law for sphere and capsule obstacles, and the distance equals an independent
    /// segment–segment computation. (parry's GJK capsule–capsule distance was up to 7e-6 off
    /// here, so it is not the reference.)
    #[test]
    fn distance_row_is_minus_the_distance_gradient_for_round_obstacles(
        dq in prop::collection::vec(-0.4f64..0.4, 7),
        rpy in prop::array::uniform3(-3.1f64..3.1),
        half_height in prop_oneof![Just(0.0), 0.01f64..0.3],
        radius in 0.01f64..0.1,
    ) {
        let panda = Panda::new();
        let q: Vec<f64> = Panda::NEUTRAL.iter().zip(&dq).map(|(a, b)| a + b).collect();
        let rot = UnitQuaternion::from_euler_angles(rpy[0], rpy[1], rpy[2]);
        let obstacle = Obstacle::Capsule { radius, half_height };
        let center = [0.5, 0.2, 0.35];
        let mk = || Distance::to_obstacle(&panda, "flange", capsule(), obstacle, center, 0.02, 2.0, 1.0)
            .unwrap()
            .with_rotation(rot);
        check_distance_gradient(&panda, &q, mk)?;

        let mut t = mk();
        row(&mut t, &panda, &q);
        let mut kin = KinematicsCache::new(&panda);
        kin.reset(&q);
        let flange = panda.frame_id("flange").unwrap();
        let pose = *kin.frame(&panda, flange).unwrap().0;
        let (ends, r) = (capsule().segment(), capsule().radius);
        let (p0, p1) = (pose * nalgebra::Point3::from(ends[0]), pose * nalgebra::Point3::from(ends[1]));
        let (oa, ob) = (
            rot * Vector3::new(0.0, 0.0, -half_height) + Vector3::from(center),
            rot * Vector3::new(0.0, 0.0, half_height) + Vector3::from(center),
        );
        let reference = segment_segment_distance(p0.coords, p1.coords, oa, ob) - r - radius;
        prop_assert!((t.distance() - reference).abs() < 1e-12, "{} vs {}", t.distance(), reference);
    }

    /// The same law for a box turned to any orientation.
    #[test]
    fn distance_row_is_minus_the_distance_gradient_for_a_turned_box(
        dq in prop::collection::vec(-0.4f64..0.4, 7),
        rpy in prop::array::uniform3(-3.1f64..3.1),
    ) {
        let panda = Panda::new();
        let q: Vec<f64> = Panda::NEUTRAL.iter().zip(&dq).map(|(a, b)| a + b).collect();
        let rot = UnitQuaternion::from_euler_angles(rpy[0], rpy[1], rpy[2]);
        let mk = || Distance::new(&panda, "flange", capsule(), [0.5, 0.1, 0.3], [0.05, 0.1, 0.02], 0.02, 2.0, 1.0)
            .unwrap()
            .with_rotation(rot);
        check_distance_gradient(&panda, &q, mk)?;
    }

    /// LinkPlane: the row is −∂d/∂q and the bound is Kp·d.
    #[test]
    fn link_plane_row_is_minus_the_distance_gradient(dq in prop::collection::vec(-0.4f64..0.4, 7)) {
        let panda = Panda::new();
        let q: Vec<f64> = Panda::NEUTRAL.iter().zip(&dq).map(|(a, b)| a + b).collect();
        let mk = || LinkPlane::new(&panda, "flange", capsule(), [0.0, 0.3, 1.0], 0.05, 2.0).unwrap();
        let mut t = mk();
        let (a, ub) = row(&mut t, &panda, &q);
        prop_assert!((ub - 2.0 * t.distance()).abs() < 1e-12);
        let h = 1e-6;
        for j in 0..7 {
            let (mut qp, mut qm) = (q.clone(), q.clone());
            qp[j] += h;
            qm[j] -= h;
            let (mut tp, mut tm) = (mk(), mk());
            row(&mut tp, &panda, &qp);
            row(&mut tm, &panda, &qm);
            let grad = (tp.distance() - tm.distance()) / (2.0 * h);
            // The witness end may switch exactly at a tie; away from it the derivative matches.
            prop_assume!((tp.distance() - tm.distance()).abs() < 1e-3);
            prop_assert!((a[j] + grad).abs() < 1e-5);
        }
    }
}

/// A capsule on the hand keeps d_min from a box while a lower-priority goal pulls it into
/// the box.
#[test]
fn distance_constraint_holds_against_a_goal_inside_the_box() {
    let panda = Panda::new();
    let mut s = HierarchicalSolver::new();
    s.add_hard_task(1, Box::new(JointVelocityLimits::new(&panda, 1.0).unwrap()));
    let d_min = 0.03;
    let centre = [0.55, 0.0, 0.25];
    s.add_task(
        1,
        Box::new(
            Distance::new(
                &panda,
                "flange",
                capsule(),
                centre,
                [0.08, 0.08, 0.08],
                d_min,
                0.5,
                5.0,
            )
            .unwrap(),
        ),
    );
    s.add_task(
        2,
        Box::new(FramePosition::new(&panda, "tcp", centre, 3.0).unwrap()),
    );
    let mut q = Panda::NEUTRAL.to_vec();
    let lim = panda.limits().clone();
    let mut probe = Distance::new(
        &panda,
        "flange",
        capsule(),
        centre,
        [0.08, 0.08, 0.08],
        d_min,
        5.0,
        1.0,
    )
    .unwrap();
    let mut closest = f64::INFINITY;
    for k in 0..4000 {
        let qd = s.solve(&panda, &q, k as f64 * 1e-3).unwrap().to_vec();
        for i in 0..7 {
            q[i] = (q[i] + qd[i] * 1e-3).clamp(lim.q_min[i], lim.q_max[i]);
        }
        row(&mut probe, &panda, &q);
        closest = closest.min(probe.distance());
    }
    assert!(
        closest >= d_min - 1e-3,
        "the capsule came within {closest} m of the box"
    );
    assert!(
        closest <= d_min + 5e-3,
        "the goal did pull it close: {closest}"
    );
}

#[test]
fn linking_registers_the_geometry_types() {
    sot_geometry::link();
    let reg = sot_core::registry::Registry::with_linked();
    for name in ["LinkPlane", "Distance"] {
        let t = reg
            .task_type(name)
            .unwrap_or_else(|| panic!("{name} is not registered"));
        assert_eq!(t.kind, sot_core::TaskKind::Constraint);
    }
}

#[test]
fn bad_parameters_name_the_parameter() {
    let panda = Panda::new();
    let e = LinkShape::new(-0.1, 0.0, [0.0; 3]).unwrap_err();
    assert!(e.to_string().contains("radius"), "{e}");
    let e = LinkPlane::new(&panda, "flange", capsule(), [0.0; 3], 0.0, 1.0).unwrap_err();
    assert!(e.to_string().contains("normal"), "{e}");
    let e = Distance::new(
        &panda,
        "wrist",
        capsule(),
        [0.5; 3],
        [0.1; 3],
        0.02,
        0.5,
        1.0,
    )
    .unwrap_err();
    assert!(e.to_string().contains("wrist"), "{e}");
    let e = Distance::new(
        &panda,
        "flange",
        capsule(),
        [0.5; 3],
        [0.1, 0.0, 0.1],
        0.02,
        0.5,
        1.0,
    )
    .unwrap_err();
    assert!(e.to_string().contains("half_extents"), "{e}");
}

/// Through the registry: each obstacle shape builds, a box without half extents and an
/// unknown shape are errors naming the parameter.
#[test]
fn distance_obstacle_shapes_through_the_registry() {
    use sot_core::registry::{ParamValue, Params, Registry};
    sot_geometry::link();
    let panda = Panda::new();
    let reg = Registry::with_linked();
    let ty = reg.task_type("Distance").unwrap();
    let build = |pairs: &[(&str, &str)]| {
        let mut p = Params::default();
        for (k, v) in pairs {
            let decl = ty.params.iter().find(|d| d.name == *k).unwrap();
            p.set(k, ParamValue::parse(decl.ty, v).unwrap());
        }
        let p = p.with_defaults(ty)?;
        (ty.build)(&p, &panda, 1.0)
    };
    let c = [("center", "0.5;0.2;0.3")];
    build(&[
        c[0],
        ("half_extents", "0.1;0.1;0.1"),
        ("rpy", "0.1;0.2;0.3"),
    ])
    .unwrap();
    build(&[c[0], ("obstacle", "sphere"), ("obstacle_radius", "0.1")]).unwrap();
    build(&[
        c[0],
        ("obstacle", "capsule"),
        ("obstacle_half_height", "0.2"),
    ])
    .unwrap();
    let e = build(&c).err().unwrap();
    assert!(e.to_string().contains("half_extents"), "{e}");
    let e = build(&[c[0], ("obstacle", "cone")]).err().unwrap();
    assert!(
        e.to_string().contains("obstacle") && e.to_string().contains("cone"),
        "{e}"
    );
    let e = build(&[c[0], ("obstacle", "sphere"), ("obstacle_radius", "-1")])
        .err()
        .unwrap();
    assert!(e.to_string().contains("obstacle_radius"), "{e}");
}

/// Distance between segments, written independently of the code under test: the minimum of
/// a convex function over [0,1]² is the interior critical point if there is one inside, or
/// lies on an edge of the square, where it is an end point's distance to the other segment.
fn segment_segment_distance(
    a0: Vector3<f64>,
    a1: Vector3<f64>,
    b0: Vector3<f64>,
    b1: Vector3<f64>,
) -> f64 {
    let point_seg = |p: Vector3<f64>, s0: Vector3<f64>, s1: Vector3<f64>| {
        let d = s1 - s0;
        let t = if d.norm_squared() > 0.0 {
            ((p - s0).dot(&d) / d.norm_squared()).clamp(0.0, 1.0)
        } else {
            0.0
        };
        (p - (s0 + d * t)).norm()
    };
    let mut best = point_seg(a0, b0, b1)
        .min(point_seg(a1, b0, b1))
        .min(point_seg(b0, a0, a1))
        .min(point_seg(b1, a0, a1));
    let (u, v, w) = (a1 - a0, b1 - b0, a0 - b0);
    let m = nalgebra::Matrix2::new(u.dot(&u), -u.dot(&v), -u.dot(&v), v.dot(&v));
    if let Some(inv) = m.try_inverse() {
        let st = inv * nalgebra::Vector2::new(-u.dot(&w), v.dot(&w));
        if (0.0..=1.0).contains(&st.x) && (0.0..=1.0).contains(&st.y) {
            best = best.min((a0 + u * st.x - (b0 + v * st.y)).norm());
        }
    }
    best
}

fn point_box_sq(p: &Vector3<f64>, half: &Vector3<f64>) -> f64 {
    let q = Vector3::new(
        p.x.clamp(-half.x, half.x),
        p.y.clamp(-half.y, half.y),
        p.z.clamp(-half.z, half.z),
    );
    (p - q).norm_squared()
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(256))]

    /// segment_box::closest is the minimum over the segment: no sampled point of the segment
    /// is nearer the box, the witnesses are consistent, and parry's GJK agrees on the distance.
    #[test]
    fn segment_box_is_the_minimum_over_the_segment(
        a in prop::array::uniform3(-2.0f64..2.0),
        b in prop::array::uniform3(-2.0f64..2.0),
        half in prop::array::uniform3(0.01f64..1.0),
    ) {
        use sot_geometry::segment_box::closest;
        let (a, b, half) = (Vector3::from(a), Vector3::from(b), Vector3::from(half));
        let c = closest(&a, &b, &half);
        prop_assert!((0.0..=1.0).contains(&c.t));
        prop_assert!((c.on_segment - (a + (b - a) * c.t)).norm() < 1e-12);
        for i in 0..3 {
            prop_assert!(c.on_box[i].abs() <= half[i]);
        }
        prop_assert!((c.dist_sq - (c.on_segment - c.on_box).norm_squared()).abs() < 1e-15);
        for k in 0..=2000 {
            let p = a + (b - a) * (f64::from(k) / 2000.0);
            prop_assert!(c.dist_sq <= point_box_sq(&p, &half) + 1e-14);
        }
        let seg = parry3d_f64::shape::Segment::new(
            parry3d_f64::math::Vector::new(a.x, a.y, a.z),
            parry3d_f64::math::Vector::new(b.x, b.y, b.z),
        );
        let cube = parry3d_f64::shape::Cuboid::new(parry3d_f64::math::Vector::new(half.x, half.y, half.z));
        let id = parry3d_f64::math::Pose::identity();
        let gjk = parry3d_f64::query::distance(&id, &seg, &id, &cube).unwrap().distance;
        prop_assert!((gjk - c.dist_sq.sqrt()).abs() < 1e-6, "parry {} vs exact {}", gjk, c.dist_sq.sqrt());
    }
}

/// A segment through the box is at distance zero, and one beside a face is at its offset.
#[test]
fn segment_box_special_positions() {
    use sot_geometry::segment_box::closest;
    let half = Vector3::new(1.0, 2.0, 3.0);
    let through = closest(
        &Vector3::new(-5.0, 0.5, 0.5),
        &Vector3::new(5.0, 0.5, 0.5),
        &half,
    );
    assert_eq!(through.dist_sq, 0.0);
    let beside = closest(
        &Vector3::new(1.5, -1.0, 0.0),
        &Vector3::new(1.5, 1.0, 0.0),
        &half,
    );
    assert!((beside.dist_sq - 0.25).abs() < 1e-15);
    let corner = closest(
        &Vector3::new(2.0, 3.0, 4.0),
        &Vector3::new(3.0, 3.0, 4.0),
        &half,
    );
    assert!((corner.dist_sq - 3.0).abs() < 1e-15);
    assert_eq!(corner.on_box, half);
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(256))]

    /// segment_box::penetration, for a segment through the box: moving it by the depth along
    /// the direction separates it (a little less does not), no direction separates it with a
    /// shorter move, the contact point then lies on the box, and parry's EPA agrees.
    #[test]
    fn penetration_is_the_minimum_translation(
        inside in prop::array::uniform3(-1.0f64..1.0),
        along in prop::array::uniform3(-1.0f64..1.0),
        (before, after) in (0.0f64..1.5, 0.0f64..1.5),
        half in prop::array::uniform3(0.1f64..1.0),
        dirs in prop::collection::vec(prop::array::uniform3(-1.0f64..1.0), 64),
    ) {
        use sot_geometry::segment_box::{closest, penetration};
        // A segment through a point of the box, so that every case penetrates.
        let half = Vector3::from(half);
        let p0 = Vector3::from(inside).component_mul(&half);
        let u = Vector3::from(along);
        prop_assume!(u.norm() > 0.1);
        let u = u.normalize();
        let (a, b) = (p0 - u * before, p0 + u * after);
        prop_assert!(closest(&a, &b, &half).dist_sq == 0.0);
        let p = penetration(&a, &b, &half);
        prop_assert!(p.depth >= 0.0 && (p.direction.norm() - 1.0).abs() < 1e-12);
        let moved = |k: f64| (a + p.direction * k, b + p.direction * k);
        let (oa, ob) = moved(p.depth + 1e-7);
        prop_assert!(closest(&oa, &ob, &half).dist_sq > 1e-15, "depth {} does not separate", p.depth);
        if p.depth > 1e-5 {
            let (ia, ib) = moved(p.depth - 1e-5);
            // Still touching (up to rounding: 1e-20 is 1e-10 in distance).
            prop_assert!(closest(&ia, &ib, &half).dist_sq < 1e-20, "less than the depth separates");
        }
        let c = p.contact + p.direction * p.depth;
        let on = closest(&c, &c, &half);
        prop_assert!(on.dist_sq < 1e-16, "contact {:?} is off the box by {}", c, on.dist_sq.sqrt());
        let support = |s: &Vector3<f64>| (0..3).map(|k| half[k] * s[k].abs()).sum::<f64>();
        for s in dirs {
            let s = Vector3::from(s);
            if s.norm() > 0.1 {
                let s = s.normalize();
                let need = support(&s) - s.dot(&a).min(s.dot(&b));
                prop_assert!(need >= p.depth - 1e-12, "direction {:?} needs only {} < {}", s, need, p.depth);
            }
        }
        let r = 0.05;
        let v = |p: &Vector3<f64>| parry3d_f64::math::Vector::new(p.x, p.y, p.z);
        let hand = parry3d_f64::shape::Capsule::new(v(&a), v(&b), r);
        let cube = parry3d_f64::shape::Cuboid::new(v(&half));
        let id = parry3d_f64::math::Pose::identity();
        let k = parry3d_f64::query::contact(&id, &hand, &id, &cube, 0.0).unwrap().unwrap();
        prop_assert!((k.dist + p.depth + r).abs() < 1e-6, "parry {} vs {}", k.dist, -p.depth - r);
    }

    /// In deep penetration the Distance row is still −∂d/∂q (away from where the deepest
    /// face switches).
    #[test]
    fn distance_row_in_penetration_is_minus_the_gradient(
        dq in prop::collection::vec(-0.3f64..0.3, 7),
        offset in prop::array::uniform3(-0.05f64..0.05),
    ) {
        let panda = Panda::new();
        let q: Vec<f64> = Panda::NEUTRAL.iter().zip(&dq).map(|(a, b)| a + b).collect();
        let mut pose = nalgebra::Isometry3::identity();
        panda.frame_kinematics(&q, panda.frame_id("flange").unwrap(), &mut pose, None).unwrap();
        let c = pose.translation.vector + Vector3::from(offset);
        let mk = || Distance::new(&panda, "flange", capsule(), [c.x, c.y, c.z], [0.12, 0.15, 0.2], 0.02, 2.0, 1.0).unwrap();
        let mut t = mk();
        let (a, _) = row(&mut t, &panda, &q);
        let d0 = t.distance();
        prop_assert!(d0 < -0.04, "the hand is inside the box: {}", d0);
        let h = 1e-6;
        for j in 0..7 {
            let (mut qp, mut qm) = (q.clone(), q.clone());
            qp[j] += h;
            qm[j] -= h;
            let (mut tp, mut tm) = (mk(), mk());
            row(&mut tp, &panda, &qp);
            row(&mut tm, &panda, &qm);
            let (dp, dm) = (tp.distance(), tm.distance());
            prop_assume!(((dp - d0) / h - (d0 - dm) / h).abs() < 1e-3);
            let grad = (dp - dm) / (2.0 * h);
            prop_assert!((a[j] + grad).abs() < 1e-7, "joint {}: row {} vs −∂d/∂q {}", j, a[j], -grad);
        }
    }
}

/// `frame="flange;link7"` through the registry: one row per frame, each equal to the row of a
/// single-frame Distance with the same parameters.
#[test]
fn distance_on_several_frames_stacks_one_row_per_frame() {
    use sot_core::registry::{ParamValue, Params, Registry};
    sot_geometry::link();
    let panda = Panda::new();
    let reg = Registry::with_linked();
    let ty = reg.task_type("Distance").unwrap();
    let build = |frames: &str| {
        let mut p = Params::default();
        p.set("frame", ParamValue::Text(frames.into()));
        p.set("center", ParamValue::Vector(vec![0.45, 0.1, 0.45]));
        p.set("half_extents", ParamValue::Vector(vec![0.05, 0.05, 0.05]));
        p.set("range", ParamValue::Number(2.0));
        (ty.build)(&p.with_defaults(ty).unwrap(), &panda, 1.0).unwrap()
    };
    let q = Panda::NEUTRAL;
    let rows_of = |t: &mut Box<dyn Task>| {
        let d = t.dim();
        let (mut a, mut lb, mut ub) = (vec![0.0; d * 7], vec![0.0; d], vec![0.0; d]);
        let mut kin = KinematicsCache::new(&panda);
        kin.reset(&q);
        let mut ctx = TaskContext {
            q: &q,
            time: 0.0,
            robot: &panda,
            kinematics: &mut kin,
        };
        t.update(&mut ctx, &mut TaskRows::new(&mut a, &mut lb, &mut ub, 7))
            .unwrap();
        (a, ub)
    };
    let mut both = build("flange; link7");
    assert_eq!(both.dim(), 2);
    let (a, ub) = rows_of(&mut both);
    for (k, frame) in ["flange", "link7"].iter().enumerate() {
        let (a1, ub1) = rows_of(&mut build(frame));
        assert_eq!(&a[k * 7..(k + 1) * 7], &a1[..], "{frame}");
        assert_eq!(ub[k], ub1[0], "{frame}");
    }
    let e = (ty.build)(
        &{
            let mut p = Params::default();
            p.set("frame", ParamValue::Text("flange;elbow".into()));
            p.set("center", ParamValue::Vector(vec![0.45, 0.1, 0.45]));
            p.set("half_extents", ParamValue::Vector(vec![0.05; 3]));
            p.with_defaults(ty).unwrap()
        },
        &panda,
        1.0,
    )
    .err()
    .unwrap();
    assert!(e.to_string().contains("elbow"), "{e}");
}
