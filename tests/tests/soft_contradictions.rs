//! Soft rows whose bounds cross (`lb > ub`) are met in the middle; hard ones are refused,
//! naming task and level.
//!
//! The law: a stack in which some soft rows have crossed bounds `[lb, ub]` gives the answer
//! of the same stack with those rows replaced by the equality `A·qdot = (lb + ub)/2`, at
//! every level (the violation `(lb − v)² + (v − ub)²` of a crossed row is least at the
//! midpoint). The two solve different formulations (a slack row with equal bounds, and an
//! equality), so they agree to the solver's tolerances, not bit for bit.
#![allow(clippy::unwrap_used)] // a failed unwrap is a failed test

use proptest::prelude::*;
use sot_core::spec::StackSpec;
use sot_core::tasks::{JointPositionLimits, LinearTask};
use sot_core::{HierarchicalSolver, RobotModel, SolveError};
use sot_planar::Planar;

const N: usize = 7;

#[derive(Debug, Clone)]
struct Row {
    a: Vec<f64>,
    /// 0 equality, 1 upper, 2 lower, 3 double, 4 crossed.
    kind: u8,
    lo: f64,
    width: f64,
}

fn row() -> impl Strategy<Value = Row> {
    (
        prop::collection::vec(-1.0f64..1.0, N),
        0u8..5,
        -1.0f64..1.0,
        1e-3f64..2.0,
    )
        .prop_map(|(a, kind, lo, width)| Row { a, kind, lo, width })
}

/// Levels of tasks of rows; level 1 also holds a hard box `|qdot_i| ≤ 1`.
fn stack() -> impl Strategy<Value = Vec<Vec<Vec<Row>>>> {
    prop::collection::vec(
        prop::collection::vec(prop::collection::vec(row(), 1..5), 1..3),
        1..5,
    )
}

fn task(rows: &[Row], midpoints: bool) -> LinearTask {
    let mut a = Vec::new();
    let (mut lb, mut ub) = (Vec::new(), Vec::new());
    for r in rows {
        a.extend_from_slice(&r.a);
        let (l, u) = match r.kind {
            0 => (r.lo, r.lo),
            1 => (f64::NEG_INFINITY, r.lo),
            2 => (r.lo, f64::INFINITY),
            3 => (r.lo, r.lo + r.width),
            // Crossed by `width`, or its midpoint equality.
            _ if midpoints => (r.lo + 0.5 * r.width, r.lo + 0.5 * r.width),
            _ => (r.lo + r.width, r.lo),
        };
        lb.push(l);
        ub.push(u);
    }
    LinearTask::new("random", N, a, lb, ub).unwrap()
}

fn solver(stack: &[Vec<Vec<Row>>], midpoints: bool) -> HierarchicalSolver {
    let mut s = HierarchicalSolver::new();
    let mut eye = vec![0.0; N * N];
    for i in 0..N {
        eye[i * N + i] = 1.0;
    }
    s.add_hard_task(
        1,
        Box::new(LinearTask::new("box", N, eye, vec![-1.0; N], vec![1.0; N]).unwrap()),
    );
    for (k, tasks) in stack.iter().enumerate() {
        for rows in tasks {
            s.add_task(k as u32 + 1, Box::new(task(rows, midpoints)));
        }
    }
    s
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(300))]

    /// Crossed soft bounds give the midpoint equality's answer: the same qdot and the same
    /// residual at every level.
    #[test]
    fn crossed_soft_bounds_are_met_in_the_middle(
        stack in stack(),
        at in any::<prop::sample::Index>(),
        q in prop::collection::vec(-1.0f64..1.0, N),
    ) {
        // At least one crossed row, at any level.
        let mut stack = stack;
        let level = at.index(stack.len());
        stack[level][0][0].kind = 4;
        let robot = Planar::new(N, 0.3);
        let mut crossed = solver(&stack, false);
        let mut mid = solver(&stack, true);
        let x = crossed.solve(&robot, &q, 0.0).unwrap().to_vec();
        let y = mid.solve(&robot, &q, 0.0).unwrap().to_vec();
        let scale = 1.0 + y.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        for (a, b) in x.iter().zip(&y) {
            prop_assert!((a - b).abs() <= 1e-6 * scale, "qdot {:?} vs midpoints {:?}", x, y);
        }
        let rx: Vec<f64> = crossed.levels().map(|l| l.residual_norm).collect();
        let ry: Vec<f64> = mid.levels().map(|l| l.residual_norm).collect();
        for (a, b) in rx.iter().zip(&ry) {
            prop_assert!((a - b).abs() <= 1e-6 * (1.0 + b), "residuals {:?} vs {:?}", rx, ry);
        }
    }

    /// The same rows in a hard task: the solve fails and names the task and its level.
    #[test]
    fn crossed_hard_bounds_name_task_and_level(lo in -1.0f64..1.0, width in 1e-6f64..2.0, level in 1u32..5) {
        let robot = Planar::new(N, 0.3);
        let mut s = HierarchicalSolver::new();
        let mut a = vec![0.0; N];
        a[0] = 1.0;
        s.add_hard_task(level, Box::new(LinearTask::new("crossed", N, a, vec![lo + width], vec![lo]).unwrap()));
        match s.solve(&robot, &[0.0; N], 0.0) {
            Err(SolveError::CrossedBounds { task, level: l, row, .. }) => {
                prop_assert_eq!(&*task, "crossed");
                prop_assert_eq!(l, level);
                prop_assert_eq!(row, 0);
            }
            other => prop_assert!(false, "expected CrossedBounds, got {:?}", other.map(<[f64]>::to_vec)),
        }
    }
}

/// One crossed row alone: `a·qdot` lands on the midpoint, however far apart the bounds are
/// (the issue's `lb 3 > ub −3`).
#[test]
fn a_lone_crossed_row_lands_on_its_midpoint() {
    let robot = Planar::new(N, 0.3);
    for (lb, ub) in [(3.0, -3.0), (0.2, 0.1), (1e3, -1e3 + 1.0), (-0.5, -0.7)] {
        let mut s = HierarchicalSolver::new();
        let a = vec![1.0, 0.5, 0.0, 0.0, 0.0, 0.0, -0.25];
        s.add_task(
            1,
            Box::new(LinearTask::new("crossed", N, a.clone(), vec![lb], vec![ub]).unwrap()),
        );
        let qdot = s.solve(&robot, &[0.0; N], 0.0).unwrap();
        let v: f64 = a.iter().zip(qdot).map(|(p, q)| p * q).sum();
        let mid = 0.5 * (lb + ub);
        // The damping ε‖qdot‖² pulls a hair toward zero: ε·mid/(‖a‖² + ε).
        assert!(
            (v - mid).abs() <= 1e-5 * (1.0 + mid.abs()),
            "[{lb}, {ub}]: a·qdot = {v}, not {mid}"
        );
    }
}

/// Joint limits shrunk past the middle of the range: soft, the damper drives each joint to
/// the centre of its range; hard, the solve names the task.
#[test]
fn joint_limits_without_room_drive_to_the_centre_when_soft() {
    let robot = Planar::new(N, 0.3);
    let limits = robot.limits().clone();
    let wide = limits
        .q_min
        .iter()
        .zip(&limits.q_max)
        .map(|(l, u)| u - l)
        .fold(0.0f64, f64::max);
    let margin = wide; // more than half of every range
    let gain = 2.0;
    let q = vec![0.3; N];
    let mut s = HierarchicalSolver::new();
    s.add_task(
        1,
        Box::new(JointPositionLimits::new(&robot, margin, gain).unwrap()),
    );
    let qdot = s.solve(&robot, &q, 0.0).unwrap();
    for i in 0..N {
        let centre = 0.5 * (limits.q_min[i] + limits.q_max[i]);
        let want = gain * (centre - q[i]);
        assert!(
            (qdot[i] - want).abs() < 1e-5 * (1.0 + want.abs()),
            "joint {i}: {} vs {want}",
            qdot[i]
        );
    }
    let mut h = HierarchicalSolver::new();
    h.add_hard_task(
        2,
        Box::new(JointPositionLimits::new(&robot, margin, gain).unwrap()),
    );
    match h.solve(&robot, &q, 0.0) {
        Err(SolveError::CrossedBounds { task, level, .. }) => {
            assert_eq!(&*task, "joint_position_limits");
            assert_eq!(level, 2);
        }
        other => panic!(
            "expected CrossedBounds, got {:?}",
            other.map(<[f64]>::to_vec)
        ),
    }
}

/// In a stack document: a soft linear task may cross its bounds and solves; a hard one is
/// refused when the document is read, at the bound's path, naming the level.
#[test]
fn stack_documents_accept_soft_and_refuse_hard_crossed_bounds() {
    let doc = |hard: bool| {
        format!(
            r#"{{"ee": "tcp", "levels": [
                {{"tasks": [{{"type": "linear", "A": [[1,0,0,0,0,0,0]], "lb": [3], "ub": [-3], "hard": {hard}}}]}}
            ]}}"#
        )
    };
    let soft = StackSpec::parse(&doc(false)).unwrap();
    let robot = Planar::new(N, 0.3);
    let mut s = HierarchicalSolver::new();
    for (k, lv) in soft.levels.iter().enumerate() {
        for t in &lv.tasks {
            s.add_task(k as u32 + 1, t.build(&robot, "tip").unwrap());
        }
    }
    let qdot = s.solve(&robot, &[0.0; N], 0.0).unwrap();
    assert!(
        qdot[0].abs() < 1e-9,
        "the middle of [3, −3] is 0, got {}",
        qdot[0]
    );
    let e = StackSpec::parse(&doc(true)).unwrap_err().to_string();
    assert!(
        e.contains("levels[0].tasks[0].lb[0]") && e.contains("level 1"),
        "{e}"
    );
}
