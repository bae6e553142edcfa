//! Lockstep runs give the tree their simulated clock: `Sleep`, `Delay` and `Timeout` count
//! simulated seconds, and `.btlog` timestamps are simulated time.
#![allow(clippy::unwrap_used)] // a failed unwrap is a failed test

use std::path::Path;
use std::sync::Arc;
use std::time::Instant;

use bt_core::NodeStatus;
use bt_sot_bridge::example::Session;
use bt_sot_bridge::runner::{Lockstep, RunEnd, SimulatedRobot, run_lockstep};
use sot_panda::Panda;

fn session(xml: &str) -> Session {
    Session::new(
        xml,
        Path::new("t.xml"),
        Arc::new(Panda::new()),
        &Panda::NEUTRAL,
    )
    .unwrap()
}

/// Runs in lockstep; the simulated time at which the tree ended, its status, and the wall time.
fn run(s: &mut Session, max_time: f64) -> (f64, NodeStatus, f64) {
    let mut robot = SimulatedRobot::new(&Panda::new(), &Panda::NEUTRAL);
    let mut ended = None;
    let wall = Instant::now();
    let cfg = Lockstep {
        max_time,
        settle_time: 0.0,
        ..Lockstep::default()
    };
    let r = run_lockstep(
        &mut s.tree,
        &s.stack,
        &s.clock,
        &mut s.controller,
        &mut robot,
        cfg,
        |c| {
            if ended.is_none() && c.ticked.is_some_and(|t| t != NodeStatus::Running) {
                ended = Some(c.t);
            }
        },
    )
    .unwrap();
    assert_eq!(r.end, RunEnd::Completed);
    (ended.unwrap(), r.status, wall.elapsed().as_secs_f64())
}

#[test]
fn sleep_and_delay_count_simulated_seconds() {
    let xml = r#"<root BTCPP_format="4"><BehaviorTree ID="T">
      <Sequence>
        <Sleep msec="1500"/>
        <Delay delay_msec="500"><AlwaysSuccess/></Delay>
      </Sequence>
    </BehaviorTree></root>"#;
    let mut s = session(xml);
    let (t, status, wall) = run(&mut s, 10.0);
    assert_eq!(status, NodeStatus::Success);
    // Ticks every 10 ms of simulated time (default bt_every): the tree sees the 2 s pass
    // within one BT period of it. Timers that read the wall clock would end it elsewhere in
    // simulated time: later when the simulation runs faster than real time, earlier when a
    // loaded machine runs it slower; `wall` is printed to show which, never compared.
    assert!(
        (2.0..=2.03).contains(&t),
        "ended at t = {t} s after {wall:.2} wall seconds: the timers read the wall clock?"
    );
}

#[test]
fn timeout_fires_after_simulated_time() {
    // A target never reached: only the Timeout ends it.
    let xml = r#"<root BTCPP_format="4"><BehaviorTree ID="T">
      <Fallback>
        <Timeout msec="1000">
          <PositionBlocking name="Far" target="0.6;0.3;0.5" threshold="0" timeout="1000"/>
        </Timeout>
        <AlwaysSuccess/>
      </Fallback>
    </BehaviorTree></root>"#;
    let mut s = session(xml);
    let (t, status, _) = run(&mut s, 10.0);
    assert_eq!(status, NodeStatus::Success);
    assert!((1.0..=1.03).contains(&t), "timed out at t = {t} s");
}

#[test]
fn btlog_timestamps_are_simulated_time() {
    let xml = r#"<root BTCPP_format="4"><BehaviorTree ID="T">
      <Sequence><Sleep msec="3000"/><AlwaysSuccess/></Sequence>
    </BehaviorTree></root>"#;
    let mut s = session(xml);
    let dir = std::env::temp_dir().join(format!("sotbt-simtime-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("run.btlog");
    let log = bt_core::log::FileLogger2::attach(&path, &mut s.tree, &s.factory).unwrap();
    let (t, _, _) = run(&mut s, 10.0);
    log.flush().unwrap();
    drop(log);
    let bytes = std::fs::read(&path).unwrap();
    std::fs::remove_dir_all(&dir).ok();
    // Header: magic (18), version byte, XML length (u32) and XML, first timestamp (i64).
    let len = u32::from_le_bytes(bytes[19..23].try_into().unwrap()) as usize;
    let records = &bytes[23 + len + 8..];
    assert!(records.len() >= 9 && records.len().is_multiple_of(9));
    let mut last = 0u64;
    for r in records.chunks_exact(9) {
        let mut us = [0u8; 8];
        us[..6].copy_from_slice(&r[..6]);
        last = u64::from_le_bytes(us);
    }
    // The last change (the root back to IDLE… or SUCCESS) is at about 3 s of simulated time.
    let last = last as f64 * 1e-6;
    assert!(
        (3.0..=t + 0.011).contains(&last),
        "last record at {last} s, run ended at {t} s"
    );
}

#[test]
fn threaded_timeout_halts_at_its_deadline_not_at_the_next_tick() {
    // The BT would tick once an hour; the Timeout's deadline is 100 ms after the first tick.
    // The runner wakes at the tree's timer, the Timeout halts its child there, the stack
    // loses the child's task and the tree, woken, ends. A runner that waited for the next
    // scheduled tick would reach the time limit instead: the outcome says which, however
    // late a loaded machine wakes the thread.
    let xml = r#"<root BTCPP_format="4"><BehaviorTree ID="T">
      <Fallback>
        <Timeout msec="100">
          <PositionBlocking name="Far" target="0.6;0.3;0.5" threshold="0" timeout="1000"/>
        </Timeout>
        <AlwaysSuccess/>
      </Fallback>
    </BehaviorTree></root>"#;
    let Session {
        mut tree,
        stack,
        clock,
        controller,
        robot,
        ..
    } = session(xml);
    let last_seen = Arc::new(std::sync::Mutex::new(0.0f64));
    let on_cycle = {
        let (stack, last_seen) = (stack.clone(), last_seen.clone());
        move |_: &bt_sot_bridge::controller::Controller, _: &[f64], t: f64, _: &_| {
            if !stack.load().tasks.is_empty()
                && let Ok(mut l) = last_seen.lock()
            {
                *l = t;
            }
        }
    };
    let cfg = bt_sot_bridge::runner::Threaded {
        bt_period: Some(std::time::Duration::from_secs(3600)),
        max_time: std::time::Duration::from_secs(600),
        ..Default::default()
    };
    let (r, _, _) = bt_sot_bridge::runner::run_threaded_with(
        &mut tree,
        stack.clone(),
        clock,
        controller,
        robot,
        cfg,
        on_cycle,
        |_| {},
    )
    .unwrap();
    assert_eq!(r.end, RunEnd::Completed, "the run took {} s", r.time);
    assert_eq!(r.status, NodeStatus::Success);
    assert_eq!(r.ticks, 2, "the first tick and the one the timer woke");
    let seen = *last_seen.lock().unwrap();
    assert!(
        seen >= 0.09,
        "the task left the stack at t = {seen} s, before the deadline"
    );
}
