//! The rows of every task, and the column form.
//!
//! Each cycle starts here: every task writes its rows (`update_rows`), which are checked
//! (finite, bounds that do not cross on hard rows; crossed soft bounds are met in the middle)
//! before anything is solved. A task may keep its constraint matrix from the last cycle
//! (`TaskRows::keep_a`): the solver holds the block, checked and transposed once, until the
//! stack is rebuilt (`Entry::held`).
//!
//! Stacks of many rows (`COLUMN_ROWS`, or any eliminated level) also keep every row column by
//! column (`at`), so that `A·x` over many rows is one pass of independent sums per column
//! (`matvec`) rather than a dependent dot product per row. Both forms add the terms of a row
//! in the same order, so `row_values` gives the same bits from either: the other mechanisms
//! rely on that to use whichever form is there.
//!
//! A row with at most n/4 nonzeros (a joint's limit, a posture's row) also has them listed
//! (`nz_idx`), once per write and kept while they stay where they are, so that its products
//! (`row_dot`, `row_values`, `add_row_square`) cost its nonzeros, not n. They add the same terms
//! in the same order less exact zeros: the same bits again, up to the sign of a zero result.

use std::sync::Arc;

use super::HierarchicalSolver;
use crate::error::SolveError;
use crate::qp::QpBackend;
use crate::qp::active_set::sparse_dot;
use crate::robot::{KinematicsCache, RobotModel};
use crate::task::{RowKind, TaskContext, TaskRows};

impl<B: QpBackend> HierarchicalSolver<B> {
    /// `a_r·x`: over the row's nonzeros when it is sparse, which adds the same terms in the
    /// same order less exact zeros, so the value is `dot`'s bit for bit (up to the sign of a
    /// zero result).
    #[inline(always)]
    pub(super) fn row_dot(&self, r: usize, n: usize, x: &[f64]) -> f64 {
        let a = &self.a[r * n..(r + 1) * n];
        let len = self.nz_len[r];
        if len == u32::MAX {
            return crate::qp::active_set::dot(a, x);
        }
        let cap = self.nz_cap;
        sparse_dot(a, &self.nz_idx[r * cap..r * cap + len as usize], x)
    }

    /// Adds row `r`'s square `½(a·x − b)²` to the objective (`add_square`), over its nonzeros
    /// when it is sparse: the entries it leaves are those the dense loop adds `±0` to, which
    /// leaves a `+0` or a nonzero entry as it is, so `H` and `g` are the same bits.
    pub(super) fn add_row_square(&mut self, r: usize, n: usize, nv: usize, b: f64) {
        let len = self.nz_len[r];
        let a = &self.a[r * n..(r + 1) * n];
        if len == u32::MAX {
            super::numerics::add_square(&mut self.h[..nv * nv], &mut self.g[..nv], nv, a, b);
            return;
        }
        let cap = self.nz_cap;
        let idx = &self.nz_idx[r * cap..r * cap + len as usize];
        for &i in idx {
            let (i, ai) = (i as usize, a[i as usize]);
            self.g[i] -= ai * b;
            for &j in idx {
                self.h[i * nv + j as usize] += ai * a[j as usize];
            }
        }
    }

    /// Updates every task at `q` and checks its rows (`solve`'s first part).
    pub(super) fn update_rows(
        &mut self,
        robot: &dyn RobotModel,
        q: &[f64],
        time: f64,
    ) -> Result<(), SolveError> {
        let n = self.n;
        let kin = match &mut self.kin {
            Some(k) if k.fits(robot) => k,
            slot => slot.insert(KinematicsCache::new(robot)),
        };
        kin.reset(q);
        self.stamp += 1;

        // Rows of every task.
        for e in &mut self.entries {
            let level = e.priority;
            let (r0, r1) = (e.row, e.row + e.dim);
            // Held again only once checked and transposed (below): an error on the way leaves
            // the task to write its rows next time.
            let held = std::mem::replace(&mut e.held, false);
            let mut rows = TaskRows::holding(
                &mut self.a[r0 * n..r1 * n],
                &mut self.lb[r0..r1],
                &mut self.ub[r0..r1],
                n,
                held,
            );
            let mut ctx = TaskContext {
                q,
                time,
                robot,
                kinematics: kin,
            };
            let updated = e.task.update(&mut ctx, &mut rows);
            // A block the task may have written (it kept nothing, or failed on the way) is
            // new to every copy of its rows (`write_frozen`).
            if updated.is_err() || !rows.a_kept() {
                self.a_stamp[r0..r1].fill(self.stamp);
            }
            updated.map_err(|source| SolveError::Task {
                task: Arc::from(e.task.name()),
                level,
                source,
            })?;
            e.kept = rows.a_kept();
            e.error_norm = e.task.error_norm();
            // The whole block at once, without an early exit; the row is looked for only when
            // there is one to name. A kept block was checked when it was written.
            let block = &self.a[r0 * n..r1 * n];
            let a_finite = e.kept || block.iter().fold(true, |ok, v| ok & v.is_finite());
            if !e.kept {
                let cap = self.nz_cap;
                for r in r0..r1 {
                    self.nz_len[r] = index_row(
                        &self.a[r * n..(r + 1) * n],
                        &mut self.nz_idx[r * cap..(r + 1) * cap],
                        self.nz_len[r],
                    );
                }
            }
            if e.hard && !e.kept {
                // Each hard row's norm, for its frozen margin (`freeze_tol·‖a‖`), once per
                // write instead of at every level that freezes or settles it; a kept block's
                // norms are those of its rows already.
                for (r, row) in (r0..r1).zip(block.chunks_exact(n)) {
                    self.hard_norm[r] = row.iter().map(|x| x * x).sum::<f64>().sqrt();
                }
            }
            if e.all_upper && a_finite {
                // Rows `a·x ≤ ub`: lb is −∞, and ub may be any number or +∞ (a free row);
                // only NaN and −∞ are wrong, and no bounds can cross.
                self.lb[r0..r1].fill(f64::NEG_INFINITY);
                let ub_ok = self.ub[r0..r1]
                    .iter()
                    .fold(true, |ok, u| ok & (*u > f64::NEG_INFINITY));
                if ub_ok {
                    continue;
                }
            }
            for r in r0..r1 {
                match self.kinds[r] {
                    RowKind::Equality => self.ub[r] = self.lb[r],
                    RowKind::Upper => self.lb[r] = f64::NEG_INFINITY,
                    RowKind::Lower => self.ub[r] = f64::INFINITY,
                    RowKind::Double => {}
                }
                let (lb, ub) = (self.lb[r], self.ub[r]);
                // NaN fails every comparison: one test covers NaN and the wrong infinity.
                let bounds_ok = lb < f64::INFINITY
                    && ub > f64::NEG_INFINITY
                    && (self.kinds[r] != RowKind::Equality || lb > f64::NEG_INFINITY);
                if !(a_finite && bounds_ok) {
                    let bad = if !self.a[r * n..(r + 1) * n].iter().all(|v| v.is_finite()) {
                        Some("A")
                    } else if lb.is_nan() || lb == f64::INFINITY {
                        Some("lb")
                    } else if ub.is_nan() || ub == f64::NEG_INFINITY {
                        Some("ub")
                    } else if self.kinds[r] == RowKind::Equality && !lb.is_finite() {
                        Some("lb")
                    } else {
                        None
                    };
                    if let Some(what) = bad {
                        return Err(SolveError::NonFiniteRows {
                            task: Arc::from(e.task.name()),
                            level,
                            what,
                            row: r - r0,
                        });
                    }
                }
                if lb > ub {
                    if e.hard {
                        return Err(SolveError::CrossedBounds {
                            task: Arc::from(e.task.name()),
                            level,
                            row: r - r0,
                            lb,
                            ub,
                        });
                    }
                    // A soft damper whose bounds cross (a joint pushed past both of its
                    // margins); meet it in the middle rather than fail the cycle.
                    let mid = 0.5 * (lb + ub);
                    self.lb[r] = mid;
                    self.ub[r] = mid;
                }
            }
        }

        if self.cols {
            // Only the blocks written this cycle; a kept block's columns and norms are those
            // of its rows already.
            for i in 0..self.entries.len() {
                let e = &self.entries[i];
                if !e.kept {
                    self.columns_of(e.row..e.row + e.dim, n);
                }
            }
        }
        for e in &mut self.entries {
            e.held = true;
        }
        Ok(())
    }

    /// The column form and the norms of stack rows `range`.
    pub(super) fn columns_of(&mut self, range: std::ops::Range<usize>, n: usize) {
        let rows = self.lb.len();
        let stride = column_stride(rows);
        // Arms have 6 to 8 joints: at a fixed width each row's entries go to their columns
        // without index checks.
        match n {
            6 => transpose_fixed::<6>(&self.a, &mut self.at, rows, range.clone()),
            7 => transpose_fixed::<7>(&self.a, &mut self.at, rows, range.clone()),
            8 => transpose_fixed::<8>(&self.a, &mut self.at, rows, range.clone()),
            _ => {
                for r in range.clone() {
                    for (j, v) in self.a[r * n..(r + 1) * n].iter().enumerate() {
                        self.at[j * stride + r] = *v;
                    }
                }
            }
        }
        // The rows' norms from the columns: passes of independent sums, in the order a row's
        // own sum would take.
        let inv = &mut self.inv_norm[range.clone()];
        inv.fill(0.0);
        for col in self.at.chunks_exact(stride) {
            for (s, c) in inv.iter_mut().zip(&col[range.clone()]) {
                *s += c * c;
            }
        }
        // A zero row gets the largest number, not an infinity: its products stay finite.
        for s in inv.iter_mut() {
            *s = (1.0 / s.sqrt()).min(f64::MAX);
        }
    }
}

/// From this many rows on, a stack keeps its rows column by column too (`cols`).
pub(super) const COLUMN_ROWS: usize = 64;

/// `A·x` of the stack rows `range` into `out[range]`: from the column form when there is one.
pub(super) fn row_values(
    rows: &StackRows<'_>,
    n: usize,
    range: std::ops::Range<usize>,
    x: &[f64],
    out: &mut [f64],
) {
    let (a, at, nz) = (rows.a, rows.at, rows.len);
    let start = range.start;
    // The column form pays for every row; when most rows of the range are sparse, their
    // nonzeros alone cost less (and give the same bits: both forms add a row's terms in order).
    let dense = nz[range.clone()]
        .iter()
        .map(|l| usize::from(*l == u32::MAX))
        .sum::<usize>();
    let out = &mut out[range.clone()];
    if rows.cols && 4 * dense >= out.len() {
        matvec(at, at.len() / n.max(1), range, x, out);
    } else {
        for (k, (v, row)) in out
            .iter_mut()
            .zip(a[range.start * n..range.end * n].chunks_exact(n))
            .enumerate()
        {
            let len = nz[start + k];
            *v = if len == u32::MAX {
                row.iter().zip(x).map(|(p, q)| p * q).sum()
            } else {
                let at = (start + k) * rows.cap;
                sparse_dot(row, &rows.idx[at..at + len as usize], x)
            };
        }
    }
}

/// The solver's rows as a [`StackRows`], borrowed field by field, so that the same call can
/// write another field of the solver (`row_values(&stack_rows!(self), …, &mut self.vals)`),
/// which a method borrowing the whole solver would not allow.
macro_rules! stack_rows {
    ($s:expr) => {
        $crate::hierarchy::rows::StackRows {
            cols: $s.cols,
            a: &$s.a,
            at: &$s.at,
            idx: &$s.nz_idx,
            len: &$s.nz_len,
            cap: $s.nz_cap,
        }
    };
}
pub(super) use stack_rows;

/// The stack's rows as `row_values` reads them, borrowed apart from the rest of the solver:
/// row by row (`a`), column by column when `cols` (`at`), and the sparse rows' nonzeros
/// (`nz_idx`, `nz_len`, `nz_cap`).
pub(super) struct StackRows<'a> {
    pub(super) cols: bool,
    pub(super) a: &'a [f64],
    pub(super) at: &'a [f64],
    pub(super) idx: &'a [u32],
    pub(super) len: &'a [u32],
    pub(super) cap: usize,
}

/// `out = A·x` over the stack rows `range`, from the column form `at` of a stack of `rows`
/// rows (`out` holds the range). Columns go up to four at a time, so `out` is read and
/// written once per four; each sum still adds its terms in column order, the order of the
/// row form's dot product, so the values are the same bit for bit.
pub(super) fn matvec(
    at: &[f64],
    rows: usize,
    range: std::ops::Range<usize>,
    x: &[f64],
    out: &mut [f64],
) {
    let len = range.len();
    let out = &mut out[..len];
    // Slices of one known length, indexed: the loops vectorise without index checks.
    let col = |j: usize| &at[j * rows + range.start..][..len];
    let mut j = 0;
    while j < x.len() {
        let first = j == 0;
        match x.len() - j {
            1 => {
                let (c0, x0) = (col(j), x[j]);
                if first {
                    for i in 0..len {
                        out[i] = c0[i] * x0;
                    }
                } else {
                    for i in 0..len {
                        out[i] += c0[i] * x0;
                    }
                }
                j += 1;
            }
            2 => {
                let (c0, c1, x0, x1) = (col(j), col(j + 1), x[j], x[j + 1]);
                if first {
                    for i in 0..len {
                        out[i] = c0[i] * x0 + c1[i] * x1;
                    }
                } else {
                    for i in 0..len {
                        out[i] = (out[i] + c0[i] * x0) + c1[i] * x1;
                    }
                }
                j += 2;
            }
            3 => {
                let (c0, c1, c2) = (col(j), col(j + 1), col(j + 2));
                let (x0, x1, x2) = (x[j], x[j + 1], x[j + 2]);
                if first {
                    for i in 0..len {
                        out[i] = (c0[i] * x0 + c1[i] * x1) + c2[i] * x2;
                    }
                } else {
                    for i in 0..len {
                        out[i] = ((out[i] + c0[i] * x0) + c1[i] * x1) + c2[i] * x2;
                    }
                }
                j += 3;
            }
            _ => {
                let (c0, c1, c2, c3) = (col(j), col(j + 1), col(j + 2), col(j + 3));
                let (x0, x1, x2, x3) = (x[j], x[j + 1], x[j + 2], x[j + 3]);
                if first {
                    for i in 0..len {
                        out[i] = ((c0[i] * x0 + c1[i] * x1) + c2[i] * x2) + c3[i] * x3;
                    }
                } else {
                    for i in 0..len {
                        out[i] = (((out[i] + c0[i] * x0) + c1[i] * x1) + c2[i] * x2) + c3[i] * x3;
                    }
                }
                j += 4;
            }
        }
    }
    if x.is_empty() {
        out.fill(0.0);
    }
}

/// Where column `j + 1` of the column form starts after column `j`, for `rows` rows: `rows`,
/// unless the columns would then start 8·rows bytes apart within 256 bytes of a multiple of
/// 4 KiB. Stores that far apart alias in the load/store unit's address check, and a
/// transposition, which writes every column in turn, stalls on each.
pub(super) fn column_stride(rows: usize) -> usize {
    let off = (rows * 8) % 4096;
    if !(256..=3840).contains(&off) {
        rows + 40
    } else {
        rows
    }
}

/// Rows `range` of `at` (`N` columns of `rows`, each `column_stride(rows)` apart) = the
/// transpose of those of the row-major `a` (`rows × N`).
pub(super) fn transpose_fixed<const N: usize>(
    a: &[f64],
    at: &mut [f64],
    rows: usize,
    range: std::ops::Range<usize>,
) {
    let mut chunks = at.chunks_exact_mut(column_stride(rows));
    let len = range.len();
    let mut cols: [&mut [f64]; N] = std::array::from_fn(|_| match chunks.next() {
        Some(c) if range.end <= c.len() => &mut c[range.clone()],
        _ => Default::default(),
    });
    if cols.iter().any(|c| c.len() != len) || a.len() < range.end * N {
        return;
    }
    for (r, row) in a[range.start * N..range.end * N]
        .chunks_exact(N)
        .enumerate()
    {
        for (col, v) in cols.iter_mut().zip(row) {
            col[r] = *v;
        }
    }
}

/// Lists the columns of `row`'s nonzeros in `idx` if they fit in all but its last slot, and
/// returns how many (`u32::MAX` for a row with more: a dense row). `before` is what the last
/// call returned for this row: a row whose nonzeros are where they were (the same count, and
/// every listed column still nonzero) keeps its list, as most rows do from cycle to cycle
/// (limits, postures). Counted in a pass that vectorises, then written without a branch per
/// entry (each column is written at the next free slot, which moves on only past a nonzero;
/// the spare slot takes the writes after the last one): a branch per entry, taken at
/// random, cost more than the products it saves.
fn index_row(row: &[f64], idx: &mut [u32], before: u32) -> u32 {
    let count = row.iter().map(|v| usize::from(*v != 0.0)).sum::<usize>();
    if count + 1 > idx.len() {
        return u32::MAX;
    }
    if before as usize == count
        && idx[..count]
            .iter()
            .fold(true, |ok, &j| ok & (row[j as usize] != 0.0))
    {
        return before;
    }
    let mut len = 0;
    for (j, v) in row.iter().enumerate() {
        idx[len] = j as u32;
        len += usize::from(*v != 0.0);
    }
    len as u32
}
