//! Screening of frozen rows (constraint generation), and the lazy freeze.
//!
//! A level below many frozen inequality rows ([`SolverSettings::screen_frozen_above`]) puts
//! into its QP only the rows that can matter: equalities, rows tight at the level above's
//! answer, and rows a level above needed. Its answer is checked against the rest
//! (`screen_misses`); any row it misses joins, and the QP is solved again. A point optimal
//! for fewer constraints that meets the others is optimal for all, so the answer is the
//! unscreened one.
//!
//! The lazy freeze skips even the check: `freeze_bounds` gives a radius within which no row
//! left out can change its frozen bounds, become tight or be missed (`reach_of`); a level
//! whose answer stays within it (`answer_meets_the_rest`) needs no pass over those rows, and
//! the next level only re-freezes the rows in the QP (`refreeze_qp_rows`).
//!
//! Relies on: `freeze_bounds` (cascade.rs) filling `fl`, `fu`, `tight`, `in_qp` and the lazy
//! ball, and the column form's `A·x` (rows.rs).
//!
//! [`SolverSettings::screen_frozen_above`]: super::SolverSettings::screen_frozen_above

use super::HierarchicalSolver;
use super::cascade::{is_tight, widening};
use super::numerics::{distance, upper};
use super::rows::{row_values, stack_rows};
use crate::qp::QpBackend;
use crate::qp::active_set::dot;

impl<B: QpBackend> HierarchicalSolver<B> {
    /// The lazy freeze's first part: the rows `..old` in the QP are frozen again at `prev`
    /// (the others keep their bounds, and stay out). Rows once in the QP stay in: a
    /// constraint of the level more or less does not change its optimum.
    pub(super) fn refreeze_qp_rows(&mut self, old: usize, n: usize) {
        let tol = self.settings.freeze_tol;
        let (before, after) = widening(self.settings.freeze_rule, tol);
        if self.qp_list != old {
            self.list_qp_rows(old);
        }
        for idx in 0..self.qp_count {
            let r = self.qp_rows[idx];
            let v = dot(&self.a[r * n..(r + 1) * n], &self.prev);
            self.vals[r] = v;
            let (l, u) = self.frozen_at(r, before, after);
            self.fl[r] = l;
            self.fu[r] = u;
            self.tight[r] = is_tight(l, u, v, tol);
        }
    }

    /// Lists in `qp_rows` the rows `..r0` in the QP, in stack order (without branches).
    pub(super) fn list_qp_rows(&mut self, r0: usize) {
        let mut count = 0;
        for (r, &inside) in self.in_qp[..r0].iter().enumerate() {
            self.qp_rows[count] = r;
            count += usize::from(inside);
        }
        self.qp_count = count;
        self.qp_list = r0;
    }

    /// After a screened level's QP, whose answer is in `x`: true when it meets every frozen
    /// row left out (then `vals[..r0]` is `A·qdot` of that answer, unless the answer is within
    /// the lazy freeze's ball, which proves it without them); false when some joined.
    pub(super) fn answer_meets_the_rest(&mut self, r0: usize, n: usize) -> bool {
        if self.lazy_rows == r0 && distance(&self.x[..n], &self.lazy_at) < self.lazy_radius {
            return true;
        }
        let mut x = std::mem::take(&mut self.qdot);
        x.copy_from_slice(&self.x[..n]);
        let joined = self.screen_misses(r0, n, &x);
        self.qdot = x;
        if joined == 0 {
            self.vals_ok = 0..r0;
        } else {
            self.qp_list = usize::MAX;
        }
        joined == 0
    }

    /// After a screened level's QP: every frozen row left out of it that `x` misses joins it
    /// (and stays needed for the levels below). Returns how many joined. A miss is what the
    /// native backend would count as a violation: beyond `1e-12·(1 + |bound|)` and the
    /// rounding of the row's product at `x`.
    pub(super) fn screen_misses(&mut self, r0: usize, n: usize, x: &[f64]) -> usize {
        let xmax = x.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        let mut joined = 0;
        row_values(&stack_rows!(self), n, 0..r0, x, &mut self.vals);
        // Now `A·x`, which is `A·prev` for the next level only if `x` is this level's answer
        // (the caller says so).
        self.vals_ok = 0..0;
        // Most checks find nothing: first the worst miss of the rows left out, in four lanes
        // without branches, then the rows one by one only if one is missed.
        let (v, fl, fu, in_qp) = (
            &self.vals[..r0],
            &self.fl[..r0],
            &self.fu[..r0],
            &self.in_qp[..r0],
        );
        let mut worst = [f64::NEG_INFINITY; 4];
        let miss_of = |i: usize| {
            let miss = upper(fl[i] - v[i], v[i] - fu[i]);
            if in_qp[i] { f64::NEG_INFINITY } else { miss }
        };
        for b in 0..r0 / 4 {
            for (l, w) in worst.iter_mut().enumerate() {
                *w = upper(*w, miss_of(4 * b + l));
            }
        }
        for i in 4 * (r0 / 4)..r0 {
            worst[0] = upper(worst[0], miss_of(i));
        }
        if worst.iter().all(|w| *w <= 0.0) {
            return 0;
        }
        let rows = self.vals[..r0]
            .iter()
            .zip(self.fl[..r0].iter().zip(&self.fu[..r0]))
            .zip(self.in_qp[..r0].iter_mut().zip(&mut self.needed[..r0]))
            .enumerate();
        for (r, ((&v, (&l, &u)), (in_qp, needed))) in rows {
            let miss = (l - v).max(v - u);
            if *in_qp || miss <= 0.0 {
                continue;
            }
            let bound = if l - v > v - u { l } else { u };
            let norm: f64 = self.a[r * n..(r + 1) * n].iter().map(|p| p.abs()).sum();
            if miss > 1e-12 * (1.0 + bound.abs()) + 1e-13 * xmax * norm {
                *in_qp = true;
                *needed = true;
                joined += 1;
            }
        }
        joined
    }
}

/// How far qdot may move (2-norm) before a row with value `v` and `1/‖a‖₂ = inv`, `room`
/// inside the interval where its frozen bounds do not depend on `v`, could leave it or come
/// within `2·tol` (and rounding) of its end, where it would be tight.
#[inline(always)]
pub(super) fn reach_of(room: f64, v: f64, tol: f64, inv: f64) -> f64 {
    (room - 2.0 * tol - 2e-12 * (1.0 + v.abs())) * inv
}
