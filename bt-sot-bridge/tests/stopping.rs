//! However a run ends (the tree's end, the time limit, a stop request, a tick error) the last
//! command is zero velocity and a tree that was still running is halted. Late control cycles
//! are counted as missed deadlines.
#![allow(clippy::unwrap_used)] // a failed unwrap is a failed test

use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use bt_core::NodeStatus;
use bt_core::api::FromValue;
use bt_sot_bridge::example::Session;
use bt_sot_bridge::runner::{
    Lockstep, RobotInterface, RunEnd, SimulatedRobot, Threaded, run_lockstep, run_threaded,
};
use sot_panda::Panda;

/// The kinematic robot, keeping every command it got.
struct Recording {
    inner: SimulatedRobot,
    commands: Arc<Mutex<Vec<Vec<f64>>>>,
}

impl RobotInterface for Recording {
    fn read_q(&mut self, q: &mut [f64]) {
        self.inner.read_q(q);
    }
    fn command(&mut self, qdot: &[f64], dt: f64) {
        self.commands.lock().unwrap().push(qdot.to_vec());
        self.inner.command(qdot, dt);
    }
}

/// A far target that is never reached, and a script that runs when the node is halted.
const RUNNING: &str = r#"<root BTCPP_format="4"><BehaviorTree ID="T">
  <Sequence>
    <PositionBlocking name="Far" target="0.6;0.3;0.5" threshold="0" timeout="1000" _onHalted="halted := true"/>
  </Sequence>
</BehaviorTree></root>"#;

fn session(xml: &str) -> Session {
    Session::new(
        xml,
        Path::new("t.xml"),
        Arc::new(Panda::new()),
        &Panda::NEUTRAL,
    )
    .unwrap()
}

fn halted(s: &Session) -> bool {
    let bbs = s.tree.blackboards();
    bbs.get(bt_core::BbId::default(), "halted")
        .and_then(|e| e.value.clone())
        .is_some_and(|v| bool::from_value(&v).unwrap_or(false))
}

fn lockstep(xml: &str, cfg: Lockstep) -> (RunEnd, Vec<Vec<f64>>, bool) {
    let mut s = session(xml);
    let commands = Arc::new(Mutex::new(Vec::new()));
    let mut robot = Recording {
        inner: SimulatedRobot::new(&Panda::new(), &Panda::NEUTRAL),
        commands: commands.clone(),
    };
    let r = run_lockstep(
        &mut s.tree,
        &s.stack,
        &s.clock,
        &mut s.controller,
        &mut robot,
        cfg,
        |_| {},
    )
    .unwrap();
    let c = commands.lock().unwrap().clone();
    (r.end, c, halted(&s))
}

#[test]
fn the_time_limit_commands_zero_velocity_and_halts_the_tree() {
    let (end, commands, halted) = lockstep(
        RUNNING,
        Lockstep {
            max_time: 0.3,
            ..Lockstep::default()
        },
    );
    assert_eq!(end, RunEnd::TimeLimit);
    assert!(
        commands[commands.len() - 2].iter().any(|v| v.abs() > 1e-3),
        "the arm was moving"
    );
    assert!(commands.last().unwrap().iter().all(|v| *v == 0.0));
    assert!(halted, "the _onHalted script did not run");
}

#[test]
fn a_stop_request_ends_the_run_at_once_with_zero_velocity() {
    let stop = Arc::new(AtomicBool::new(true));
    let (end, commands, _) = lockstep(
        RUNNING,
        Lockstep {
            stop: Some(stop),
            ..Lockstep::default()
        },
    );
    assert_eq!(end, RunEnd::Interrupted);
    assert_eq!(commands.len(), 1, "only the final zero command");
    assert!(commands[0].iter().all(|v| *v == 0.0));
}

#[test]
fn the_end_of_the_tree_commands_zero_velocity() {
    let xml = r#"<root BTCPP_format="4"><BehaviorTree ID="T">
      <Sequence><Position target="0.6;0.3;0.5"/><Sleep msec="1"/><AlwaysSuccess/></Sequence>
    </BehaviorTree></root>"#;
    let (end, commands, _) = lockstep(
        xml,
        Lockstep {
            settle_time: 0.05,
            ..Lockstep::default()
        },
    );
    assert_eq!(end, RunEnd::Completed);
    assert!(commands.iter().any(|c| c.iter().any(|v| v.abs() > 1e-3)));
    assert!(commands.last().unwrap().iter().all(|v| *v == 0.0));
}

#[test]
fn threaded_stop_zero_velocity_halt_and_counted_deadlines() {
    let s = session(RUNNING);
    let Session {
        mut tree,
        stack,
        clock,
        controller,
        ..
    } = s;
    let commands = Arc::new(Mutex::new(Vec::new()));
    let robot = Recording {
        inner: SimulatedRobot::new(&Panda::new(), &Panda::NEUTRAL),
        commands: commands.clone(),
    };
    let stop = Arc::new(AtomicBool::new(false));
    let cfg = Threaded {
        bt_period: Some(Duration::from_millis(10)),
        control_period: Duration::from_millis(1),
        max_time: Duration::MAX,
        stop: Some(stop.clone()),
    };
    let mut n = 0u64;
    // Cycle 100 takes 20 ms: at least 19 periods pass without a cycle, however loaded the
    // machine. The stop comes at cycle 300, a count, not a time.
    let stopper = stop.clone();
    let on_cycle = move |_: &bt_sot_bridge::controller::Controller, _: &[f64]| {
        n += 1;
        if n == 100 {
            std::thread::sleep(Duration::from_millis(20));
        }
        if n == 300 {
            stopper.store(true, Ordering::Relaxed);
        }
    };
    let (r, _, _) =
        run_threaded(&mut tree, stack, clock, controller, robot, cfg, on_cycle).unwrap();
    assert_eq!(r.end, RunEnd::Interrupted);
    assert_eq!(r.status, NodeStatus::Running);
    assert!(
        r.deadline_misses >= 15,
        "a 20 ms stall at 1 kHz counted only {} misses",
        r.deadline_misses
    );
    assert!(r.max_gap_us >= 20_000.0, "longest gap {} µs", r.max_gap_us);
    assert!(
        commands
            .lock()
            .unwrap()
            .last()
            .unwrap()
            .iter()
            .all(|v| *v == 0.0)
    );
    let bbs = tree.blackboards();
    let halted = bbs
        .get(bt_core::BbId::default(), "halted")
        .and_then(|e| e.value.clone());
    assert!(
        halted
            .as_ref()
            .is_some_and(|v| bool::from_value(v).unwrap_or(false)),
        "{halted:?}"
    );
}
