//! `solve_known`: what the caller knows of a QP changes the work, never the answer.

use proptest::prelude::*;

use super::*;

/// A QP with a diagonal (or, with `dense_h`, a full) `H` and rows of which some have few
/// nonzeros (limits, slack columns) and some many, feasible at a known point:
/// (n, H, g, C, l, u).
type Qp = (usize, Vec<f64>, Vec<f64>, Vec<f64>, Vec<f64>, Vec<f64>);

fn qp_strategy(dense_h: bool) -> impl Strategy<Value = Qp> {
    (2usize..40, 0usize..50).prop_flat_map(move |(n, m)| {
        (
            Just(n),
            prop::collection::vec(0.1f64..3.0, n),
            prop::collection::vec(-1.0f64..1.0, n * n),
            prop::collection::vec(-2.0f64..2.0, n),
            prop::collection::vec(
                (
                    prop::collection::vec(-1.0f64..1.0, n),
                    0usize..4,
                    any::<u64>(),
                ),
                m,
            ),
            prop::collection::vec(-0.5f64..0.5, n),
            prop::collection::vec((0u8..4, 0.0f64..0.5, 0.0f64..0.5), m),
        )
            .prop_map(move |(n, diag, mm, g, rows, x0, kinds)| {
                let mut h = vec![0.0; n * n];
                for i in 0..n {
                    h[i * n + i] = diag[i];
                    if dense_h {
                        for j in 0..n {
                            h[i * n + j] +=
                                (0..n).map(|k| mm[i * n + k] * mm[j * n + k]).sum::<f64>()
                                    / n as f64;
                        }
                    }
                }
                let mut c = Vec::with_capacity(m * n);
                for (row, shape, seed) in &rows {
                    // 0: one nonzero, 1: a few, 2: about half, 3: all.
                    let keep = match shape {
                        0 => 1,
                        1 => 1 + (seed % 3) as usize,
                        2 => n.div_ceil(2),
                        _ => n,
                    };
                    let start = (seed % n as u64) as usize;
                    for (j, v) in row.iter().enumerate() {
                        let on = (j + n - start) % n < keep;
                        c.push(if on { *v } else { 0.0 });
                    }
                }
                let (l, u) = bounds_around(n, &c, &x0, &kinds);
                (n, h, g, c, l, u)
            })
    })
}

/// Bounds on each row of `c` (`n` columns) that `x0` meets, by kind: 0 an equality at
/// `c·x0`, 1 an upper bound `a` above it, 2 a lower bound `a` below it, 3 both (`a` below,
/// `b` above). Shared with the property tests against Clarabel.
pub(super) fn bounds_around(
    n: usize,
    c: &[f64],
    x0: &[f64],
    kinds: &[(u8, f64, f64)],
) -> (Vec<f64>, Vec<f64>) {
    let (mut l, mut u) = (Vec::new(), Vec::new());
    for (i, &(kind, a, b)) in kinds.iter().enumerate() {
        let v: f64 = (0..n).map(|k| c[i * n + k] * x0[k]).sum();
        let (lo, hi) = match kind {
            0 => (v, v),
            1 => (f64::NEG_INFINITY, v + a),
            2 => (v - a, f64::INFINITY),
            _ => (v - a, v + b),
        };
        l.push(lo);
        u.push(hi);
    }
    (l, u)
}

/// The true counts and columns of `c`'s rows, with the rows `unknown` picks (bit `i % 64`)
/// left to the backend.
fn truth(n: usize, c: &[f64], unknown: u64) -> (Vec<u32>, Vec<u32>) {
    let (mut counts, mut cols) = (Vec::new(), Vec::new());
    for (i, row) in c.chunks_exact(n).enumerate() {
        if unknown >> (i % 64) & 1 == 1 {
            counts.push(u32::MAX);
            continue;
        }
        let nz: Vec<u32> = (0..n as u32).filter(|&j| row[j as usize] != 0.0).collect();
        counts.push(nz.len() as u32);
        cols.extend(nz);
    }
    (counts, cols)
}

fn bits(x: &[f64]) -> Vec<u64> {
    x.iter().map(|v| v.to_bits()).collect()
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(200))]

    /// The law: with promises that hold, `solve_known` gives `solve_hinted`'s result bit for
    /// bit (the same x, iterations and active rows, or the same error), whichever rows'
    /// counts are given and whether `H` is said to be diagonal.
    #[test]
    fn true_promises_keep_the_answer_bit_for_bit(
        (n, h, g, c, l, u) in qp_strategy(false),
        unknown in any::<u64>(),
        say_diagonal in any::<bool>(),
    ) {
        let qp = QpProblem { n, h: &h, g: &g, c: &c, l: &l, u: &u };
        let (counts, cols) = truth(n, &c, unknown);
        let known = QpKnown {
            c_finite: true,
            h_diagonal: say_diagonal,
            row_nonzeros: &counts,
            nonzero_columns: &cols,
        };
        let (mut x0, mut x1) = (vec![0.0; n], vec![0.0; n]);
        let plain = ActiveSetBackend::default().solve_hinted(&qp, &mut x0, &[]);
        let told = ActiveSetBackend::default().solve_known(&qp, &known, &mut x1, &[]);
        prop_assert_eq!(&plain, &told);
        prop_assert_eq!(bits(&x0), bits(&x1));
    }

    /// The same law for a full `H` (nothing said of it), where the rows' counts alone are
    /// given.
    #[test]
    fn true_counts_keep_the_answer_with_a_full_h(
        (n, h, g, c, l, u) in qp_strategy(true),
        unknown in any::<u64>(),
    ) {
        let qp = QpProblem { n, h: &h, g: &g, c: &c, l: &l, u: &u };
        let (counts, cols) = truth(n, &c, unknown);
        let known = QpKnown {
            c_finite: true,
            h_diagonal: false,
            row_nonzeros: &counts,
            nonzero_columns: &cols,
        };
        let (mut x0, mut x1) = (vec![0.0; n], vec![0.0; n]);
        let mut backend = ActiveSetBackend::default();
        let plain = backend.solve_hinted(&qp, &mut x0, &[]);
        // The same backend again: nothing from the last solve leaks into this one.
        let told = backend.solve_known(&qp, &known, &mut x1, &[]);
        prop_assert_eq!(&plain, &told);
        prop_assert_eq!(bits(&x0), bits(&x1));
    }

    /// Promises that do not hold (counts too low or too high, columns shuffled) may change
    /// the answer but never panic: the backend answers or reports an error.
    #[test]
    fn broken_promises_do_not_panic(
        (n, h, g, c, l, u) in qp_strategy(false),
        shift in 0u32..3,
        col in any::<u32>(),
    ) {
        let qp = QpProblem { n, h: &h, g: &g, c: &c, l: &l, u: &u };
        let (mut counts, mut cols) = truth(n, &c, 0);
        for k in &mut counts {
            *k = match shift {
                0 => k.saturating_sub(1),
                1 => *k + 1,
                _ => *k,
            };
        }
        if let Some(first) = cols.first_mut() {
            *first = col % (2 * n as u32);
        }
        let known = QpKnown {
            c_finite: true,
            h_diagonal: true,
            row_nonzeros: &counts,
            nonzero_columns: &cols,
        };
        let mut x = vec![0.0; n];
        let _ = ActiveSetBackend::default().solve_known(&qp, &known, &mut x, &[]);
    }
}

#[test]
fn malformed_facts_are_named() {
    // x₀ ≤ 0.5, x₁ ≥ −1 on min ½‖x‖² − x₀ − x₁.
    let (h, g) = ([1.0, 0.0, 0.0, 1.0], [-1.0, -1.0]);
    let (c, l, u) = (
        [1.0, 0.0, 0.0, 1.0],
        [f64::NEG_INFINITY, -1.0],
        [0.5, f64::INFINITY],
    );
    let qp = QpProblem {
        n: 2,
        h: &h,
        g: &g,
        c: &c,
        l: &l,
        u: &u,
    };
    let solve = |counts: &[u32], cols: &[u32]| {
        let known = QpKnown {
            c_finite: true,
            h_diagonal: true,
            row_nonzeros: counts,
            nonzero_columns: cols,
        };
        let mut x = [0.0; 2];
        ActiveSetBackend::default()
            .solve_known(&qp, &known, &mut x, &[])
            .map(|_| x)
    };
    let wrong = |what| Err(QpError::InvalidInput(what));
    assert_eq!(solve(&[1], &[0]), wrong("row_nonzeros has the wrong size"));
    assert_eq!(solve(&[1, 1], &[0]), wrong("nonzero_columns is too short"));
    // n = 2: a quarter of it is below one, so no row is sparse and columns are not read.
    let x = solve(&[1, 1], &[0, 1]).expect("an answer");
    assert!((x[0] - 0.5).abs() < 1e-12 && (x[1] - 1.0).abs() < 1e-12);
    // Eight variables: rows of one nonzero are sparse, and a column past the last is named.
    let n = 8;
    let mut h8 = vec![0.0; n * n];
    for i in 0..n {
        h8[i * n + i] = 1.0;
    }
    let mut c8 = vec![0.0; n];
    c8[3] = 1.0;
    let qp8 = QpProblem {
        n,
        h: &h8,
        g: &[-1.0; 8],
        c: &c8,
        l: &[f64::NEG_INFINITY],
        u: &[0.5],
    };
    let mut x = vec![0.0; n];
    let at = |col: u32, x: &mut [f64]| {
        let known = QpKnown {
            c_finite: true,
            h_diagonal: true,
            row_nonzeros: &[1],
            nonzero_columns: &[col],
        };
        ActiveSetBackend::default().solve_known(&qp8, &known, x, &[])
    };
    assert_eq!(
        at(8, &mut x),
        Err(QpError::InvalidInput("a nonzero column is out of range"))
    );
    at(3, &mut x).expect("an answer");
    assert!((x[3] - 0.5).abs() < 1e-12 && (x[0] - 1.0).abs() < 1e-12);
    // A diagonal H said to be diagonal still has its entries checked.
    h8[9] = f64::NAN;
    let qp8 = QpProblem {
        n,
        h: &h8,
        g: &[-1.0; 8],
        c: &c8,
        l: &[f64::NEG_INFINITY],
        u: &[0.5],
    };
    let known = QpKnown {
        c_finite: true,
        h_diagonal: true,
        ..QpKnown::default()
    };
    assert_eq!(
        ActiveSetBackend::default().solve_known(&qp8, &known, &mut x, &[]),
        Err(crate::qp::NOT_FINITE)
    );
}
