//! Once warm, the control cycle allocates nothing: a counting global allocator proves it.
#![allow(clippy::unwrap_used)] // a failed unwrap is a failed test

use bt_sot_bench_stack::nominal;
use sot_bt_tests::counting::{Counting, SERIAL, counted};

#[global_allocator]
static GLOBAL: Counting = Counting;

mod bt_sot_bench_stack {
    use sot_core::HierarchicalSolver;
    use sot_core::spec::StackSpec;
    use sot_panda::Panda;

    /// The four-level stack of the golden `nominal` cases.
    pub fn nominal(panda: &Panda) -> HierarchicalSolver {
        let g = sot_bt_tests::golden();
        let spec = StackSpec::from_value(&g["hqp_cases"][0]["spec"]).unwrap();
        assert_eq!(g["hqp_cases"][0]["scenario"], "nominal");
        spec.solver(panda, sot_core::qp::ActiveSetBackend::default())
            .unwrap()
    }
}

/// `count` configurations within ±0.2 rad of the neutral pose, deterministic.
fn states(count: usize) -> Vec<Vec<f64>> {
    (0..count)
        .map(|k| {
            sot_panda::Panda::NEUTRAL
                .iter()
                .enumerate()
                .map(|(i, v)| v + 0.2 * ((k * 7 + i * 13) as f64 * 0.37).sin())
                .collect()
        })
        .collect()
}

#[test]
fn thousand_warm_cycles_allocate_nothing() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let panda = sot_panda::Panda::new();
    let mut solver = nominal(&panda);
    let states = states(1000);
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
    assert_eq!(ok, 1000);
    assert_eq!(allocs, 0, "{allocs} allocations in 1000 warm cycles");
    // The counter does count: a cold solver allocates its workspace.
    let (_, cold) = counted(|| {
        let mut fresh = nominal(&panda);
        fresh.solve(&panda, &states[0], 0.0).map(|_| ())
    });
    assert!(cold > 0);
}

#[test]
fn removing_and_re_adding_a_task_does_not_reallocate_when_warm() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let panda = sot_panda::Panda::new();
    let mut solver = nominal(&panda);
    let q = sot_panda::Panda::NEUTRAL;
    solver.solve(&panda, &q, 0.0).unwrap();
    let (mut id, _) = solver.task_ids().last().unwrap();
    let (ok, allocs) = counted(|| {
        for _ in 0..100 {
            let Some(task) = solver.remove_task(id) else {
                return false;
            };
            if solver.solve(&panda, &q, 0.0).is_err() {
                return false;
            }
            id = solver.add_task(4, task);
            if solver.solve(&panda, &q, 0.0).is_err() {
                return false;
            }
        }
        true
    });
    assert!(ok);
    assert_eq!(allocs, 0, "{allocs} allocations while the stack changed");
}

/// Distance in deep penetration (the hand's core segment inside the box) takes the
/// separating-axis path instead of the closest points; it must not allocate either.
#[test]
fn distance_in_penetration_does_not_allocate() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    use sot_core::RobotModel;
    let panda = sot_panda::Panda::new();
    let flange = panda.frame_id("flange").unwrap();
    let mut pose = nalgebra::Isometry3::identity();
    panda
        .frame_kinematics(&sot_panda::Panda::NEUTRAL, flange, &mut pose, None)
        .unwrap();
    let c = pose.translation.vector;
    let shape = sot_geometry::LinkShape::new(0.04, 0.05, [0.0, 0.0, -0.05]).unwrap();
    let mut probe = sot_geometry::distance::Distance::new(
        &panda,
        "flange",
        shape,
        [c.x, c.y, c.z],
        [0.2, 0.2, 0.2],
        0.02,
        0.5,
        1.0,
    )
    .unwrap();
    let (mut a, mut lb, mut ub) = (vec![0.0; 7], vec![0.0], vec![0.0]);
    let mut kin = sot_core::KinematicsCache::new(&panda);
    let mut run = |probe: &mut sot_geometry::distance::Distance,
                   kin: &mut sot_core::KinematicsCache| {
        use sot_core::Task;
        kin.reset(&sot_panda::Panda::NEUTRAL);
        let mut ctx = sot_core::TaskContext {
            q: &sot_panda::Panda::NEUTRAL,
            time: 0.0,
            robot: &panda,
            kinematics: kin,
        };
        probe
            .update(
                &mut ctx,
                &mut sot_core::TaskRows::new(&mut a, &mut lb, &mut ub, 7),
            )
            .is_ok()
    };
    assert!(run(&mut probe, &mut kin));
    assert!(
        probe.distance() < -0.05,
        "the hand is deep inside: {}",
        probe.distance()
    );
    let (ok, allocs) = counted(|| (0..100).all(|_| run(&mut probe, &mut kin)));
    assert!(ok);
    assert_eq!(allocs, 0, "{allocs} allocations in 100 penetration updates");
}

/// The many-row paths (a level of 500 soft half-spaces solved without slacks, and the levels
/// below it screening the frozen rows) reuse their workspace too.
#[test]
fn many_row_levels_allocate_nothing_when_warm() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let panda = sot_panda::Panda::new();
    let mut solver = nominal(&panda);
    let planes = 500;
    let a: Vec<f64> = (0..planes * 7)
        .map(|i| ((i * 37 % 101) as f64 / 50.0) - 1.0)
        .collect();
    let ub: Vec<f64> = (0..planes)
        .map(|i| {
            if i % 10 == 0 {
                0.0
            } else {
                0.2 + 0.8 * ((i * 13 % 17) as f64 / 17.0)
            }
        })
        .collect();
    let task =
        sot_core::tasks::LinearTask::new("planes", 7, a, vec![f64::NEG_INFINITY; planes], ub)
            .unwrap();
    solver.add_task(2, Box::new(task));
    let states = states(200);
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
    assert_eq!(ok, 200);
    assert_eq!(allocs, 0, "{allocs} allocations in 200 warm cycles");
    // Some planes give way, so the many-row paths had work to do (the level's first three
    // rows are the TCP task's, added before the planes).
    let levels: Vec<_> = solver.levels().collect();
    assert_eq!(levels[1].slacks.len(), 3 + planes);
    assert!(
        levels[1].slacks[3..].iter().any(|w| *w > 0.0),
        "no plane gives way"
    );
}

/// A 30-joint chain's levels take the paths a 7-joint arm's do not: slack columns, a diagonal
/// `H` cleared by its diagonal alone, and the rows' nonzeros listed for the backend.
#[test]
fn a_long_chains_warm_cycles_allocate_nothing() {
    use sot_core::RobotModel;
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let robot = sot_planar::Planar::new(30, 0.1);
    let mut solver = sot_bt_tests::chain_stack(
        &robot,
        sot_core::qp::ActiveSetBackend::default(),
        Vec::new(),
    );
    let states: Vec<Vec<f64>> = (0..200)
        .map(|k| {
            (0..robot.dof())
                .map(|i| 0.1 + 0.3 * ((k * 7 + i * 13) as f64 * 0.37).sin())
                .collect()
        })
        .collect();
    for q in &states[..10] {
        solver.solve(&robot, q, 0.0).unwrap();
    }
    let (ok, allocs) = counted(|| {
        let mut ok = 0;
        for (k, q) in states.iter().enumerate() {
            ok += usize::from(solver.solve(&robot, q, k as f64 * 1e-3).is_ok());
        }
        ok
    });
    assert_eq!(ok, 200);
    assert_eq!(allocs, 0, "{allocs} allocations in 200 warm cycles");
    // Both QP levels were solved (the limits' level is answered by zero).
    assert!(solver.levels().skip(1).all(|l| l.qp_solved));
}
