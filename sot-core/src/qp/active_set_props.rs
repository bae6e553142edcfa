//! Property tests of the active-set backend against Clarabel.

use proptest::prelude::*;

use super::*;
use crate::qp::ClarabelBackend;

/// A strictly convex QP with a known feasible point, so a solution always exists.
/// (n, H, g, C, l, u).
type Qp = (usize, Vec<f64>, Vec<f64>, Vec<f64>, Vec<f64>, Vec<f64>);

fn qp_strategy() -> impl Strategy<Value = Qp> {
    (2usize..8, 0usize..12).prop_flat_map(|(n, m)| {
        (
            Just(n),
            prop::collection::vec(-1.0f64..1.0, n * n),
            prop::collection::vec(-2.0f64..2.0, n),
            prop::collection::vec(-1.0f64..1.0, m * n),
            prop::collection::vec(-0.5f64..0.5, n),
            prop::collection::vec((0u8..4, 0.0f64..0.5, 0.0f64..0.5), m),
        )
            .prop_map(|(n, mm, g, c, x0, kinds)| {
                // H = M·Mᵀ + I.
                let mut h = vec![0.0; n * n];
                for i in 0..n {
                    for j in 0..n {
                        h[i * n + j] = (0..n).map(|k| mm[i * n + k] * mm[j * n + k]).sum::<f64>()
                            + if i == j { 1.0 } else { 0.0 };
                    }
                }
                let (l, u) = super::known::bounds_around(n, &c, &x0, &kinds);
                (n, h, g, c, l, u)
            })
    })
}

fn objective(h: &[f64], g: &[f64], x: &[f64]) -> f64 {
    let n = x.len();
    let mut f = 0.0;
    for i in 0..n {
        f += g[i] * x[i];
        for j in 0..n {
            f += 0.5 * x[i] * h[i * n + j] * x[j];
        }
    }
    f
}

proptest! {
    /// The native solution is feasible, and no worse than Clarabel's verified optimum.
    #[test]
    fn native_agrees_with_clarabel((n, h, g, c, l, u) in qp_strategy()) {
        let qp = QpProblem { n, h: &h, g: &g, c: &c, l: &l, u: &u };
        let mut xn = vec![0.0; n];
        ActiveSetBackend::default().solve(&qp, &mut xn).expect("feasible by construction");
        for i in 0..qp.m() {
            let v: f64 = qp.row(i).iter().zip(&xn).map(|(a, b)| a * b).sum();
            prop_assert!(v >= l[i] - 1e-9 && v <= u[i] + 1e-9, "row {} = {} not in [{}, {}]", i, v, l[i], u[i]);
        }
        let mut xc = vec![0.0; n];
        if ClarabelBackend::default().solve(&qp, &mut xc).is_ok() {
            let (fnat, fcla) = (objective(&h, &g, &xn), objective(&h, &g, &xc));
            prop_assert!(fnat <= fcla + 1e-7 * (1.0 + fcla.abs()), "native {} vs clarabel {}", fnat, fcla);
            for (a, b) in xn.iter().zip(&xc) {
                prop_assert!((a - b).abs() < 1e-4, "x {:?} vs {:?}", xn, xc);
            }
        }
    }
}
