//! The paper's narrative, replayed on the lockstep runner with the framework example.
#![allow(clippy::unwrap_used)] // a failed unwrap is a failed test

use std::collections::BTreeSet;
use std::path::Path;
use std::sync::Arc;

use bt_core::NodeStatus;
use bt_sot_bridge::example::{FRAMEWORK_EXAMPLE, Report, Session, run};
use bt_sot_bridge::runner::Lockstep;
use nalgebra::Isometry3;
use sot_core::RobotModel;
use sot_panda::Panda;

const WALL: &str = r#"<Plane name="Avoid Wall" frame="tcp;link7;flange" normal="0;-1;0" offset="-0.30" priority="1"/>"#;

fn run_xml(xml: &str) -> Report {
    let robot = Arc::new(Panda::new());
    let mut s = Session::new(xml, Path::new("tree.xml"), robot, &Panda::NEUTRAL).unwrap();
    run(&mut s, Lockstep::default(), 10).unwrap()
}

fn labels(report: &Report, phase: usize) -> BTreeSet<String> {
    report.phases[phase]
        .tasks
        .iter()
        .map(|t| t.label.clone())
        .collect()
}

fn set(items: &[&str]) -> BTreeSet<String> {
    items.iter().map(|s| (*s).to_owned()).collect()
}

/// Highest y and lowest z reached by a frame over the whole run.
fn extremes(report: &Report, frame: &str) -> (f64, f64) {
    let panda = Panda::new();
    let id = panda.frame_id(frame).unwrap();
    let mut pose = Isometry3::identity();
    report.q.iter().fold((f64::MIN, f64::MAX), |(y, z), q| {
        panda.frame_kinematics(q, id, &mut pose, None).unwrap();
        (y.max(pose.translation.y), z.min(pose.translation.z))
    })
}

#[test]
fn the_paper_narrative() {
    assert!(
        FRAMEWORK_EXAMPLE.contains(WALL),
        "the test's wall matches the example"
    );
    let r = run_xml(FRAMEWORK_EXAMPLE);
    assert_eq!(r.status, Some(NodeStatus::Success));
    assert_eq!(r.solve_failures, 0);

    // The phases, in order, with the paper's active-task tables.
    assert_eq!(r.phases.len(), 3, "{:#?}", r.phases);
    assert_eq!(
        labels(&r, 0),
        set(&["Avoid Table", "Avoid Wall", "Go to Point1"])
    );
    assert_eq!(
        labels(&r, 1),
        set(&["Avoid Table", "Follow Line", "Go to Point2"])
    );
    assert!(
        labels(&r, 2).is_empty(),
        "the root SoT-Parallel removes Avoid Table last"
    );
    let priorities: Vec<u32> = r.phases[0].tasks.iter().map(|t| t.priority).collect();
    assert!(priorities.contains(&1) && priorities.contains(&3));

    // Each SoT-Parallel removed exactly its children's tasks.
    let removed_1: BTreeSet<String> = labels(&r, 0).difference(&labels(&r, 1)).cloned().collect();
    assert_eq!(removed_1, set(&["Avoid Wall", "Go to Point1"]));
    let removed_2: BTreeSet<String> = labels(&r, 1).difference(&labels(&r, 2)).cloned().collect();
    assert_eq!(
        removed_2,
        set(&["Avoid Table", "Follow Line", "Go to Point2"])
    );

    // The BT statuses of the paper's figure: in phase 2 the Point1 branch is not ticked.
    let status = |phase: usize, name: &str| {
        r.phases[phase]
            .statuses
            .iter()
            .find(|(n, _)| n == name)
            .map(|(_, s)| *s)
            .unwrap()
    };
    assert_eq!(status(0, "Go to Point1"), NodeStatus::Running);
    assert_eq!(status(0, "Avoid Wall"), NodeStatus::Success);
    assert_eq!(status(0, "Has Point1 Been Visited"), NodeStatus::Failure);
    assert_eq!(status(1, "Go to Point2"), NodeStatus::Running);
    assert_eq!(status(1, "Follow Line"), NodeStatus::Success);
    assert_eq!(status(1, "Go to Point1"), NodeStatus::Idle);

    // No table or wall violation in any control cycle, for any constrained frame.
    for frame in ["tcp", "link7", "flange"] {
        let (max_y, _) = extremes(&r, frame);
        assert!(max_y <= 0.30 + 1e-6, "{frame} reached y = {max_y}");
    }
    let (_, min_z) = extremes(&r, "tcp");
    assert!(min_z >= 0.05 - 1e-6, "the TCP went down to z = {min_z}");
    assert!(r.plane_min["Avoid Wall"] >= -1e-6 && r.plane_min["Avoid Table"] >= -1e-6);

    // The line held during the second motion, and both points were reached.
    assert!(r.line_max["Follow Line"] <= 3e-3, "{:?}", r.line_max);
    assert!(r.goal_error["Go to Point1"] <= 2e-3, "{:?}", r.goal_error);
    assert!(r.goal_error["Go to Point2"] <= 2e-3, "{:?}", r.goal_error);
}

#[test]
fn without_avoid_wall_the_wrist_crosses_the_wall() {
    let r = run_xml(&FRAMEWORK_EXAMPLE.replace(WALL, ""));
    assert_eq!(r.status, Some(NodeStatus::Success));
    let (max_y, _) = extremes(&r, "link7");
    assert!(
        max_y > 0.30 + 5e-3,
        "link7 stayed at y ≤ {max_y}: the wall would not matter"
    );
}

#[test]
fn lockstep_runs_are_deterministic() {
    let a = run_xml(FRAMEWORK_EXAMPLE);
    let b = run_xml(FRAMEWORK_EXAMPLE);
    assert_eq!(a.q, b.q);
    assert_eq!(a.phases, b.phases);
}
