//! A robot whose joint state cannot be trusted for a while (a network robot whose states went
//! stale): the controller commands zero velocity without solving for exactly that while, the
//! running Blocking node fails with the reason, and the run resumes and succeeds once the
//! state is good again. Deterministic: lockstep, no network.
#![allow(clippy::unwrap_used)] // a failed unwrap is a failed test

use std::path::Path;
use std::sync::{Arc, Mutex};

use bt_core::NodeStatus;
use bt_sot_bridge::example::Session;
use bt_sot_bridge::runner::{
    Health, Lockstep, RobotInterface, RunEnd, SimulatedRobot, run_lockstep,
};
use sot_panda::Panda;

/// The kinematic robot, stale from command `from` to command `to` (exclusive), keeping
/// every command it got.
struct Flaky {
    inner: SimulatedRobot,
    commands: Arc<Mutex<Vec<Vec<f64>>>>,
    from: usize,
    to: usize,
}

impl RobotInterface for Flaky {
    fn read_q(&mut self, q: &mut [f64]) {
        self.inner.read_q(q);
    }
    fn command(&mut self, qdot: &[f64], dt: f64) {
        self.commands.lock().unwrap().push(qdot.to_vec());
        self.inner.command(qdot, dt);
    }
    fn health(&self) -> Health {
        let k = self.commands.lock().unwrap().len();
        if (self.from..self.to).contains(&k) {
            Health::Stale {
                age_s: (k - self.from + 21) as f64 * 1e-3,
                limit_s: 0.02,
            }
        } else {
            Health::Ok
        }
    }
}

const TREE: &str = r#"<root BTCPP_format="4"><BehaviorTree ID="T">
  <RetryUntilSuccessful num_attempts="-1">
    <PositionBlocking name="Reach" target="0.5;0.2;0.4" gain="3" threshold="0.002"/>
  </RetryUntilSuccessful>
</BehaviorTree></root>"#;

#[test]
fn a_stale_robot_is_held_at_zero_and_the_run_resumes() {
    let mut s = Session::new(
        TREE,
        Path::new("t.xml"),
        Arc::new(Panda::new()),
        &Panda::NEUTRAL,
    )
    .unwrap();
    let commands = Arc::new(Mutex::new(Vec::new()));
    let (from, to) = (300, 500);
    let mut robot = Flaky {
        inner: SimulatedRobot::new(&Panda::new(), &Panda::NEUTRAL),
        commands: commands.clone(),
        from,
        to,
    };
    let failures = s.failures.clone();
    let r = run_lockstep(
        &mut s.tree,
        &s.stack,
        &s.clock,
        &mut s.controller,
        &mut robot,
        Lockstep {
            max_time: 20.0,
            ..Lockstep::default()
        },
        |_| {},
    )
    .unwrap();
    assert_eq!((r.end, r.status), (RunEnd::Completed, NodeStatus::Success));
    let c = commands.lock().unwrap();
    // Moving before, zero for exactly the stale commands, moving again after.
    assert!(c[from - 1].iter().any(|v| *v != 0.0));
    for (k, cmd) in c.iter().enumerate().take(to).skip(from) {
        assert!(cmd.iter().all(|v| *v == 0.0), "command {k}: {cmd:?}");
    }
    assert!(c[to].iter().any(|v| *v != 0.0), "resumed");
    assert_eq!(s.controller.stale_stops, 1);
    assert_eq!(s.controller.held_cycles, (to - from) as u64);
    assert!(matches!(
        s.controller.last_health,
        Some(Health::Stale { .. })
    ));
    assert_eq!(r.solve_failures, 0, "a held cycle is not a failed solve");
    let f = failures.lock().unwrap();
    let lines = f.lines().collect::<Vec<_>>().join("\n");
    assert!(
        lines.contains("Reach: the robot is not available (the last joint state is"),
        "{lines}"
    );
    // And the stack's view is healthy again at the end.
    assert!(s.stack.robot_health().is_ok());
}

/// The kinematic robot, at fault from command `at` on (a physics world that diverged).
struct Faulty {
    inner: SimulatedRobot,
    commands: Arc<Mutex<Vec<Vec<f64>>>>,
    at: usize,
}

impl RobotInterface for Faulty {
    fn read_q(&mut self, q: &mut [f64]) {
        self.inner.read_q(q);
    }
    fn command(&mut self, qdot: &[f64], dt: f64) {
        self.commands.lock().unwrap().push(qdot.to_vec());
        self.inner.command(qdot, dt);
    }
    fn health(&self) -> Health {
        if self.commands.lock().unwrap().len() >= self.at {
            Health::Fault
        } else {
            Health::Ok
        }
    }
    fn fault(&self) -> Option<String> {
        Some("joint 3 is NaN".into())
    }
}

#[test]
fn a_robot_at_fault_ends_the_run_with_zero_velocity_and_an_error_naming_it() {
    for threaded in [false, true] {
        let mut s = Session::new(
            TREE,
            Path::new("t.xml"),
            Arc::new(Panda::new()),
            &Panda::NEUTRAL,
        )
        .unwrap();
        let commands = Arc::new(Mutex::new(Vec::new()));
        let robot = Faulty {
            inner: SimulatedRobot::new(&Panda::new(), &Panda::NEUTRAL),
            commands: commands.clone(),
            at: 200,
        };
        let e = if threaded {
            let cfg = bt_sot_bridge::runner::Threaded {
                max_time: std::time::Duration::from_secs(600),
                ..Default::default()
            };
            let controller = std::mem::replace(
                &mut s.controller,
                bt_sot_bridge::controller::Controller::new(
                    Arc::new(Panda::new()),
                    s.stack.clone(),
                    Default::default(),
                ),
            );
            match bt_sot_bridge::runner::run_threaded(
                &mut s.tree,
                s.stack.clone(),
                s.clock.clone(),
                controller,
                robot,
                cfg,
                |_, _| {},
            ) {
                Ok(_) => panic!("the fault ends the run with an error"),
                Err(e) => e,
            }
        } else {
            let mut robot = robot;
            match run_lockstep(
                &mut s.tree,
                &s.stack,
                &s.clock,
                &mut s.controller,
                &mut robot,
                Lockstep {
                    max_time: 600.0,
                    ..Lockstep::default()
                },
                |_| {},
            ) {
                Ok(_) => panic!("the fault ends the run with an error"),
                Err(e) => e,
            }
        };
        assert!(
            e.0.contains("the robot reports a fault: joint 3 is NaN"),
            "{threaded}: {e}"
        );
        let c = commands.lock().unwrap();
        assert!(
            c[c.len() - 2].iter().any(|v| *v != 0.0),
            "moving until then"
        );
        assert!(
            c.last().unwrap().iter().all(|v| *v == 0.0),
            "the last command is zero velocity"
        );
        // Long before the time limit: the fault, not the clock, ended it.
        assert!(c.len() < 1000, "{threaded}: {} commands", c.len());
    }
}
