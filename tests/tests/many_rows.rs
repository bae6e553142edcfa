//! Levels of many soft inequalities are solved without slack variables. The law: the
//! answer is the slack formulation's (the same strictly convex problem), at any number of
//! rows; and a stack of 20,000 rows solves in bounded memory.
#![allow(clippy::unwrap_used)] // a failed unwrap is a failed test

use proptest::prelude::*;
use proptest::test_runner::TestCaseError;
use sot_core::qp::{ClarabelBackend, QpBackend};
use sot_core::tasks::LinearTask;
use sot_core::{HierarchicalSolver, SolverSettings};
use sot_planar::Planar;

const N: usize = 7;

fn stack(
    settings: SolverSettings,
    planes: &[([f64; 7], f64)],
    goal: &[f64; 7],
) -> HierarchicalSolver {
    let mut s = HierarchicalSolver::with_backend(Default::default(), settings);
    // Level 1: a few hard-ish limits (soft, few rows: the slack path either way).
    let mut eye = vec![0.0; N * N];
    for i in 0..N {
        eye[i * N + i] = 1.0;
    }
    s.add_task(
        1,
        Box::new(LinearTask::new("limits", N, eye.clone(), vec![-2.0; N], vec![2.0; N]).unwrap()),
    );
    // Level 2: the planes (soft upper bounds) and a pull through them.
    let mut a = Vec::new();
    let mut ub = Vec::new();
    for (row, b) in planes {
        a.extend_from_slice(row);
        ub.push(*b);
    }
    let m = planes.len();
    s.add_task(
        2,
        Box::new(LinearTask::new("planes", N, a, vec![f64::NEG_INFINITY; m], ub).unwrap()),
    );
    s.add_task(
        2,
        Box::new(LinearTask::new("pull", N, eye.clone(), goal.to_vec(), goal.to_vec()).unwrap()),
    );
    // Level 3: a posture, below.
    s.add_task(
        3,
        Box::new(LinearTask::new("rest", N, eye, vec![0.0; N], vec![0.0; N]).unwrap()),
    );
    s
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(100))]

    #[test]
    fn eliminated_slacks_give_the_slack_formulations_answer(
        planes in prop::collection::vec((prop::array::uniform7(-1.0f64..1.0), -0.5f64..0.5), 25..120),
        goal in prop::array::uniform7(-1.5f64..1.5),
    ) {
        let robot = Planar::new(N, 0.3);
        let slack = SolverSettings { eliminate_slacks_above: usize::MAX, ..Default::default() };
        let mut a = stack(SolverSettings::default(), &planes, &goal);
        let mut b = stack(slack, &planes, &goal);
        let qa = a.solve(&robot, &[0.1; N], 0.0).unwrap().to_vec();
        let qb = b.solve(&robot, &[0.1; N], 0.0).unwrap().to_vec();
        for (x, y) in qa.iter().zip(&qb) {
            prop_assert!((x - y).abs() < 1e-6, "{qa:?} vs {qb:?}");
        }
        let (ra, rb): (Vec<f64>, Vec<f64>) = (
            a.levels().map(|l| l.residual_norm).collect(),
            b.levels().map(|l| l.residual_norm).collect(),
        );
        for (x, y) in ra.iter().zip(&rb) {
            prop_assert!((x - y).abs() < 1e-6 * (1.0 + y), "{ra:?} vs {rb:?}");
        }
    }
}

/// Hard planes at level 1 (so the levels below see them frozen, with a slack-formulation QP
/// of their own), a pull at level 2 and another at level 3.
fn hard_stack(
    settings: SolverSettings,
    planes: &[([f64; 7], f64)],
    goal: &[f64; 7],
) -> HierarchicalSolver {
    hard_stack_on(Default::default(), settings, planes, goal)
}

fn hard_stack_on<B: QpBackend>(
    backend: B,
    settings: SolverSettings,
    planes: &[([f64; 7], f64)],
    goal: &[f64; 7],
) -> HierarchicalSolver<B> {
    let mut s = HierarchicalSolver::with_backend(backend, settings);
    let mut a = Vec::new();
    let mut ub = Vec::new();
    for (row, b) in planes {
        a.extend_from_slice(row);
        ub.push(b.abs());
    }
    let m = planes.len();
    s.add_hard_task(
        1,
        Box::new(LinearTask::new("planes", N, a, vec![f64::NEG_INFINITY; m], ub).unwrap()),
    );
    let mut eye = vec![0.0; N * N];
    for i in 0..N {
        eye[i * N + i] = 1.0;
    }
    let half: Vec<f64> = goal.iter().map(|g| 0.5 * g).collect();
    s.add_task(
        2,
        Box::new(
            LinearTask::new(
                "pull",
                N,
                eye[..3 * N].to_vec(),
                goal[..3].to_vec(),
                goal[..3].to_vec(),
            )
            .unwrap(),
        ),
    );
    // Soft limits beside the last pull: a level with slack variables of its own.
    s.add_task(
        3,
        Box::new(LinearTask::new("box", N, eye.clone(), vec![-1.0; N], vec![1.0; N]).unwrap()),
    );
    s.add_task(
        3,
        Box::new(LinearTask::new("rest", N, eye, half.clone(), half).unwrap()),
    );
    s
}

fn assert_same_answer<A: QpBackend, B: QpBackend>(
    a: &mut HierarchicalSolver<A>,
    b: &mut HierarchicalSolver<B>,
) -> Result<(), TestCaseError> {
    assert_close_answer(a, b, 1e-8)
}

fn assert_close_answer<A: QpBackend, B: QpBackend>(
    a: &mut HierarchicalSolver<A>,
    b: &mut HierarchicalSolver<B>,
    tol: f64,
) -> Result<(), TestCaseError> {
    let robot = Planar::new(N, 0.3);
    let qa = a.solve(&robot, &[0.1; N], 0.0).unwrap().to_vec();
    let qb = b.solve(&robot, &[0.1; N], 0.0).unwrap().to_vec();
    for (x, y) in qa.iter().zip(&qb) {
        prop_assert!((x - y).abs() < tol, "{qa:?} vs {qb:?}");
    }
    for (la, lb) in a.levels().zip(b.levels()) {
        let (x, y) = (la.residual_norm, lb.residual_norm);
        prop_assert!(
            (x - y).abs() < tol * (1.0 + y),
            "level {}: {x} vs {y}",
            la.priority
        );
    }
    Ok(())
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(100))]

    /// Screening frozen rows (constraint generation) changes the work, not the answer: the
    /// optimum of a QP over the rows that matter, when it meets the rest, is the optimum over
    /// all rows. Checked below soft planes (eliminated slacks) and below hard ones.
    #[test]
    fn screening_frozen_rows_keeps_the_answer(
        planes in prop::collection::vec((prop::array::uniform7(-1.0f64..1.0), -0.5f64..0.5), 65..200),
        goal in prop::array::uniform7(-1.5f64..1.5),
    ) {
        let all = SolverSettings { screen_frozen_above: usize::MAX, ..Default::default() };
        assert_same_answer(
            &mut stack(SolverSettings::default(), &planes, &goal),
            &mut stack(all, &planes, &goal),
        )?;
        assert_same_answer(
            &mut hard_stack(SolverSettings::default(), &planes, &goal),
            &mut hard_stack(all, &planes, &goal),
        )?;
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(20))]

    /// Screening works with any backend: Clarabel, screened, gives the native backend's
    /// answer over every row, to Clarabel's accuracy.
    #[test]
    fn screening_keeps_the_answer_with_clarabel(
        planes in prop::collection::vec((prop::array::uniform7(-1.0f64..1.0), -0.5f64..0.5), 65..120),
        goal in prop::array::uniform7(-1.5f64..1.5),
    ) {
        let all = SolverSettings { screen_frozen_above: usize::MAX, ..Default::default() };
        assert_close_answer(
            &mut hard_stack_on(ClarabelBackend::default(), SolverSettings::default(), &planes, &goal),
            &mut hard_stack(all, &planes, &goal),
            1e-5,
        )?;
    }
}

/// 20,000 rows in one task: solved (the slack formulation would need a 20,007² Hessian, 3 GB).
#[test]
fn twenty_thousand_rows_solve() {
    let robot = Planar::new(N, 0.3);
    let mut x: u64 = 0x1234_5678_9abc_def1;
    let mut unit = || {
        x ^= x << 13;
        x ^= x >> 7;
        x ^= x << 17;
        (x >> 11) as f64 / (1u64 << 52) as f64 - 1.0
    };
    let planes: Vec<([f64; 7], f64)> = (0..20_000)
        .map(|_| {
            let mut r = [0.0; 7];
            r.iter_mut().for_each(|v| *v = unit());
            (r, 0.2 + 0.3 * unit().abs())
        })
        .collect();
    let goal = [1.0; 7];
    let mut s = stack(SolverSettings::default(), &planes, &goal);
    let qdot = s.solve(&robot, &[0.1; N], 0.0).unwrap().to_vec();
    assert!(qdot.iter().all(|v| v.is_finite()));
    // Most planes hold (a soft level: some give way to the pull).
    let held = planes
        .iter()
        .filter(|(r, b)| r.iter().zip(&qdot).map(|(p, q)| p * q).sum::<f64>() <= b + 1e-6)
        .count();
    assert!(held > 19_000, "{held} of 20000 planes hold");
}
