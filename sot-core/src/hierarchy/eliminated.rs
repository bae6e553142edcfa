//! Eliminated levels: many soft inequalities without slack variables (finite Newton).
//!
//! A level with more soft inequality rows than [`SolverSettings::eliminate_slacks_above`]
//! drops their slacks: each optimal slack is its row's violation, so the level minimises
//! `F(x) = ½ε‖x‖² + ½‖A_E·x − b_E‖² + ½Σ dist(A_i·x, [lb_i, ub_i])²` (convex, piecewise
//! quadratic) under the frozen and hard rows. `minimise_eliminated` takes Newton steps on the
//! rows violated at the current point (finite Newton, Mangasarian 2002): each step is a QP in
//! qdot alone whose Hessian holds only those rows (`eliminated_model`), then a backtracking
//! line search on `F`; a full step that keeps the set of violated rows ends at the exact
//! optimum.
//!
//! After the first step, only the rows that can reach a bound within a ball around the point
//! are looked at (`watch_rows`), for as long as the steps stay inside the ball, which shrinks
//! with them; a level that ends inside it is finished and frozen from those rows alone
//! (`finish_watched`, `freeze_watched`): every other row is inside its bounds by more than
//! `2·freeze_tol`.
//!
//! Relies on: the column form (rows.rs) for passes over all rows, the freezing rules of
//! cascade.rs, and the native backend's tolerance. The answer is the slack formulation's
//! (`tests/many_rows.rs` checks it).
//!
//! [`SolverSettings::eliminate_slacks_above`]: super::SolverSettings::eliminate_slacks_above

use super::HierarchicalSolver;
#[cfg(test)]
use super::cascade::soft_frozen;
use super::cascade::{is_tight, level_error, widening};
use super::numerics::{distance, lower, upper};
use super::rows::{column_stride, matvec};
use super::screening::reach_of;
use crate::error::SolveError;
use crate::qp::active_set::dot;
use crate::qp::{QpBackend, QpProblem};
use crate::task::RowKind;

impl<B: QpBackend> HierarchicalSolver<B> {
    /// `½ε‖x‖² + ½‖A_E·x − b_E‖² + ½Σ dist(A_i·x, [lb_i, ub_i])²` over the level's soft rows:
    /// the level's objective once its inequality slacks are eliminated (each optimal slack is
    /// the row's violation). Leaves `A·x` of the level's rows in `av`, and lists in `cand` the
    /// soft rows that count at `x` (the equalities and the rows violated there). Returns the
    /// cost and how many are listed.
    pub(super) fn eliminated_cost(&mut self, k: usize, x: &[f64]) -> (f64, usize) {
        let (r0, r1) = self.levels[k].rows;
        let mr = r1 - r0;
        let av = &mut self.av[..mr];
        if x.iter().all(|v| *v == 0.0) {
            // The usual start (the limits above were answered by qdot = 0): every product is
            // zero, whatever the rows.
            av.fill(0.0);
        } else {
            matvec(&self.at, column_stride(self.lb.len()), r0..r1, x, av);
        }
        let f = 0.5 * self.settings.eps * x.iter().map(|v| v * v).sum::<f64>();
        let (soft, eq) = (&self.soft_w[r0..r1], &self.eq_w[r0..r1]);
        let (lb, ub) = (&self.lb[r0..r1], &self.ub[r0..r1]);
        let (av, score) = (&self.av[..mr], &mut self.score[..mr]);
        let row = |i: usize| {
            let d = miss(av[i], lb[i], ub[i]);
            score[i] = soft[i] * (d.abs() + eq[i]);
            soft[i] * (d * d)
        };
        let f = f + 0.5 * sum_in_lanes(mr, row);
        let cand = &mut self.cand[..mr];
        let mut count = 0;
        for (i, &s) in self.score[..mr].iter().enumerate() {
            cand[count] = i;
            count += usize::from(s > 0.0);
        }
        (f, count)
    }

    /// The quadratic model of the eliminated cost at the point whose `A·x` is in `av`: the
    /// squares of the rows violated there (and of the equalities). Looks only at the level's
    /// rows listed in `cand[..n_cand]` (the others are known to be met, and were): records
    /// their sides in `side` and returns whether each is the one recorded before.
    pub(super) fn eliminated_model(&mut self, k: usize, n: usize, n_cand: usize) -> bool {
        let (r0, r1) = self.levels[k].rows;
        let mr = r1 - r0;
        let eps = self.settings.eps;
        let (av, kinds, hard) = (&self.av[..mr], &self.kinds[r0..r1], &self.hard[r0..r1]);
        let (lb, ub, side) = (&self.lb[r0..r1], &self.ub[r0..r1], &mut self.side[r0..r1]);
        let violated = &mut self.violated[..mr];
        // Without branches on the data: the side is 2 − 3·below − above (−1 below, 1 above,
        // 2 neither; 0 for an equality), a hard row keeps its side, and the rows of the model
        // are compacted into `violated`.
        let mut count = 0;
        let mut changed = 0u8;
        for &i in &self.cand[..n_cand] {
            let v = av[i];
            let free = 2 - 3 * i8::from(v < lb[i]) - i8::from(v > ub[i]);
            let new = if hard[i] {
                side[i]
            } else if kinds[i] == RowKind::Equality {
                0
            } else {
                free
            };
            changed |= u8::from(side[i] != new);
            side[i] = new;
            violated[count] = i;
            count += usize::from(new != 2 && !hard[i]);
        }
        // Not a layout `clear_h` knows: the next level's QP clears what this one leaves.
        self.h_clean = usize::MAX;
        self.h_dirty = self.h_dirty.max(n * n);
        let h = &mut self.h[..n * n];
        let g = &mut self.g[..n];
        h.fill(0.0);
        g.fill(0.0);
        for i in 0..n {
            h[i * n + i] = eps;
        }
        for &i in &self.violated[..count] {
            let r = r0 + i;
            let b = if self.side[r] == 1 {
                self.ub[r]
            } else {
                self.lb[r]
            };
            let a = &self.a[r * n..(r + 1) * n];
            // Arms have 6 to 8 joints: at a fixed size the 21–36 products unroll without
            // index checks, several times fewer instructions than the general loop.
            match n {
                6 => add_square_upper_fixed::<6>(h, g, a, b),
                7 => add_square_upper_fixed::<7>(h, g, a, b),
                8 => add_square_upper_fixed::<8>(h, g, a, b),
                _ => add_square_upper(h, g, n, a, b),
            }
        }
        for i in 0..n {
            for j in 0..i {
                h[i * n + j] = h[j * n + i];
            }
        }
        changed == 0
    }

    /// The eliminated cost's rows part at `x + d` (`av + ad`), and the list in `cand` of the
    /// level's rows that count anywhere on the segment from `x` to `x + d`: the equalities and
    /// the soft rows violated at either end (a linear function leaves an interval on a segment
    /// only if it does at an end, also in rounded arithmetic, rounding being monotone). Over
    /// the level's rows, or the first `watched` of `watch` (the only ones that can count).
    /// Returns (cost part, rows listed).
    pub(super) fn violations_at_end(&mut self, k: usize, watched: Option<usize>) -> (f64, usize) {
        let (r0, r1) = self.levels[k].rows;
        let mr = r1 - r0;
        let (av, ad) = (&self.av[..mr], &self.ad[..mr]);
        let (lb, ub) = (&self.lb[r0..r1], &self.ub[r0..r1]);
        let (soft, eq) = (&self.soft_w[r0..r1], &self.eq_w[r0..r1]);
        let score = &mut self.score[..mr];
        let cand = &mut self.cand[..mr];
        let mut count = 0;
        if let Some(w) = watched {
            let mut f = 0.0;
            for &i in &self.watch[..w] {
                let (v0, v1) = (av[i], av[i] + ad[i]);
                let (d0, d1) = (miss(v0, lb[i], ub[i]), miss(v1, lb[i], ub[i]));
                f += soft[i] * (d1 * d1);
                cand[count] = i;
                count += usize::from(soft[i] * (d0.abs() + d1.abs() + eq[i]) > 0.0);
            }
            return (0.5 * f, count);
        }
        // Arithmetic only, without branches on the data (this runs over every row of the
        // level): a row's score is positive when it counts on the segment, and the list is
        // made from the scores in a second pass.
        let f = sum_in_lanes(mr, |i| {
            let (v0, v1) = (av[i], av[i] + ad[i]);
            let (d0, d1) = (miss(v0, lb[i], ub[i]), miss(v1, lb[i], ub[i]));
            score[i] = soft[i] * (d0.abs() + d1.abs() + eq[i]);
            soft[i] * (d1 * d1)
        });
        for (i, &s) in score.iter().enumerate() {
            cand[count] = i;
            count += usize::from(s > 0.0);
        }
        (0.5 * f, count)
    }

    /// For the tests: at both ends of a watched step (`x`, and `x + d` with `d` in `step`),
    /// every soft row of level `k` that is not watched is strictly within its bounds.
    #[cfg(test)]
    pub(super) fn check_unwatched(&mut self, k: usize, n: usize, n_watch: usize) {
        self.watched_steps += 1;
        let (r0, r1) = self.levels[k].rows;
        let mut watched = vec![false; r1 - r0];
        for &i in &self.watch[..n_watch] {
            watched[i] = true;
        }
        for (i, &w) in watched.iter().enumerate() {
            let r = r0 + i;
            if w || self.hard[r] {
                continue;
            }
            let a = &self.a[r * n..(r + 1) * n];
            let (at_x, along) = (dot(a, &self.x[..n]), dot(a, &self.step[..n]));
            for v in [at_x, at_x + along] {
                assert!(
                    self.lb[r] < v && v < self.ub[r],
                    "row {i} is not watched but reaches its bounds: {v} in [{}, {}]",
                    self.lb[r],
                    self.ub[r]
                );
            }
        }
    }

    /// After a full step of length `t` (along `d`, whose `A·d` is in `ad`) to the point now in
    /// `x`: moves `av` on to `A·x`, and lists in `watch` the rows of level `k` that can count
    /// anywhere within `radius` of `x`: the equalities, and the soft rows violated or within
    /// `radius·‖a‖₂` of a bound (with a margin for rounding, many times over). Returns how
    /// many.
    pub(super) fn watch_rows(&mut self, k: usize, t: f64, radius: f64) -> usize {
        let (r0, r1) = self.levels[k].rows;
        let mr = r1 - r0;
        let (reach, tol) = self.watch_reach(radius);
        let (av, ad) = (&mut self.av[..mr], &self.ad[..mr]);
        let (lb, ub) = (&self.lb[r0..r1], &self.ub[r0..r1]);
        let (soft, eq, inv) = (
            &self.soft_w[r0..r1],
            &self.eq_w[r0..r1],
            &self.inv_norm[r0..r1],
        );
        let mut count = 0;
        for i in 0..mr {
            av[i] += t * ad[i];
            self.watch[count] = i;
            count += watched_row(av[i], lb[i], ub[i], soft[i], eq[i], inv[i], reach, tol);
        }
        self.watch_at.copy_from_slice(&self.x[..self.n]);
        self.watch_radius = radius;
        count
    }

    /// The reach of a ball of `radius` around `x` in [`watched_row`]'s test, with a rounding
    /// margin, and the freeze tolerance: a row not watched is also `2·freeze_tol` from every
    /// bound, so it is never tight when frozen below (see `freeze_watched`).
    pub(super) fn watch_reach(&self, radius: f64) -> (f64, f64) {
        let xnorm = self.x[..self.n].iter().map(|v| v * v).sum::<f64>().sqrt();
        (
            radius + 1e-9 * (1.0 + xnorm + radius),
            self.settings.freeze_tol,
        )
    }

    /// After a watched step to `x`: when the ball of `radius` around `x` lies within the
    /// watched one, it becomes the watched ball, and the rows watched so far that cannot count
    /// in it (by the test of [`watch_rows`](Self::watch_rows)) leave the list; the rows never
    /// watched stay met in it, being met in the larger ball. Returns how many stay.
    pub(super) fn shrink_watch(&mut self, k: usize, n_watch: usize, radius: f64) -> usize {
        let n = self.n;
        let off = distance(&self.x[..n], &self.watch_at);
        if off + radius > self.watch_radius * (1.0 - 1e-9) {
            return n_watch;
        }
        let r0 = self.levels[k].rows.0;
        let (reach, tol) = self.watch_reach(radius);
        let mut count = 0;
        for idx in 0..n_watch {
            let i = self.watch[idx];
            let r = r0 + i;
            let (v, lb, ub) = (self.av[i], self.lb[r], self.ub[r]);
            let (soft, eq, inv) = (self.soft_w[r], self.eq_w[r], self.inv_norm[r]);
            self.watch[count] = i;
            count += watched_row(v, lb, ub, soft, eq, inv, reach, tol);
        }
        self.watch_at.copy_from_slice(&self.x[..n]);
        self.watch_radius = radius;
        count
    }

    /// The rows part of the eliminated cost at `x + t·d` (`av + t·ad`), over the rows listed in
    /// `cand[..n_cand]` (the only ones that count on the segment).
    pub(super) fn violations_along(&self, k: usize, t: f64, n_cand: usize) -> f64 {
        let (r0, r1) = self.levels[k].rows;
        let mr = r1 - r0;
        let (av, ad) = (&self.av[..mr], &self.ad[..mr]);
        let (lb, ub) = (&self.lb[r0..r1], &self.ub[r0..r1]);
        let cand = &self.cand[..n_cand];
        // In four lanes: one sum would wait on each addition in turn.
        let f = sum_in_lanes(n_cand, |j| {
            let i = cand[j];
            let d = miss(av[i] + t * ad[i], lb[i], ub[i]);
            d * d
        });
        0.5 * f
    }

    /// A level of many soft inequalities, solved without their slack variables. Its QP in
    /// (qdot, w) has the same unique optimum as `min F(qdot)` under the frozen and hard rows,
    /// with `F` the [`eliminated_cost`](Self::eliminated_cost), a convex piecewise quadratic.
    /// That is minimised by Newton steps on the rows violated at the current point (finite
    /// Newton, Mangasarian 2002): each step is a QP in qdot alone, whose Hessian holds only
    /// the violated rows, followed by a backtracking line search on `F`. It stops when a full
    /// step keeps the set of violated rows, which makes the point exactly optimal. Work per
    /// step: one pass over the rows, plus a QP of `n` variables.
    pub(super) fn solve_level_eliminated(
        &mut self,
        k: usize,
        n: usize,
        widen_equalities: bool,
    ) -> Result<(), SolveError> {
        let lv = self.levels[k];
        let (r0, r1) = lv.rows;
        let screen = self.freeze_bounds(k, n, widen_equalities);
        self.qp_solved[k] = true;
        loop {
            let mut m = self.write_frozen(r0, n, n, true);
            // The level's hard rows, among the rows listed at rebuild as special.
            for idx in self.special_span(r0..r1) {
                let r = self.special[idx];
                if !self.hard[r] {
                    continue;
                }
                self.c[m * n..(m + 1) * n].copy_from_slice(&self.a[r * n..(r + 1) * n]);
                self.c_tag[m] = super::NO_COPY;
                self.l[m] = self.lb[r];
                self.u[m] = self.ub[r];
                m += 1;
            }
            self.minimise_eliminated(k, n, m)?;
            // Rows that joined cut off the answer: start again from the previous level's
            // answer, which meets them all.
            if !screen || self.answer_meets_the_rest(r0, n) {
                break;
            }
        }
        self.settle(k, n, n, true, false);
        self.qdot.copy_from_slice(&self.x[..n]);
        // Ended inside the watched ball: the rows not watched are inside their bounds there,
        // by a margin, so their slacks are zero and the next freeze knows their bounds.
        let dist = distance(&self.x[..n], &self.watch_at);
        if self.watched_end > 0 && dist < self.watch_radius * (1.0 - 1e-6) {
            self.finish_watched(k, n, self.watch_radius - dist * (1.0 + 1e-11));
        } else {
            self.finish_level(k, n);
        }
        Ok(())
    }

    /// [`finish_level`](Self::finish_level) for an eliminated level whose Newton steps ended
    /// within the watched ball: only the watched rows (and the hard rows, which are never
    /// watched) are evaluated; every other row is inside its bounds by more than
    /// `2·freeze_tol` anywhere within `radius` of the answer, so its slack is zero. The next
    /// freeze takes `sparse` for the bounds of those rows.
    pub(super) fn finish_watched(&mut self, k: usize, n: usize, radius: f64) {
        let (r0, r1) = self.levels[k].rows;
        self.slack[r0..r1].fill(0.0);
        for idx in 0..self.watched_end {
            self.finish_row(r0 + self.watch[idx], n);
        }
        for idx in self.special_span(r0..r1) {
            self.finish_row(self.special[idx], n);
        }
        #[cfg(test)]
        {
            self.check_watched_finish(k, n);
            self.watched_finishes += 1;
        }
        // In row order, as the full finish adds them (the zeros change nothing).
        let r2: f64 = self.slack[r0..r1].iter().map(|w| w * w).sum();
        self.residuals[k] = r2.sqrt();
        self.qdot_levels[k * n..(k + 1) * n].copy_from_slice(&self.qdot);
        self.prev.copy_from_slice(&self.qdot);
        self.vals_ok = 0..0;
        self.sparse = Some((r0, r1, radius));
    }

    /// Row `r`'s value at qdot and its slack.
    pub(super) fn finish_row(&mut self, r: usize, n: usize) {
        let v = dot(&self.a[r * n..(r + 1) * n], &self.qdot);
        self.vals[r] = v;
        self.slack[r] = v - v.clamp(self.lb[r], self.ub[r]);
    }

    /// For the tests: a finish from the watched rows leaves the slacks a full one would, and
    /// the rows not evaluated are inside their bounds by more than `2·freeze_tol`.
    #[cfg(test)]
    pub(super) fn check_watched_finish(&self, k: usize, n: usize) {
        let (r0, r1) = self.levels[k].rows;
        let tol = self.settings.freeze_tol;
        for r in r0..r1 {
            let v = dot(&self.a[r * n..(r + 1) * n], &self.qdot);
            let w = v - v.clamp(self.lb[r], self.ub[r]);
            assert_eq!(
                w, self.slack[r],
                "row {r}: slack {} instead of {w}",
                self.slack[r]
            );
            let listed =
                self.watch[..self.watched_end].contains(&(r - r0)) || self.special.contains(&r);
            if !listed {
                let room = (v - self.lb[r]).min(self.ub[r] - v);
                assert!(
                    room > 2.0 * tol,
                    "row {r} not watched but {room} from a bound"
                );
            }
        }
    }

    /// The bounds of rows `s0..r0`, an eliminated level finished from its watched rows
    /// (`finish_watched`), frozen for the level below: a row not watched is inside its bounds
    /// with zero slack, far from tight, so its frozen bounds are its own widened by `tol`;
    /// the watched and hard rows are frozen at their values. Returns how far qdot may move
    /// before a row left out of the QP could matter (see `freeze_bounds`), for these rows.
    // `n` is for the tests' check at the end (the rows' values at their exact products).
    #[cfg_attr(not(test), allow(unused_variables))]
    pub(super) fn freeze_watched(
        &mut self,
        s0: usize,
        r0: usize,
        n: usize,
        screen: bool,
        radius: f64,
    ) -> f64 {
        let tol = self.settings.freeze_tol;
        let (before, after) = widening(self.settings.freeze_rule, tol);
        for r in s0..r0 {
            self.fl[r] = self.lb[r] - tol;
            self.fu[r] = self.ub[r] + tol;
            self.tight[r] = false;
            self.in_qp[r] = !screen | self.needed[r];
        }
        let mut radius = radius;
        let specials = self.special_span(s0..r0);
        let (mut iw, mut is) = (0, specials.start);
        // The watched rows and the equality and hard rows, merged in stack order.
        loop {
            let w = (iw < self.watched_end).then(|| s0 + self.watch[iw]);
            let sp = (is < specials.end).then(|| self.special[is]);
            let r = match (w, sp) {
                (Some(a), Some(b)) if a == b => {
                    iw += 1;
                    is += 1;
                    a
                }
                (Some(a), Some(b)) if a < b => {
                    iw += 1;
                    a
                }
                (Some(_), Some(b)) | (None, Some(b)) => {
                    is += 1;
                    b
                }
                (Some(a), None) => {
                    iw += 1;
                    a
                }
                (None, None) => break,
            };
            let v = self.vals[r];
            let (l, u) = self.frozen_at(r, before, after);
            self.fl[r] = l;
            self.fu[r] = u;
            let t = is_tight(l, u, v, tol);
            self.tight[r] = t;
            let inside = !screen | (l == u) | t | self.needed[r];
            self.in_qp[r] = inside;
            if !inside {
                let shift = self.soft_w[r] * self.slack[r];
                let room = lower(v - (self.lb[r] + shift), (self.ub[r] + shift) - v);
                radius = lower(radius, reach_of(room, v, tol, self.inv_norm[r]));
            }
        }
        // For the tests: every row's frozen bounds and tightness are those of the full
        // freeze at its exact value.
        #[cfg(test)]
        {
            self.watched_freezes += 1;
        }
        #[cfg(test)]
        for r in s0..r0 {
            let v = dot(&self.a[r * n..(r + 1) * n], &self.prev);
            let (l, u) = if self.kinds[r] == RowKind::Equality || self.hard[r] {
                // Frozen from `vals[r]`, which the watched finish computed as `v` is here.
                assert_eq!(self.vals[r], v, "row {r}: value");
                self.special_bounds(r, false)
            } else {
                soft_frozen(self.lb[r], self.ub[r], self.slack[r], v, before, after)
            };
            assert_eq!((l, u), (self.fl[r], self.fu[r]), "row {r} at {v}");
            assert_eq!(is_tight(l, u, v, tol), self.tight[r], "row {r}: tight");
        }
        radius
    }

    /// Finite Newton on the eliminated cost of level `k` under the first `m` rows of `c`,
    /// from the previous level's answer; leaves the minimiser in `x`.
    pub(super) fn minimise_eliminated(
        &mut self,
        k: usize,
        n: usize,
        m: usize,
    ) -> Result<(), SolveError> {
        const MAX_STEPS: usize = 50;
        let lv = self.levels[k];
        let (r0, r1) = lv.rows;
        let eps = self.settings.eps;
        // The previous level's qdot meets every frozen row: a feasible start.
        self.x[..n].copy_from_slice(&self.prev);
        let start = std::mem::take(&mut self.prev);
        let (mut f, n_cand) = self.eliminated_cost(k, &start);
        self.prev = start;
        // Every soft row is met at the start but those listed: the model's sides hold for the
        // others as they are (2, neither), and stay so for every row the steps do not list.
        let mr = r1 - r0;
        self.side[r0..r1].fill(2);
        self.eliminated_model(k, n, n_cand);
        let mut f_prev = f64::INFINITY;
        let mut n_watch = 0;
        let mut first = true;
        for _ in 0..MAX_STEPS {
            let qp = QpProblem {
                n,
                h: &self.h[..n * n],
                g: &self.g[..n],
                c: &self.c[..m * n],
                l: &self.l[..m],
                u: &self.u[..m],
            };
            // Most models' minimisers meet the few frozen rows (a level of limits and a table,
            // inactive mid-range): then that is the model's QP solution, found with one
            // Cholesky solve instead of a run of the active set.
            let found = unconstrained_minimiser(&qp, &mut self.lchol, &mut self.step[..n]);
            // The first step only has to leave the start downhill: when the first model's
            // minimiser misses a frozen row (a goal beyond a velocity limit), it goes as far
            // towards it as the frozen rows allow instead of solving the model's QP. (The
            // steps after it solve theirs: their minimisers are what certifies the answer.)
            let mut clipped = false;
            let fraction = match found {
                Some(false) if first => feasible_fraction(&qp, &self.x[..n], &self.step[..n]),
                _ => 0.0,
            };
            if fraction > 0.0 {
                for (s, x) in self.step[..n].iter_mut().zip(&self.x[..n]) {
                    *s = x + fraction * (*s - x);
                }
                clipped = true;
                #[cfg(test)]
                {
                    self.clipped_steps += 1;
                }
            } else if found != Some(true) {
                self.backend
                    .solve_hinted(&qp, &mut self.step[..n], &self.hint)
                    .map_err(|source| level_error(&self.entries, &lv, source))?;
            }
            first = false;
            // step holds the model's minimiser; go there, or part way while F does not drop.
            // Along d = step − x the rows' values are av + t·A·d: one product per step, not
            // one per trial. Within the watched ball (x is in it, and so is the segment if
            // its end is) only the watched rows can count.
            let within =
                n_watch > 0 && distance(&self.step[..n], &self.watch_at) < self.watch_radius;
            for (s, x) in self.step[..n].iter_mut().zip(&self.x[..n]) {
                *s -= x;
            }
            let (rows_at_end, n_cand) = if within {
                for &i in &self.watch[..n_watch] {
                    let r = r0 + i;
                    self.ad[i] = dot(&self.a[r * n..(r + 1) * n], &self.step[..n]);
                }
                #[cfg(test)]
                self.check_unwatched(k, n, n_watch);
                self.violations_at_end(k, Some(n_watch))
            } else {
                #[cfg(test)]
                {
                    self.watch_exits += usize::from(n_watch > 0);
                }
                if n_watch > 0 {
                    // Leaving the ball: the rows not watched were not followed.
                    matvec(
                        &self.at,
                        column_stride(self.lb.len()),
                        r0..r1,
                        &self.x[..n],
                        &mut self.av[..mr],
                    );
                    n_watch = 0;
                }
                let ad = &mut self.ad[..mr];
                matvec(
                    &self.at,
                    column_stride(self.lb.len()),
                    r0..r1,
                    &self.step[..n],
                    ad,
                );
                // The full step's cost in one pass over the rows, which also lists the rows
                // that count on the way: the shorter trials and the next model look only at
                // those.
                self.violations_at_end(k, None)
            };
            let mut t = 1.0;
            let mut accepted = false;
            let mut trial = std::mem::take(&mut self.qdot);
            for _ in 0..40 {
                for ((v, x), d) in trial.iter_mut().zip(&self.x[..n]).zip(&self.step[..n]) {
                    *v = x + t * d;
                }
                let rows = if t == 1.0 {
                    rows_at_end
                } else {
                    self.violations_along(k, t, n_cand)
                };
                let f_new = 0.5 * eps * trial.iter().map(|v| v * v).sum::<f64>() + rows;
                if f_new <= f + 1e-15 * (1.0 + f.abs()) {
                    f = f_new;
                    accepted = true;
                    break;
                }
                t *= 0.5;
            }
            self.qdot = trial;
            if !accepted && clipped {
                // Then the model's QP, from the same point and model.
                continue;
            }
            if !accepted {
                break;
            }
            // (After a full step, the rows' values move on in the pass that lists the watch.)
            for &i in &self.watch[..n_watch] {
                self.av[i] += t * self.ad[i];
            }
            let xmax = self.x[..n].iter().fold(0.0f64, |m, v| m.max(v.abs()));
            let moved = (0..n).any(|i| (self.qdot[i] - self.x[i]).abs() > 1e-13 * (1.0 + xmax));
            let f_before = f_prev;
            f_prev = f;
            self.x[..n].copy_from_slice(&self.qdot[..n]);
            // Newton's steps shrink: the next ones are expected within twice this one, and the
            // ball shrinks with them (at most sixteen times at once: a tiny step is not always
            // the last).
            let length = t * self.step[..n].iter().map(|v| v * v).sum::<f64>().sqrt();
            n_watch = if n_watch > 0 {
                let radius = (2.0 * length).max(self.watch_radius / 16.0);
                self.shrink_watch(k, n_watch, radius)
            } else {
                self.watch_rows(k, t, 2.0 * length)
            };
            // Converged to rounding: rows sitting on their bounds may flip sides by 1e-16
            // from step to step without changing anything.
            // (A clipped step's end is not the model's minimiser: it proves nothing.)
            let full = t == 1.0 && !clipped;
            if f_before - f <= 1e-14 * (1.0 + f.abs()) && full {
                break;
            }
            // Optimal once a full step keeps every row on the side the model assumed; the
            // model at the new point is built in the same pass, for the next step.
            let same = self.eliminated_model(k, n, n_cand);
            if (same && full) || (!moved && !clipped) {
                break;
            }
        }
        self.watched_end = n_watch;
        if let Some(i) = self.x[..n].iter().position(|v| !v.is_finite()) {
            return Err(level_error(
                &self.entries,
                &lv,
                crate::qp::QpError::Numerical(format!("x[{i}] is not finite")),
            ));
        }
        Ok(())
    }
}

/// `x = −H⁻¹g` by Cholesky (`l` is scratch, `n × n`). `Some(true)` when it meets every row
/// of the QP exactly, which makes it the QP's solution; `Some(false)` when a row is missed;
/// `None` (and `x` unspecified) when `H` is not positive definite or `x` is not finite. In
/// both last cases the active set settles.
pub(super) fn unconstrained_minimiser(
    qp: &QpProblem<'_>,
    l: &mut [f64],
    x: &mut [f64],
) -> Option<bool> {
    let n = qp.n;
    let (g, l) = (&qp.g[..n], &mut l[..n * n]);
    if !crate::qp::active_set::cholesky(&qp.h[..n * n], l, n) {
        return None;
    }
    // L·z = −g, then Lᵀ·x = z.
    for i in 0..n {
        let mut s = -g[i];
        for p in 0..i {
            s -= l[i * n + p] * x[p];
        }
        x[i] = s / l[i * n + i];
    }
    for i in (0..n).rev() {
        let mut s = x[i];
        for p in i + 1..n {
            s -= l[p * n + i] * x[p];
        }
        x[i] = s / l[i * n + i];
    }
    if !x.iter().all(|v| v.is_finite()) {
        return None;
    }
    Some((0..qp.m()).all(|r| {
        let v = dot(qp.row(r), x);
        qp.l[r] <= v && v <= qp.u[r]
    }))
}

/// The largest `t` in `[0, 1]` (a hair less, to stay inside) for which `x + t·(y − x)` meets
/// every row of the QP, `x` meeting them; 0 if `x` does not.
pub(super) fn feasible_fraction(qp: &QpProblem<'_>, x: &[f64], y: &[f64]) -> f64 {
    let mut t = 1.0f64;
    for r in 0..qp.m() {
        let row = qp.row(r);
        let (v0, v1) = (dot(row, x), dot(row, y));
        let (l, u) = (qp.l[r], qp.u[r]);
        if !(l <= v0 && v0 <= u) {
            return 0.0;
        }
        if v1 > u {
            t = t.min((u - v0) / (v1 - v0));
        } else if v1 < l {
            t = t.min((l - v0) / (v1 - v0));
        }
    }
    if t >= 1.0 { 1.0 } else { t * (1.0 - 1e-12) }
}

/// Whether a row of an eliminated level, value `v`, counts somewhere within `reach` of its
/// point (`watch_rows`): an equality, or a soft row violated or within `reach·‖a‖₂` of a bound,
/// with `2·tol` and a rounding margin besides. 1 or 0.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
pub(super) fn watched_row(
    v: f64,
    lb: f64,
    ub: f64,
    soft: f64,
    eq: f64,
    inv: f64,
    reach: f64,
    tol: f64,
) -> usize {
    // Negative when violated; infinite against infinite bounds.
    let inside = lower(v - lb, ub - v) - 2.0 * tol - 1e-9 * (1.0 + v.abs());
    usize::from(soft * (eq + f64::from(u8::from(inside * inv <= reach))) > 0.0)
}

/// How far `v` is outside `[lb, ub]` (lb ≤ ub), signed: positive above, negative below, 0
/// inside or against an infinite bound. Without branches, for passes over many rows.
#[inline(always)]
pub(super) fn miss(v: f64, lb: f64, ub: f64) -> f64 {
    upper(v - ub, 0.0) + lower(v - lb, 0.0)
}

/// Sums `term(i)` for `i < len` in four interleaved partial sums, combined pairwise: the
/// additions do not wait on each other, and the result does not depend on who calls.
// Always inlined, with its closure: called once per row otherwise, it costs more than the row.
#[inline(always)]
pub(super) fn sum_in_lanes(len: usize, mut term: impl FnMut(usize) -> f64) -> f64 {
    let mut acc = [0.0f64; 4];
    for b in 0..len / 4 {
        for (l, a) in acc.iter_mut().enumerate() {
            *a += term(4 * b + l);
        }
    }
    for i in 4 * (len / 4)..len {
        acc[0] += term(i);
    }
    (acc[0] + acc[1]) + (acc[2] + acc[3])
}

/// [`add_square`] on the upper triangle of `H` only (`j ≥ i`), for a caller that mirrors it.
pub(super) fn add_square_upper(h: &mut [f64], g: &mut [f64], nv: usize, a: &[f64], b: f64) {
    for (i, &ai) in a.iter().enumerate() {
        g[i] -= ai * b;
        for (hij, &aj) in h[i * nv + i..i * nv + a.len()].iter_mut().zip(&a[i..]) {
            *hij += ai * aj;
        }
    }
}

/// [`add_square_upper`] for `N` variables (`h` is `N × N`, `a` has `N` entries).
pub(super) fn add_square_upper_fixed<const N: usize>(
    h: &mut [f64],
    g: &mut [f64],
    a: &[f64],
    b: f64,
) {
    let (Ok(a), Some(h), Some(g)) = (<&[f64; N]>::try_from(a), h.get_mut(..N * N), g.get_mut(..N))
    else {
        return add_square_upper(h, g, N, a, b);
    };
    for i in 0..N {
        g[i] -= a[i] * b;
        for j in i..N {
            h[i * N + j] += a[i] * a[j];
        }
    }
}
