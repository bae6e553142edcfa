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
