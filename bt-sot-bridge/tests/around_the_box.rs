//! examples/around-the-box: the plugin task types (Distance on two frames, AxisCone, Gaze) in
//! one tree on the lockstep runner. Both goals are reached, the hand never comes closer to the
//! box than d_min in any cycle, and without the Distance constraint it goes through the box.
#![allow(clippy::unwrap_used)] // a failed unwrap is a failed test

use std::path::Path;
use std::sync::Arc;

use bt_core::NodeStatus;
use bt_sot_bridge::example::{Report, Session, run};
use bt_sot_bridge::runner::Lockstep;
use sot_geometry::LinkShape;
use sot_geometry::distance::Distance;
use sot_panda::Panda;

const TREE: &str = include_str!("../../examples/around-the-box/tree.xml");

fn run_xml(xml: &str) -> Report {
    let robot = Arc::new(Panda::new());
    let mut s = Session::new(xml, Path::new("tree.xml"), robot, &Panda::NEUTRAL).unwrap();
    run(&mut s, Lockstep::default(), 10).unwrap()
}

/// The smallest distance of the hand capsule on `frame` to the box over the whole run,
/// computed here from the recorded joint positions.
fn closest_approach(report: &Report, frame: &str) -> f64 {
    let panda = Panda::new();
    let shape = LinkShape::new(0.05, 0.05, [0.0, 0.0, -0.05]).unwrap();
    let mut probe = Distance::new(
        &panda,
        frame,
        shape,
        [0.45, 0.0, 0.37],
        [0.04, 0.15, 0.04],
        0.02,
        10.0,
        1.0,
    )
    .unwrap();
    report
        .q
        .iter()
        .map(|q| {
            sot_core::rows_at(&mut probe, &panda, q, 0.0).unwrap();
            probe.distance()
        })
        .fold(f64::INFINITY, f64::min)
}

#[test]
fn the_hand_goes_around_the_box_to_both_goals() {
    let r = run_xml(TREE);
    assert_eq!(r.status, Some(NodeStatus::Success));
    for (goal, e) in &r.goal_error {
        assert!(*e <= 0.002 + 1e-4, "{goal}: {e}");
    }
    assert_eq!(r.goal_error.len(), 2);
    for frame in ["flange", "link7"] {
        let d = closest_approach(&r, frame);
        assert!(d >= 0.02 - 1e-4, "{frame} came within {d} m of the box");
    }
    assert!(
        r.violation_max["Keep Upright"] < 1e-3,
        "{:?}",
        r.violation_max
    );
    // The Gaze is met: when Go Aside is reached, the TCP's y axis points at the box, measured
    // from the recorded joints (not the controller's ‖e‖).
    let panda = Panda::new();
    let tcp = sot_core::RobotModel::frame_id(&panda, "tcp").unwrap();
    let mut pose = nalgebra::Isometry3::identity();
    sot_core::RobotModel::frame_kinematics(&panda, r.q.last().unwrap(), tcp, &mut pose, None)
        .unwrap();
    let axis = pose.rotation * nalgebra::Vector3::y();
    let to_box = (nalgebra::Vector3::new(0.45, 0.0, 0.37) - pose.translation.vector).normalize();
    let off = axis.dot(&to_box).clamp(-1.0, 1.0).acos();
    assert!(
        off < 0.02,
        "the fingers' axis ends {:.1}° off the box",
        off.to_degrees()
    );
}

#[test]
fn without_avoid_box_the_hand_goes_through_it() {
    let start = TREE.find("<Distance").unwrap();
    let end = start + TREE[start..].find("/>").unwrap() + 2;
    let r = run_xml(&format!("{}{}", &TREE[..start], &TREE[end..]));
    assert_eq!(r.status, Some(NodeStatus::Success));
    let d = closest_approach(&r, "flange").min(closest_approach(&r, "link7"));
    assert!(
        d < 0.0,
        "the hand stayed {d} m clear: the box would not matter"
    );
}

/// The plot: one panel per unit (motion errors in m and in rad, constraint margins in m and
/// in rad), the phases numbered and named in a key beside the panels (right of the plotting
/// area, so it covers no curve), and tick labels.
#[test]
fn the_plot_has_a_panel_per_unit_phases_and_a_key_beside_the_data() {
    let r = run_xml(TREE);
    let svg = bt_sot_bridge::example::errors_svg(&r);
    for text in [
        "‖e‖ (m)",
        "‖e‖ (rad)",
        "margin to the bound (m)",
        "margin to the bound (rad)",
        "time (s)",
        "Go Behind the Box",
        "Go Aside",
        "Look at the Box (Gaze)",
        "Avoid Box (Distance)",
        "Keep Upright (AxisCone)",
        "bound",
    ] {
        assert!(svg.contains(text), "`{text}` missing");
    }
    // Key entries start right of the panels (which end at x = 880).
    let key_x: Vec<f64> = svg
        .match_indices("(Distance)")
        .filter_map(|(i, _)| {
            let start = svg[..i].rfind("<text x=\"")? + 9;
            svg[start..].split('"').next()?.parse().ok()
        })
        .collect();
    assert!(
        !key_x.is_empty() && key_x.iter().all(|x| *x > 880.0),
        "{key_x:?}"
    );
    // Tick labels on the axes.
    assert!(svg.matches("<text").count() > 30);
}

/// Each panel holds one unit: the gaze (an angle) and the cone (an angle) are never on a
/// metre axis, the box distance never on a radian one, and the constraints are drawn as
/// margins, not as their violation (0 throughout in a run that keeps them).
#[test]
fn every_panel_holds_one_unit_and_constraints_show_their_margin() {
    use bt_sot_bridge::plot::{PanelKind, panels};
    let r = run_xml(TREE);
    let ps = panels(&r);
    let find = |name: &str| {
        ps.iter()
            .find(|(_, lines)| lines.iter().any(|l| l.name.starts_with(name)))
            .map(|(k, _)| *k)
    };
    assert_eq!(find("Look at the Box"), Some(PanelKind::ErrorRadians));
    assert_eq!(find("Keep Upright"), Some(PanelKind::MarginRadians));
    assert_eq!(find("Avoid Box"), Some(PanelKind::MarginMetres));
    assert_eq!(find("Go Aside"), Some(PanelKind::ErrorMetres));
    let kinds: Vec<PanelKind> = ps.iter().map(|(k, _)| *k).collect();
    let mut unique = kinds.clone();
    unique.dedup();
    assert_eq!(kinds, unique, "a unit's lines are in one panel");
}

/// The margin the report records for the Distance constraint is the distance the task
/// measured less d_min: its smallest value matches the closest approach computed here from
/// the joint positions (the report samples every 10th cycle, so it can only be at or above
/// the every-cycle minimum, and close to it).
#[test]
fn the_recorded_margin_is_the_distance_to_the_bound() {
    let r = run_xml(TREE);
    let recorded = r
        .margins
        .iter()
        .filter(|(_, l, _)| l == "Avoid Box")
        .map(|(_, _, m)| *m)
        .fold(f64::INFINITY, f64::min);
    let closest = closest_approach(&r, "flange").min(closest_approach(&r, "link7"));
    let d_min = 0.02;
    assert!(recorded.is_finite(), "no margin recorded for Avoid Box");
    assert!(
        recorded >= closest - d_min - 1e-9 && recorded <= closest - d_min + 2e-3,
        "recorded {recorded}, closest approach {closest} less d_min {d_min}"
    );
}
