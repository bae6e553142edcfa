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
        <ScriptCondition code="gen &lt; 1000000"/>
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
    // The run ends on counts, not on time: once the controller has checked 2,000 cycles
    // and seen 100 generations, however slowly a loaded machine got there.
    let stop = Arc::new(std::sync::atomic::AtomicBool::new(false));
    let on_cycle = {
        let (stack, torn, checked, gens, stop) = (
            stack.clone(),
            torn.clone(),
            checked.clone(),
            gens.clone(),
            stop.clone(),
        );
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
                    if g.len() >= 100 && checked.load(Ordering::Relaxed) >= 2000 {
                        stop.store(true, Ordering::Relaxed);
                    }
                }
            }
        }
    };
    // The time limit only guards against a hang: the counts end the run long before.
    let cfg = Threaded {
        bt_period: Some(Duration::from_millis(20)),
        control_period: Duration::from_millis(1),
        max_time: Duration::from_secs(600),
        stop: Some(stop.clone()),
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
        r.end,
        bt_sot_bridge::runner::RunEnd::Interrupted,
        "the counts, not the time limit, end the run"
    );
    assert_eq!(
        torn.load(Ordering::Relaxed),
        0,
        "a control cycle saw a half-edited stack"
    );
    assert!(checked.load(Ordering::Relaxed) >= 2000);
    assert!(gens.lock().unwrap().len() >= 100);
    // The controller followed the ticks: it saw as many generations as there were ticks
    // that made one, at most (every tick makes one).
    assert!(r.ticks >= 100, "{} ticks", r.ticks);
    assert_eq!(controller.failures, 0);
}

/// A BT tick held by two nodes does not stop the controller: it keeps solving the last stack
/// it saw (the nodes wait for 300 of its cycles each).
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
    // A node that holds its tick until the controller has run 300 more cycles: the tick can
    // only end if the controller keeps cycling while the BT thread is stuck in it. (A
    // controller that waited for the BT would hang it: the 600 s bound makes that a failure.)
    let cycles = Arc::new(AtomicU64::new(0));
    let waited = {
        let cycles = cycles.clone();
        move |_: &mut bt_core::Ctx<'_>| {
            let start = cycles.load(Ordering::Relaxed);
            let t0 = std::time::Instant::now();
            while cycles.load(Ordering::Relaxed) < start + 300 {
                if t0.elapsed() > Duration::from_secs(600) {
                    return Ok(NodeStatus::Failure);
                }
                std::thread::sleep(Duration::from_millis(1));
            }
            Ok(NodeStatus::Success)
        }
    };
    factory
        .register_simple_action("Stall", vec![], waited)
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
        max_time: Duration::from_secs(1200),
        stop: None,
    };
    let counter = cycles.clone();
    let (r, _, _) = run_threaded(
        &mut tree,
        stack,
        clock,
        controller,
        sim,
        cfg,
        move |_, _| {
            counter.fetch_add(1, Ordering::Relaxed);
        },
    )
    .unwrap();
    assert_eq!(
        r.status,
        NodeStatus::Success,
        "both stalls saw the controller run"
    );
    assert_eq!(r.ticks, 1, "one tick, held by the two nodes");
    assert!(r.cycles >= 600, "{} cycles", r.cycles);
}
