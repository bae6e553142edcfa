//! The thin form for a diagonal `H` against the full factorisation: the same dual steps in
//! exact arithmetic, so the same outcome and, to rounding, the same point.

use proptest::prelude::*;

use super::*;

/// A QP with diagonal `H` (a posture's weights, slacks' ones) and rows of the kinds a cascade
/// gives it: dense rows (a Jacobian's), unit rows (joint limits), equalities, and rows nearly
/// parallel to another (`δ` apart), all met by a known point so that a solution exists.
/// (n, H, g, C, l, u).
type Qp = (usize, Vec<f64>, Vec<f64>, Vec<f64>, Vec<f64>, Vec<f64>);

fn diagonal_qp() -> impl Strategy<Value = Qp> {
    (2usize..40, 0usize..50).prop_flat_map(|(n, m)| {
        (
            Just(n),
            prop::collection::vec(1e-6f64..10.0, n),
            prop::collection::vec(-2.0f64..2.0, n),
            prop::collection::vec(-1.0f64..1.0, m * n),
            prop::collection::vec(-0.5f64..0.5, n),
            prop::collection::vec(
                (0u8..8, 0.0f64..0.5, 0.0f64..0.5, 0usize..64, -12i32..-5),
                m,
            ),
        )
            .prop_map(|(n, hd, g, mut c, x0, kinds)| {
                let mut h = vec![0.0; n * n];
                for i in 0..n {
                    h[i * n + i] = hd[i];
                }
                let m = kinds.len();
                let (mut l, mut u) = (Vec::new(), Vec::new());
                for (i, &(kind, a, b, pick, e)) in kinds.iter().enumerate() {
                    match kind {
                        // A unit row, as a joint's limit.
                        4 | 5 => {
                            let j = pick % n;
                            for (k, v) in c[i * n..(i + 1) * n].iter_mut().enumerate() {
                                *v = if k == j { 1.0 } else { 0.0 };
                            }
                        }
                        // Nearly parallel to an earlier row.
                        6 if i > 0 => {
                            let src = pick % i;
                            let d = 10f64.powi(e);
                            for k in 0..n {
                                c[i * n + k] = c[src * n + k] + if k == pick % n { d } else { 0.0 };
                            }
                        }
                        _ => {}
                    }
                    let v: f64 = (0..n).map(|k| c[i * n + k] * x0[k]).sum();
                    let (lo, hi) = match kind % 4 {
                        0 if i % 3 == 0 => (v, v),
                        1 => (f64::NEG_INFINITY, v + a),
                        2 => (v - a, f64::INFINITY),
                        _ => (v - a, v + b),
                    };
                    l.push(lo);
                    u.push(hi);
                }
                debug_assert_eq!(l.len(), m);
                (n, h, g, c, l, u)
            })
    })
}

fn solve_with(thin: bool, qp: &QpProblem<'_>) -> (Result<QpInfo, QpError>, Vec<f64>) {
    let settings = ActiveSetSettings {
        thin_diagonal: thin,
        cross_check: false,
        ..ActiveSetSettings::default()
    };
    let mut x = vec![0.0; qp.n];
    let r = ActiveSetBackend::new(settings).solve(qp, &mut x);
    (r, x)
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(600))]

    /// Law: the thin form solves what the full factorisation solves, with the same number of
    /// active rows, and their points agree to rounding (scaled by the problem's size).
    #[test]
    fn the_thin_form_is_the_full_factorisation((n, h, g, c, l, u) in diagonal_qp()) {
        let qp = QpProblem { n, h: &h, g: &g, c: &c, l: &l, u: &u };
        let (rf, xf) = solve_with(false, &qp);
        let (rt, xt) = solve_with(true, &qp);
        match (&rf, &rt) {
            (Ok(a), Ok(b)) => {
                let scale = 1.0 + xf.iter().fold(0.0f64, |m, v| m.max(v.abs()));
                for (a, b) in xf.iter().zip(&xt) {
                    prop_assert!((a - b).abs() <= 1e-7 * scale, "full {:?}\nthin {:?}", xf, xt);
                }
                // Near-parallel rows may enter or settle on either side of a tolerance;
                // the point above is what must not move.
                prop_assert!(a.active.abs_diff(b.active) <= 1, "{a:?} vs {b:?}");
            }
            // Both met every row (feasible by construction) or both gave up the same way.
            _ => prop_assert_eq!(
                std::mem::discriminant(&rf.clone().map(|_| ())),
                std::mem::discriminant(&rt.clone().map(|_| ())),
                "full {:?}, thin {:?}", rf, rt
            ),
        }
    }
}

/// The thin form is taken only for a diagonal `H`, and then it is exact on a problem whose
/// answer is known: min ½Σ dᵢxᵢ² − Σ xᵢ s.t. Σ xᵢ = 1, x₀ ≤ 0.1.
#[test]
fn the_thin_form_solves_a_known_problem() {
    let n = 6;
    let d = [1.0, 2.0, 4.0, 0.5, 1.0, 8.0];
    let mut h = vec![0.0; n * n];
    for i in 0..n {
        h[i * n + i] = d[i];
    }
    let g = vec![-1.0; n];
    let mut c = vec![1.0; n];
    c.extend([1.0, 0.0, 0.0, 0.0, 0.0, 0.0]);
    let (l, u) = ([1.0, f64::NEG_INFINITY], [1.0, 0.1]);
    let qp = QpProblem {
        n,
        h: &h,
        g: &g,
        c: &c,
        l: &l,
        u: &u,
    };
    let (r, x) = solve_with(true, &qp);
    assert!(r.is_ok(), "{r:?}");
    // x₀ = 0.1 active; the rest: dᵢxᵢ − 1 + λ = 0 with Σ_{i>0} xᵢ = 0.9.
    let inv: f64 = d[1..].iter().map(|v| 1.0 / v).sum();
    let lambda = (inv - 0.9) / inv;
    assert!((x[0] - 0.1).abs() < 1e-14, "{x:?}");
    for i in 1..n {
        assert!((x[i] - (1.0 - lambda) / d[i]).abs() < 1e-14, "{x:?}");
    }
}
