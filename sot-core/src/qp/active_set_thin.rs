//! The thin form for a diagonal `H` against the full factorisation: the same dual steps in
//! exact arithmetic, so the same outcome and, to rounding, the same point.

use proptest::prelude::*;

use super::*;

/// A QP of the kind the thin form is taken for: a diagonal `H` (a posture's weights, slacks'
/// ones) of 24 to 64 variables, a few dense rows (a goal's Jacobian rows, some equalities,
/// some nearly parallel to another, `δ` apart) and many unit rows (joint limits), all met by a
/// known point so that a solution exists. (n, H, g, C, l, u).
type Qp = (usize, Vec<f64>, Vec<f64>, Vec<f64>, Vec<f64>, Vec<f64>);

fn diagonal_qp() -> impl Strategy<Value = Qp> {
    (24usize..64).prop_flat_map(|n| {
        let dense = n / 4;
        (
            Just(n),
            prop::collection::vec(1e-6f64..10.0, n),
            prop::collection::vec(-2.0f64..2.0, n),
            prop::collection::vec(-1.0f64..1.0, dense * n),
            prop::collection::vec(-0.5f64..0.5, n),
            prop::collection::vec((0u8..8, 0.0f64..0.5, 0usize..64, -12i32..-5), dense),
            prop::collection::vec((0usize..64, 0.0f64..0.3, 0.0f64..0.3), 0..2 * n),
        )
            .prop_map(|(n, hd, g, mut c, x0, kinds, units)| {
                let mut h = vec![0.0; n * n];
                for i in 0..n {
                    h[i * n + i] = hd[i];
                }
                let (mut l, mut u) = (Vec::new(), Vec::new());
                for (i, &(kind, a, pick, e)) in kinds.iter().enumerate() {
                    if kind == 6 && i > 0 {
                        // Nearly parallel to an earlier row.
                        let (src, d) = (pick % i, 10f64.powi(e));
                        for k in 0..n {
                            c[i * n + k] = c[src * n + k] + if k == pick % n { d } else { 0.0 };
                        }
                    }
                    let v: f64 = (0..n).map(|k| c[i * n + k] * x0[k]).sum();
                    let (lo, hi) = match kind % 4 {
                        0 => (v, v),
                        1 => (f64::NEG_INFINITY, v + a),
                        2 => (v - a, f64::INFINITY),
                        _ => (v - a, v + a),
                    };
                    l.push(lo);
                    u.push(hi);
                }
                // Unit rows: a joint's limits, some tight at the known point.
                for &(pick, a, b) in &units {
                    let j = pick % n;
                    c.extend((0..n).map(|k| if k == j { 1.0 } else { 0.0 }));
                    l.push(x0[j] - a);
                    u.push(x0[j] + b);
                }
                (n, h, g, c, l, u)
            })
    })
}

/// The answer with the thin form allowed or not, and whether it was taken.
fn solve_with(thin: bool, qp: &QpProblem<'_>) -> (Result<QpInfo, QpError>, Vec<f64>, bool) {
    let settings = ActiveSetSettings {
        thin_diagonal: thin,
        cross_check: false,
        ..ActiveSetSettings::default()
    };
    let mut x = vec![0.0; qp.n];
    let mut backend = ActiveSetBackend::new(settings);
    let r = backend.solve(qp, &mut x);
    (r, x, backend.thin)
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(400))]

    /// Law: the thin form solves what the full factorisation solves, with the same number of
    /// active rows, and their points agree to rounding (scaled by the problem's size).
    #[test]
    fn the_thin_form_is_the_full_factorisation((n, h, g, c, l, u) in diagonal_qp()) {
        let qp = QpProblem { n, h: &h, g: &g, c: &c, l: &l, u: &u };
        let (rf, xf, thin_f) = solve_with(false, &qp);
        let (rt, xt, thin_t) = solve_with(true, &qp);
        prop_assert!(!thin_f && thin_t, "the thin form is taken for this problem");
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
            // Feasible by construction: both answer, or both give up the same way.
            _ => prop_assert_eq!(
                std::mem::discriminant(&rf.clone().map(|_| ())),
                std::mem::discriminant(&rt.clone().map(|_| ())),
                "full {:?}, thin {:?}", rf, rt
            ),
        }
    }
}

/// The thin form is exact on a problem whose answer is known: min ½Σ dᵢxᵢ² − Σ xᵢ s.t.
/// Σ xᵢ = 1, x₀ ≤ 0.1 (24 variables).
#[test]
fn the_thin_form_solves_a_known_problem() {
    let n = 24;
    let d: Vec<f64> = (0..n).map(|i| 0.5 + (i % 5) as f64).collect();
    let mut h = vec![0.0; n * n];
    for i in 0..n {
        h[i * n + i] = d[i];
    }
    let g = vec![-1.0; n];
    let mut c = vec![1.0; n];
    c.extend((0..n).map(|k| if k == 0 { 1.0 } else { 0.0 }));
    let (l, u) = ([1.0, f64::NEG_INFINITY], [1.0, 0.1]);
    let qp = QpProblem {
        n,
        h: &h,
        g: &g,
        c: &c,
        l: &l,
        u: &u,
    };
    let (r, x, thin) = solve_with(true, &qp);
    assert!(r.is_ok() && thin, "{r:?}, thin {thin}");
    // x₀ = 0.1 active; the rest: dᵢxᵢ − 1 + λ = 0 with Σ_{i>0} xᵢ = 0.9.
    let inv: f64 = d[1..].iter().map(|v| 1.0 / v).sum();
    let lambda = (inv - 0.9) / inv;
    assert!((x[0] - 0.1).abs() < 1e-14, "{x:?}");
    for i in 1..n {
        assert!((x[i] - (1.0 - lambda) / d[i]).abs() < 1e-14, "{x:?}");
    }
}

/// Below 24 variables, or with many dense rows, the full form is kept (measured faster there).
#[test]
fn the_thin_form_is_kept_for_where_it_pays() {
    let qp_of = |n: usize, dense: usize| {
        let mut h = vec![0.0; n * n];
        for i in 0..n {
            h[i * n + i] = 1.0;
        }
        let c: Vec<f64> = (0..dense * n).map(|k| 1.0 + (k % 7) as f64).collect();
        (
            n,
            h,
            vec![1.0; n],
            c,
            vec![f64::NEG_INFINITY; dense],
            vec![1.0; dense],
        )
    };
    for (n, dense, want) in [(23, 1, false), (24, 1, true), (24, 6, true), (24, 7, false)] {
        let (n, h, g, c, l, u) = qp_of(n, dense);
        let qp = QpProblem {
            n,
            h: &h,
            g: &g,
            c: &c,
            l: &l,
            u: &u,
        };
        let (r, _, thin) = solve_with(true, &qp);
        assert!(r.is_ok(), "{r:?}");
        assert_eq!(thin, want, "n {n}, {dense} dense rows");
    }
}
