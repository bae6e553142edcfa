//! Small numeric kernels shared by the mechanisms: `min`/`max` for numbers known not to be
//! NaN, the backend's bound margin, the square of a row added to a QP objective, and a
//! distance. Nothing here depends on the solver's state.

/// What the QP backend may miss a bound by, `1e-12·(1 + |bound|)`: the active-set
/// backend's violation tolerance.
#[inline(always)]
pub(super) fn qp_margin(bound: f64) -> f64 {
    1e-12 * (1.0 + bound.abs())
}

/// The smaller of two numbers that are not NaN (the passes over rows never see one: rows are
/// checked finite, and no bound is NaN). One `minsd`, where `f64::min`'s NaN rule costs
/// several instructions more in every row of every pass.
#[inline(always)]
pub(super) fn lower(a: f64, b: f64) -> f64 {
    if a < b { a } else { b }
}

/// The larger of two numbers that are not NaN (see [`lower`]).
#[inline(always)]
pub(super) fn upper(a: f64, b: f64) -> f64 {
    if a > b { a } else { b }
}

/// Adds the square `½(a·x − b)²` of one row to the objective `½xᵀHx + gᵀx` (H is `nv × nv`,
/// row-major; the row covers the first `a.len()` variables).
pub(super) fn add_square(h: &mut [f64], g: &mut [f64], nv: usize, a: &[f64], b: f64) {
    for (i, &ai) in a.iter().enumerate() {
        if ai == 0.0 {
            continue;
        }
        g[i] -= ai * b;
        // Zipped slices: no index checks, and the row update vectorises.
        for (hij, &aj) in h[i * nv..i * nv + a.len()].iter_mut().zip(a) {
            *hij += ai * aj;
        }
    }
}

/// `‖x − y‖₂`.
pub(super) fn distance(x: &[f64], y: &[f64]) -> f64 {
    x.iter()
        .zip(y)
        .map(|(a, b)| (a - b) * (a - b))
        .sum::<f64>()
        .sqrt()
}
