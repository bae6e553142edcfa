//! The paper's experiment: seeded trials of each protocol (the full protocols are `sotbt
//! experiment`, a command, not a test), the strict rules on situations built in the world
//! directly, and the scene-reading tree on scenes other than the embedded one.
#![allow(clippy::unwrap_used)] // a failed unwrap is a failed test

use std::sync::Arc;

use bt_sot_bridge::experiment::{
    Cause, Protocol, Referee, TrialSpec, cube_on_platform, planned_disturbance, run_trial,
    scene_variant,
};
use nalgebra::{Isometry3, Translation3, UnitQuaternion};
use sot_sim::{Scene, SimWorld};

/// The first seed from `from` whose disturbance comes during `node`.
fn seed_for(protocol: Protocol, node: &str, from: u64) -> u64 {
    (from..from + 1000)
        .find(|s| planned_disturbance(&TrialSpec::new(protocol, 0, *s)) == Some(node))
        .unwrap()
}

#[test]
fn a_robustness_trial_succeeds_at_the_first_attempt_and_is_deterministic() {
    let spec = TrialSpec::new(Protocol::Robustness, 2, 7);
    let a = run_trial(&spec, None).unwrap();
    // The second run is traced: tracing only watches, so it changes nothing below.
    let traced = TrialSpec {
        trace: true,
        ..spec.clone()
    };
    let b = run_trial(&traced, None).unwrap();
    assert!(a.timeline.is_empty());
    println!(
        "robustness: success {} attempts {} in {:.2} s, cube at {:?}",
        a.success, a.attempts, a.duration, a.cube_end
    );
    assert!(a.success, "{:?} after {} s", a.cause, a.duration);
    assert!(a.tree_success);
    assert_eq!(a.attempts, 1);
    assert!(a.disturbance.is_none());
    // One seed, one run: the same duration and the same final state, bit for bit.
    assert_eq!(a.duration.to_bits(), b.duration.to_bits());
    let (ea, eb) = (a.snapshots.last().unwrap(), b.snapshots.last().unwrap());
    assert_eq!(ea.q, eb.q);
    assert_eq!(ea.cube, eb.cube);
    // The storyboard has the key moments.
    let labels: Vec<&str> = a.snapshots.iter().map(|s| s.label.as_str()).collect();
    for l in ["start", "grasp", "place", "push", "platform", "success"] {
        assert!(labels.contains(&l), "{l} missing from {labels:?}");
    }
    // The trace: a row every 0.1 s of the trial, the phases in order, the goal's task on
    // the stack while its node runs, and the cube's true place at the last row near its end.
    let tl = &b.timeline;
    assert!(
        tl.len() as f64 >= b.duration / 0.1 - 1.0,
        "{} rows",
        tl.len()
    );
    assert!(tl.windows(2).all(|w| (w[1].t - w[0].t - 0.1).abs() < 1e-9));
    let first = |leaf: &str| tl.iter().position(|r| r.running.iter().any(|n| n == leaf));
    let (above, grasp, top) = (
        first("Above Cube").unwrap(),
        first("Grasp").unwrap(),
        first("Slope Top").unwrap(),
    );
    assert!(above < grasp && grasp < top, "{above} {grasp} {top}");
    assert!(
        tl[above].tasks.iter().any(|t| t == "Above Cube (p3)"),
        "{:?}",
        tl[above].tasks
    );
    assert!(tl[top].width < 0.01, "the fingers are closed for the push");
    let end = tl.last().unwrap();
    assert!((end.cube[0] - eb.cube.translation.x).abs() < 0.01);
    // Where the cube truly ended: on the platform (its top at 58 mm, the cube 40 mm).
    assert!(
        (a.cube_end[2] - (0.0581 + 0.02)).abs() < 0.005,
        "{:?}",
        a.cube_end
    );
}

#[test]
fn a_local_disturbance_during_the_approach_is_absorbed_by_the_goal() {
    let seed = seed_for(Protocol::Local, "Above Cube", 11);
    let spec = TrialSpec::new(Protocol::Local, 0, seed);
    let r = run_trial(&spec, None).unwrap();
    let d = r.disturbance.clone().expect("the cube was moved");
    let moved = ((d.to[0] - d.from[0]).powi(2) + (d.to[1] - d.from[1]).powi(2)).sqrt();
    println!(
        "local (seed {seed}): moved {moved:.3} m at {:.2} s in {:.2} s; estimate {:.4} m from the cube when the fingers closed; success {} attempts {}",
        d.t, d.duration, r.grasp_estimate_error, r.success, r.attempts
    );
    assert_eq!(d.during, "Above Cube");
    assert!((0.03..=0.10 + 1e-9).contains(&moved), "{moved}");
    // A hand moved it: it took time.
    assert!(d.duration >= 0.5);
    // The goals followed it: when the fingers closed, the estimate they were built from was
    // within what the open fingers take (80 mm apart on a 40 mm cube) of where it had gone,
    // not at the old place 3–10 cm away.
    assert!(
        r.grasp_estimate_error < 0.02,
        "the estimate was {} m from the moved cube at the grasp",
        r.grasp_estimate_error
    );
    // ... and the SoT handled it: no BT recovery was needed.
    assert!(r.success, "{:?}", r.cause);
    assert_eq!(r.attempts, 1);
}

#[test]
fn a_cube_taken_while_the_fingers_close_is_grasped_again() {
    let seed = seed_for(Protocol::Local, "Grasp", 11);
    let r = run_trial(&TrialSpec::new(Protocol::Local, 1, seed), None).unwrap();
    let d = r.disturbance.clone().expect("the cube was moved");
    println!(
        "local while grasping (seed {seed}): {d:?}; success {} attempts {} failed node {:?}",
        r.success, r.attempts, r.failed_node
    );
    assert_eq!(d.during, "Grasp");
    assert!(r.success, "{:?}", r.cause);
    assert!(
        r.attempts >= 2,
        "the fingers closed on nothing: the BT started again"
    );
}

#[test]
fn a_global_disturbance_takes_the_recovery_path() {
    let seed = seed_for(Protocol::Global, "Slope Top", 5);
    let spec = TrialSpec::new(Protocol::Global, 1, seed);
    let r = run_trial(&spec, None).unwrap();
    let d = r
        .disturbance
        .clone()
        .expect("the cube was moved during the push");
    println!(
        "global (seed {seed}): cube carried from {:?} to {:?} at {:.2} s; success {} attempts {}",
        d.from, d.to, d.t, r.success, r.attempts
    );
    assert_eq!(d.during, "Slope Top");
    assert!(
        d.from[2] > 0.025,
        "the cube was on the ramp when it was taken: {:?}",
        d.from
    );
    // Anywhere free on the table within reach (the default region).
    let r_to = d.to[0].hypot(d.to[1]);
    assert!((0.30..=0.72).contains(&r_to), "{:?}", d.to);
    assert!(r.success, "{:?}", r.cause);
    assert!(
        r.attempts >= 2,
        "the BT started again from the cube's new place"
    );
}

#[test]
fn a_large_perception_offset_fails_and_is_classified_as_perception() {
    let mut spec = TrialSpec::new(Protocol::Robustness, 0, 3);
    spec.bias_m = [0.035, 0.0, 0.0];
    spec.time_limit = 60.0;
    let r = run_trial(&spec, None).unwrap();
    println!(
        "biased camera: success {} cause {:?} attempt {:?} branch {:?} grasp error {:.4} m after {:.1} s",
        r.success, r.cause, r.failed_attempt, r.branch, r.grasp_estimate_error, r.duration
    );
    assert!(!r.success);
    assert_eq!(r.cause, Some(Cause::Perception));
    assert!(r.grasp_estimate_error > 0.03);
    assert!(r.failed_attempt.is_some() && r.branch.is_some());
}

/// A world with the cube resting at (x, y) on the platform of the embedded scene.
fn cube_on_the_platform(shift_across: f64) -> SimWorld {
    let scene = Scene::embedded();
    let ra = scene.ramp.clone();
    let mut w = SimWorld::new(scene, 1).unwrap();
    let [dx, dy] = ra.dir();
    let s = ra.length + ra.platform_length / 2.0;
    let (x, y) = (
        ra.foot[0] + dx * s - dy * shift_across,
        ra.foot[1] + dy * s + dx * shift_across,
    );
    let pose = Isometry3::from_parts(
        Translation3::new(x, y, ra.height() + 0.02 + 1e-4),
        UnitQuaternion::from_euler_angles(0.0, 0.0, ra.direction_deg.to_radians()),
    );
    w.set_cube_pose(&pose).unwrap();
    w.idle(0.5);
    w
}

#[test]
fn a_cube_at_rest_inside_the_platform_passes_and_one_over_its_edge_does_not() {
    let w = cube_on_the_platform(0.0);
    assert!(cube_on_platform(&w));
    // 6 cm to the side: its centre is over the platform (7 cm half width), two corners are
    // not.
    let w = cube_on_the_platform(0.06);
    let c = w.cube_pose().translation.vector;
    assert!(
        w.scene().ramp.over_platform(c.x, c.y),
        "centre over the platform"
    );
    assert!(
        !cube_on_platform(&w),
        "a cube over the edge is not inside the footprint"
    );
}

#[test]
fn a_cube_knocked_off_the_platform_is_a_failure() {
    let mut w = cube_on_the_platform(0.0);
    let mut referee = Referee::default();
    assert_eq!(
        referee.check(&w, false, false),
        None,
        "resting up there is fine"
    );
    // Knocked sideways, off the platform's side: it falls to the table.
    let [dx, dy] = w.scene().ramp.dir();
    w.knock_cube([-dy * 1.0, dx * 1.0, 0.0]);
    let mut verdict = None;
    for _ in 0..200 {
        w.idle(0.01);
        verdict = verdict.or(referee.check(&w, false, false));
    }
    println!("knocked: cube at {:?}", w.cube_pose().translation.vector);
    assert_eq!(verdict, Some(Cause::CubeFell));
    assert!(!cube_on_platform(&w));
}

#[test]
fn a_cube_dropped_while_placing_is_a_failure_and_set_down_is_not() {
    for (height, want) in [(0.03, Some(Cause::PlaceStrike)), (0.003, None)] {
        let scene = Scene::embedded();
        let mut w = SimWorld::new(scene, 1).unwrap();
        let pose = Isometry3::translation(0.62, -0.095, 0.02 + height);
        w.set_cube_pose(&pose).unwrap();
        let mut referee = Referee::default();
        let mut verdict = None;
        for _ in 0..50 {
            w.idle(0.01);
            verdict = verdict.or(referee.check(&w, false, true));
        }
        println!("let go {height} m above the table: {verdict:?}");
        assert_eq!(verdict, want, "let go {height} m above the table");
    }
}

#[test]
fn the_scene_reading_tree_works_on_other_ramps() {
    // A shallow ramp, the steepest, and one turned and moved with a longer platform: the tree
    // has no number of the scene in it.
    for (angle, foot, dir, platform) in [
        (10.0, [0.0, 0.0], 90.0, 0.14),
        (25.0, [0.0, 0.0], 90.0, 0.14),
        (15.0, [0.03, -0.02], 105.0, 0.18),
    ] {
        let scene = scene_variant(angle, foot, dir, platform).unwrap();
        let name = format!("{angle}° ramp, direction {dir}°");
        let spec = TrialSpec::on(Arc::new(scene), &name, Protocol::Robustness, 0, 21);
        let r = run_trial(&spec, None).unwrap();
        println!(
            "{name}: success {} attempts {} cause {:?} cube at {:?}",
            r.success, r.attempts, r.cause, r.cube_end
        );
        assert!(r.success, "{name}: {:?} ({:?})", r.cause, r.failed_node);
    }
}

proptest::proptest! {
    #![proptest_config(proptest::prelude::ProptestConfig::with_cases(64))]
    /// `--resume` reads back what `trials.csv` says: a result written as a row and read again
    /// for its spec has the same outcome, attempts, cause, branch, node, disturbance and end
    /// pose (to the file's precision); rows of other trials are not taken for it.
    #[test]
    fn a_trials_csv_row_reads_back_as_the_result_it_was(
        success: bool,
        attempts in 1u32..4,
        cause in proptest::option::of(0usize..9),
        position in 0usize..5,
        seed: u64,
        disturbed: bool,
        end in proptest::array::uniform4(-1.0f64..1.0),
        duration in 0.0f64..90.0,
    ) {
        use bt_sot_bridge::experiment::{Disturbance, csv, resumed_results};
        let spec = TrialSpec::new(Protocol::Global, position, seed);
        let r = bt_sot_bridge::experiment::TrialResult {
            spec: spec.clone(),
            success,
            tree_success: !success,
            attempts,
            cause: cause.map(|i| Cause::ALL[i]),
            failed_attempt: (!success).then_some(attempts),
            branch: (!success).then(|| "Push".to_owned()),
            duration,
            bt_rate: 100.0,
            sot_rate: 1000.0,
            disturbance: disturbed.then(|| Disturbance {
                t: 1.5,
                duration: 1.0,
                during: "Slope Top".into(),
                from: [0.6, 0.05, 0.06],
                to: [0.3, -0.2, 0.02],
            }),
            grasp_goal: None,
            grasp_estimate_error: 0.004,
            failed_node: (!success).then(|| "Cube In Front".to_owned()),
            cube_end: end,
            max_link_force: 2.5,
            max_saturation_s: 0.01,
            snapshots: Vec::new(),
            timeline: Vec::new(),
            wall_s: 1.25,
        };
        let other = TrialSpec::new(Protocol::Global, position, seed.wrapping_add(1));
        let text = csv(std::slice::from_ref(&r));
        let back = resumed_results(&text, "trials.csv", &[other, spec]).unwrap();
        proptest::prop_assert!(back[0].is_none());
        let b = back[1].as_ref().unwrap();
        proptest::prop_assert_eq!(b.success, r.success);
        proptest::prop_assert_eq!(b.tree_success, r.tree_success);
        proptest::prop_assert_eq!(b.attempts, r.attempts);
        proptest::prop_assert_eq!(b.cause, r.cause);
        proptest::prop_assert_eq!(b.failed_attempt, r.failed_attempt);
        proptest::prop_assert_eq!(&b.branch, &r.branch);
        proptest::prop_assert_eq!(&b.failed_node, &r.failed_node);
        proptest::prop_assert_eq!(
            b.disturbance.as_ref().map(|d| (d.during.clone(), d.from, d.to)),
            r.disturbance.as_ref().map(|d| (d.during.clone(), d.from, d.to))
        );
        for i in 0..4 {
            proptest::prop_assert!((b.cube_end[i] - r.cube_end[i]).abs() <= 5e-4);
        }
        proptest::prop_assert!((b.duration - r.duration).abs() <= 5e-4);
        // Written again, it is the same row.
        proptest::prop_assert_eq!(csv(std::slice::from_ref(b)), text);
    }
}

/// A file that is not a trials.csv, or a row that cannot be read, is an error naming the file
/// and the line; a row cut short at the end (a kill while writing) is left to run again.
#[test]
fn a_bad_trials_csv_is_an_error_naming_its_line() {
    use bt_sot_bridge::experiment::{CSV_HEADER, resumed_results};
    let spec = TrialSpec::new(Protocol::Robustness, 0, 7);
    let e = resumed_results(
        "not,a,header\n",
        "out/trials.csv",
        std::slice::from_ref(&spec),
    )
    .unwrap_err();
    assert!(e.starts_with("out/trials.csv: line 1:"), "{e}");
    let bad_row =
        format!("{CSV_HEADER}robustness,\"embedded\",1,7,realistic\nrobustness,\"embedded\",1,8\n");
    let e = resumed_results(&bad_row, "out/trials.csv", std::slice::from_ref(&spec)).unwrap_err();
    assert!(e.starts_with("out/trials.csv: line 2:"), "{e}");
    let cut = format!("{CSV_HEADER}robustness,\"embedded\",1,7,realis");
    let back = resumed_results(&cut, "out/trials.csv", &[spec]).unwrap();
    assert!(back[0].is_none());
}

proptest::proptest! {
    /// `--per-position k` asks `protocol_trials` for k × positions trials: every protocol
    /// then puts exactly k at each start position.
    #[test]
    fn k_trials_per_position_cover_every_position_k_times(k in 1usize..12, protocol in 0usize..3) {
        let protocol = [Protocol::Robustness, Protocol::Local, Protocol::Global][protocol];
        let template = TrialSpec::new(protocol, 0, 1);
        let positions = template.scene.cube.start_positions.len();
        let trials = bt_sot_bridge::experiment::protocol_trials(protocol, k * positions, 9, &template);
        let mut at = vec![0usize; positions];
        for t in &trials {
            at[t.position] += 1;
        }
        proptest::prop_assert_eq!(at, vec![k; positions]);
    }
}
