//! Trees on the physics world (sot-sim): the framework example unchanged, the gripper nodes,
//! and the camera's estimate on the blackboard.
#![allow(clippy::unwrap_used)] // a failed unwrap is a failed test

use std::path::Path;
use std::sync::Arc;

use bt_core::NodeStatus;
use bt_sot_bridge::example::{FRAMEWORK_EXAMPLE, Session, run};
use bt_sot_bridge::runner::Lockstep;
use nalgebra::Isometry3;
use sot_core::RobotModel;
use sot_panda::Panda;
use sot_sim::{Scene, SimWorld};

fn session(xml: &str, scene: Scene, seed: u64) -> Session {
    let world = SimWorld::new(scene, seed).unwrap();
    Session::with_driver(
        xml,
        Path::new("tree.xml"),
        Arc::new(Panda::new()),
        Box::new(world),
        sot_core::registry::Registry::with_linked(),
    )
    .unwrap()
}

fn world(s: &Session) -> &SimWorld {
    s.robot
        .as_any()
        .and_then(|a| a.downcast_ref::<SimWorld>())
        .unwrap()
}

#[test]
fn the_framework_example_succeeds_on_the_physics_world() {
    bt_sot_bridge::link_types();
    let mut s = session(FRAMEWORK_EXAMPLE, Scene::embedded(), 1);
    let r = run(&mut s, Lockstep::default(), 10).unwrap();
    assert_eq!(r.status, Some(NodeStatus::Success));
    assert_eq!(r.solve_failures, 0);
    assert_eq!(r.goal_error.len(), 2);
    for (label, e) in &r.goal_error {
        assert!(*e <= 0.002, "{label}: {e} m from its point");
    }
    // The constraints hold on the simulated joints (not only on the commands).
    let panda = Panda::new();
    let mut pose = Isometry3::identity();
    let mut wall = f64::MAX;
    for q in &r.q {
        for f in ["tcp", "link7", "flange"] {
            panda
                .frame_kinematics(q, panda.frame_id(f).unwrap(), &mut pose, None)
                .unwrap();
            wall = wall.min(0.30 - pose.translation.y);
        }
    }
    println!(
        "closest to the wall: {wall:.5} m; {:?}",
        world(&s).tracking()
    );
    assert!(wall > -5e-4, "the wall was crossed by {} m", -wall);
    assert!(r.plane_min["Avoid Table"] > 0.0);
    // The recorded joints are the world's: after the last recorded cycle, the runner's final
    // zero-velocity command advanced the world by one 1 ms step, no more.
    let mut q = [0.0; 7];
    sot_core::driver::RobotInterface::read_q(&mut s.robot, &mut q);
    for (a, b) in r.q.last().unwrap().iter().zip(&q) {
        assert!((a - b).abs() < 1e-3, "{a} vs {b}");
    }
}

const GRIPPER_TREE: &str = r#"
<root BTCPP_format="4" main_tree_to_execute="Main">
  <BehaviorTree ID="Main">
    <Sequence>
      <GripperOpen/>
      <GripperWidth width="{open_width}"/>
      <Inverter><GripperClose force="20" min_width="0.005"/></Inverter>
      <GripperWidth width="{closed_width}"/>
      <GripperOpen/>
      <Script code="done := true"/>
    </Sequence>
  </BehaviorTree>
</root>"#;

#[test]
fn gripper_nodes_open_close_on_nothing_fails_and_width_is_reported() {
    bt_sot_bridge::link_types();
    let mut s = session(GRIPPER_TREE, Scene::embedded(), 1);
    let cfg = Lockstep {
        max_time: 10.0,
        ..Lockstep::default()
    };
    let r = run(&mut s, cfg, 10).unwrap();
    assert_eq!(r.status, Some(NodeStatus::Success));
    let bbs = s.tree.blackboards();
    let open: f64 = bbs.get_as(0, "open_width").unwrap().unwrap();
    let closed: f64 = bbs.get_as(0, "closed_width").unwrap().unwrap();
    println!(
        "open {open}, closed on nothing {closed}, run {:.2} s",
        r.time
    );
    assert!((open - 0.08).abs() < 1e-3, "{open}");
    assert!(closed < 0.005, "{closed}");
    // Closing 80 mm at 2 × 0.05 m/s takes 0.8 s; opening again as long.
    assert!(r.time > 1.6 && r.time < 3.0, "{}", r.time);
}

#[test]
fn gripper_nodes_fail_on_a_robot_without_a_gripper() {
    bt_sot_bridge::link_types();
    let robot = Arc::new(Panda::new());
    let mut s = Session::new(GRIPPER_TREE, Path::new("t.xml"), robot, &Panda::NEUTRAL).unwrap();
    let r = run(&mut s, Lockstep::default(), 10).unwrap();
    assert_eq!(r.status, Some(NodeStatus::Failure));
}

const WATCH_TREE: &str = r#"
<root BTCPP_format="4" main_tree_to_execute="Main">
  <BehaviorTree ID="Main">
    <Sequence>
      <Sleep msec="500"/>
      <Position name="Reach" target="{cube_position}" priority="3"/>
    </Sequence>
  </BehaviorTree>
</root>"#;

#[test]
fn the_cameras_estimate_reaches_the_blackboard_and_a_goal_can_use_it() {
    bt_sot_bridge::link_types();
    let mut scene = Scene::embedded();
    scene.camera.realistic = sot_sim::scene::RealisticCamera::noiseless();
    let truth = scene.cube.start;
    let mut s = session(WATCH_TREE, scene, 1);
    let cfg = Lockstep {
        max_time: 2.0,
        ..Lockstep::default()
    };
    run(&mut s, cfg, 10).unwrap();
    let bbs = s.tree.blackboards();
    let p: Vec<f64> = bbs.get_as(0, "cube_position").unwrap().unwrap();
    let seen: String = bbs.get_as(0, "cube_seen").unwrap().unwrap();
    let age: f64 = bbs.get_as(0, "cube_age").unwrap().unwrap();
    println!("cube_position {p:?}, seen {seen}, age {age}");
    assert_eq!(seen, "true");
    assert!((p[0] - truth[0]).abs() < 1e-6 && (p[1] - truth[1]).abs() < 1e-6);
    assert!((p[2] - 0.02).abs() < 1e-3);
    // Latency 50 ms, 30 Hz frames: the estimate is 50 to 84 ms old.
    assert!((0.05..0.085).contains(&age), "{age}");
}

#[test]
fn noisy_estimates_differ_by_seed_and_stay_near_the_truth() {
    bt_sot_bridge::link_types();
    let est = |seed| {
        let mut s = session(WATCH_TREE, Scene::embedded(), seed);
        let cfg = Lockstep {
            max_time: 0.4,
            ..Lockstep::default()
        };
        run(&mut s, cfg, 10).unwrap();
        let v: Vec<f64> = s
            .tree
            .blackboards()
            .get_as(0, "cube_position")
            .unwrap()
            .unwrap();
        v
    };
    let (a, b, a2) = (est(1), est(2), est(1));
    assert_eq!(a, a2, "one seed, one estimate");
    assert_ne!(a, b, "another seed, other noise");
    let truth = Scene::embedded().cube.start;
    for v in [&a, &b] {
        // σ = 2 mm; outliers (1 %) aside, within 5σ.
        assert!(
            (v[0] - truth[0]).abs() < 0.01 && (v[1] - truth[1]).abs() < 0.01,
            "{v:?}"
        );
    }
}

const PICK_TREE: &str = r#"
<root BTCPP_format="4" main_tree_to_execute="Main">
  <BehaviorTree ID="Main">
    <SoTSequence>
      <Plane name="Table" normal="0;0;1" offset="0.005" priority="1"/>
      <GripperOpen/>
      <SoTParallel success_count="1" failure_count="1">
        <PoseBlocking name="Above" position="0.45;-0.25;0.12" orientation="0;1;0;0" threshold="0.003" timeout="6"/>
      </SoTParallel>
      <SoTParallel success_count="1" failure_count="1">
        <PoseBlocking name="Descend" position="0.45;-0.25;0.02" orientation="0;1;0;0" threshold="0.002" timeout="6"/>
      </SoTParallel>
      <GripperClose force="20" min_width="0.03"/>
      <GripperWidth width="{grasp_width}"/>
      <SoTParallel success_count="1" failure_count="1">
        <PoseBlocking name="Lift" position="0.45;-0.25;0.2" orientation="0;1;0;0" threshold="0.003" timeout="6"/>
      </SoTParallel>
    </SoTSequence>
  </BehaviorTree>
</root>"#;

#[test]
fn a_tree_picks_the_cube_by_friction() {
    bt_sot_bridge::link_types();
    let mut s = session(PICK_TREE, Scene::embedded(), 1);
    let cfg = Lockstep {
        max_time: 20.0,
        ..Lockstep::default()
    };
    let r = run(&mut s, cfg, 10).unwrap();
    assert_eq!(r.status, Some(NodeStatus::Success), "after {} s", r.time);
    let w: f64 = s
        .tree
        .blackboards()
        .get_as(0, "grasp_width")
        .unwrap()
        .unwrap();
    let cube = world(&s).cube_pose().translation.vector;
    println!(
        "grasp width {w:.4} m, cube at {cube:?} after {:.2} s",
        r.time
    );
    assert!((w - 0.04).abs() < 1e-3, "closed on the cube: {w}");
    assert!(cube.z > 0.17, "the cube was lifted with the hand: {cube:?}");
}
