//! Recording costs the control thread no allocation: the sample a threaded run's control
//! thread hands over (`CycleSample::capture_with`, ground truth and estimate included), and
//! `sotbt serve --mcap`'s recording driver, whose writer thread does the encoding.
#![allow(clippy::unwrap_used)] // a failed unwrap is a failed test

use std::path::Path;
use std::sync::Arc;

use bt_sot_bridge::example::{CycleSample, FRAMEWORK_EXAMPLE, Session};
use bt_sot_bridge::mcap_log::{McapSetup, RecordingRobot};
use bt_sot_bridge::runner::RobotInterface;
use sot_bt_tests::counting::{Counting, SERIAL, counted};
use sot_panda::Panda;
use sot_sim::{Scene, SimWorld};

#[global_allocator]
static GLOBAL: Counting = Counting;

fn setup(world: &SimWorld) -> McapSetup {
    McapSetup::new(
        Arc::new(Panda::new()),
        bt_sot_bridge::mcap_log::panda_urdf(),
        Some(world),
    )
    .unwrap()
}

#[test]
fn the_sample_a_control_thread_hands_over_allocates_nothing() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let world = SimWorld::new(Scene::embedded(), 1).unwrap();
    let mut s = Session::with_driver(
        FRAMEWORK_EXAMPLE,
        Path::new("tree.xml"),
        Arc::new(Panda::new()),
        Box::new(world),
        sot_core::registry::Registry::with_linked(),
    )
    .unwrap();
    s.tick_at(0.0).unwrap();
    for k in 0..200 {
        s.control_cycle(k as f64 * 1e-3, 1e-3);
    }
    let (seen, allocs) = counted(|| {
        let mut seen = 0;
        for k in 0..1000 {
            let v = CycleSample::capture_with(
                k as f64 * 1e-3,
                s.measured_q(),
                &s.controller,
                &*s.robot,
            );
            seen += usize::from(v.truth.is_some() && !v.tasks().is_empty());
        }
        seen
    });
    assert_eq!(
        seen, 1000,
        "the samples carry the cube's truth and the tasks"
    );
    assert_eq!(allocs, 0, "{allocs} allocations in 1000 samples");
}

#[test]
fn a_recording_robot_allocates_nothing_on_the_control_thread() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let dir = std::env::temp_dir().join(format!("sotbt-mcap-alloc-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("serve.mcap");
    let world = SimWorld::new(Scene::embedded(), 1).unwrap();
    let cfg = setup(&world);
    let mut bare = SimWorld::new(Scene::embedded(), 1).unwrap();
    let mut rec = RecordingRobot::new(Box::new(world), &path, cfg, 1).unwrap();
    let qdot = [0.05, -0.05, 0.05, 0.05, 0.0, 0.05, 0.0];
    let mut q = [0.0; 7];
    let mut cycle = |r: &mut dyn RobotInterface, n: usize| {
        for _ in 0..n {
            r.read_q(&mut q);
            r.command(&qdot, 1e-3);
        }
    };
    cycle(&mut bare, 100);
    cycle(&mut rec, 100);
    // The physics step's own allocations (if any) are rapier's: what recording adds is the
    // difference, on the same trajectory.
    let ((), bare_allocs) = counted(|| cycle(&mut bare, 1000));
    let ((), rec_allocs) = counted(|| cycle(&mut rec, 1000));
    assert_eq!(
        rec_allocs,
        bare_allocs,
        "recording every cycle added {} allocations to 1000 control cycles",
        rec_allocs as i64 - bare_allocs as i64
    );
    let (_, done) = rec.finish();
    let done = done.unwrap();
    let data = bt_sot_bridge::mcap_log::replay::read(&std::fs::read(&done).unwrap()).unwrap();
    assert!(
        data.samples >= 1000,
        "{} samples recorded of 1100",
        data.samples
    );
    eprintln!("physics step allocations per 1000 cycles: {bare_allocs}");
    let _ = std::fs::remove_dir_all(&dir);
}
