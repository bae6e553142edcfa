//! Semantics of the SoT nodes: Blocking outcomes, task removal, no duplicates, moving goals,
//! and creation-time errors.
#![allow(clippy::unwrap_used)] // a failed unwrap is a failed test

use std::path::Path;
use std::sync::Arc;

use bt_core::{NodeStatus, TickMode, Value};
use bt_sot_bridge::example::Session;
use bt_sot_bridge::runner::RobotInterface;
use proptest::prelude::*;
use sot_panda::Panda;

fn doc(body: &str) -> String {
    format!("<root BTCPP_format=\"4\"><BehaviorTree ID=\"T\">{body}</BehaviorTree></root>")
}

fn session(body: &str) -> Session {
    Session::new(
        &doc(body),
        Path::new("t.xml"),
        Arc::new(Panda::new()),
        &Panda::NEUTRAL,
    )
    .unwrap()
}

fn create_error(body: &str) -> String {
    match Session::new(
        &doc(body),
        Path::new("t.xml"),
        Arc::new(Panda::new()),
        &Panda::NEUTRAL,
    ) {
        Ok(_) => panic!("{body} should not load"),
        Err(e) => e,
    }
}

/// One BT tick, then `cycles` control cycles of 1 ms. Returns the root status.
fn step(s: &mut Session, t: &mut f64, cycles: usize) -> NodeStatus {
    s.clock.set(*t);
    let st = s.tree.tick(TickMode::ExactlyOnce).unwrap();
    s.stack.commit();
    let mut q = vec![0.0; 7];
    for _ in 0..cycles {
        s.robot.read_q(&mut q);
        let (qd, _) = s.controller.step(&q, *t);
        let qd = qd.to_vec();
        s.robot.command(&qd, 1e-3);
        *t += 1e-3;
    }
    st
}

fn task_count(s: &Session) -> usize {
    s.stack.published_keys().len()
}

#[test]
fn blocking_runs_then_succeeds_when_the_error_is_small() {
    let mut s = session(
        r#"<PositionBlocking target="0.40;0.10;0.40" gain="5" threshold="0.002" timeout="10"/>"#,
    );
    let mut t = 0.0;
    assert_eq!(
        step(&mut s, &mut t, 10),
        NodeStatus::Running,
        "set, ‖e‖ not yet small"
    );
    let mut ticks = 1;
    let mut last = NodeStatus::Running;
    while last == NodeStatus::Running && ticks < 500 {
        last = step(&mut s, &mut t, 10);
        ticks += 1;
    }
    assert_eq!(last, NodeStatus::Success, "after {ticks} ticks");
    assert!(ticks > 10, "it needed the controller to converge");
}

#[test]
fn blocking_fails_on_timeout() {
    // An unreachable goal: 3 m away.
    let mut s = session(r#"<PositionBlocking target="3;0;0.4" threshold="0.001" timeout="0.2"/>"#);
    let mut t = 0.0;
    let mut last = NodeStatus::Running;
    let mut ticks = 0;
    while last == NodeStatus::Running && ticks < 100 {
        last = step(&mut s, &mut t, 10);
        ticks += 1;
    }
    assert_eq!(last, NodeStatus::Failure);
    assert!((0.2..0.35).contains(&t), "failed at t = {t}");
}

#[test]
fn a_task_that_cannot_be_set_fails() {
    // Parameters from the blackboard that make no task (an unknown frame, a zero normal, a
    // missing entry): both node kinds return FAILURE at once, and nothing is set.
    for body in [
        r#"<Sequence><Script code="f := 'gripper'"/><Position frame="{f}" target="0.4;0;0.4"/></Sequence>"#,
        r#"<Sequence><Script code="f := 'gripper'"/><PositionBlocking frame="{f}" target="0.4;0;0.4"/></Sequence>"#,
        r#"<Sequence><Script code="n := '0;0;0'"/><Plane normal="{n}"/></Sequence>"#,
        r#"<Position target="{missing}"/>"#,
    ] {
        let mut s = session(body);
        let mut t = 0.0;
        assert_eq!(step(&mut s, &mut t, 1), NodeStatus::Failure, "{body}");
        assert_eq!(task_count(&s), 0, "{body}");
    }
}

#[test]
fn sot_controls_remove_children_tasks_on_success_and_failure() {
    for (control, leaf, want) in [
        ("SoTSequence", "AlwaysSuccess", NodeStatus::Success),
        ("SoTSequence", "AlwaysFailure", NodeStatus::Failure),
        // A fallback succeeds at its first child that succeeds: the Plane.
        ("SoTFallback", "AlwaysFailure", NodeStatus::Success),
        ("SoTParallel", "AlwaysSuccess", NodeStatus::Success),
        ("SoTReactiveSequence", "AlwaysSuccess", NodeStatus::Success),
        ("SoTReactiveFallback", "AlwaysFailure", NodeStatus::Success),
    ] {
        let mut s = session(&format!(
            r#"<Sequence><{control}><Plane normal="0;0;1" offset="0.05"/><{leaf}/></{control}><AlwaysSuccess/></Sequence>"#
        ));
        let mut t = 0.0;
        assert_eq!(step(&mut s, &mut t, 1), want, "{control} with {leaf}");
        assert_eq!(task_count(&s), 0, "{control} removed its child's task");
    }
}

#[test]
fn standard_controls_do_not_remove_tasks() {
    for control in ["Sequence", "Fallback", "Parallel", "ReactiveSequence"] {
        let mut s = session(&format!(
            r#"<{control}><Plane normal="0;0;1" offset="0.05"/><AlwaysFailure/></{control}>"#
        ));
        let mut t = 0.0;
        step(&mut s, &mut t, 1);
        assert_eq!(task_count(&s), 1, "{control} kept the task");
    }
}

#[test]
fn halting_a_running_sot_control_removes_its_tasks_but_halted_actions_keep_theirs() {
    // The ReactiveSequence halts the SoTSequence when `go` turns false.
    let body = r#"<ReactiveSequence>
        <ScriptCondition code="go == 1"/>
        <SoTSequence><Plane normal="0;0;1" offset="0.05"/><PositionBlocking target="3;0;0.4" timeout="100"/></SoTSequence>
      </ReactiveSequence>"#;
    let mut s = session(body);
    s.tree.blackboards().set(0, "go", Value::Int(1)).unwrap();
    let mut t = 0.0;
    assert_eq!(step(&mut s, &mut t, 1), NodeStatus::Running);
    assert_eq!(task_count(&s), 2);
    s.tree.blackboards().set(0, "go", Value::Int(0)).unwrap();
    assert_eq!(step(&mut s, &mut t, 1), NodeStatus::Failure);
    assert_eq!(task_count(&s), 0, "halted while RUNNING: tasks removed");

    // A halted Blocking node under a standard control keeps its task.
    let body = r#"<ReactiveSequence>
        <ScriptCondition code="go == 1"/>
        <Sequence><PositionBlocking target="3;0;0.4" timeout="100"/></Sequence>
      </ReactiveSequence>"#;
    let mut s = session(body);
    s.tree.blackboards().set(0, "go", Value::Int(1)).unwrap();
    let mut t = 0.0;
    step(&mut s, &mut t, 1);
    s.tree.blackboards().set(0, "go", Value::Int(0)).unwrap();
    step(&mut s, &mut t, 1);
    assert_eq!(task_count(&s), 1);
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(16))]

    /// However often a node is ticked, its task is on the stack once.
    #[test]
    fn ticking_again_never_duplicates(ticks in 1usize..60) {
        let mut s = session(r#"<ReactiveSequence><Plane normal="0;0;1" offset="0.05"/><Position target="0.4;0;0.4"/><PositionBlocking target="3;0;0.4" timeout="100"/></ReactiveSequence>"#);
        let mut t = 0.0;
        for _ in 0..ticks {
            step(&mut s, &mut t, 2);
            prop_assert_eq!(task_count(&s), 3);
        }
    }
}

#[test]
fn a_moving_goal_is_followed_without_the_bt_failing() {
    let mut s =
        session(r#"<PositionBlocking target="{goal}" gain="5" threshold="0.001" timeout="100"/>"#);
    let mut t = 0.0;
    let goal = |t: f64| [0.40 + 0.05 * (t * 1.5).sin(), 0.05 * (t * 1.5).cos(), 0.40];
    let mut keys = Vec::new();
    for _ in 0..300 {
        let g = goal(t);
        s.tree
            .blackboards()
            .set(0, "goal", Value::Str(format!("{};{};{}", g[0], g[1], g[2])))
            .unwrap();
        let st = step(&mut s, &mut t, 10);
        assert_ne!(st, NodeStatus::Failure, "the BT failed at t = {t}");
        keys.push(s.stack.published_keys());
    }
    assert!(
        keys.windows(2).all(|w| w[0] == w[1]),
        "the task kept its identity"
    );
    // The controller tracks the moving goal: the remaining error stays small.
    let fb = s.stack.feedback(keys[0][0].0).unwrap();
    assert!(
        fb.error_norm().unwrap() < 0.02,
        "tracking error {:?}",
        fb.error_norm()
    );
}

#[test]
fn bad_trees_fail_at_creation_naming_node_and_attribute() {
    let e = create_error(r#"<Teleport name="beam"/>"#);
    assert!(e.contains("Teleport") && e.starts_with("t.xml:1:"), "{e}");
    let e = create_error(r#"<PositionBlocking name="Go"/>"#);
    assert!(e.contains("'Go'") && e.contains("`target`"), "{e}");
    let e = create_error(r#"<Position name="P" target="1;2"/>"#);
    assert!(
        e.contains("'P'") && e.contains("`target`") && e.contains("3 numbers"),
        "{e}"
    );
    let e = create_error(r#"<Plane name="W" normal="0;x;1"/>"#);
    assert!(e.contains("'W'") && e.contains("`normal`"), "{e}");
    let e = create_error(r#"<Position name="P" target="0.4;0;0.4" speed="3"/>"#);
    assert!(e.contains("speed"), "{e}");
    // Literal parameters that make no task are creation errors naming the node and the port.
    let e = create_error(r#"<Plane name="Floor" normal="0;0;0"/>"#);
    assert!(e.contains("'Floor'") && e.contains("normal"), "{e}");
    let e = create_error(r#"<PositionBlocking name="Reach" frame="gripper" target="0.4;0;0.4"/>"#);
    assert!(e.contains("'Reach'") && e.contains("gripper"), "{e}");
    let e = create_error(r#"<Position name="G" target="0.4;0;0.4" gain="-1"/>"#);
    assert!(e.contains("'G'") && e.contains("gain"), "{e}");
}

/// Attribute text a user might write, good or bad: numbers (also NaN, infinities, huge),
/// vectors of any length, words, blackboard references to missing entries, empty text.
fn attribute_text() -> impl Strategy<Value = String> {
    let number = prop_oneof![
        (-10.0f64..10.0).prop_map(|x| format!("{x}")),
        Just("0".to_owned()),
        Just("nan".to_owned()),
        Just("inf".to_owned()),
        Just("-inf".to_owned()),
        Just("1e308".to_owned()),
        Just("-1e-300".to_owned()),
    ];
    prop_oneof![
        number.clone(),
        prop::collection::vec(number, 0..9).prop_map(|v| v.join(";")),
        "[a-z_]{0,12}",
        "\\{[a-z_]{1,8}\\}",
        Just(String::new()),
        Just(";;".to_owned()),
        Just("tcp;flange".to_owned()),
    ]
}

/// Whatever a user writes in a SoT node's attributes, loading either fails with a message or
/// the tree runs: no panic, and every commanded velocity is finite and within the joint limits
/// (the controller holds the limits itself). The run counts the trees that loaded, so the law
/// cannot hold only because nothing did.
#[test]
fn any_attribute_text_is_an_error_or_a_safe_run() {
    sot_geometry::link();
    let reg = sot_core::registry::Registry::with_linked();
    let types = reg.task_types();
    let limits = sot_core::RobotModel::limits(&Panda::new()).qd_max.clone();
    let (loaded, refused) = (std::cell::Cell::new(0), std::cell::Cell::new(0));
    let strategy = (
        0usize..64,
        any::<bool>(),
        prop::collection::vec((0usize..32, attribute_text()), 0..6),
    );
    // A fixed seed: about 17 % of the random trees load, so with fresh seeds the count of
    // 25 below would fail about once in 1,500 runs.
    let mut runner = proptest::test_runner::TestRunner::new_with_rng(
        ProptestConfig::with_cases(256),
        proptest::test_runner::TestRng::deterministic_rng(
            proptest::test_runner::RngAlgorithm::ChaCha,
        ),
    );
    runner
        .run(&strategy, |(type_pick, blocking, attrs)| {
            let ty = &types[type_pick % types.len()];
            let mut names: Vec<&str> = ty.params.iter().map(|p| p.name).collect();
            names.extend(["priority", "gain", "threshold", "timeout"]);
            let mut xml_attrs = String::new();
            let mut used = Vec::new();
            for (k, text) in &attrs {
                let name = names[k % names.len()];
                if !used.contains(&name) {
                    used.push(name);
                    xml_attrs.push_str(&format!(" {name}=\"{text}\""));
                }
            }
            // Required parameters get a sensible value unless the case already set them, so
            // that a fair share of the trees load.
            for p in ty.params.iter().filter(|p| p.default.is_none()) {
                if !used.contains(&p.name) {
                    let v = match p.ty {
                        sot_core::registry::ParamType::Vector(Some(4)) => "0;1;0;0".to_owned(),
                        sot_core::registry::ParamType::Vector(Some(n)) => vec!["0.3"; n].join(";"),
                        sot_core::registry::ParamType::Vector(None) => {
                            "0;0;0;-2;0;2;0.8".to_owned()
                        }
                        sot_core::registry::ParamType::Number => "0.1".to_owned(),
                        sot_core::registry::ParamType::Text => "tcp".to_owned(),
                    };
                    xml_attrs.push_str(&format!(" {}=\"{v}\"", p.name));
                }
            }
            let node = if blocking {
                format!("{}Blocking", ty.name)
            } else {
                ty.name.to_owned()
            };
            let body = format!("<{node}{xml_attrs}/>");
            let loading = Session::new(
                &doc(&body),
                Path::new("t.xml"),
                Arc::new(Panda::new()),
                &Panda::NEUTRAL,
            );
            let mut s = match loading {
                Ok(s) => s,
                Err(e) => {
                    // The message points at the file, line and column, and names the node.
                    prop_assert!(
                        e.contains("t.xml:1:") && e.contains(&node),
                        "{}: {}",
                        body,
                        e
                    );
                    refused.set(refused.get() + 1);
                    return Ok(());
                }
            };
            loaded.set(loaded.get() + 1);
            let mut q = vec![0.0; 7];
            let mut t = 0.0;
            for _ in 0..5 {
                s.clock.set(t);
                let _ = s.tree.tick(TickMode::ExactlyOnce);
                s.stack.commit();
                for _ in 0..5 {
                    s.robot.read_q(&mut q);
                    let (qd, _) = s.controller.step(&q, t);
                    for (v, l) in qd.iter().zip(&limits) {
                        prop_assert!(
                            v.is_finite() && v.abs() <= l * (1.0 + 1e-9),
                            "{}: qdot {:?}",
                            body,
                            qd
                        );
                    }
                    let qd = qd.to_vec();
                    s.robot.command(&qd, 1e-3);
                    t += 1e-3;
                }
            }
            Ok(())
        })
        .unwrap();
    eprintln!("{} trees loaded, {} refused", loaded.get(), refused.get());
    assert!(
        loaded.get() >= 25,
        "only {} of 256 trees loaded",
        loaded.get()
    );
    assert!(
        refused.get() >= 25,
        "only {} of 256 trees were refused",
        refused.get()
    );
}

#[test]
fn frame_pose_reports_where_the_hand_is_and_frame_point_offsets_it() {
    use sot_core::RobotModel;
    let mut s = session(
        r#"<Sequence>
             <FramePose frame="tcp" position="{hand}" orientation="{hand_q}" z="{hand_z}"/>
             <FramePoint origin="{hand}" up="0.06" position="{above}" z="{above_z}"/>
           </Sequence>"#,
    );
    // Before the robot's first report the node waits; the session's control cycle reports it.
    assert_eq!(s.tick_at(0.0).unwrap(), NodeStatus::Running);
    let mut t = 0.0;
    let mut st = NodeStatus::Running;
    for _ in 0..20 {
        for _ in 0..10 {
            s.control_cycle(t, 1e-3);
            t += 1e-3;
        }
        st = s.tick_at(t).unwrap();
        if st != NodeStatus::Running {
            break;
        }
    }
    assert_eq!(st, NodeStatus::Success);
    let read = |key: &str| -> Vec<f64> {
        s.tree
            .blackboards()
            .get_as::<Vec<f64>>(0, key)
            .unwrap()
            .unwrap()
    };
    let (hand, hand_q, above) = (read("hand"), read("hand_q"), read("above"));
    let panda = Panda::new();
    let mut q = vec![0.0; 7];
    s.robot.read_q(&mut q);
    let mut pose = nalgebra::Isometry3::identity();
    panda
        .frame_kinematics(&q, panda.frame_id("tcp").unwrap(), &mut pose, None)
        .unwrap();
    let p = pose.translation.vector;
    for i in 0..3 {
        assert!((hand[i] - p[i]).abs() < 1e-9, "{hand:?} vs {p:?}");
    }
    let r = pose.rotation.quaternion();
    let dot = hand_q[0] * r.w + hand_q[1] * r.i + hand_q[2] * r.j + hand_q[3] * r.k;
    assert!(dot.abs() > 1.0 - 1e-9, "{hand_q:?} vs {r:?}");
    assert!((above[2] - p.z - 0.06).abs() < 1e-9 && (above[0] - p.x).abs() < 1e-9);
    let z = |key: &str| -> f64 { s.tree.blackboards().get_as::<f64>(0, key).unwrap().unwrap() };
    assert!((z("hand_z") - p.z).abs() < 1e-9);
    assert!((z("above_z") - above[2]).abs() < 1e-12);
}

#[test]
fn frame_pose_names_an_unknown_frame() {
    let mut s = session(r#"<FramePose frame="no_such_link" position="{p}"/>"#);
    s.clock.set(0.0);
    let e = s.tree.tick(TickMode::ExactlyOnce).unwrap_err().to_string();
    assert!(e.contains("no_such_link") && e.contains("frame"), "{e}");
}
