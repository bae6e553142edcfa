//! The threaded runner: the BT at 50 Hz, the SoT at 1 kHz. The controller never blocks on the
//! BT and always sees a whole tick's stack.
#![allow(clippy::unwrap_used)] // a failed unwrap is a failed test

use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Duration;

use bt_core::NodeStatus;
use bt_sot_bridge::example::Session;
use bt_sot_bridge::runner::{Threaded, run_threaded};
use sot_panda::Panda;

/// Every tick writes the generation counter into two tasks' targets. A controller that saw
/// half a tick would see two different generations.
const TREE: &str = r#"<root BTCPP_format="4"><BehaviorTree ID="T">
  <Sequence>
    <Script code="gen := 0"/>
    <KeepRunningUntilFailure>
      <Sequence>
        <Script code="gen := gen + 1; ta := (0.4 + gen * 0.000001) .. ';0.0;0.4'; tb := (0.4 + gen * 0.000001) .. ';0.1;0.4'"/>
        <Position name="A" target="{ta}" priority="3"/>
        <Position name="B" frame="link7" target="{tb}" priority="4"/>
        <ScriptCondition code="gen &lt; 150"/>
      </Sequence>
    </KeepRunningUntilFailure>
  </Sequence>
</BehaviorTree></root>"#;

#[test]
fn controller_sees_whole_ticks_and_never_waits() {
    let s = Session::new(
        TREE,
        Path::new("t.xml"),
        Arc::new(Panda::new()),
        &Panda::NEUTRAL,
    )
    .unwrap();
    let Session {
        mut tree,
        stack,
        clock,
        controller,
        robot,
        ..
    } = s;
    let torn = Arc::new(AtomicU64::new(0));
    let checked = Arc::new(AtomicU64::new(0));
    let gens = Arc::new(std::sync::Mutex::new(std::collections::BTreeSet::new()));
    let on_cycle = {
        let (stack, torn, checked, gens) =
            (stack.clone(), torn.clone(), checked.clone(), gens.clone());
        move |_: &bt_sot_bridge::controller::Controller, _: &[f64]| {
            let snap = stack.load();
            let xs: Vec<f64> = snap
                .tasks
                .iter()
                .filter(|e| e.spec.type_name() == "Position")
                .filter_map(|e| e.spec.params.array::<3>("target").ok().map(|t| t[0]))
                .collect();
            if xs.len() == 2 {
                checked.fetch_add(1, Ordering::Relaxed);
                if (xs[0] - xs[1]).abs() > 1e-9 {
                    torn.fetch_add(1, Ordering::Relaxed);
                }
                if let Ok(mut g) = gens.try_lock() {
                    g.insert((xs[0] * 1e6).round() as i64);
                }
            }
        }
    };
    let cfg = Threaded {
        bt_period: Some(Duration::from_millis(20)),
        control_period: Duration::from_millis(1),
        max_time: Duration::from_secs(6),
        stop: None,
    };
    let (r, controller, _) = run_threaded(
        &mut tree,
        stack.clone(),
        clock,
        controller,
        robot,
        cfg,
        on_cycle,
    )
    .unwrap();
    assert_eq!(
        r.status,
        NodeStatus::Failure,
        "the tree ends when gen reaches 150"
    );
    assert_eq!(
        torn.load(Ordering::Relaxed),
        0,
        "a control cycle saw a half-edited stack"
    );
    let n = checked.load(Ordering::Relaxed);
    assert!(n > 1000, "only {n} cycles checked");
    assert!(
        gens.lock().unwrap().len() > 50,
        "the controller followed the tick updates"
    );
    assert!(r.ticks >= 150);
    // 1 kHz for about 3 s (150 ticks at 50 Hz), on a shared machine: most cycles ran.
    assert!(
        r.cycles as f64 > 0.5 * r.time * 1000.0,
        "{} cycles in {} s",
        r.cycles,
        r.time
    );
    assert_eq!(controller.failures, 0);
}

/// A BT tick that takes 600 ms (two nodes sleeping 300 ms) does not stop the controller: it
/// keeps solving the last stack it saw.
#[test]
fn a_stalled_bt_does_not_stall_the_controller() {
    let stack = bt_sot_bridge::stack::SharedStack::new();
    let clock = bt_sot_bridge::nodes::BtClock::new();
    let robot: Arc<dyn sot_core::RobotModel> = Arc::new(Panda::new());
    let bridge = bt_sot_bridge::nodes::Bridge {
        stack: stack.clone(),
        robot: robot.clone(),
        clock: clock.clone(),
        registry: Arc::new(sot_core::registry::Registry::with_linked()),
    };
    let mut factory = bt_core::Factory::new();
    bt_sot_bridge::nodes::register(&mut factory, &bridge).unwrap();
    factory
        .register_simple_action("Stall", vec![], |_| {
            std::thread::sleep(Duration::from_millis(300));
            Ok(NodeStatus::Success)
        })
        .unwrap();
    factory
        .load_text(
            r#"<root BTCPP_format="4"><BehaviorTree ID="T"><Sequence>
             <Position target="0.4;0.1;0.4"/><Stall/><Stall/>
           </Sequence></BehaviorTree></root>"#,
        )
        .unwrap();
    let mut tree = factory.create_tree(None).unwrap();
    let controller = bt_sot_bridge::controller::Controller::new(
        robot.clone(),
        stack.clone(),
        bt_sot_bridge::controller::BaseTasks::default(),
    );
    let sim = bt_sot_bridge::runner::SimulatedRobot::new(&*robot, &Panda::NEUTRAL);
    let cfg = Threaded {
        bt_period: None,
        control_period: Duration::from_millis(1),
        max_time: Duration::from_secs(5),
        stop: None,
    };
    let (r, _, _) = run_threaded(&mut tree, stack, clock, controller, sim, cfg, |_, _| {}).unwrap();
    assert_eq!(r.status, NodeStatus::Success);
    assert_eq!(r.ticks, 1, "one tick of about 600 ms");
    assert!(
        r.cycles > 300,
        "the controller ran only {} cycles during a 600 ms tick",
        r.cycles
    );
}
