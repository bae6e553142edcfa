//! The level loop and freezing: the cascade itself.
//!
//! `solve_inner` checks the inputs, has the rows written (`rows.rs`), and solves the levels
//! in priority order. Before level p, `freeze_bounds` turns the rows of every level above
//! into constraints at the answer they reached: equalities at their achieved value, soft
//! inequalities widened by the [`FreezeRule`], hard rows at their own bounds to `freeze_tol`.
//! `solve_level` builds the level's QP (slack variables for its soft inequalities) or hands a
//! level of many soft rows to `eliminated.rs`; `settle` keeps a level from ending worse than
//! where it started, or past a hard bound, by the backend's rounding; `finish_level` records
//! its slacks, which stay frozen below.
//!
//! Relies on: the backend's tolerance (`1e-12·(1 + |bound|)`, `qp_margin`), `screening.rs` for
//! which frozen rows a QP holds, and `vals` (`A·qdot` of the rows above) being valid over the
//! range `vals_ok` says.

use std::sync::Arc;

use super::numerics::{distance, lower, qp_margin, upper};
use super::rows::{row_values, stack_rows};
use super::screening::reach_of;
use super::{Entry, FreezeRule, HierarchicalSolver, Level, MAX_EPS, MAX_ROWS, MIN_EPS, NO_COPY};
use crate::error::SolveError;
use crate::qp::{QpBackend, QpKnown, QpProblem};
use crate::robot::RobotModel;
use crate::task::RowKind;

impl<B: QpBackend> HierarchicalSolver<B> {
    pub(super) fn solve_inner(
        &mut self,
        robot: &dyn RobotModel,
        q: &[f64],
        time: f64,
    ) -> Result<(), SolveError> {
        let n = robot.dof();
        if q.len() != n {
            return Err(SolveError::Dimension {
                expected: n,
                got: q.len(),
            });
        }
        if let Some(index) = q.iter().position(|v| !v.is_finite()) {
            return Err(SolveError::NonFiniteInput { index });
        }
        if self.entries.is_empty() {
            return Err(SolveError::EmptyStack);
        }
        let st = &self.settings;
        if !(MIN_EPS..=MAX_EPS).contains(&st.eps) {
            return Err(SolveError::Settings("eps must be within [1e-12, 1]"));
        }
        if !(0.0..=1e-3).contains(&st.freeze_tol) {
            return Err(SolveError::Settings("freeze_tol must be within [0, 1e-3]"));
        }
        if self.dirty || self.n != n || self.entries.iter().any(|e| e.dim != e.task.dim()) {
            let mut rows = 0usize;
            for e in &self.entries {
                rows += e.task.dim();
                if rows > MAX_ROWS {
                    return Err(SolveError::TooManyRows {
                        task: Arc::from(e.task.name()),
                        level: e.priority,
                        rows: e.task.dim(),
                        max: MAX_ROWS,
                    });
                }
            }
            self.rebuild(n);
        }
        self.update_rows(robot, q, time)?;
        self.prev.iter_mut().for_each(|v| *v = 0.0);
        self.vals_ok = 0..0;
        self.lazy_rows = 0;
        self.qp_list = usize::MAX;
        self.sparse = None;
        self.needed.iter_mut().for_each(|v| *v = false);
        for k in 0..self.levels.len() {
            // Exact frozen equalities match the reference, but rows that depend linearly on
            // each other are consistent only up to rounding; when that makes a level look
            // infeasible, solve it again with those equalities widened like inequalities.
            // The same for a backend that ran out of iterations or lost accuracy: the
            // widened problem is better conditioned. Hard rows are never widened.
            match self.solve_level(k, n, false) {
                Err(SolveError::Qp {
                    source:
                        crate::qp::QpError::Infeasible
                        | crate::qp::QpError::MaxIterations(_)
                        | crate::qp::QpError::Numerical(_),
                    ..
                }) if k > 0 => self.solve_level(k, n, true)?,
                other => other?,
            }
        }
        Ok(())
    }

    /// Freezes the rows of the levels above level `k` at the previous level's answer: their
    /// bounds go to `fl`/`fu`, and `in_qp` says which of them the level's QP holds (all of
    /// them, unless the level screens: see [`SolverSettings::screen_frozen_above`]). Returns
    /// whether the level screens.
    pub(super) fn freeze_bounds(&mut self, k: usize, n: usize, widen_equalities: bool) -> bool {
        let tol = self.settings.freeze_tol;
        let rule = self.settings.freeze_rule;
        let lv = self.levels[k];
        let r0 = lv.rows.0;
        // Decided by the rows' kinds, before their bounds: a widened equality is an inequality.
        let frozen_ineq = lv.ineq_above
            + if widen_equalities {
                lv.soft_eq_above
            } else {
                0
            };
        let screen = frozen_ineq > self.settings.screen_frozen_above;
        let keeps = screen && self.cols && !widen_equalities;
        // Rows frozen by the level above, whose bounds hold as long as qdot stays in the ball
        // (see `lazy_rows`): only those in the QP are frozen again, then the level above's
        // own rows.
        let kept = keeps && self.lazy_rows > 0 && self.lazy_rows <= r0;
        let moved = if kept {
            distance(&self.prev, &self.lazy_at)
        } else {
            f64::INFINITY
        };
        let lazy = kept && moved < self.lazy_radius;
        let lo = if lazy { self.lazy_rows } else { 0 };
        // The level above, eliminated, finished from its watched rows: its other rows'
        // values were not computed, and are not needed (`freeze_watched`).
        let sparse = self
            .sparse
            .take()
            .filter(|&(s0, s1, _)| s1 == r0 && s0 >= lo && self.cols && !widen_equalities);
        let g1 = sparse.map_or(r0, |(s0, _, _)| s0);
        if lazy {
            self.refreeze_qp_rows(lo, n);
            #[cfg(test)]
            {
                self.lazy_freezes += 1;
            }
        }
        self.values_at_prev(n, lo..g1);
        // Valid until this level moves qdot; a final check at its answer makes them valid
        // again (see `finish_level`).
        self.vals_ok = 0..0;
        // This runs over every newly frozen row: first every row as a soft inequality, in
        // passes without branches on the data, then the equalities and hard rows, listed at
        // rebuild, are set right.
        let (v, w) = (&self.vals[lo..g1], &self.slack[lo..g1]);
        let (lb, ub) = (&self.lb[lo..g1], &self.ub[lo..g1]);
        let (fl, fu) = (&mut self.fl[lo..g1], &mut self.fu[lo..g1]);
        // One loop per rule, so that each one's constant widening folds away.
        let mut pass = |before: f64, after: f64| {
            for i in 0..g1 - lo {
                (fl[i], fu[i]) = soft_frozen(lb[i], ub[i], w[i], v[i], before, after);
            }
        };
        match rule {
            FreezeRule::Reference => pass(0.0, tol),
            FreezeRule::Bounded => pass(tol, 0.0),
        }
        for idx in self.special_span(lo..g1) {
            let r = self.special[idx];
            let (l, u) = self.special_bounds(r, widen_equalities);
            self.fl[r] = l;
            self.fu[r] = u;
        }
        let (v, w, soft) = (
            &self.vals[lo..g1],
            &self.slack[lo..g1],
            &self.soft_w[lo..g1],
        );
        let (lb, ub) = (&self.lb[lo..g1], &self.ub[lo..g1]);
        let (fl, fu) = (&self.fl[lo..g1], &self.fu[lo..g1]);
        let (tight, in_qp) = (&mut self.tight[lo..g1], &mut self.in_qp[lo..g1]);
        let needed = &self.needed[lo..g1];
        let inv_norm = if keeps {
            &self.inv_norm[lo..g1]
        } else {
            &[][..]
        };
        for i in 0..g1 - lo {
            let (l, u, v) = (fl[i], fu[i], v[i]);
            // Inequalities the level above ended on (or next to) are likely active here.
            let t = is_tight(l, u, v, tol);
            tight[i] = t;
            in_qp[i] = !screen | (l == u) | t | needed[i];
        }
        let mut radius = f64::INFINITY;
        if keeps {
            // How far qdot may move before a row left out of the QP could leave the interval
            // in which its frozen bounds do not depend on its value, or come within `2·tol`
            // (and rounding) of its end, where it would be tight: that interval is
            // `[lb + w, ub + w]` for a soft row, `[lb, ub]` for a hard one.
            let mut lanes = [f64::INFINITY; 4];
            let reach = |i: usize| {
                let shift = soft[i] * w[i];
                let room = lower(v[i] - (lb[i] + shift), (ub[i] + shift) - v[i]);
                let r = reach_of(room, v[i], tol, inv_norm[i]);
                if in_qp[i] { f64::INFINITY } else { r }
            };
            let len = g1 - lo;
            for b in 0..len / 4 {
                for (l, m) in lanes.iter_mut().enumerate() {
                    *m = lower(*m, reach(4 * b + l));
                }
            }
            for i in 4 * (len / 4)..len {
                lanes[0] = lower(lanes[0], reach(i));
            }
            radius = lanes.iter().fold(f64::INFINITY, |m, v| m.min(*v));
        }
        if let Some((s0, _, reach)) = sparse {
            radius = lower(radius, self.freeze_watched(s0, r0, n, screen, reach));
        }
        if lazy {
            radius = radius.min(self.lazy_radius - moved);
            // The list of rows in the QP goes on with the new ones, still in stack order.
            for r in lo..r0 {
                self.qp_rows[self.qp_count] = r;
                self.qp_count += usize::from(self.in_qp[r]);
            }
            self.qp_list = r0;
        } else {
            self.qp_list = usize::MAX;
        }
        if keeps {
            // The rounding of a row's value, at most about `n·2⁻⁵³·‖a‖₁·‖qdot‖∞`, is covered
            // many times over.
            let xmax = self.prev.iter().fold(0.0f64, |m, v| m.max(v.abs()));
            self.lazy_radius = radius - 1e-12 * (n as f64).sqrt() * (1.0 + xmax);
            self.lazy_rows = r0;
            self.lazy_at.copy_from_slice(&self.prev);
        } else {
            self.lazy_rows = 0;
        }
        screen
    }

    /// The frozen bounds of an equality or hard row `r` (one of `special`) at `vals[r]`.
    #[inline(always)]
    pub(super) fn special_bounds(&self, r: usize, widen_equalities: bool) -> (f64, f64) {
        let tol = self.settings.freeze_tol;
        let (lb, ub, w, v) = (self.lb[r], self.ub[r], self.slack[r], self.vals[r]);
        if self.kinds[r] == RowKind::Equality && (!widen_equalities || self.hard[r]) {
            // An equality stays an equality at its achieved value, as in the reference;
            // a hard one is never widened, not even to retry a level.
            (lb + w, lb + w)
        } else if self.hard[r] {
            // A hard row keeps its bounds at every depth, to `freeze_tol` relative to the
            // row's size: the bounded rule, whose margin does not add up level by level,
            // scaled so that a row of any size gets the same relative margin.
            let t = tol * self.hard_norm[r];
            (lower(lb - t, v), upper(ub + t, v))
        } else {
            // A widened soft equality: the general rule, already applied.
            (self.fl[r], self.fu[r])
        }
    }

    /// Row `r`'s frozen bounds at `vals[r]`, equalities not widened (the lazy freeze and the
    /// freeze of watched rows, which never retry).
    #[inline(always)]
    pub(super) fn frozen_at(&self, r: usize, before: f64, after: f64) -> (f64, f64) {
        if self.kinds[r] == RowKind::Equality || self.hard[r] {
            self.special_bounds(r, false)
        } else {
            let (lb, ub, w, v) = (self.lb[r], self.ub[r], self.slack[r], self.vals[r]);
            soft_frozen(lb, ub, w, v, before, after)
        }
    }

    /// The indices in `special` of the equality and hard rows within `rows`.
    pub(super) fn special_span(&self, rows: std::ops::Range<usize>) -> std::ops::Range<usize> {
        let first = self.special.partition_point(|&r| r < rows.start);
        let end = self.special.partition_point(|&r| r < rows.end);
        first..end.max(first)
    }

    /// `vals[range] = A·prev`, for the rows of `range` whose values are not there already.
    pub(super) fn values_at_prev(&mut self, n: usize, range: std::ops::Range<usize>) {
        let (lo, hi) = (
            self.vals_ok.start.max(range.start),
            self.vals_ok.end.min(range.end),
        );
        let parts = if lo < hi {
            [range.start..lo, hi..range.end]
        } else {
            [range, 0..0]
        };
        for part in parts {
            if !part.is_empty() {
                row_values(&stack_rows!(self), n, part, &self.prev, &mut self.vals);
            }
        }
    }

    /// Writes the frozen rows in the QP (`in_qp`) of the levels above row `r0` as constraints
    /// of a QP with `nv` variables (the first `n` are qdot), with their hint and their
    /// nonzeros (`qp_nz`, `qp_cols`). Returns how many. With `copy` false, only the hint and
    /// the nonzeros: the QP reads the rows where they are (see `solve_level`).
    pub(super) fn write_frozen(&mut self, r0: usize, n: usize, nv: usize, copy: bool) -> usize {
        let mut m = 0;
        self.hint.clear();
        self.qp_cols.clear();
        if copy && self.c_width != nv {
            // Rows of another width: no copy is where its tag says.
            self.c_tag[..self.c_tagged].fill(NO_COPY);
            self.c_tagged = 0;
            self.c_width = nv;
        }
        if self.qp_list != r0 {
            self.list_qp_rows(r0);
        }
        let count = self.qp_count;
        for idx in 0..count {
            let r = self.qp_rows[idx];
            if copy {
                // The same row, at the same width, not written since its last copy here: the
                // copy is there already.
                let tag = (r, nv, self.a_stamp[r]);
                if self.c_tag[m] != tag {
                    let crow = &mut self.c[m * nv..(m + 1) * nv];
                    crow[..n].copy_from_slice(&self.a[r * n..(r + 1) * n]);
                    if nv > n {
                        crow[n..].fill(0.0);
                    }
                    self.c_tag[m] = tag;
                    self.c_tagged = self.c_tagged.max(m + 1);
                }
                self.l[m] = self.fl[r];
                self.u[m] = self.fu[r];
            }
            self.list_qp_nonzeros(m, r, None);
            if count >= HINT_ROWS && self.tight[r] {
                self.hint.push(m);
            }
            m += 1;
        }
        m
    }

    pub(super) fn solve_level(
        &mut self,
        k: usize,
        n: usize,
        widen_equalities: bool,
    ) -> Result<(), SolveError> {
        let lv = self.levels[k];
        if lv.eliminate {
            return self.solve_level_eliminated(k, n, widen_equalities);
        }
        let (r0, r1) = lv.rows;
        let eps = self.settings.eps;
        let eq_slacks = self.equality_slacks(k, n);
        let nv = n + lv.n_soft_ineq + if eq_slacks { lv.n_soft_eq } else { 0 };

        let screen = self.freeze_bounds(k, n, widen_equalities);

        // A level without soft equality rows minimises ½ε‖qdot‖² + ½‖w‖², whose unique
        // optimum is (0, 0) whenever zero meets every constraint. That is the common case for a
        // level of limits (a robot inside its limits, above its table), and it skips the
        // factorisation of an (n + slacks)-sized QP, the largest of the cascade.
        let has_soft_equality =
            (r0..r1).any(|r| !self.hard[r] && self.kinds[r] == RowKind::Equality);
        let zero_is_optimal = self.settings.zero_shortcut
            && !has_soft_equality
            && self.fl[..r0]
                .iter()
                .zip(&self.fu[..r0])
                .all(|(l, u)| *l <= 0.0 && 0.0 <= *u)
            && (r0..r1)
                .filter(|&r| self.hard[r] || self.kinds[r].is_inequality())
                .all(|r| self.lb[r] <= 0.0 && 0.0 <= self.ub[r]);
        self.qp_solved[k] = !zero_is_optimal;
        if zero_is_optimal {
            self.x[..nv].fill(0.0);
        } else {
            // Objective: ½‖A_E·qdot − b_E‖² + ½ε‖qdot‖² + ½‖w‖².
            self.clear_h(nv);
            let h = &mut self.h[..nv * nv];
            let g = &mut self.g[..nv];
            g.fill(0.0);
            for i in 0..n {
                h[i * nv + i] = eps;
            }
            for i in n..nv {
                h[i * nv + i] = 1.0;
            }
            // H stays diagonal while every square added is of a row with one nonzero.
            self.h_diagonal = true;
            for r in r0..r1 {
                if eq_slacks || self.hard[r] || self.kinds[r] != RowKind::Equality {
                    continue;
                }
                self.h_diagonal &= self.nz_len[r] <= 1;
                self.add_row_square(r, n, nv, self.lb[r]);
            }
            self.h_dirty = nv * nv;
            self.h_clean = if self.h_diagonal { nv } else { usize::MAX };
            // A QP of every frozen row in stack order and nothing else (no slack columns, no
            // hard rows of its own, nothing screened: a level of soft equalities, a posture)
            // reads the stack's rows and their frozen bounds where they are: the same C, l
            // and u, without writing them.
            let direct = nv == n && !screen && (r0..r1).all(|r| !self.hard[r]);
            // Screened: again with the frozen rows the answer missed, until it misses none.
            loop {
                // Constraints: frozen higher levels, then this level's hard rows and soft
                // inequalities.
                let mut m = self.write_frozen(r0, n, nv, !direct);
                let mut w_col = n;
                for r in r0..r1 {
                    // A soft row with a slack variable: an inequality, or an equality of a
                    // badly scaled level.
                    let with_slack = !self.hard[r] && (eq_slacks || self.kinds[r].is_inequality());
                    if !self.hard[r] && !with_slack {
                        continue;
                    }
                    let crow = &mut self.c[m * nv..(m + 1) * nv];
                    crow[..n].copy_from_slice(&self.a[r * n..(r + 1) * n]);
                    if nv > n {
                        crow[n..].fill(0.0);
                    }
                    self.c_tag[m] = NO_COPY;
                    if with_slack {
                        crow[w_col] = -1.0;
                    }
                    self.list_qp_nonzeros(m, r, with_slack.then_some(w_col));
                    w_col += usize::from(with_slack);
                    self.l[m] = self.lb[r];
                    self.u[m] = self.ub[r];
                    m += 1;
                }
                // Unscreened, every frozen row is in the QP: rows `..r0`, in order.
                debug_assert!(!direct || m == r0);
                let (c, l, u) = if direct {
                    (&self.a[..m * n], &self.fl[..m], &self.fu[..m])
                } else {
                    (&self.c[..m * nv], &self.l[..m], &self.u[..m])
                };
                let qp = QpProblem {
                    n: nv,
                    h: &self.h[..nv * nv],
                    g: &self.g[..nv],
                    c,
                    l,
                    u,
                };
                // Rows written from the stack's, checked finite in `update_rows`, with their
                // lists of nonzeros; H diagonal as `h_diagonal` says.
                let known = QpKnown {
                    c_finite: true,
                    h_diagonal: self.h_diagonal,
                    row_nonzeros: &self.qp_nz[..m],
                    nonzero_columns: &self.qp_cols,
                };
                let x = &mut self.x[..nv];
                self.backend
                    .solve_known(&qp, &known, x, &self.hint)
                    .map_err(|source| level_error(&self.entries, &lv, source))?;
                if let Some(i) = x.iter().position(|v| !v.is_finite()) {
                    return Err(level_error(
                        &self.entries,
                        &lv,
                        crate::qp::QpError::Numerical(format!("x[{i}] is not finite")),
                    ));
                }
                if !screen || self.answer_meets_the_rest(r0, n) {
                    break;
                }
            }
            self.settle(k, n, nv, false, eq_slacks);
        }
        self.qdot.copy_from_slice(&self.x[..n]);
        self.finish_level(k, n);
        Ok(())
    }

    /// Row `m` of the QP is stack row `r` (and, with `slack`, a slack column there): its count
    /// of nonzeros and their columns for [`QpKnown`], from the row's list when it has one
    /// (`u32::MAX`, not known, for a dense row). Inlined: it runs for every row of every QP,
    /// and as a call it cost a 30-joint chain 1.4 % more instructions per cycle.
    #[inline(always)]
    fn list_qp_nonzeros(&mut self, m: usize, r: usize, slack: Option<usize>) {
        let len = self.nz_len[r];
        self.qp_nz[m] = len;
        if len == u32::MAX {
            return;
        }
        let cap = self.nz_cap;
        self.qp_cols
            .extend_from_slice(&self.nz_idx[r * cap..r * cap + len as usize]);
        if let Some(col) = slack {
            self.qp_nz[m] = len + 1;
            self.qp_cols.push(col as u32);
        }
    }

    /// Zeros `h` for a QP of `nv` variables, but for its diagonal (which the caller writes):
    /// only the entries that may not be zero already (`h_clean`, `h_dirty`), so that a run of
    /// diagonal `H`s (a long chain's levels, of slacks and a posture) clears nv entries, not
    /// nv². The same `H`, bit for bit, as clearing it all.
    fn clear_h(&mut self, nv: usize) {
        let clean = self.h_clean;
        if clean == usize::MAX {
            // Every entry from `h_dirty` on is zero.
            self.h[..self.h_dirty].fill(0.0);
        } else if clean != nv {
            // Zero but for the diagonal of the `clean × clean` layout.
            for i in 0..clean {
                self.h[i * (clean + 1)] = 0.0;
            }
        }
    }

    /// Whether level `k`'s soft equalities enter its QP as constraints with slack variables
    /// (`A_E·qdot − w_E = b_E`, cost `½‖w_E‖²`) instead of as squares in `H`: the same
    /// problem, but `H = εI + A_Eᵀ·A_E` formed from rows much larger than `√ε` is singular to
    /// rounding (its rounding, about `n·2⁻⁵²·max‖a‖²`, swamps `ε` in the directions the rows
    /// leave free, and Cholesky fails or loses those directions), while the slack form keeps
    /// `H = diag(εI, I)` and leaves the rows' scale to the constraints, whose factorisation is
    /// orthogonal. Chosen when that rounding exceeds `10⁻⁶·ε`, for levels of at most
    /// [`EQ_SLACK_ROWS`] soft equalities (beyond, the workspace would grow with their square);
    /// rows of ordinary size (a Jacobian's, a posture's) never reach it.
    fn equality_slacks(&self, k: usize, n: usize) -> bool {
        let lv = self.levels[k];
        if lv.n_soft_eq == 0 || lv.n_soft_eq > EQ_SLACK_ROWS {
            return false;
        }
        if n >= SLACK_FORM_JOINTS && 4 * lv.n_soft_eq <= n {
            return true;
        }
        let (r0, r1) = lv.rows;
        let mut big = 0.0f64;
        for r in r0..r1 {
            if !self.hard[r] && self.kinds[r] == RowKind::Equality {
                // Over the row's nonzeros when it is sparse (a posture's row has one): the
                // same sum of squares, bit for bit.
                big = big.max(self.row_dot(r, n, &self.a[r * n..(r + 1) * n]));
            }
        }
        n as f64 * f64::EPSILON * big > 1e-6 * self.settings.eps
    }

    /// Checks a level's answer in `x` (`nv` variables, `nv = n` for an eliminated level)
    /// against the level above's answer `p`, which meets every frozen row: their bounds are
    /// widened to contain it.
    ///
    /// When a level leaves qdot little or no freedom (its frozen equalities fix it, or nearly),
    /// the backend re-solves those rows, and its rounding, amplified by their conditioning,
    /// moves qdot for nothing; a frozen hard bound that depends on those equalities is then
    /// met only to the backend's redundancy tolerance (1e-9), so a joint limit could drift
    /// past its margin at every level. So, when `p` also meets this level's own hard rows
    /// (not frozen yet; if not, `x` stands):
    /// - the level never ends worse than where it started: if `x` costs more than `p` in the
    ///   level's objective (known here only for a level that is not eliminated), `p` stays;
    /// - `x` is pulled back toward `p`, along the segment between them, until every hard
    ///   inequality meets its frozen bounds (its own bounds for this level's rows) to the
    ///   QP's tolerance `1e-12·(1 + |bound|)`. All rows are linear and `p` meets them, so the
    ///   point found meets them too, and the objective, convex, is no worse than at `p`.
    pub(super) fn settle(
        &mut self,
        k: usize,
        n: usize,
        nv: usize,
        eliminated: bool,
        eq_slacks: bool,
    ) {
        if k == 0 {
            // Level 1 starts from qdot = 0: nothing was frozen, and zero need not meet its
            // hard rows.
            return;
        }
        let (r0, r1) = self.levels[k].rows;
        self.x_prev[..n].copy_from_slice(&self.prev);
        let mut w_col = n;
        for r in r0..r1 {
            let hard = self.hard[r];
            if !hard && (eliminated || !(eq_slacks || self.kinds[r].is_inequality())) {
                continue;
            }
            let v = self.row_dot(r, n, &self.prev);
            let (lb, ub) = (self.lb[r], self.ub[r]);
            if hard {
                if v < lb - qp_margin(lb) || v > ub + qp_margin(ub) {
                    return;
                }
            } else {
                // The row's slack at its optimum for this qdot: the bound violation.
                self.x_prev[w_col] = v - v.clamp(lb, ub);
                w_col += 1;
            }
        }
        if !eliminated && self.costs_more(nv) {
            self.x[..nv].copy_from_slice(&self.x_prev[..nv]);
            return;
        }
        let tol = self.settings.freeze_tol;
        let mut t = 1.0f64;
        for idx in self.special_span(0..r1) {
            let r = self.special[idx];
            if !self.hard[r] || self.kinds[r] == RowKind::Equality {
                continue;
            }
            let vx = self.row_dot(r, n, &self.x[..n]);
            let (lb, ub) = (self.lb[r], self.ub[r]);
            // Within its own bounds, x is within the wider ones below (frozen bounds only
            // widen them, and the margins too): most rows, which then need nothing more.
            if lb <= vx && vx <= ub {
                continue;
            }
            let vp = self.row_dot(r, n, &self.prev);
            // A frozen hard row's bounds, as `special_bounds` gives them at `p`.
            let (lo, hi) = if r < r0 {
                let m = tol * self.hard_norm[r];
                (lower(lb - m, vp), upper(ub + m, vp))
            } else {
                (lb, ub)
            };
            let (lo, hi) = (lo - qp_margin(lo), hi + qp_margin(hi));
            if vx > hi && vx > vp {
                t = t.min((hi - vp) / (vx - vp));
            } else if vx < lo && vx < vp {
                t = t.min((lo - vp) / (vx - vp));
            }
        }
        if t < 1.0 {
            let t = t.max(0.0);
            for (x, p) in self.x[..nv].iter_mut().zip(&self.x_prev[..nv]) {
                *x = p + t * (*x - p);
            }
        }
    }

    /// Whether the QP's answer `x` costs more than `x_prev` in the level's objective
    /// `½xᵀHx + gᵀx`.
    pub(super) fn costs_more(&self, nv: usize) -> bool {
        // f(x) − f(p) = dᵀ(H·(p + x)/2 + g) with d = x − p: one product, and no cancellation
        // between two nearly equal costs.
        let (h, g) = (&self.h[..nv * nv], &self.g[..nv]);
        let (x, p) = (&self.x[..nv], &self.x_prev[..nv]);
        let mut rise = 0.0;
        if self.h_diagonal {
            // The one term of each row's sum that is not an exact zero: the same value (a
            // sum of zeros is a zero, whose sign cannot change `rise > 0`).
            for i in 0..nv {
                let d = x[i] - p[i];
                if d != 0.0 {
                    rise += d * (h[i * nv + i] * 0.5 * (x[i] + p[i]) + g[i]);
                }
            }
            return rise > 0.0;
        }
        for i in 0..nv {
            let d = x[i] - p[i];
            if d == 0.0 {
                continue;
            }
            let hm: f64 = h[i * nv..(i + 1) * nv]
                .iter()
                .zip(x.iter().zip(p))
                .map(|(hij, (xj, pj))| hij * 0.5 * (xj + pj))
                .sum();
            rise += d * (hm + g[i]);
        }
        rise > 0.0
    }

    /// Slacks of this level's rows at its own solution (they stay frozen below), its
    /// residual, and its qdot.
    pub(super) fn finish_level(&mut self, k: usize, n: usize) {
        let (r0, r1) = self.levels[k].rows;
        let mut r2 = 0.0;
        // The rows above are `A·qdot` already when the level's last check was at its answer;
        // if not, the next level's freeze computes those it needs.
        let above = self.vals_ok.start == 0 && self.vals_ok.end >= r0;
        row_values(&stack_rows!(self), n, r0..r1, &self.qdot, &mut self.vals);
        self.vals_ok = if above { 0..r1 } else { r0..r1 };
        for r in r0..r1 {
            let v = self.vals[r];
            let w = v - v.clamp(self.lb[r], self.ub[r]);
            self.slack[r] = w;
            r2 += w * w;
        }
        self.residuals[k] = r2.sqrt();
        self.qdot_levels[k * n..(k + 1) * n].copy_from_slice(&self.qdot);
        self.prev.copy_from_slice(&self.qdot);
    }
}

/// From this many joints on, a level with few soft equalities (at most a quarter of the
/// joints) takes them as constraints with slack variables whatever their scale: `H` is then
/// diagonal, factorised in `O(n)` instead of `O(n³)`, and each equality costs the active set
/// `O(n²)` to enter. Below it, the dense factorisation of a small `H` is cheaper.
pub(super) const SLACK_FORM_JOINTS: usize = 16;

/// The most soft equality rows a level may have for its QP to take them as constraints with
/// slack variables when they are badly scaled (see `equality_slacks`).
pub(super) const EQ_SLACK_ROWS: usize = 64;

/// From this many frozen rows in a level's QP on, the rows tight at the level above's answer
/// are passed to the backend as a hint ([`QpBackend::solve_hinted`]); smaller QPs (and a
/// screened level's QP is usually small) take the most violated row first, which costs a scan
/// of few rows and, measured, enters fewer rows.
pub(super) const HINT_ROWS: usize = 64;

/// The error of a level's QP, naming the level and its first task.
pub(super) fn level_error(entries: &[Entry], lv: &Level, source: crate::qp::QpError) -> SolveError {
    SolveError::Qp {
        level: lv.priority,
        task: Arc::from(entries[lv.first_entry].task.name()),
        source,
    }
}

/// `(before, after)` of a soft row's frozen bounds (see [`soft_frozen`]) under `rule`: the
/// reference rule widens after the min/max, the bounded rule before.
pub(super) fn widening(rule: FreezeRule, tol: f64) -> (f64, f64) {
    match rule {
        FreezeRule::Reference => (0.0, tol),
        FreezeRule::Bounded => (tol, 0.0),
    }
}

/// A soft row's frozen bounds at value `v`, with slack `w`, widened by `before` and `after`
/// (see [`widening`]); `x − 0` is `x`, so one formula gives either rule bit for bit.
///
/// A row whose bounds meet (`lb = ub`: equal as written, or crossed and met in the middle) is
/// an equality whatever its declared kind, and is frozen as one, at `lb + w`, the value its
/// level achieved: so crossed soft bounds leave the levels below what the midpoint equality
/// leaves them.
#[inline(always)]
pub(super) fn soft_frozen(lb: f64, ub: f64, w: f64, v: f64, before: f64, after: f64) -> (f64, f64) {
    let l = lower(lb + w - before, v) - after;
    let u = upper(ub + w + before, v) + after;
    if lb == ub { (lb + w, lb + w) } else { (l, u) }
}

/// Whether a frozen inequality `[l, u]` is tight at `v`: the level above ended on it, or next
/// to it (within `2·tol` and rounding).
#[inline(always)]
pub(super) fn is_tight(l: f64, u: f64, v: f64, tol: f64) -> bool {
    let near = 2.0 * tol + 1e-12 * (1.0 + v.abs());
    (l != u) & ((u - v <= near) | (v - l <= near))
}
