//! The active set's linear algebra: the factorisation of `H` (Cholesky, or the diagonal's
//! square root), the steps of the dual method on `J = L⁻ᵀ·Q` and `R` (a normal's `d = Jᵀ·n`,
//! the primal and dual directions, adding and dropping a row by Givens rotations, the Newton
//! correction onto the active rows) in the full and the thin form (see the parent's module
//! doc), and the products over sparse rows. The parent, `active_set.rs`, holds the settings,
//! the workspace and the iteration that calls these.

use super::{ActiveSetBackend, QpProblem};

/// In-place Cholesky of a row-major SPD matrix into its lower triangle. False if not SPD.
pub(crate) fn cholesky(h: &[f64], l: &mut [f64], n: usize) -> bool {
    if h.len() < n * n || l.len() < n * n {
        return false;
    }
    for i in 0..n {
        // Row i of L so far, and the rows above it: sums over p in ascending order, as
        // indexed loops would take them, without an index check per term.
        let (done, rest) = l.split_at_mut(i * n);
        let row_i = &mut rest[..n];
        for k in 0..=i {
            let row_k: &[f64] = if k == i { &[] } else { &done[k * n..k * n + k] };
            let mut s = h[i * n + k];
            if k == i {
                for v in &row_i[..k] {
                    s -= v * v;
                }
            } else {
                for (a, b) in row_i[..k].iter().zip(row_k) {
                    s -= a * b;
                }
            }
            if i == k {
                if s <= 0.0 || !s.is_finite() {
                    return false;
                }
                row_i[i] = s.sqrt();
            } else {
                row_i[k] = s / done[k * n + k];
            }
        }
    }
    true
}

/// Whether the `n × n` matrix `h` is diagonal (every entry off the diagonal exactly zero): a
/// level whose only squares are a posture's, or whose variables are slacks.
/// And whether every entry is finite, in the same pass (both vectorise). Read in strides of
/// `n + 1`, each of which starts with a diagonal entry and goes on with the `n` entries off
/// the diagonal before the next one.
pub(super) fn diagonal_and_finite(h: &[f64], n: usize) -> (bool, bool) {
    let (mut off, mut bits) = (0u64, 0u64);
    for part in h[..n * n].chunks(n + 1) {
        bits |= crate::qp::finite_bits(part[0]);
        let (o, b) = part[1..].iter().fold((0u64, 0u64), |(o, b), x| {
            (o | (x.to_bits() << 1), b | crate::qp::finite_bits(*x))
        });
        off |= o;
        bits |= b;
    }
    (off == 0, bits & (1 << 63) == 0)
}

/// Whether every entry on the diagonal of the `n × n` matrix `h` is finite: all of
/// [`diagonal_and_finite`]'s finiteness test for a matrix known to be diagonal.
pub(super) fn diagonal_finite(h: &[f64], n: usize) -> bool {
    (0..n).fold(0u64, |b, i| b | crate::qp::finite_bits(h[i * n + i])) & (1 << 63) == 0
}

pub(super) struct Dims {
    pub(super) n: usize,
    pub(super) q: usize,
}

impl ActiveSetBackend {
    /// d = Jᵀ·normal. In the thin form, d₁ = Q₁ᵀ·L⁻¹·normal and the rest already rotated into
    /// `d[q] = ‖d₂‖` (zeros after it), with the residual itself in `resid`.
    pub(super) fn compute_d(&mut self, dims: &Dims) {
        let n = dims.n;
        if self.thin {
            self.thin_d(dims);
            return;
        }
        if self.dense_pos[self.cur_row] == usize::MAX {
            let idx = &self.nz[self.nz_at[self.cur_row]..self.nz_at[self.cur_row + 1]];
            for col in 0..n {
                let jc = &self.j[col * n..(col + 1) * n];
                self.d[col] = sparse_dot(jc, idx, &self.normal);
            }
            return;
        }
        for col in 0..n {
            let jc = &self.j[col * n..(col + 1) * n];
            self.d[col] = jc.iter().zip(&self.normal[..n]).map(|(a, b)| a * b).sum();
        }
    }

    /// `normal·x`, over the current row's nonzeros when it is sparse.
    pub(super) fn normal_dot(&self, x: &[f64]) -> f64 {
        let n = x.len();
        if self.dense_pos[self.cur_row] == usize::MAX {
            sparse_dot(
                &self.normal,
                &self.nz[self.nz_at[self.cur_row]..self.nz_at[self.cur_row + 1]],
                x,
            )
        } else {
            dot(&self.normal[..n], x)
        }
    }

    /// `c·x` for row `row`: over its nonzeros for a sparse row.
    pub(super) fn row_dot(&self, qp: &QpProblem<'_>, row: usize, x: &[f64]) -> f64 {
        let c = qp.row(row);
        if self.dense_pos[row] == usize::MAX {
            sparse_dot(c, &self.nz[self.nz_at[row]..self.nz_at[row + 1]], x)
        } else {
            dot(c, x)
        }
    }

    /// z = J₂·d₂ (primal direction), rr = R⁻¹·d₁ (dual direction). Returns ‖d₂‖² = zᵀ·normal.
    pub(super) fn compute_steps(&mut self, dims: &Dims) -> f64 {
        let (n, q) = (dims.n, dims.q);
        let mut zn = 0.0;
        if self.thin {
            // J₂·d₂ = L⁻ᵀ·Q₂·Q₂ᵀ·L⁻¹·normal = L⁻ᵀ·resid.
            for ((zi, s), r) in self.z[..n]
                .iter_mut()
                .zip(&self.scale[..n])
                .zip(&self.resid)
            {
                *zi = s * r;
            }
            if q < n {
                zn = self.d[q] * self.d[q];
            }
        } else {
            self.z[..n].fill(0.0);
        }
        for col in q..n {
            if self.thin {
                break;
            }
            let dc = self.d[col];
            zn += dc * dc;
            if dc != 0.0 {
                let jc = &self.j[col * n..(col + 1) * n];
                for (zi, ji) in self.z[..n].iter_mut().zip(jc) {
                    *zi += ji * dc;
                }
            }
        }
        for i in (0..q).rev() {
            let mut s = self.d[i];
            for k in i + 1..q {
                s -= self.r[k * n + i] * self.rr[k];
            }
            self.rr[i] = s * self.r_inv[i];
        }
        zn
    }

    /// Appends the constraint whose d = Jᵀ·normal is in `self.d` to the factorisation.
    pub(super) fn add_to_factorisation(&mut self, dims: &mut Dims) {
        let (n, q) = (dims.n, dims.q);
        if self.thin {
            // The residual, normalised, is Q₁'s new column; d is already in rotated form.
            // Finite: `d[q]² = zn > 0` made the row enter (see `r_inv` below).
            let ih = 1.0 / self.d[q];
            let qc = &mut self.j[q * n..(q + 1) * n];
            for (o, r) in qc.iter_mut().zip(&self.resid[..n]) {
                *o = r * ih;
            }
        }
        for col in (q + 1..n).rev() {
            let (a, b) = (self.d[col - 1], self.d[col]);
            if b == 0.0 {
                continue;
            }
            let (h, c, s) = givens(a, b);
            self.d[col - 1] = h;
            self.d[col] = 0.0;
            rotate_columns(&mut self.j, n, col - 1, col, c, s);
        }
        for i in 0..=q {
            self.r[q * n + i] = self.d[i];
        }
        // `d[q]² ≈ zn > 0` made the row enter, so `d[q] ≥ 2⁻⁵³⁷`: its reciprocal is finite.
        self.r_inv[q] = 1.0 / self.d[q];
        dims.q += 1;
    }

    /// Removes active constraint `k` and restores the triangular form of R.
    pub(super) fn drop_constraint(&mut self, k: usize, dims: &mut Dims) {
        let (n, q) = (dims.n, dims.q);
        self.off[self.act_row[k]] = 0.0;
        self.act_row.remove(k);
        self.act_side.remove(k);
        self.act_u.remove(k);
        for col in k..q - 1 {
            for i in 0..n {
                self.r[col * n + i] = self.r[(col + 1) * n + i];
            }
        }
        for row in k..q - 1 {
            let (a, b) = (self.r[row * n + row], self.r[row * n + row + 1]);
            if b == 0.0 {
                continue;
            }
            let (_, c, s) = givens(a, b);
            for col in row..q - 1 {
                let (x, y) = (self.r[col * n + row], self.r[col * n + row + 1]);
                self.r[col * n + row] = c * x + s * y;
                self.r[col * n + row + 1] = -s * x + c * y;
            }
            self.r[row * n + row + 1] = 0.0;
            rotate_columns(&mut self.j, n, row, row + 1, c, s);
        }
        for col in k..q - 1 {
            self.r_inv[col] = 1.0 / self.r[col * n + col];
        }
        dims.q -= 1;
    }

    /// The bound of a constraint in the orientation of its normal (`normal·x ≥ bound`).
    pub(super) fn oriented_bound(qp: &QpProblem<'_>, row: usize, side: i8) -> f64 {
        if side < 0 { -qp.u[row] } else { qp.l[row] }
    }

    /// How far the entering row of a dependency `normal ≈ Σ rr_k·n_k` on the active rows may
    /// miss before the dependency proves a contradiction: the rounding of the bounds the
    /// certificate combines (`certify_tol` of them) and of the products at this `x`
    /// (`rounding_tol·‖row‖·‖x‖`).
    pub(super) fn dependency_allowance(
        &mut self,
        qp: &QpProblem<'_>,
        dims: &Dims,
        bound: f64,
        row: usize,
        xmax: f64,
    ) -> f64 {
        let mut b = 1.0 + bound.abs();
        let mut c = self.norm_of(qp, row);
        for k in 0..dims.q {
            let (r, side) = (self.act_row[k], self.act_side[k]);
            b += self.rr[k].abs() * Self::oriented_bound(qp, r, side).abs();
            c += self.rr[k].abs() * self.norm_of(qp, r);
        }
        self.settings.certify_tol * b + self.settings.rounding_tol * c * xmax
    }

    /// One Newton correction of `x` onto the active rows: `Δx = J₁·R⁻ᵀ·r` with `r` their
    /// residuals. It moves within `range(H⁻¹N)`, so stationarity holds with updated
    /// multipliers, and it removes the rounding an ill-conditioned start (`x = −H⁻¹g` may be
    /// huge) leaves in the active rows.
    pub(super) fn refine(&mut self, qp: &QpProblem<'_>, x: &mut [f64], dims: &Dims) {
        let (n, q) = (dims.n, dims.q);
        for k in 0..q {
            let (row, side) = (self.act_row[k], self.act_side[k]);
            let sign = if side < 0 { -1.0 } else { 1.0 };
            let r = Self::oriented_bound(qp, row, side) - sign * self.row_dot(qp, row, x);
            // Rᵀ·y = r, forward (R is upper triangular, column k at k·n).
            let mut y = r;
            for i in 0..k {
                y -= self.r[k * n + i] * self.rr[i];
            }
            self.rr[k] = y * self.r_inv[k];
        }
        if self.thin {
            // J₁·y = L⁻ᵀ·(Q₁·y).
            let dx = &mut self.resid[..n];
            dx.fill(0.0);
            for k in 0..q {
                let y = self.rr[k];
                for (v, qi) in dx.iter_mut().zip(&self.j[k * n..(k + 1) * n]) {
                    *v += qi * y;
                }
            }
            for ((xi, v), s) in x.iter_mut().zip(&*dx).zip(&self.scale[..n]) {
                *xi += s * v;
            }
            return;
        }
        for k in 0..q {
            let y = self.rr[k];
            for (xi, ji) in x.iter_mut().zip(&self.j[k * n..(k + 1) * n]) {
                *xi += ji * y;
            }
        }
    }

    /// The thin form's `compute_d`: w = L⁻¹·normal, d₁ = Q₁ᵀ·w by two passes of classical
    /// Gram–Schmidt (the second takes out what rounding left of Q₁ in the residual), and
    /// `d[q] = ‖w − Q₁·d₁‖`. Rows after `q` are zero, as the full form leaves them rotated.
    pub(super) fn thin_d(&mut self, dims: &Dims) {
        let (n, q) = (dims.n, dims.q);
        for ((r, s), v) in self.resid[..n]
            .iter_mut()
            .zip(&self.scale[..n])
            .zip(&self.normal[..n])
        {
            *r = s * v;
        }
        self.d[..n].fill(0.0);
        for _pass in 0..2 {
            for k in 0..q {
                let qc = &self.j[k * n..(k + 1) * n];
                let c = dot(qc, &self.resid[..n]);
                self.d[k] += c;
                for (r, qi) in self.resid[..n].iter_mut().zip(qc) {
                    *r -= qi * c;
                }
            }
        }
        if q < n {
            self.d[q] = dot(&self.resid[..n], &self.resid[..n]).sqrt();
        }
    }

    /// ‖row‖₁, computed once per solve.
    pub(super) fn norm_of(&mut self, qp: &QpProblem<'_>, row: usize) -> f64 {
        if self.row_norm[row] < 0.0 {
            let c = qp.row(row);
            self.row_norm[row] = if self.dense_pos[row] == usize::MAX {
                self.nz[self.nz_at[row]..self.nz_at[row + 1]]
                    .iter()
                    .map(|&i| c[i as usize].abs())
                    .sum()
            } else {
                c.iter().map(|v| v.abs()).sum()
            };
        }
        self.row_norm[row]
    }

    /// The largest miss at `x` of the rows in `rows` (all rows when `None`), as a multiple of
    /// what a row may miss: `final_tol·(1 + |bound|) + rounding_tol·‖row‖₁·‖x‖∞`. Above 1 is a
    /// failure.
    pub(super) fn worst_miss(
        &mut self,
        qp: &QpProblem<'_>,
        x: &[f64],
        only_unscanned: bool,
    ) -> f64 {
        let xmax = x.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        let mut worst = 0.0f64;
        for row in 0..qp.m() {
            let (l, u) = (qp.l[row], qp.u[row]);
            // The last scan for violations has checked every other row, to a tighter
            // tolerance than this one, at (nearly) this x.
            if only_unscanned && !(self.is_settled[row] || l == u) {
                continue;
            }
            let v = self.row_dot(qp, row, x);
            let allowed = self.settings.final_tol * (1.0 + l.abs().min(u.abs()))
                + self.settings.rounding_tol * self.norm_of(qp, row) * xmax;
            let miss = (l - v).max(v - u).max(0.0);
            worst = worst.max(miss / allowed);
        }
        worst
    }

    pub(super) fn set_normal(&mut self, qp: &QpProblem<'_>, row: usize, side: i8) {
        self.cur_row = row;
        let sign = if side < 0 { -1.0 } else { 1.0 };
        for (v, c) in self.normal[..qp.n].iter_mut().zip(qp.row(row)) {
            *v = sign * c;
        }
    }
}

/// `√(a² + b²)` for a Givens rotation: the plain formula where neither square can overflow or
/// underflow (within 1 ulp, as `hypot`), `hypot` beyond. libm's `hypot` guards every call
/// against both and cost a twentieth of a Panda cycle.
#[inline]
pub(super) fn givens_norm(a: f64, b: f64) -> f64 {
    let m = a.abs().max(b.abs());
    if m > 1e-150 && m < 1e150 {
        (a * a + b * b).sqrt()
    } else {
        a.hypot(b)
    }
}

/// The Givens rotation that takes `(a, b)` to `(h, 0)`: `(h, c, s)` with `c = a/h`, `s = b/h`,
/// formed as products with `1/h`, since a division would sit on the chain of dependent steps
/// of an update (each rotation's `h` feeds the next); divided where `h` is subnormal, whose
/// reciprocal overflows.
#[inline(always)]
pub(super) fn givens(a: f64, b: f64) -> (f64, f64, f64) {
    let h = givens_norm(a, b);
    if h >= f64::MIN_POSITIVE {
        let ih = 1.0 / h;
        (h, a * ih, b * ih)
    } else {
        (h, a / h, b / h)
    }
}

/// (J_a, J_b) ← (c·J_a + s·J_b, −s·J_a + c·J_b) for two columns of a column-major n×n matrix.
fn rotate_columns(j: &mut [f64], n: usize, a: usize, b: usize, c: f64, s: f64) {
    let (lo, hi) = j.split_at_mut(b * n);
    let ja = &mut lo[a * n..(a + 1) * n];
    let jb = &mut hi[..n];
    for (x, y) in ja.iter_mut().zip(jb.iter_mut()) {
        let (xa, yb) = (*x, *y);
        *x = c * xa + s * yb;
        *y = -s * xa + c * yb;
    }
}

pub(crate) fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

/// [`dot`] over the columns `idx` of a sparse row (its nonzeros, in order): the same terms in
/// the same order less exact zeros, so the same bits up to the sign of a zero result.
pub(crate) fn sparse_dot(a: &[f64], idx: &[u32], b: &[f64]) -> f64 {
    idx.iter().map(|&j| a[j as usize] * b[j as usize]).sum()
}
