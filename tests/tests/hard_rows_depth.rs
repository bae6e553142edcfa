//! A hard row is kept at every depth: with 1 to 8 levels below it pulling against it, it is
//! met to 1e-9 relative to the row's size, whatever that size (rows scaled by 1e−6 … 1e6).
#![allow(clippy::unwrap_used)] // a failed unwrap is a failed test

use proptest::prelude::*;
use sot_core::HierarchicalSolver;
use sot_core::tasks::LinearTask;
use sot_planar::Planar;

const N: usize = 7;

proptest! {
    #![proptest_config(ProptestConfig::with_cases(200))]

    #[test]
    fn hard_rows_hold_to_1e_9_relative_at_every_depth(
        levels in 1usize..=8,
        rows in prop::collection::vec(
            (prop::array::uniform7(-1.0f64..1.0), -6i32..=6, -0.5f64..0.5), 1..4),
        pulls in prop::collection::vec(prop::array::uniform7(-3.0f64..3.0), 8),
    ) {
        let robot = Planar::new(N, 0.3);
        let mut solver = HierarchicalSolver::new();
        let (mut a, mut ub) = (Vec::new(), Vec::new());
        for (dir, exp, b) in &rows {
            let s = 10f64.powi(*exp);
            a.extend(dir.iter().map(|v| v * s));
            ub.push(b * s);
        }
        let m = rows.len();
        solver.add_hard_task(1, Box::new(
            LinearTask::new("hard", N, a.clone(), vec![f64::NEG_INFINITY; m], ub.clone()).unwrap()));
        // Each lower level asks for a velocity that the hard rows forbid, in part.
        for (k, pull) in pulls.iter().take(levels).enumerate() {
            let mut eye = vec![0.0; N * N];
            for i in 0..N {
                eye[i * N + i] = 1.0;
            }
            solver.add_task(2 + k as u32, Box::new(
                LinearTask::new(format!("pull {k}"), N, eye, pull.to_vec(), pull.to_vec()).unwrap()));
        }
        let qdot = match solver.solve(&robot, &[0.1; N], 0.0) {
            Ok(q) => q.to_vec(),
            // A hard set that is empty is a fair error; these rows pass through qdot = 0
            // only when every bound is ≥ 0, so check that case must solve.
            Err(e) => {
                prop_assert!(ub.iter().any(|b| *b < 0.0), "{e}");
                return Ok(());
            }
        };
        for (i, b) in ub.iter().enumerate() {
            let row = &a[i * N..(i + 1) * N];
            let v: f64 = row.iter().zip(&qdot).map(|(x, y)| x * y).sum();
            let norm = row.iter().map(|x| x * x).sum::<f64>().sqrt();
            prop_assert!(
                v - b <= 1.01e-9 * norm,
                "levels {levels}, row {i}: misses by {:e} of its size", (v - b) / norm
            );
        }
    }
}

/// The drift by depth, printed: the worst miss of the rows above (relative to each row's
/// size, and absolute) over seeded stacks with 1 to 8 levels below, as hard rows and, for comparison, as
/// soft rows under the default freeze rule (the rule hard rows followed before they were
/// kept to 1e-9). The hard rows must hold at every depth.
#[test]
fn hard_row_drift_by_depth() {
    let robot = Planar::new(N, 0.3);
    let mut state = 0x2545_F491_4F6C_DD1Du64;
    let mut unit = move || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        (state >> 11) as f64 / (1u64 << 53) as f64
    };
    for levels in 1..=8usize {
        let (mut worst_hard, mut worst_soft) = (0.0f64, 0.0f64);
        let (mut abs_hard, mut abs_soft) = (0.0f64, 0.0f64);
        for _ in 0..100 {
            let m = 1 + (unit() * 3.0) as usize;
            let (mut a, mut ub) = (Vec::new(), Vec::new());
            for _ in 0..m {
                let s = 10f64.powi((unit() * 13.0) as i32 - 6);
                a.extend((0..N).map(|_| (2.0 * unit() - 1.0) * s));
                // Through or beside qdot = 0, so the set is never empty.
                ub.push(unit() * 0.5 * s);
            }
            let pulls: Vec<Vec<f64>> = (0..levels)
                .map(|_| (0..N).map(|_| 6.0 * unit() - 3.0).collect())
                .collect();
            for hard in [true, false] {
                let mut solver = HierarchicalSolver::new();
                let task = Box::new(
                    LinearTask::new("rows", N, a.clone(), vec![f64::NEG_INFINITY; m], ub.clone())
                        .unwrap(),
                );
                if hard {
                    solver.add_hard_task(1, task);
                } else {
                    solver.add_task(1, task);
                }
                for (k, pull) in pulls.iter().enumerate() {
                    let mut eye = vec![0.0; N * N];
                    for i in 0..N {
                        eye[i * N + i] = 1.0;
                    }
                    solver.add_task(
                        2 + k as u32,
                        Box::new(
                            LinearTask::new(
                                format!("pull {k}"),
                                N,
                                eye,
                                pull.clone(),
                                pull.clone(),
                            )
                            .unwrap(),
                        ),
                    );
                }
                let qdot = solver.solve(&robot, &[0.1; N], 0.0).unwrap().to_vec();
                for (i, b) in ub.iter().enumerate() {
                    let row = &a[i * N..(i + 1) * N];
                    let v: f64 = row.iter().zip(&qdot).map(|(x, y)| x * y).sum();
                    let norm = row.iter().map(|x| x * x).sum::<f64>().sqrt();
                    let miss = (v - b) / norm;
                    if hard {
                        worst_hard = worst_hard.max(miss);
                        abs_hard = abs_hard.max(v - b);
                    } else {
                        worst_soft = worst_soft.max(miss);
                        abs_soft = abs_soft.max(v - b);
                    }
                }
            }
        }
        println!(
            "{levels} levels below: hard rows miss by at most {worst_hard:.2e} of their size \
             ({abs_hard:.2e} absolute); as soft rows {worst_soft:.2e} ({abs_soft:.2e})"
        );
        assert!(worst_hard <= 1.01e-9, "{levels} levels: {worst_hard:e}");
    }
}
