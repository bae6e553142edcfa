//! The controller's steady-state cycle allocates nothing, and a failed solve commands zero.
#![allow(clippy::unwrap_used)] // a failed unwrap is a failed test

use std::sync::Arc;

use bt_sot_bridge::controller::{BaseTasks, Controller, CycleOutcome};
use bt_sot_bridge::spec::TaskSpec;
use bt_sot_bridge::stack::SharedStack;
use sot_bt_tests::counting::{Counting, SERIAL, counted};
use sot_panda::Panda;

#[global_allocator]
static GLOBAL: Counting = Counting;

fn controller_with_tasks() -> (Controller, Arc<SharedStack>) {
    let stack = SharedStack::new();
    let robot: Arc<dyn sot_core::RobotModel> = Arc::new(Panda::new());
    let reg = sot_core::registry::Registry::with_linked();
    let table = TaskSpec::parse(
        &reg,
        "Plane",
        &[("normal", "0;0;1"), ("offset", "0.05")],
        None,
    );
    let goal = TaskSpec::parse(&reg, "Position", &[("target", "0.4;0.1;0.4")], None);
    stack.set(1, "table", 1, table.unwrap());
    stack.set(2, "goal", 3, goal.unwrap());
    stack.commit();
    (
        Controller::new(robot, stack.clone(), BaseTasks::default()),
        stack,
    )
}

#[test]
fn warm_control_cycles_allocate_nothing() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let (mut c, _stack) = controller_with_tasks();
    let q = Panda::NEUTRAL;
    for _ in 0..10 {
        c.step(&q, 0.0);
    }
    let (ok, allocs) = counted(|| {
        let mut ok = 0;
        for k in 0..1000 {
            let (_, outcome) = c.step(&q, k as f64 * 1e-3);
            ok += usize::from(outcome == CycleOutcome::Solved);
        }
        ok
    });
    assert_eq!(ok, 1000);
    assert_eq!(
        allocs, 0,
        "{allocs} allocations in 1000 warm control cycles"
    );
}

#[test]
fn a_failed_solve_commands_zero_velocity_and_is_counted() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let (mut c, _stack) = controller_with_tasks();
    let mut q = Panda::NEUTRAL;
    let (qd, _) = c.step(&q, 0.0);
    assert!(qd.iter().any(|v| *v != 0.0));
    q[2] = f64::NAN;
    let (qd, outcome) = c.step(&q, 0.001);
    assert!(qd.iter().all(|v| *v == 0.0));
    assert!(matches!(outcome, CycleOutcome::ZeroVelocity(_)));
    assert_eq!(c.failures, 1);
    assert!(c.last_error.is_some());
}

/// Runs 300 ticks in which the BT changes the stack (a moving goal, a task removed and set
/// again), one control cycle each; returns (allocations, frees, snapshots applied) on the
/// control side over the last 290.
fn changing_stack(
    stack: Arc<SharedStack>,
    robot: Arc<dyn sot_core::RobotModel>,
) -> (usize, usize, usize) {
    use sot_bt_tests::counting::counted_with_frees;
    let reg = sot_core::registry::Registry::with_linked();
    let table = TaskSpec::parse(
        &reg,
        "Plane",
        &[("normal", "0;0;1"), ("offset", "0.05")],
        None,
    )
    .unwrap();
    let goal = |k: usize| {
        let x = 0.4 + 0.001 * (k % 50) as f64;
        TaskSpec::parse(
            &reg,
            "Position",
            &[("target", &format!("{x};0.1;0.4"))],
            None,
        )
        .unwrap()
    };
    let mut c = Controller::new(robot, stack.clone(), BaseTasks::default());
    let q = Panda::NEUTRAL;
    let (mut allocs, mut frees, mut applied) = (0, 0, 0);
    for k in 0..300 {
        // BT side, not counted: this tick's edits.
        stack.set(2, "goal", 3, goal(k));
        if k % 2 == 0 {
            stack.set(1, "table", 1, table.clone());
        } else {
            stack.remove(1);
        }
        stack.commit();
        let before = c.version();
        let ((), a, f) = counted_with_frees(|| {
            c.step(&q, k as f64 * 1e-3);
        });
        if k >= 10 {
            allocs += a;
            frees += f;
            applied += usize::from(c.version() != before);
        }
    }
    assert_eq!(c.failures, 0);
    (allocs, frees, applied)
}

/// With a stack that builds tasks at commit, the control cycles that apply changing snapshots
/// neither allocate nor free once warm: building and dropping happen on the BT side. With a
/// plain stack the controller builds them itself, and the same run does allocate (so the
/// count can fail).
#[test]
fn applying_new_snapshots_neither_allocates_nor_frees() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let robot: Arc<dyn sot_core::RobotModel> = Arc::new(Panda::new());
    let (allocs, frees, applied) =
        changing_stack(SharedStack::with_robot(robot.clone()), robot.clone());
    assert_eq!(applied, 290, "every counted cycle applied a new snapshot");
    assert_eq!(
        (allocs, frees),
        (0, 0),
        "allocations and frees in 290 cycles that changed the stack"
    );
    let (allocs, _, _) = changing_stack(SharedStack::new(), robot);
    assert!(allocs > 0, "building on the control side allocates");
}

/// Every registered task type, linked plugin crates included (with the bench's sample
/// parameters), on one stack at its default priority: 1000 warm cycles allocate nothing. Task
/// types are user code in the control loop, so each must keep the real-time rule, not only the
/// solver.
#[test]
fn every_task_type_updates_without_allocating() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    bt_sot_bridge::link_types();
    let panda = Panda::new();
    let reg = sot_core::registry::Registry::with_linked();
    let mut solver = sot_core::HierarchicalSolver::new();
    let mut names = Vec::new();
    for (name, task) in bt_sot_bridge::fixtures::sample_tasks(&reg, &panda) {
        // Variants are named `Type(variant)`.
        let ty = reg
            .task_type(name.split('(').next().unwrap_or(&name))
            .unwrap();
        solver.add_task(ty.default_priority, task);
        names.push(name);
    }
    for t in reg.task_types() {
        assert!(
            names.iter().any(|n| n == t.name),
            "{} was not built",
            t.name
        );
    }
    let states = bt_sot_bridge::fixtures::states(&Panda::NEUTRAL, 1000, 0.2, 5);
    for q in &states[..10] {
        solver.solve(&panda, q, 0.0).unwrap();
    }
    let (ok, allocs) = counted(|| {
        let mut ok = 0;
        for (k, q) in states.iter().enumerate() {
            ok += usize::from(solver.solve(&panda, q, k as f64 * 1e-3).is_ok());
        }
        ok
    });
    assert_eq!(ok, 1000, "every cycle solves");
    assert_eq!(
        allocs,
        0,
        "{allocs} allocations in 1000 warm cycles of {} task types",
        names.len()
    );
}
