//! Dense QP backends: `min ½xᵀHx + gᵀx  s.t.  l ≤ Cx ≤ u`, equality rows where `l = u`.
//!
//! The cascade calls a backend once per priority level. Backends are chosen by type
//! ([`ActiveSetBackend`], [`ClarabelBackend`]), never by a string.

pub(crate) mod active_set;
#[cfg(feature = "clarabel")]
mod clarabel_backend;

pub use active_set::{ActiveSetBackend, ActiveSetSettings};
#[cfg(feature = "clarabel")]
pub use clarabel_backend::ClarabelBackend;

/// One dense QP. Matrices are row-major slices.
#[derive(Debug, Clone, Copy)]
pub struct QpProblem<'a> {
    /// Number of variables.
    pub n: usize,
    /// Hessian, `n × n`, symmetric positive definite.
    pub h: &'a [f64],
    /// Linear cost, length `n`.
    pub g: &'a [f64],
    /// Constraint matrix, `m × n`.
    pub c: &'a [f64],
    /// Lower bounds, length `m`; may be −∞.
    pub l: &'a [f64],
    /// Upper bounds, length `m`; may be +∞. `l[i] = u[i]` makes row `i` an equality.
    pub u: &'a [f64],
}

impl QpProblem<'_> {
    /// Number of constraint rows.
    pub fn m(&self) -> usize {
        self.l.len()
    }

    /// Row `i` of `C`.
    pub fn row(&self, i: usize) -> &[f64] {
        &self.c[i * self.n..(i + 1) * self.n]
    }

    /// Checks sizes and values: finite `H`, `g`, `C`; no NaN bound; `l ≤ u`.
    pub fn validate(&self) -> Result<(), QpError> {
        self.check_sizes()?;
        if !(all_finite(self.h) & all_finite(self.g) & all_finite(self.c)) {
            return Err(NOT_FINITE);
        }
        self.check_bounds()
    }

    /// The sizes part of [`validate`](Self::validate).
    pub(crate) fn check_sizes(&self) -> Result<(), QpError> {
        let (n, m) = (self.n, self.m());
        if self.h.len() != n * n || self.g.len() != n {
            return Err(QpError::InvalidInput("H or g has the wrong size"));
        }
        if self.u.len() != m || self.c.len() != m * n {
            return Err(QpError::InvalidInput("C, l or u has the wrong size"));
        }
        Ok(())
    }

    /// The bounds part of [`validate`](Self::validate).
    pub(crate) fn check_bounds(&self) -> Result<(), QpError> {
        for i in 0..self.m() {
            let (l, u) = (self.l[i], self.u[i]);
            if l.is_nan() || u.is_nan() || l > u || l == f64::INFINITY || u == f64::NEG_INFINITY {
                return Err(QpError::InvalidInput("a bound is NaN or l > u"));
            }
        }
        Ok(())
    }
}

/// What the caller already knows of a [`QpProblem`]'s data, given beside it to
/// [`QpBackend::solve_known`] so that the backend need not find it again in passes over `H`
/// and `C`. (A cascade writes each level's QP from rows it has checked and indexed already; at
/// 30 joints those passes were a seventh of the cycle.) Every field is a promise about the
/// data, on which the backend may rely; the default promises nothing. A broken promise can
/// change the answer, but never makes a backend panic.
///
/// ```
/// use sot_core::qp::{ActiveSetBackend, QpBackend, QpKnown, QpProblem};
/// // min ½‖x‖² − x₀  s.t.  x₁ ≥ 0.25 (row 0: one nonzero, column 1),  x₀ + x₁ ≤ 0.5
/// let qp = QpProblem { n: 2, h: &[1.0, 0.0, 0.0, 1.0], g: &[-1.0, 0.0],
///     c: &[0.0, 1.0, 1.0, 1.0], l: &[0.25, f64::NEG_INFINITY], u: &[f64::INFINITY, 0.5] };
/// let known = QpKnown {
///     c_finite: true,
///     h_diagonal: true,
///     // Row 0's count and columns; row 1's left to the backend to count.
///     row_nonzeros: &[1, u32::MAX],
///     nonzero_columns: &[1],
/// };
/// let mut x = [0.0; 2];
/// ActiveSetBackend::default().solve_known(&qp, &known, &mut x, &[]).unwrap();
/// assert!((x[0] - 0.25).abs() < 1e-12 && (x[1] - 0.25).abs() < 1e-12);
/// ```
#[derive(Debug, Clone, Copy, Default)]
pub struct QpKnown<'a> {
    /// Every entry of `C` is finite.
    pub c_finite: bool,
    /// Every entry of `H` off its diagonal is an exact zero.
    pub h_diagonal: bool,
    /// Per row of `C`, how many nonzeros it has, or `u32::MAX` where that is not known (the
    /// backend then counts them). Empty, or one entry per row; used with `c_finite` (without
    /// it, the backend reads every row anyway).
    pub row_nonzeros: &'a [u32],
    /// The columns of those nonzeros, for every row with a known count, one row after the
    /// other in row order, ascending within a row.
    pub nonzero_columns: &'a [u32],
}

/// What [`QpProblem::validate`] says of a non-finite `H`, `g` or `C`.
pub(crate) const NOT_FINITE: QpError = QpError::InvalidInput("H, g or C is not finite");

/// The bits of `x` that [`all_finite`] accumulates: the top bit is set exactly when `x` is
/// infinite or NaN.
#[inline(always)]
pub(crate) fn finite_bits(x: f64) -> u64 {
    (x.to_bits() & 0x7ff0_0000_0000_0000).wrapping_add(1 << 52)
}

/// Whether every entry is finite, in one pass of integer operations that vectorises: an entry
/// is infinite or NaN exactly when its exponent bits are all ones, and adding one to them then
/// carries into the top bit. (A chained `all(is_finite)` stops at every entry to ask, and was
/// a sixth of a 60-joint cycle.)
pub(crate) fn all_finite(v: &[f64]) -> bool {
    v.iter().fold(0u64, |acc, x| acc | finite_bits(*x)) & (1 << 63) == 0
}

/// Why a backend gave no solution.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum QpError {
    /// The constraints admit no point.
    #[error("the constraints are infeasible")]
    Infeasible,
    /// The iteration limit was reached.
    #[error("no solution after {0} iterations")]
    MaxIterations(usize),
    /// The backend lost accuracy or reported an unusable status.
    #[error("numerical failure: {0}")]
    Numerical(String),
    /// The problem data are malformed.
    #[error("invalid problem: {0}")]
    InvalidInput(&'static str),
}

/// What a successful solve reports.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct QpInfo {
    /// Iterations used (active-set changes, or interior-point steps).
    pub iterations: usize,
    /// Constraints active at the solution, where the backend knows it.
    pub active: usize,
}

/// A dense QP solver.
pub trait QpBackend: Send {
    /// A short name for reports.
    fn name(&self) -> &'static str;
    /// Solves `qp` into `x` (length `qp.n`). On error `x` is unspecified but finite.
    fn solve(&mut self, qp: &QpProblem<'_>, x: &mut [f64]) -> Result<QpInfo, QpError>;
    /// [`solve`](Self::solve), told which rows are likely active at the optimum (the cascade
    /// passes the frozen rows that are tight at the level above's answer). Only a hint: the
    /// answer is the same QP optimum whatever `hint` holds; the default ignores it.
    fn solve_hinted(
        &mut self,
        qp: &QpProblem<'_>,
        x: &mut [f64],
        hint: &[usize],
    ) -> Result<QpInfo, QpError> {
        let _ = hint;
        self.solve(qp, x)
    }
    /// [`solve_hinted`](Self::solve_hinted), told what the caller knows of the data
    /// ([`QpKnown`]): the same answer, with less work for a backend that uses it. The default
    /// ignores `known`.
    fn solve_known(
        &mut self,
        qp: &QpProblem<'_>,
        known: &QpKnown<'_>,
        x: &mut [f64],
        hint: &[usize],
    ) -> Result<QpInfo, QpError> {
        let _ = known;
        self.solve_hinted(qp, x, hint)
    }
}
