//! A task may keep its `A` from one cycle to the next (`TaskRows::keep_a`) instead of writing
//! it again. The laws: keeping never changes an answer (cycle for cycle, bit for bit, the
//! answers are those of the same rows written every cycle, through stack changes, `task_mut`
//! and failed cycles); and a keep is granted only while the solver holds what the task wrote.
#![allow(clippy::unwrap_used)] // a failed unwrap is a failed test

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};

use proptest::prelude::*;
use sot_core::tasks::{FramePosition, JointVelocityLimits, LinearTask, Posture};
use sot_core::{
    HierarchicalSolver, RowKind, SolveError, Task, TaskContext, TaskError, TaskId, TaskRows,
};
use sot_panda::Panda;

const N: usize = 7;

/// Constant upper-bound rows that either keep `A` when allowed or write it every cycle, and
/// can be told to write a NaN once (a failed cycle; told from outside, so not through
/// `task_mut`) or to change their rows (through `task_as_mut`). Records what each `keep_a`
/// answered.
struct Planes {
    a: Vec<f64>,
    ub: Vec<f64>,
    keep: bool,
    poison_next: Arc<AtomicBool>,
    granted: Arc<Mutex<Vec<bool>>>,
}

impl Planes {
    fn new(a: Vec<f64>, ub: Vec<f64>, keep: bool) -> Self {
        Self {
            a,
            ub,
            keep,
            poison_next: Arc::default(),
            granted: Arc::default(),
        }
    }
    fn set_rows(&mut self, a: Vec<f64>) {
        self.a = a;
    }
}

impl Task for Planes {
    fn name(&self) -> &str {
        "planes"
    }
    fn dim(&self) -> usize {
        self.ub.len()
    }
    fn row_kind(&self, _: usize) -> RowKind {
        RowKind::Upper
    }
    fn update(
        &mut self,
        _: &mut TaskContext<'_>,
        rows: &mut TaskRows<'_>,
    ) -> Result<(), TaskError> {
        if self.keep {
            let granted = rows.keep_a();
            self.granted.lock().unwrap().push(granted);
            if !granted {
                rows.a_rows_mut().copy_from_slice(&self.a);
            }
        } else {
            rows.a_rows_mut().copy_from_slice(&self.a);
        }
        if self.poison_next.swap(false, Ordering::Relaxed) {
            // Written over a kept block too: the solver must notice.
            rows.row_mut(1)[3] = f64::NAN;
        }
        rows.bounds_mut().1.copy_from_slice(&self.ub);
        Ok(())
    }
    fn error_norm(&self) -> f64 {
        0.0
    }
}

fn planes_data(seed: u64, m: usize) -> (Vec<f64>, Vec<f64>) {
    let mut state = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
    let mut next = move || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        (state >> 11) as f64 / (1u64 << 53) as f64
    };
    let a = (0..m * N).map(|_| 2.0 * next() - 1.0).collect();
    let ub = (0..m)
        .map(|i| if i % 10 == 0 { 0.0 } else { 0.2 + 0.8 * next() })
        .collect();
    (a, ub)
}

/// Limits, then the planes with a TCP goal, then a posture: the many-row paths (column form,
/// slacks eliminated, screening) are all in use.
fn solver(panda: &Panda, planes: Planes) -> (HierarchicalSolver, TaskId) {
    let mut s = HierarchicalSolver::new();
    s.add_task(1, Box::new(JointVelocityLimits::new(panda, 1.0).unwrap()));
    let id = s.add_task(2, Box::new(planes));
    s.add_task(
        2,
        Box::new(FramePosition::new(panda, "tcp", [0.55, 0.1, 0.25], 5.0).unwrap()),
    );
    s.add_task(
        3,
        Box::new(Posture::new(Panda::NEUTRAL.to_vec(), 1.0).unwrap()),
    );
    (s, id)
}

fn state(seed: u64, k: usize) -> Vec<f64> {
    let (a, _) = planes_data(seed ^ (k as u64 + 1) << 20, 1);
    Panda::NEUTRAL
        .iter()
        .zip(a)
        .map(|(c, d)| c + 0.3 * d)
        .collect()
}

/// Bit for bit, error for error.
fn same(
    a: &Result<Vec<f64>, SolveError>,
    b: &Result<Vec<f64>, SolveError>,
) -> Result<(), TestCaseError> {
    match (a, b) {
        (Ok(x), Ok(y)) => {
            let xb: Vec<u64> = x.iter().map(|v| v.to_bits()).collect();
            let yb: Vec<u64> = y.iter().map(|v| v.to_bits()).collect();
            prop_assert_eq!(xb, yb, "kept {:?} vs written {:?}", x, y);
        }
        (Err(x), Err(y)) => prop_assert_eq!(x.to_string(), y.to_string()),
        _ => prop_assert!(false, "kept {a:?} vs written {b:?}"),
    }
    Ok(())
}

#[derive(Debug, Clone)]
enum Op {
    Solve,
    /// A task added at this priority (the rows move).
    Add(u32),
    /// The last added task removed.
    Remove,
    /// `task_as_mut` on the planes, with new rows from this seed.
    NewRows(u64),
    /// The planes write a NaN at the next update.
    Poison,
}

fn op() -> impl Strategy<Value = Op> {
    prop_oneof![
        6 => Just(Op::Solve),
        1 => (1u32..5).prop_map(Op::Add),
        1 => Just(Op::Remove),
        1 => any::<u64>().prop_map(Op::NewRows),
        1 => Just(Op::Poison),
    ]
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(40))]

    /// Keeping rows never changes an answer.
    #[test]
    fn kept_rows_give_the_answers_of_written_rows(
        seed in any::<u64>(),
        m in 70usize..300,
        ops in prop::collection::vec(op(), 5..40),
    ) {
        let panda = Panda::new();
        let (a, ub) = planes_data(seed, m);
        let (kp, wp) = (Planes::new(a.clone(), ub.clone(), true), Planes::new(a, ub, false));
        let poison = [kp.poison_next.clone(), wp.poison_next.clone()];
        let (mut kept, kid) = solver(&panda, kp);
        let (mut written, wid) = solver(&panda, wp);
        let mut added: Vec<(TaskId, TaskId)> = Vec::new();
        for (k, op) in ops.iter().enumerate() {
            match op {
                Op::Solve => {
                    let q = state(seed, k);
                    let x = kept.solve(&panda, &q, 0.0).map(|v| v.to_vec());
                    let y = written.solve(&panda, &q, 0.0).map(|v| v.to_vec());
                    same(&x, &y)?;
                }
                Op::Add(p) => {
                    let (r, _) = planes_data(seed ^ k as u64, 2);
                    let make = || Box::new(LinearTask::new("extra", N, r.clone(),
                        vec![-0.3, f64::NEG_INFINITY], vec![0.3, 0.2]).unwrap());
                    added.push((kept.add_task(*p, make()), written.add_task(*p, make())));
                }
                Op::Remove => {
                    if let Some((x, y)) = added.pop() {
                        kept.remove_task(x);
                        written.remove_task(y);
                    }
                }
                Op::NewRows(s) => {
                    let (r, _) = planes_data(*s, m);
                    kept.task_as_mut::<Planes>(kid).unwrap().set_rows(r.clone());
                    written.task_as_mut::<Planes>(wid).unwrap().set_rows(r);
                }
                Op::Poison => poison.iter().for_each(|p| p.store(true, Ordering::Relaxed)),
            }
        }
        // And the last word, whatever came before.
        let q = state(seed, ops.len());
        same(&kept.solve(&panda, &q, 0.0).map(|v| v.to_vec()),
             &written.solve(&panda, &q, 0.0).map(|v| v.to_vec()))?;
    }
}

/// A keep is granted from the second cycle on, and refused after whatever could have changed
/// the rows or what the solver derived from them: a stack change, `task_mut`, a failed cycle.
#[test]
fn a_keep_is_granted_only_while_the_solver_holds_the_rows() {
    let panda = Panda::new();
    let (a, ub) = planes_data(3, 120);
    let planes = Planes::new(a.clone(), ub, true);
    let granted = planes.granted.clone();
    let poison = planes.poison_next.clone();
    let (mut s, id) = solver(&panda, planes);
    let q = Panda::NEUTRAL;
    let solve = |s: &mut HierarchicalSolver| s.solve(&panda, &q, 0.0).map(|v| v.to_vec());
    let take = || std::mem::take(&mut *granted.lock().unwrap());

    let first = solve(&mut s).unwrap();
    assert_eq!(take(), [false], "a first update must write");
    assert_eq!(solve(&mut s).unwrap(), first);
    assert_eq!(solve(&mut s).unwrap(), first);
    assert_eq!(take(), [true, true]);

    // A stack change moves rows.
    let extra = s.add_task(
        4,
        Box::new(LinearTask::new("extra", N, vec![1.0; N], vec![-1.0], vec![1.0]).unwrap()),
    );
    solve(&mut s).unwrap();
    solve(&mut s).unwrap();
    assert_eq!(take(), [false, true]);
    s.remove_task(extra);
    assert_eq!(solve(&mut s).unwrap(), first);
    assert_eq!(take(), [false]);

    // New rows through task_as_mut are used, although the task asks to keep.
    let moved: Vec<f64> = a.iter().map(|v| -v).collect();
    s.task_as_mut::<Planes>(id).unwrap().set_rows(moved.clone());
    let after = solve(&mut s).unwrap();
    assert_eq!(take(), [false]);
    let (mut fresh, _) = solver(&panda, Planes::new(moved, planes_data(3, 120).1, true));
    assert_eq!(after, fresh.solve(&panda, &q, 0.0).unwrap().to_vec());
    assert_ne!(after, first, "the new rows must matter here");

    // A NaN written over a kept block is caught, and the next update must write again.
    assert_eq!(solve(&mut s).unwrap(), after);
    assert_eq!(take(), [true]);
    poison.store(true, Ordering::Relaxed);
    let err = solve(&mut s).unwrap_err();
    assert!(matches!(err, SolveError::NonFiniteRows { .. }), "{err}");
    assert!(err.to_string().contains("planes"), "{err}");
    assert_eq!(
        take(),
        [true],
        "the keep was granted, then cancelled by the write"
    );
    assert_eq!(solve(&mut s).unwrap(), after);
    assert_eq!(
        take(),
        [false],
        "after a failed cycle the rows must be written"
    );
    assert_eq!(solve(&mut s).unwrap(), after);
    assert_eq!(take(), [true]);
}

/// Rows outside a solver (a caller's own buffers, a group's sub-tasks) cannot be kept.
#[test]
fn rows_outside_a_solver_cannot_be_kept() {
    let (mut a, mut lb, mut ub) = (vec![0.0; 4], vec![0.0; 2], vec![0.0; 2]);
    let mut rows = TaskRows::new(&mut a, &mut lb, &mut ub, 2);
    assert!(!rows.keep_a());
    assert!(!rows.sub_rows(0, 1).keep_a());
}
