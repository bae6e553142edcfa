//! Consistent equalities whose rows differ in scale by up to 16 orders of magnitude
//! (`‖a‖` from 1e-8 to 1e8) in one level.
//!
//! The law: the level's answer minimises its objective `½‖A·qdot − b‖² + ½ε‖qdot‖²`: at the
//! solver's qdot after that level, the objective is no larger than at the exact minimiser
//! `(AᵀA + εI)⁻¹Aᵀb`, computed here independently from the SVD of `A` (which never forms
//! `AᵀA`, whose rounding is what broke the solver: "H is not positive definite" on 102 of 200
//! such stacks before the slack form for badly scaled equalities). Every stack solves, and the
//! levels below it solve too.
#![allow(clippy::unwrap_used)] // a failed unwrap is a failed test

use nalgebra::{DMatrix, DVector};
use proptest::prelude::*;
use sot_core::HierarchicalSolver;
use sot_core::tasks::LinearTask;
use sot_planar::Planar;

const N: usize = 7;
const EPS: f64 = 1e-6; // the solver's default ε

fn eye() -> Vec<f64> {
    let mut a = vec![0.0; N * N];
    for i in 0..N {
        a[i * N + i] = 1.0;
    }
    a
}

/// `(AᵀA + εI)⁻¹Aᵀb` from the SVD `A = UΣVᵀ`: `Σ σ/(σ² + ε)·(uᵢᵀb)·vᵢ`.
fn damped_minimiser(a: &DMatrix<f64>, b: &DVector<f64>) -> DVector<f64> {
    let svd = a.clone().svd(true, true);
    let (u, vt) = (svd.u.as_ref().unwrap(), svd.v_t.as_ref().unwrap());
    let mut x = DVector::zeros(a.ncols());
    for (i, s) in svd.singular_values.iter().enumerate() {
        x += vt.row(i).transpose() * (u.column(i).dot(b) * s / (s * s + EPS));
    }
    x
}

fn objective(a: &DMatrix<f64>, b: &DVector<f64>, x: &DVector<f64>) -> f64 {
    0.5 * (a * x - b).norm_squared() + 0.5 * EPS * x.norm_squared()
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(400))]

    #[test]
    fn badly_scaled_consistent_equalities_are_minimised(
        rows in prop::collection::vec((prop::collection::vec(-1.0f64..1.0, N), -8.0f64..8.0), 1..11),
        x0 in prop::collection::vec(-0.5f64..0.5, N),
        goal in prop::collection::vec(-0.5f64..0.5, N),
    ) {
        let m = rows.len();
        let mut a = Vec::with_capacity(m * N);
        let mut b = Vec::with_capacity(m);
        for (dir, exp) in &rows {
            let s = 10f64.powf(*exp);
            let row: Vec<f64> = dir.iter().map(|v| v * s).collect();
            b.push(row.iter().zip(&x0).map(|(p, q)| p * q).sum::<f64>());
            a.extend(row);
        }
        let robot = Planar::new(N, 0.3);
        let mut s = HierarchicalSolver::new();
        // A hard box at level 1, wide enough not to bind at the minimiser (checked below).
        s.add_hard_task(1, Box::new(LinearTask::new("box", N, eye(), vec![-4.0; N], vec![4.0; N]).unwrap()));
        s.add_task(2, Box::new(LinearTask::new("scaled", N, a.clone(), b.clone(), b.clone()).unwrap()));
        s.add_task(3, Box::new(LinearTask::new("goal", N, eye(), goal.clone(), goal).unwrap()));
        let solved = s.solve(&robot, &[0.0; N], 0.0).map(|_| ()).map_err(|e| e.to_string());
        prop_assert!(solved.is_ok(), "{:?}", solved);
        let am = DMatrix::from_row_slice(m, N, &a);
        let bm = DVector::from_vec(b);
        let x_ref = damped_minimiser(&am, &bm);
        prop_assume!(x_ref.amax() < 3.9);
        let at_level_2 = DVector::from_column_slice(s.levels().nth(1).unwrap().qdot);
        let (f, f_ref) = (objective(&am, &bm, &at_level_2), objective(&am, &bm, &x_ref));
        prop_assert!(f <= f_ref * (1.0 + 1e-9) + 1e-15,
            "level 2's objective {:e} > the minimum {:e} (qdot {:?}, minimiser {:?})",
            f, f_ref, at_level_2.as_slice(), x_ref.as_slice());
    }
}
