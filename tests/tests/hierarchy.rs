//! Laws of the hierarchical cascade, checked with proptest on random stacks.
#![allow(clippy::unwrap_used)] // a failed unwrap is a failed test

use nalgebra::{DMatrix, DVector};
use proptest::prelude::*;
use sot_bt_tests::{Rows, rows_of};
use sot_core::tasks::{FramePosition, JointVelocityLimits, LinearTask};
use sot_core::{FreezeRule, HierarchicalSolver, RobotModel, SolverSettings, Task};
use sot_panda::Panda;

/// Row kinds as generated: 0 equality, 1 upper, 2 lower, 3 double.
#[derive(Debug, Clone)]
struct RowSpec {
    a: Vec<f64>,
    kind: u8,
    lo: f64,
    width: f64,
}

#[derive(Debug, Clone)]
struct TaskSpec {
    rows: Vec<RowSpec>,
}

fn row_strategy(n: usize) -> impl Strategy<Value = RowSpec> {
    (
        prop::collection::vec(-1.0f64..1.0, n),
        0u8..4,
        -1.0f64..1.0,
        0.0f64..0.5,
    )
        .prop_map(|(a, kind, lo, width)| RowSpec { a, kind, lo, width })
}

fn task_strategy(n: usize) -> impl Strategy<Value = TaskSpec> {
    prop::collection::vec(row_strategy(n), 1..5).prop_map(|rows| TaskSpec { rows })
}

/// Up to 4 levels of 1–2 random linear tasks each.
fn stack_strategy(n: usize) -> impl Strategy<Value = Vec<Vec<TaskSpec>>> {
    prop::collection::vec(prop::collection::vec(task_strategy(n), 1..3), 1..5)
}

fn q_strategy() -> impl Strategy<Value = Vec<f64>> {
    prop::collection::vec(-0.3f64..0.3, 7)
        .prop_map(|d| d.iter().zip(Panda::NEUTRAL).map(|(a, b)| a + b).collect())
}

fn linear(t: &TaskSpec, n: usize, equalities_only: bool) -> LinearTask {
    let mut a = Vec::new();
    let (mut lb, mut ub) = (Vec::new(), Vec::new());
    for r in &t.rows {
        a.extend_from_slice(&r.a);
        let kind = if equalities_only { 0 } else { r.kind };
        let (l, u) = match kind {
            0 => (r.lo, r.lo),
            1 => (f64::NEG_INFINITY, r.lo),
            2 => (r.lo, f64::INFINITY),
            _ => (r.lo, r.lo + r.width + 1e-3),
        };
        lb.push(l);
        ub.push(u);
    }
    LinearTask::new("random", n, a, lb, ub).expect("valid random task")
}

/// ‖A·qdot − clamp(A·qdot, lb, ub)‖ over a set of rows.
fn residual(rows: &[Rows], qdot: &[f64]) -> f64 {
    let n = qdot.len();
    let mut s = 0.0;
    for (a, lb, ub) in rows {
        for r in 0..lb.len() {
            let v: f64 = a[r * n..(r + 1) * n]
                .iter()
                .zip(qdot)
                .map(|(x, y)| x * y)
                .sum();
            let w = v - v.clamp(lb[r], ub[r]);
            s += w * w;
        }
    }
    s.sqrt()
}

struct Built {
    solver: HierarchicalSolver,
    /// Rows per level, for re-evaluating residuals at any qdot.
    level_rows: Vec<Vec<Rows>>,
}

/// Level 1 always holds hard joint velocity limits; a TCP position goal joins a random level.
fn build(
    stack: &[Vec<TaskSpec>],
    q: &[f64],
    goal_level: usize,
    settings: SolverSettings,
    reverse_within_level: bool,
) -> Built {
    let panda = Panda::new();
    let mut solver =
        HierarchicalSolver::with_backend(sot_core::qp::ActiveSetBackend::default(), settings);
    let mut level_rows = vec![Vec::new(); stack.len()];
    let mut per_level: Vec<Vec<Box<dyn Task>>> = stack
        .iter()
        .map(|tasks| {
            tasks
                .iter()
                .map(|t| Box::new(linear(t, 7, false)) as Box<dyn Task>)
                .collect()
        })
        .collect();
    let goal = FramePosition::new(&panda, "tcp", [0.4, 0.2, 0.4], 3.0).expect("goal");
    per_level[goal_level % stack.len()].push(Box::new(goal));
    // Hard limits at level 1: random soft rows there cannot trade them away.
    solver.add_hard_task(
        1,
        Box::new(JointVelocityLimits::new(&panda, 0.5).expect("limits")),
    );
    level_rows[0].push(rows_of(
        &mut JointVelocityLimits::new(&panda, 0.5).expect("limits"),
        &panda,
        q,
    ));
    for (k, mut tasks) in per_level.into_iter().enumerate() {
        if reverse_within_level {
            tasks.reverse();
        }
        for mut t in tasks {
            level_rows[k].push(rows_of(&mut *t, &panda, q));
            solver.add_task(k as u32 + 1, t);
        }
    }
    Built { solver, level_rows }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(200))]

    /// Strict priority: the final qdot never raises a higher level's residual beyond 1e-8
    /// above what that level achieved when it was solved.
    #[test]
    fn no_level_degrades_a_higher_one(stack in stack_strategy(7), q in q_strategy(), gl in 0usize..4) {
        let panda = Panda::new();
        let mut b = build(&stack, &q, gl, SolverSettings::default(), false);
        let qdot = b.solver.solve(&panda, &q, 0.0).expect("soft stacks are always solvable").to_vec();
        let reports: Vec<(f64, Vec<f64>)> =
            b.solver.levels().map(|l| (l.residual_norm, l.qdot.to_vec())).collect();
        prop_assert_eq!(reports.len(), stack.len());
        for (k, (achieved, at_level)) in reports.iter().enumerate() {
            let own = residual(&b.level_rows[k], at_level);
            prop_assert!((own - achieved).abs() < 1e-9, "level {} reports {} but rows give {}", k, achieved, own);
            let later = residual(&b.level_rows[k], &qdot);
            prop_assert!(later <= achieved + 1e-8,
                "level {} residual rose from {} to {}", k + 1, achieved, later);
        }
    }

    /// Reordering tasks inside each level does not change the solution.
    #[test]
    fn order_within_a_level_does_not_matter(stack in stack_strategy(7), q in q_strategy(), gl in 0usize..4) {
        let panda = Panda::new();
        let mut a = build(&stack, &q, gl, SolverSettings::default(), false);
        let mut b = build(&stack, &q, gl, SolverSettings::default(), true);
        let qa = a.solver.solve(&panda, &q, 0.0).expect("solve").to_vec();
        let qb = b.solver.solve(&panda, &q, 0.0).expect("solve").to_vec();
        let ra: Vec<f64> = a.solver.levels().map(|l| l.residual_norm).collect();
        let rb: Vec<f64> = b.solver.levels().map(|l| l.residual_norm).collect();
        for (x, y) in ra.iter().zip(&rb) {
            prop_assert!((x - y).abs() < 1e-7, "residuals {:?} vs {:?}", ra, rb);
        }
        for (x, y) in qa.iter().zip(&qb) {
            prop_assert!((x - y).abs() < 1e-5, "qdot {:?} vs {:?}", qa, qb);
        }
    }

    /// Joint velocity limits at level 1 hold: within `tol` per lower level under the reference
    /// freeze rule, and within `tol` whatever the depth under the bounded rule.
    #[test]
    fn velocity_limits_hold(stack in stack_strategy(7), q in q_strategy(), gl in 0usize..4) {
        let panda = Panda::new();
        let limits: Vec<f64> = panda.limits().qd_max.iter().map(|v| 0.5 * v).collect();
        for rule in [FreezeRule::Reference, FreezeRule::Bounded] {
            let settings = SolverSettings { freeze_rule: rule, ..SolverSettings::default() };
            let mut b = build(&stack, &q, gl, settings, false);
            let qdot = b.solver.solve(&panda, &q, 0.0).expect("solve").to_vec();
            // Plus the QP's own feasibility tolerance, 1e-12·(1 + |bound|) per level.
            let qp_tol = 1e-12 * (1.0 + limits.iter().fold(0.0f64, |a, b| a.max(*b))) * stack.len() as f64;
            let allowed = match rule {
                FreezeRule::Reference => 1e-9 * (stack.len().max(2) - 1) as f64 + qp_tol,
                FreezeRule::Bounded => 1e-9 + qp_tol,
            };
            for (v, l) in qdot.iter().zip(&limits) {
                prop_assert!(v.abs() <= l + allowed, "{:?}: |{}| > {} + {:e}", rule, v, l, allowed);
            }
        }
    }

    /// With only equality tasks, the cascade equals the recursive null-space projection
    /// q_p = q_{p−1} + Z·y, Z an orthonormal basis of the null space of all higher rows and
    /// y = argmin ½‖A_p(q_{p−1} + Z·y) − b_p‖² + ½ε‖q_{p−1} + Z·y‖².
    #[test]
    fn equalities_equal_null_space_projection(stack in stack_strategy(7)) {
        let panda = Panda::new();
        let q = Panda::NEUTRAL;
        let eps = SolverSettings::default().eps;
        let mut solver = HierarchicalSolver::new();
        let mut levels: Vec<(DMatrix<f64>, DVector<f64>)> = Vec::new();
        for (k, tasks) in stack.iter().enumerate() {
            let mut rows: Vec<f64> = Vec::new();
            let mut b: Vec<f64> = Vec::new();
            for t in tasks {
                let lt = linear(t, 7, true);
                for r in &t.rows {
                    rows.extend_from_slice(&r.a);
                    b.push(r.lo);
                }
                solver.add_task(k as u32 + 1, Box::new(lt));
            }
            levels.push((DMatrix::from_row_slice(b.len(), 7, &rows), DVector::from_vec(b)));
        }
        let got = DVector::from_column_slice(solver.solve(&panda, &q, 0.0).expect("solve"));

        let mut qd = DVector::<f64>::zeros(7);
        let mut stacked = DMatrix::<f64>::zeros(0, 7);
        for (a, b) in &levels {
            let z = null_space(&stacked);
            if z.ncols() == 0 {
                break;
            }
            let az = a * &z;
            let lhs = az.transpose() * &az + DMatrix::identity(z.ncols(), z.ncols()) * eps;
            let rhs = -(az.transpose() * (a * &qd - b) + z.transpose() * &qd * eps);
            let y = lhs.lu().solve(&rhs).expect("regularised system is invertible");
            qd += &z * y;
            stacked = DMatrix::from_rows(
                &stacked.row_iter().chain(a.row_iter()).map(|r| r.into_owned()).collect::<Vec<_>>(),
            );
        }
        let diff = (&got - &qd).amax();
        prop_assert!(diff < 1e-6, "cascade {:?} vs projection {:?} (diff {:e})", got.as_slice(), qd.as_slice(), diff);
    }
}

/// A level with no equality rows whose constraints admit qdot = 0 is answered (0, 0)
/// without a QP; that equals the QP's own answer. Checked twice: with the shortcut switched
/// off, and with a zero equality row (0·qdot = 0) in every level, which changes no level's
/// problem but sends it through the QP. The run also counts the levels the shortcut answered,
/// so the law cannot hold vacuously.
#[test]
fn zero_velocity_shortcut_equals_the_qp() {
    let panda = Panda::new();
    let skipped = std::cell::Cell::new(0usize);
    // A fixed seed, and more cases: about 2.5 % of the random stacks have a level the
    // shortcut answers, so with fresh seeds 200 cases drew none about once in 150 runs (a
    // full test run here saw it), and the count below failed.
    let mut runner = proptest::test_runner::TestRunner::new_with_rng(
        ProptestConfig::with_cases(600),
        proptest::test_runner::TestRng::deterministic_rng(
            proptest::test_runner::RngAlgorithm::ChaCha,
        ),
    );
    let strategy = (stack_strategy(7), q_strategy(), 0usize..4);
    runner
        .run(&strategy, |(stack, q, gl)| {
            let mut a = build(&stack, &q, gl, SolverSettings::default(), false);
            let mut b = build(&stack, &q, gl, SolverSettings::default(), false);
            for k in 0..stack.len() {
                let zero = LinearTask::new("zero", 7, vec![0.0; 7], vec![0.0], vec![0.0]).unwrap();
                b.solver.add_task(k as u32 + 1, Box::new(zero));
            }
            let off = SolverSettings {
                zero_shortcut: false,
                ..SolverSettings::default()
            };
            let mut c = build(&stack, &q, gl, off, false);
            let qa = a.solver.solve(&panda, &q, 0.0).expect("solve").to_vec();
            skipped.set(skipped.get() + a.solver.levels().filter(|l| !l.qp_solved).count());
            let ra: Vec<f64> = a.solver.levels().map(|l| l.residual_norm).collect();
            for other in [&mut b.solver, &mut c.solver] {
                let qb = other.solve(&panda, &q, 0.0).expect("solve").to_vec();
                prop_assert!(other.levels().all(|l| l.qp_solved));
                let rb: Vec<f64> = other.levels().map(|l| l.residual_norm).collect();
                for (x, y) in ra.iter().zip(&rb) {
                    prop_assert!((x - y).abs() < 1e-9, "residuals {:?} vs {:?}", ra, rb);
                }
                for (x, y) in qa.iter().zip(&qb) {
                    prop_assert!((x - y).abs() < 1e-9, "qdot {:?} vs {:?}", qa, qb);
                }
            }
            Ok(())
        })
        .unwrap();
    eprintln!("levels answered by the shortcut: {}", skipped.get());
    assert!(
        skipped.get() > 0,
        "no level took the zero-velocity shortcut"
    );
}

/// Orthonormal basis of the null space of `a` (columns), rank by singular values > 1e-9.
fn null_space(a: &DMatrix<f64>) -> DMatrix<f64> {
    let n = a.ncols();
    if a.nrows() == 0 {
        return DMatrix::identity(n, n);
    }
    // Pad to a square matrix so the SVD returns a full V.
    let mut sq = DMatrix::zeros(n.max(a.nrows()), n);
    sq.view_mut((0, 0), (a.nrows(), n)).copy_from(a);
    let svd = sq.svd(false, true);
    let v_t = svd.v_t.expect("v_t");
    let cols: Vec<DVector<f64>> = (0..n)
        .filter(|&i| svd.singular_values[i] <= 1e-9)
        .map(|i| v_t.row(i).transpose())
        .collect();
    if cols.is_empty() {
        DMatrix::zeros(n, 0)
    } else {
        DMatrix::from_columns(&cols)
    }
}

/// The solver keeps working when tasks come and go between cycles.
#[test]
fn tasks_can_be_added_updated_and_removed_between_cycles() {
    let panda = Panda::new();
    let q = Panda::NEUTRAL;
    let mut s = HierarchicalSolver::new();
    let limits = s.add_task(1, Box::new(JointVelocityLimits::new(&panda, 1.0).unwrap()));
    let goal = s.add_task(
        2,
        Box::new(FramePosition::new(&panda, "tcp", [0.4, 0.0, 0.4], 2.0).unwrap()),
    );
    let first = s.solve(&panda, &q, 0.0).unwrap().to_vec();
    s.task_as_mut::<FramePosition>(goal)
        .unwrap()
        .set_target([0.4, 0.1, 0.4])
        .unwrap();
    let moved = s.solve(&panda, &q, 0.001).unwrap().to_vec();
    assert_ne!(first, moved, "an updated goal changes qdot");
    let task = s.remove_task(goal).unwrap();
    assert_eq!(s.len(), 1);
    let alone = s.solve(&panda, &q, 0.002).unwrap().to_vec();
    assert!(
        alone.iter().all(|v| v.abs() < 1e-12),
        "limits alone keep still"
    );
    let goal2 = s.add_task(2, task);
    let again = s.solve(&panda, &q, 0.003).unwrap().to_vec();
    assert_eq!(moved, again);
    assert!(s.error_norm(goal2).unwrap() > 0.0);
    assert!(s.contains(limits));
}
