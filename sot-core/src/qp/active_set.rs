//! A dense dual active-set QP solver (the method of Goldfarb and Idnani, 1983).
//!
//! Written here on plain slices because no permissively licensed Rust crate offers a dense,
//! allocation-free active-set QP for small control problems; `quadprog` is GPL.
//!
//! The dual method starts from the unconstrained minimum `x = −H⁻¹g` and adds violated
//! constraints one at a time, dropping those whose multipliers would turn negative. It keeps
//! `J = L⁻ᵀ·Q` and the triangular `R` of the QR factorisation of `L⁻¹·N` (N the active
//! normals), updated by Givens rotations, so that every step costs O(n²).
//!
//! A double-bounded row `l ≤ c·x ≤ u` is one constraint with two possible sides; at most one
//! side is active. Equality rows are added first and never dropped.
//!
//! A large diagonal `H` (a long chain's posture level, a level whose soft rows became slack
//! variables) with few rows likely to be active is kept in the thin form: `L = √H` is diagonal, and of `Q` only its first `q` columns `Q₁` (an
//! orthonormal basis of `L⁻¹N`) are stored. The part of a new normal outside their span, which
//! the full form gets by rotating `Jᵀ·n` into place, is formed as the residual of `L⁻¹·n`
//! after two Gram–Schmidt passes against `Q₁` (the second pass restores orthogonality to
//! rounding, "twice is enough"); `J₂·d₂` is then `L⁻ᵀ` times that residual. Dropping a row
//! rotates `R` and the columns of `Q₁` as the full form rotates `R` and `J`. Every step costs
//! O(n·q) instead of O(n²), but its passes are chains of dependent sums: measured, it pays
//! from 24 variables on with equalities and dense rows at most a quarter of them (at 60
//! joints and three active rows, the cascade's QPs take half the time), and not below.
//!
//! Rows with at most n/4 nonzeros (joint limits) are listed in the setup and multiplied over
//! their nonzeros (scans, entering normals): the same sums less exact zeros, the same bits.

use super::{QpBackend, QpError, QpInfo, QpKnown, QpProblem};

mod steps;
use steps::{Dims, diagonal_and_finite, diagonal_finite};
pub(crate) use steps::{cholesky, dot, sparse_dot};
#[cfg(test)]
use steps::{givens, givens_norm};

const NOT_PD: &str = "H is not positive definite";

/// Tuning of [`ActiveSetBackend`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ActiveSetSettings {
    /// A row counts as violated when it misses its bound by more than
    /// `violation_tol·(1 + |bound|)`.
    pub violation_tol: f64,
    /// A new normal counts as linearly dependent on the active ones when its component outside
    /// their span is below `dependency_tol` times its size (in the `H⁻¹` metric).
    pub dependency_tol: f64,
    /// The same test for equality rows, looser: an equality whose component outside the
    /// earlier ones' span is below `equality_rank_tol` (relative, in the `H⁻¹` metric) is
    /// redundant when consistent. 1e-9, the reference cascade's rank tolerance: a frozen
    /// equality `a + δ·r` beside `a` with δ below it then no longer locks the direction `r`
    /// for every lower level, and the answer is continuous in δ away from that tolerance.
    pub equality_rank_tol: f64,
    /// Iteration cap is `max_iter_factor·(n + m) + 20`, so work per solve is bounded.
    pub max_iter_factor: usize,
    /// An equality that depends linearly on earlier ones is dropped as redundant when it
    /// misses by at most `redundancy_tol·(1 + |b|)`, and is infeasible otherwise. Frozen
    /// equalities of a cascade are consistent only up to rounding, amplified by the
    /// conditioning of the rows, so this is looser than `violation_tol`.
    pub redundancy_tol: f64,
    /// A row that depends on the active ones and cannot enter (no multiplier can give way)
    /// proves the problem infeasible (its dual direction is a Farkas certificate) only when it
    /// misses by more than `certify_tol` times the rounding scale of that dependency (its
    /// bound, the active rows' bounds weighted by the certificate, and ‖row‖·‖x‖). Below that,
    /// the miss is rounding: the row is met as well as the active rows allow.
    pub certify_tol: f64,
    /// Rounding allowed in a product `row·x`, relative to `‖row‖₁·‖x‖∞` (used with
    /// `certify_tol` and `final_tol`).
    pub rounding_tol: f64,
    /// The answer is checked before it is returned: every row must be met to `final_tol`
    /// times its scale (`1 + |bound| + ‖row‖₁·‖x‖∞`), or the solve is a numerical failure.
    pub final_tol: f64,
    /// Check a failed solve with Clarabel before reporting it (feature `clarabel`): see
    /// [`ActiveSetBackend`]'s error path.
    pub cross_check: bool,
    /// For a diagonal `H`, keep only the active part of the factorisation (see
    /// [`ActiveSetBackend`]): each step then costs O(n·q) for q active rows instead of O(n²).
    /// Taken where that pays (24 variables or more, and few equalities and dense rows: a
    /// long chain's levels); the same steps in exact arithmetic. Off only to compare the two.
    pub thin_diagonal: bool,
}

impl Default for ActiveSetSettings {
    fn default() -> Self {
        Self {
            violation_tol: 1e-12,
            dependency_tol: 1e-11,
            equality_rank_tol: 1e-9,
            max_iter_factor: 10,
            redundancy_tol: 1e-9,
            certify_tol: 1e-9,
            rounding_tol: 1e-13,
            final_tol: 1e-9,
            cross_check: true,
            thin_diagonal: true,
        }
    }
}

/// The default backend: dense dual active set, allocation-free once its buffers have grown to
/// the largest problem seen.
///
/// ```
/// use sot_core::qp::{ActiveSetBackend, QpBackend, QpProblem};
/// // min ½‖x‖² − x₀  s.t.  x₀ + x₁ ≤ 0.5
/// let qp = QpProblem { n: 2, h: &[1.0, 0.0, 0.0, 1.0], g: &[-1.0, 0.0],
///     c: &[1.0, 1.0], l: &[f64::NEG_INFINITY], u: &[0.5] };
/// let mut x = [0.0; 2];
/// ActiveSetBackend::default().solve(&qp, &mut x).unwrap();
/// assert!((x[0] - 0.75).abs() < 1e-12 && (x[1] + 0.25).abs() < 1e-12);
/// ```
#[derive(Debug, Clone, Default)]
pub struct ActiveSetBackend {
    settings: ActiveSetSettings,
    /// Cholesky factor of H, row-major lower triangle.
    chol: Vec<f64>,
    /// J = L⁻ᵀQ, column-major (column j at `j*n`).
    j: Vec<f64>,
    /// R, column-major, upper triangular in its first `q` columns.
    r: Vec<f64>,
    /// `1/R[k][k]` of its first `q` columns: the dual direction's back substitution then
    /// multiplies, where a division on its chain of dependent steps would stall it.
    r_inv: Vec<f64>,
    d: Vec<f64>,
    z: Vec<f64>,
    rr: Vec<f64>,
    normal: Vec<f64>,
    /// Active constraints: row index and side (+1: `c·x ≥ l`, −1: `c·x ≤ u`, 0: equality).
    act_row: Vec<usize>,
    act_side: Vec<i8>,
    act_u: Vec<f64>,
    /// 0 for a row the scan tests, +∞ for one it leaves out (active, settled, an equality):
    /// subtracted from both of its misses, so the scan needs no branch to skip it.
    off: Vec<f64>,
    /// `violation_tol·(1 + |bound|)` of each side of each row.
    tol_l: Vec<f64>,
    tol_u: Vec<f64>,
    /// Rows found consistent with the active set up to rounding (dependent on it and missed
    /// by no more than the rounding of that dependency): left out for the rest of the solve.
    is_settled: Vec<bool>,
    /// ‖row‖₁ of every row: the scale of its rounding at a given ‖x‖.
    row_norm: Vec<f64>,
    /// C column by column (column j at `j·m`), and `C·x` at the last scan. A row-by-row dot
    /// product is one dependent chain of additions per row; the column form is independent
    /// across rows and vectorises, several times faster per scan for many rows, at the price
    /// of one copy of C per solve. The sums are formed in the same order either way, so the
    /// values are bit for bit those of [`dot`].
    ct: Vec<f64>,
    cx: Vec<f64>,
    /// The thin form (diagonal `H`): `j` holds `Q₁`, `scale` the diagonal of `L⁻¹ = H^{-1/2}`
    /// (for a dense `H`, `scale` holds the diagonal of `L⁻¹` too: `1/L[i][i]`),
    /// `resid` the part of `L⁻¹·normal` outside `Q₁`'s span after the last `compute_d`.
    thin: bool,
    scale: Vec<f64>,
    resid: Vec<f64>,
    /// Rows with at most `n/4` nonzeros (a joint's limit, a posture's row): their columns,
    /// `nz[nz_at[row]..nz_at[row + 1]]`, so that their products cost their nonzeros, not n.
    /// The sum runs over the same terms in the same order less the exact zeros, so a value
    /// is bit for bit the dense product's (up to the sign of a zero result).
    nz: Vec<u32>,
    nz_at: Vec<usize>,
    /// Per row: its place among the dense rows (the column form holds only those), or
    /// `usize::MAX` for a sparse row.
    dense_pos: Vec<usize>,
    /// The row of the current normal.
    cur_row: usize,
}

/// The fewest variables for which a diagonal `H` takes the thin form (see `solve_active`).
const THIN_MIN_VARIABLES: usize = 24;

/// From this many rows on, the scan uses the column form (`ct`); below, the copy would cost
/// more than it saves.
const COLUMN_SCAN_ROWS: usize = 32;

impl ActiveSetBackend {
    /// A backend with the given settings.
    pub fn new(settings: ActiveSetSettings) -> Self {
        Self {
            settings,
            ..Self::default()
        }
    }

    fn grow(&mut self, n: usize, m: usize) {
        fn at_least<T: Clone + Default>(v: &mut Vec<T>, len: usize) {
            if v.len() < len {
                v.resize(len, T::default());
            }
        }
        at_least(&mut self.chol, n * n);
        at_least(&mut self.j, n * n);
        at_least(&mut self.r, n * n);
        at_least(&mut self.r_inv, n);
        at_least(&mut self.d, n);
        at_least(&mut self.z, n);
        at_least(&mut self.rr, n);
        at_least(&mut self.normal, n);
        at_least(&mut self.scale, n);
        at_least(&mut self.resid, n);
        at_least(&mut self.off, m);
        at_least(&mut self.tol_l, m);
        at_least(&mut self.tol_u, m);
        at_least(&mut self.is_settled, m);
        at_least(&mut self.row_norm, m);
        at_least(&mut self.nz_at, m + 1);
        at_least(&mut self.dense_pos, m);
        // Every sparse row's columns, and the spare slot the listing writes past the last.
        at_least(&mut self.nz, m * (n / 4) + 1);
        if m >= COLUMN_SCAN_ROWS {
            at_least(&mut self.ct, n * m);
            at_least(&mut self.cx, m);
        }
        if self.act_row.capacity() < n {
            self.act_row.reserve(n - self.act_row.len());
            self.act_side.reserve(n - self.act_side.len());
            self.act_u.reserve(n - self.act_u.len());
        }
    }
}

impl QpBackend for ActiveSetBackend {
    fn name(&self) -> &'static str {
        "native"
    }

    fn solve(&mut self, qp: &QpProblem<'_>, x: &mut [f64]) -> Result<QpInfo, QpError> {
        self.solve_hinted(qp, x, &[])
    }

    /// Violated hinted rows enter before any scan for the most violated row: adding any
    /// violated constraint is a valid dual step (choosing the most violated one is only a
    /// heuristic), and a hint that is right saves a pass over all rows per active row.
    fn solve_hinted(
        &mut self,
        qp: &QpProblem<'_>,
        x: &mut [f64],
        hint: &[usize],
    ) -> Result<QpInfo, QpError> {
        self.solve_known(qp, &QpKnown::default(), x, hint)
    }

    /// The passes over `H` and `C` that find what `known` says are left out: the check that
    /// `C` is finite, the search of `H` for entries off its diagonal, and the count and
    /// listing of the nonzeros of rows with a known count. The rest, and the answer, are
    /// [`solve_hinted`](QpBackend::solve_hinted)'s, bit for bit, when the promises hold.
    fn solve_known(
        &mut self,
        qp: &QpProblem<'_>,
        known: &QpKnown<'_>,
        x: &mut [f64],
        hint: &[usize],
    ) -> Result<QpInfo, QpError> {
        match self.solve_active(qp, known, x, hint) {
            Ok(info) => Ok(info),
            // Bad data and a Hessian that is not positive definite are the caller's: no
            // second opinion changes them.
            Err(e @ QpError::InvalidInput(_)) => Err(e),
            Err(QpError::Numerical(m)) if m == NOT_PD => Err(QpError::Numerical(m)),
            Err(e) => self.cross_check(qp, x, e),
        }
    }
}

impl ActiveSetBackend {
    /// On the error path only: an `Infeasible`, an iteration cap or a failed final check is
    /// checked with the Clarabel interior-point solver. If it finds a point that passes the
    /// same final check, that point is the answer; if not, the error stands (for
    /// `Infeasible`, now confirmed by a second, independent method). Allocates, but only when
    /// the native method has already failed.
    #[cfg(feature = "clarabel")]
    fn cross_check(
        &mut self,
        qp: &QpProblem<'_>,
        x: &mut [f64],
        error: QpError,
    ) -> Result<QpInfo, QpError> {
        if !self.settings.cross_check {
            return Err(error);
        }
        let mut other = super::ClarabelBackend::default();
        match other.solve(qp, x) {
            Ok(info) if self.worst_miss(qp, x, false) <= 1.0 => Ok(info),
            _ => {
                x.fill(0.0);
                Err(error)
            }
        }
    }

    #[cfg(not(feature = "clarabel"))]
    fn cross_check(
        &mut self,
        _qp: &QpProblem<'_>,
        _x: &mut [f64],
        error: QpError,
    ) -> Result<QpInfo, QpError> {
        Err(error)
    }

    fn solve_active(
        &mut self,
        qp: &QpProblem<'_>,
        known: &QpKnown<'_>,
        x: &mut [f64],
        hint: &[usize],
    ) -> Result<QpInfo, QpError> {
        // `validate`, with the passes over H and C folded into the setup's own passes over
        // them below (it reads every entry of both anyway): the same checks, the same errors.
        qp.check_sizes()?;
        if !super::all_finite(qp.g) {
            return Err(super::NOT_FINITE);
        }
        let (n, m) = (qp.n, qp.m());
        if x.len() != n {
            return Err(QpError::InvalidInput("x has the wrong size"));
        }
        self.grow(n, m);
        self.act_row.clear();
        self.act_side.clear();
        self.act_u.clear();
        self.is_settled[..m].fill(false);
        let vtol = self.settings.violation_tol;
        // Which rows are sparse, first: the column form holds only the dense ones.
        let mut dense = 0;
        let mut sparse_eq = 0;
        let mut pos = 0;
        let mut c_bits = 0u64;
        if !known.row_nonzeros.is_empty() && known.row_nonzeros.len() != m {
            return Err(QpError::InvalidInput("row_nonzeros has the wrong size"));
        }
        // Counts are taken as given only where C is known finite: otherwise each row is read
        // for the check anyway, and counted in the same pass.
        let given = if known.c_finite {
            known.row_nonzeros
        } else {
            &[][..]
        };
        let mut from = 0;
        for (row, c) in qp.c.chunks_exact(n).enumerate() {
            self.nz_at[row] = pos;
            if let Some(&count) = given.get(row).filter(|k| **k != u32::MAX) {
                let count = count as usize;
                let cols = known
                    .nonzero_columns
                    .get(from..from + count)
                    .ok_or(QpError::InvalidInput("nonzero_columns is too short"))?;
                from += count;
                // The same choice as for a row counted here.
                if 4 * count > n {
                    self.dense_pos[row] = dense;
                    dense += 1;
                } else {
                    if cols.iter().any(|&j| j as usize >= n) {
                        return Err(QpError::InvalidInput("a nonzero column is out of range"));
                    }
                    self.dense_pos[row] = usize::MAX;
                    sparse_eq += usize::from(qp.l[row] == qp.u[row]);
                    self.nz[pos..pos + count].copy_from_slice(cols);
                    pos += count;
                }
                continue;
            }
            // Counted in a pass that vectorises (with the finiteness check), then listed: a
            // branch per entry, taken at random, costs more than the products it saves.
            let (count, bits) = c.iter().fold((0usize, 0u64), |(k, b), v| {
                (k + usize::from(*v != 0.0), b | super::finite_bits(*v))
            });
            c_bits |= bits;
            if 4 * count > n {
                self.dense_pos[row] = dense;
                dense += 1;
            } else {
                self.dense_pos[row] = usize::MAX;
                sparse_eq += usize::from(qp.l[row] == qp.u[row]);
                pos = list_nonzeros(c, count, &mut self.nz, pos);
            }
        }
        self.nz_at[m] = pos;
        if !known.c_finite && c_bits & (1 << 63) != 0 {
            return Err(super::NOT_FINITE);
        }
        let column_scan = dense >= COLUMN_SCAN_ROWS;
        for (row, c) in qp.c.chunks_exact(n).enumerate() {
            // Row norms: here when the copy reads the row anyway, else when first needed.
            self.row_norm[row] = -1.0;
            let k = self.dense_pos[row];
            if column_scan && k != usize::MAX {
                for (j, v) in c.iter().enumerate() {
                    self.ct[j * dense + k] = *v;
                }
                self.row_norm[row] = c.iter().map(|v| v.abs()).sum();
            }
            let (l, u) = (qp.l[row], qp.u[row]);
            self.off[row] = if l == u { f64::INFINITY } else { 0.0 };
            self.tol_l[row] = vtol * (1.0 + l.abs());
            self.tol_u[row] = vtol * (1.0 + u.abs());
        }
        x.fill(0.0);

        let (diagonal, h_finite) = if known.h_diagonal {
            (true, diagonal_finite(qp.h, n))
        } else {
            diagonal_and_finite(qp.h, n)
        };
        if !h_finite {
            return Err(super::NOT_FINITE);
        }
        qp.check_bounds()?;
        // The thin form's step costs about 4·n·q against the full form's few n², and its
        // passes are chains of dependent sums: measured, it loses below 24 variables and when
        // many rows may be active. So only for a large diagonal H whose equalities and dense
        // rows, a bound on the rows likely to be active, are few (a long chain's level: a goal's
        // few rows beside joint limits); unit rows (limits) are rarely all active at once.
        self.thin = diagonal
            && self.settings.thin_diagonal
            && n >= THIN_MIN_VARIABLES
            && 4 * (dense + sparse_eq) <= n;
        if self.thin {
            for (i, (xi, si)) in x.iter_mut().zip(&mut self.scale[..n]).enumerate() {
                let d = qp.h[i * n + i];
                if d <= 0.0 || !d.is_finite() {
                    return Err(QpError::Numerical(NOT_PD.into()));
                }
                *si = 1.0 / d.sqrt();
                // x = −L⁻ᵀ·L⁻¹·g, as the full form's loop below forms it.
                *xi = -(*si * (*si * qp.g[i]));
            }
        } else {
            self.j[..n * n].fill(0.0);
        }
        if self.thin {
            // Nothing to factorise: `scale` is L⁻¹, and Q₁ starts empty.
        } else if diagonal {
            // L = √H and J = L⁻ᵀ, both diagonal: what the general loops give (their every
            // other term is an exact zero), without their n³ work.
            for i in 0..n {
                let d = qp.h[i * n + i];
                if d <= 0.0 || !d.is_finite() {
                    return Err(QpError::Numerical(NOT_PD.into()));
                }
                self.j[i * n + i] = 1.0 / d.sqrt();
            }
        } else {
            if !cholesky(qp.h, &mut self.chol, n) {
                return Err(QpError::Numerical(NOT_PD.into()));
            }
            // J = L⁻ᵀ: solve Lᵀ·J = I column by column (J is upper triangular). Lᵀ's rows,
            // L's columns, are copied into the upper triangle first, so that each sum reads
            // two contiguous slices (in the same order as before: the same values).
            let chol = &mut self.chol[..n * n];
            for i in 0..n {
                for k in i + 1..n {
                    chol[i * n + k] = chol[k * n + i];
                }
            }
            // The reciprocals of L's diagonal: each step of a column's chain of dependent
            // sums then ends in a product, not a division (measured: 3–4 % of the Panda's
            // cycle with the Givens rotations' reciprocals).
            let inv = &mut self.scale[..n];
            for (i, v) in inv.iter_mut().enumerate() {
                *v = 1.0 / chol[i * n + i];
            }
            for col in 0..n {
                let jc = &mut self.j[col * n..(col + 1) * n];
                for i in (0..=col).rev() {
                    let mut s = if i == col { 1.0 } else { 0.0 };
                    let lt = &chol[i * n + i + 1..i * n + col + 1];
                    for (a, b) in lt.iter().zip(&jc[i + 1..=col]) {
                        s -= a * b;
                    }
                    jc[i] = s * inv[i];
                }
            }
        }
        // x = −J·Jᵀ·g.
        for col in 0..n {
            if self.thin {
                break;
            }
            let jc = &self.j[col * n..(col + 1) * n];
            let t = dot(jc, qp.g);
            for (xi, ji) in x.iter_mut().zip(jc) {
                *xi -= ji * t;
            }
        }

        let mut dims = Dims { n, q: 0 };
        let max_iter = self.settings.max_iter_factor * (n + m) + 20;
        let mut iterations = 0;
        let rtol = self.settings.rounding_tol;
        // The largest |x| on the way: rounding in the answer grows with it.
        let mut x_peak = 0.0f64;
        let mut settled_any = false;
        let dtol2 = self.settings.dependency_tol * self.settings.dependency_tol;
        let etol2 = self.settings.equality_rank_tol * self.settings.equality_rank_tol;

        // Equalities first; they are never dropped.
        for row in 0..m {
            if qp.l[row] != qp.u[row] {
                continue;
            }
            let b = qp.l[row];
            let s_raw = self.row_dot(qp, row, x) - b;
            let side: i8 = if s_raw > 0.0 { -1 } else { 1 };
            self.set_normal(qp, row, side);
            let s = -s_raw.abs();
            self.compute_d(&dims);
            let zn = self.compute_steps(&dims);
            let dd: f64 = self.d[..n].iter().map(|v| v * v).sum();
            if zn <= etol2 * dd || zn == 0.0 {
                // Dependent on earlier equalities: redundant if it misses by no more than the
                // rounding of that dependency, a contradiction otherwise.
                let xmax = x.iter().fold(0.0f64, |m, v| m.max(v.abs()));
                let allowed = self.dependency_allowance(qp, &dims, b, row, xmax)
                    + self.settings.redundancy_tol * (1.0 + b.abs());
                if -s <= allowed {
                    self.is_settled[row] = true;
                    settled_any = true;
                    continue;
                }
                return Err(QpError::Infeasible);
            }
            let t = -s / zn;
            for (xi, zi) in x.iter_mut().zip(&self.z[..n]) {
                *xi += t * zi;
            }
            for k in 0..dims.q {
                self.act_u[k] -= t * self.rr[k];
            }
            self.add_to_factorisation(&mut dims);
            self.act_row.push(row);
            self.act_side.push(side);
            self.act_u.push(t);
            iterations += 1;
        }
        let n_eq = dims.q;
        let mut hints = hint.iter().copied().filter(|&r| r < m);

        loop {
            // The most violated inactive inequality, if any.
            // Violations are measured against the row's own rounding scale at this x.
            let xmax = x.iter().fold(0.0f64, |m, v| m.max(v.abs()));
            x_peak = x_peak.max(xmax);
            // A miss within the row's rounding at this x (`rtol·‖row‖₁·‖x‖∞`) is none.
            let round = rtol * xmax;
            let mut pick: Option<(usize, i8)> = None;
            for row in hints.by_ref() {
                if self.off[row] > 0.0 {
                    continue;
                }
                let v = self.row_dot(qp, row, x);
                let below = qp.l[row] - v;
                let above = v - qp.u[row];
                if below > self.tol_l[row]
                    && below - self.tol_l[row] > round * self.norm_of(qp, row)
                {
                    pick = Some((row, 1));
                } else if above > self.tol_u[row]
                    && above - self.tol_u[row] > round * self.norm_of(qp, row)
                {
                    pick = Some((row, -1));
                }
                if pick.is_some() {
                    break;
                }
            }
            if pick.is_none() && column_scan {
                let cx = &mut self.cx[..dense];
                cx.fill(0.0);
                for (j, xj) in x.iter().enumerate() {
                    for (v, c) in cx.iter_mut().zip(&self.ct[j * dense..(j + 1) * dense]) {
                        *v += c * xj;
                    }
                }
            }
            let mut worst = 0.0;
            // No scan when a hinted row entered.
            let scanned = if pick.is_none() { m } else { 0 };
            for row in 0..scanned {
                let off = self.off[row];
                if off > 0.0 {
                    continue;
                }
                let k = self.dense_pos[row];
                let v = if k == usize::MAX {
                    self.row_dot(qp, row, x)
                } else if column_scan {
                    self.cx[k]
                } else {
                    dot(qp.row(row), x)
                };
                let below = qp.l[row] - v - off;
                let above = v - qp.u[row] - off;
                if below > worst
                    && below > self.tol_l[row]
                    && below - self.tol_l[row] > round * self.norm_of(qp, row)
                {
                    worst = below;
                    pick = Some((row, 1));
                }
                if above > worst
                    && above > self.tol_u[row]
                    && above - self.tol_u[row] > round * self.norm_of(qp, row)
                {
                    worst = above;
                    pick = Some((row, -1));
                }
            }
            let Some((row, side)) = pick else {
                // The scan above found every inequality met. When the way here went through a
                // much larger x (an ill-conditioned start, `−H⁻¹g` far out) or left rows
                // settled, the rest is checked too: the active rows are refined as exactly as
                // the factorisation allows, then the equalities and settled rows, which the
                // scan does not test. An answer that misses one is never returned. (A smooth
                // solve has met its equalities to rounding when they entered.)
                let rough = settled_any || x_peak > 1e3 * (1.0 + xmax);
                if rough {
                    self.refine(qp, x, &dims);
                    self.refine(qp, x, &dims);
                    let miss = self.worst_miss(qp, x, true);
                    if miss > 1.0 {
                        return Err(QpError::Numerical(format!(
                            "the active-set answer misses a row by {miss:.1} times its tolerance"
                        )));
                    }
                }
                return Ok(QpInfo {
                    iterations,
                    active: dims.q,
                });
            };
            self.set_normal(qp, row, side);
            let bound = if side > 0 { qp.l[row] } else { -qp.u[row] };
            let mut s = self.normal_dot(x) - bound;
            let mut u_new = 0.0;
            loop {
                iterations += 1;
                if iterations > max_iter {
                    return Err(QpError::MaxIterations(iterations - 1));
                }
                self.compute_d(&dims);
                let zn = self.compute_steps(&dims);
                // Largest dual step that keeps the active inequalities' multipliers ≥ 0.
                let mut t1 = f64::INFINITY;
                let mut drop: Option<usize> = None;
                for k in n_eq..dims.q {
                    if self.rr[k] > 0.0 {
                        let ratio = self.act_u[k] / self.rr[k];
                        if ratio < t1 {
                            t1 = ratio;
                            drop = Some(k);
                        }
                    }
                }
                let dd: f64 = self.d[..n].iter().map(|v| v * v).sum();
                if zn <= dtol2 * dd || zn == 0.0 {
                    // The normal lies in the span of the active ones: a pure dual step.
                    let Some(k) = drop else {
                        // No multiplier can give way: the row contradicts the active set
                        // (a Farkas certificate, the dual direction), unless its miss is
                        // within the rounding of the dependency, as for the second row of a
                        // pinned pair. Then it is met as well as the active rows allow.
                        let allowed = self.dependency_allowance(qp, &dims, bound, row, xmax);
                        // The active rows exactly first: the miss left is then the
                        // certificate's, not the rounding of a long way to this x.
                        self.refine(qp, x, &dims);
                        let s = self.normal_dot(x) - bound;
                        if -s <= allowed {
                            self.is_settled[row] = true;
                            self.off[row] = f64::INFINITY;
                            settled_any = true;
                            break;
                        }
                        return Err(QpError::Infeasible);
                    };
                    for i in 0..dims.q {
                        self.act_u[i] -= t1 * self.rr[i];
                    }
                    u_new += t1;
                    self.drop_constraint(k, &mut dims);
                    continue;
                }
                let t2 = -s / zn;
                let t = t1.min(t2);
                for (xi, zi) in x.iter_mut().zip(&self.z[..n]) {
                    *xi += t * zi;
                }
                for i in 0..dims.q {
                    self.act_u[i] -= t * self.rr[i];
                }
                u_new += t;
                s += t * zn;
                if t2 <= t1 {
                    self.add_to_factorisation(&mut dims);
                    self.act_row.push(row);
                    self.act_side.push(side);
                    self.act_u.push(u_new);
                    self.off[row] = f64::INFINITY;
                    break;
                }
                if let Some(k) = drop {
                    self.drop_constraint(k, &mut dims);
                }
            }
        }
    }
}

/// Lists the columns of `row`'s `count` nonzeros into `nz` from `pos` on (ascending), and
/// returns the next free slot. `nz` has a spare slot past the last row's.
#[inline(always)]
fn list_nonzeros(row: &[f64], count: usize, nz: &mut [u32], mut pos: usize) -> usize {
    let end = pos + count;
    // Short rows (a small arm's): each column written at the next free slot, which moves on
    // only past a nonzero, with no branch per entry (the spare slot takes the writes after
    // the last). Long ones: eight entries tested at once and their nonzeros taken from the
    // mask, stopping at the last, since the count is known: a store per entry costs more
    // than the few nonzeros.
    let mut base = 0;
    if row.len() >= 16 {
        for (k, chunk) in row.chunks_exact(8).enumerate() {
            if pos == end {
                return pos;
            }
            let mut mask = nonzero_mask8(chunk);
            while mask != 0 {
                nz[pos] = (8 * k) as u32 + mask.trailing_zeros();
                pos += 1;
                mask &= mask - 1;
            }
        }
        base = row.len() - row.len() % 8;
    }
    for (j, v) in row[base..].iter().enumerate() {
        nz[pos] = (base + j) as u32;
        pos += usize::from(*v != 0.0);
    }
    pos
}

/// Bit `k` set where `chunk[k]` is not zero (NaN included), for a chunk of eight: a compare
/// and a shift per entry, with no branch, which the compiler turns into vector compares.
#[inline(always)]
fn nonzero_mask8(chunk: &[f64]) -> u32 {
    chunk
        .iter()
        .take(8)
        .enumerate()
        .fold(0, |m, (k, v)| m | (u32::from(*v != 0.0) << k))
}

#[cfg(test)]
#[path = "active_set_tests.rs"]
mod tests;

#[cfg(all(test, feature = "clarabel"))]
#[path = "active_set_props.rs"]
mod props;

#[cfg(test)]
#[path = "active_set_thin.rs"]
mod thin;

#[cfg(test)]
#[path = "active_set_known.rs"]
mod known;
