//! Unit tests of the active-set backend, apart from the solver so that it reads on its own.

use super::*;

fn solve(
    n: usize,
    h: &[f64],
    g: &[f64],
    c: &[f64],
    l: &[f64],
    u: &[f64],
) -> Result<Vec<f64>, QpError> {
    let qp = QpProblem { n, h, g, c, l, u };
    let mut x = vec![0.0; n];
    ActiveSetBackend::default().solve(&qp, &mut x)?;
    Ok(x)
}

#[test]
fn box_constrained_projection() {
    // min ½‖x − (2, −3)‖² s.t. −1 ≤ x ≤ 1.
    let x = solve(
        2,
        &[1.0, 0.0, 0.0, 1.0],
        &[-2.0, 3.0],
        &[1.0, 0.0, 0.0, 1.0],
        &[-1.0, -1.0],
        &[1.0, 1.0],
    )
    .unwrap();
    assert!(
        (x[0] - 1.0).abs() < 1e-14 && (x[1] + 1.0).abs() < 1e-14,
        "{x:?}"
    );
}

#[test]
fn equality_and_inequality() {
    // min ½‖x‖² s.t. x0 + x1 + x2 = 3, x0 ≤ 0.5: solution (0.5, 1.25, 1.25).
    let x = solve(
        3,
        &[1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
        &[0.0; 3],
        &[1.0, 1.0, 1.0, 1.0, 0.0, 0.0],
        &[3.0, f64::NEG_INFINITY],
        &[3.0, 0.5],
    )
    .unwrap();
    for (a, b) in x.iter().zip([0.5, 1.25, 1.25]) {
        assert!((a - b).abs() < 1e-13, "{x:?}");
    }
}

#[test]
fn infeasible_is_reported() {
    // x ≥ 1 and x ≤ 0.
    let r = solve(
        1,
        &[1.0],
        &[0.0],
        &[1.0, 1.0],
        &[1.0, f64::NEG_INFINITY],
        &[f64::INFINITY, 0.0],
    );
    assert_eq!(r, Err(QpError::Infeasible));
}

#[test]
fn inconsistent_equalities_are_infeasible() {
    let r = solve(
        2,
        &[1.0, 0.0, 0.0, 1.0],
        &[0.0, 0.0],
        &[1.0, 1.0, 2.0, 2.0],
        &[1.0, 3.0],
        &[1.0, 3.0],
    );
    assert_eq!(r, Err(QpError::Infeasible));
}

#[test]
fn not_positive_definite_is_numerical() {
    let r = solve(2, &[1.0, 0.0, 0.0, -1.0], &[0.0, 0.0], &[], &[], &[]);
    assert!(matches!(r, Err(QpError::Numerical(_))));
}

#[test]
fn nan_is_invalid_input() {
    let r = solve(1, &[1.0], &[f64::NAN], &[], &[], &[]);
    assert!(matches!(r, Err(QpError::InvalidInput(_))));
}

/// The bit tests behind the input checks agree with `is_finite` and `== 0.0` on every kind
/// of number: zeros of both signs, subnormals, the largest finite, infinities, NaNs.
#[test]
fn the_bit_checks_are_is_finite_and_is_zero() {
    let values = [
        0.0,
        -0.0,
        f64::MIN_POSITIVE / 2.0,
        -f64::MIN_POSITIVE,
        1.0,
        -3.5e300,
        f64::MAX,
        f64::MIN,
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::NAN,
        -f64::NAN,
        f64::from_bits(0x7ff0_0000_0000_0001),
    ];
    for a in values {
        for b in values {
            let v = [1.0, a, b, 2.0];
            assert_eq!(
                crate::qp::all_finite(&v),
                v.iter().all(|x| x.is_finite()),
                "{v:?}"
            );
            // H = [[1, a], [b, 2]]: diagonal when a and b are zeros, finite when they are.
            let h = [1.0, a, b, 2.0];
            assert_eq!(
                diagonal_and_finite(&h, 2),
                (a == 0.0 && b == 0.0, a.is_finite() && b.is_finite()),
                "{h:?}"
            );
        }
    }
    assert!(crate::qp::all_finite(&[]));
    assert_eq!(diagonal_and_finite(&[f64::NAN], 1), (true, false));
}

/// Pairs a Givens rotation may meet: ordinary, near the plain formula's limits (1e±150), far
/// beyond them, subnormal, and zeros.
const GIVENS_PAIRS: [(f64, f64); 9] = [
    (3.0, 4.0),
    (1e-140, 3e-141),
    (-7.5e140, 1.0),
    (1e300, 1e300),
    (1e-300, -2e-300),
    (3e-310, 4e-310),
    (0.0, 0.0),
    (0.0, -5.0),
    (f64::MIN_POSITIVE, 0.0),
];

/// The rotation takes `(a, b)` to `(h, 0)`: `c = a/h` and `s = b/h` to an ulp, finite, with
/// `c² + s² = 1` (to the digits a subnormal `h` has), from 1e300 down to subnormal pairs
/// (where `1/h` would overflow).
#[test]
fn the_givens_rotation_is_a_rotation() {
    // (0, 0) has none (h = 0); the updates never rotate it (they skip b = 0).
    for (a, b) in GIVENS_PAIRS
        .into_iter()
        .filter(|&(a, b)| a != 0.0 || b != 0.0)
    {
        let (h, c, s) = givens(a, b);
        assert!(c.is_finite() && s.is_finite(), "{a} {b}: {c} {s}");
        assert!(
            (c - a / h).abs() <= f64::EPSILON,
            "{a} {b}: c {c} vs {}",
            a / h
        );
        assert!(
            (s - b / h).abs() <= f64::EPSILON,
            "{a} {b}: s {s} vs {}",
            b / h
        );
        // A subnormal h carries fewer digits (about 14 at 5e-310).
        assert!((c * c + s * s - 1.0).abs() <= 1e-12, "{a} {b}");
    }
}

/// The rotation's norm is `hypot`'s to an ulp where the plain formula is used, and `hypot`'s
/// own beyond (no overflow at 1e300, no underflow at 1e-300).
#[test]
fn the_givens_norm_is_hypot() {
    for (a, b) in GIVENS_PAIRS {
        let (h, r) = (givens_norm(a, b), a.hypot(b));
        assert!(
            h.is_finite() && (h - r).abs() <= f64::EPSILON * r,
            "{a} {b}: {h} vs {r}"
        );
    }
}
