//! The strict-priority cascade (Kanoun et al.) with frozen slacks.
//!
//! Level p solves
//!
//! ```text
//! min ½‖w_p‖² + ½ε‖qdot‖²
//! s.t. lb_p ≤ A_p·qdot − w_p ≤ ub_p            (own rows; equality slacks eliminated)
//!      lb_i + w_i* ≤ A_i·qdot ≤ ub_i + w_i*    (every higher level i < p, frozen)
//! ```
//!
//! Frozen inequality bounds are widened so they contain the previous level's `A_i·qdot` plus
//! `freeze_tol`: without that, the previous solution sits exactly on the boundary and exact
//! solvers call a large share of states infeasible. Frozen equality rows stay equalities at
//! the value their level achieved (`A_i·qdot = b_i + w_i*`), which is what the reference
//! cascade does and keeps every equality level's residual exactly where it was.
//!
//! Many rows (a point cloud's half-spaces, a mesh's distances) change how, not what, a level
//! solves: a level of many soft inequalities drops their slack variables and minimises the
//! piecewise-quadratic cost they leave by finite Newton steps
//! ([`SolverSettings::eliminate_slacks_above`]), and a level below many frozen inequality
//! rows puts into its QP only those that can matter, checks its answer against the rest and
//! solves again with any it misses ([`SolverSettings::screen_frozen_above`]). Both give the
//! same optimum as the plain formulation; their work grows with the rows that are violated
//! or tight, plus a few passes without branches over all rows.
//!
//! Fewer passes still, each exact by a bound on how far qdot moves: after its first Newton
//! step, a level of many rows looks only at the rows that can reach a bound within a ball
//! around its point (2-norm radius times the row's norm), for as long as its steps stay in
//! the ball, which shrinks with them; ending inside it, the level is finished, and frozen
//! for the levels below, from those rows alone (every other row is inside its bounds by more
//! than `2·freeze_tol`). Below a screened level, the rows left out of the QP keep their
//! frozen bounds while qdot stays within the distance at which any of them could change
//! them, so a level that barely moves (under a goal that many rows oppose) makes no pass
//! over them at all.

use std::sync::Arc;

use crate::error::SolveError;
use crate::qp::active_set::dot;
use crate::qp::{ActiveSetBackend, QpBackend, QpProblem};
use crate::robot::{KinematicsCache, RobotModel};
use crate::task::{RowKind, Task, TaskContext, TaskRows};

/// The smallest damping ε accepted: below it `H = εI + AᵀA` is singular to rounding.
pub const MIN_EPS: f64 = 1e-12;
/// The largest damping ε accepted: above it the damping outweighs the tasks.
pub const MAX_EPS: f64 = 1.0;

/// Settings of the cascade.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SolverSettings {
    /// Damping ε of `½ε‖qdot‖²` in every level, within [`MIN_EPS`, `MAX_EPS`] = [1e-12, 1]
    /// (checked at every solve: outside it, the solve fails with `SolveError::Settings`).
    pub eps: f64,
    /// Widening of frozen bounds around the previous level's solution.
    pub freeze_tol: f64,
    /// How frozen inequality bounds are widened.
    pub freeze_rule: FreezeRule,
    /// Answer a level without equality rows by (qdot, w) = (0, 0), its exact optimum,
    /// whenever zero meets all its constraints, instead of solving its QP. On by default;
    /// off only to measure what it saves.
    pub zero_shortcut: bool,
    /// A level with more soft inequality rows than this is solved without slack variables
    /// (default 24): its work then grows with the rows that are violated, not with all rows,
    /// and its memory with the rows, not their square. Same optimum; `usize::MAX` keeps every
    /// level on the slack formulation.
    pub eliminate_slacks_above: usize,
    /// A level below more than this many frozen inequality rows (default 64) puts into its QP
    /// only the frozen rows that can matter: equalities, rows tight at the level above's
    /// answer, and rows that were needed by a level above in this solve. Its answer is then
    /// checked against every frozen row, and any row it misses joins the QP, which is solved
    /// again (constraint generation). The optimum is the same: a point that is optimal for
    /// fewer constraints and meets the rest is optimal for all of them. The work then grows
    /// with the rows that matter, not with all rows. `usize::MAX` puts every row in every QP.
    pub screen_frozen_above: usize,
}

impl Default for SolverSettings {
    fn default() -> Self {
        Self {
            eps: 1e-6,
            freeze_tol: 1e-9,
            freeze_rule: FreezeRule::Reference,
            zero_shortcut: true,
            eliminate_slacks_above: 24,
            screen_frozen_above: 64,
        }
    }
}

/// How a frozen inequality bound `[lb + w*, ub + w*]` is widened at each lower level, so that
/// it contains the previous level's value `v = A·qdot_prev`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum FreezeRule {
    /// `[min(lb + w*, v) − tol, max(ub + w*, v) + tol]`: the reference cascade's rule, which the
    /// golden data follow. A row pinned at its bound may drift by `tol` per lower level, so a
    /// level-1 limit can be exceeded by up to `(levels − 1)·tol`.
    #[default]
    Reference,
    /// `[min(lb + w* − tol, v), max(ub + w* + tol, v)]`: never more than `tol` past a bound,
    /// whatever the number of levels. Solutions differ from the reference's by up to the
    /// freeze-tolerance sensitivity of the state (see the golden README).
    Bounded,
}

/// Identity of a task on the stack, returned by [`HierarchicalSolver::add_task`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct TaskId(u64);

struct Entry {
    id: TaskId,
    priority: u32,
    hard: bool,
    task: Box<dyn Task>,
    dim: usize,
    row: usize,
    error_norm: f64,
    /// Every row of the task is an upper bound (a point cloud's or a mesh's half-spaces):
    /// its rows are checked as a block.
    all_upper: bool,
    /// The solver's block of `A` holds what the task wrote at its last update, checked, with
    /// its column form and norms: the task may keep it ([`TaskRows::keep_a`]).
    held: bool,
    /// The task kept its `A` at this cycle's update.
    kept: bool,
}

#[derive(Debug, Clone, Copy, Default)]
struct Level {
    priority: u32,
    first_entry: usize,
    rows: (usize, usize),
    n_soft_ineq: usize,
    /// Rows of the levels above that are not equalities, and soft equalities among them (a
    /// retry widens those into inequalities).
    ineq_above: usize,
    soft_eq_above: usize,
    /// Many soft inequalities: their slacks are eliminated (see `solve_level_eliminated`).
    eliminate: bool,
}

/// Rows a stack may have in all. A level's rows are kept dense (rows × joints), so this is a
/// memory cap: 200,000 rows of a 7-joint robot take about 60 MB (each row is kept three times,
/// as a row, as a column and as a QP constraint, with a dozen numbers of bookkeeping).
pub const MAX_ROWS: usize = 200_000;

/// What one level of the last solve achieved.
#[derive(Debug, Clone, Copy)]
pub struct LevelReport<'a> {
    /// The level's priority (1 = highest).
    pub priority: u32,
    /// `‖w_p‖`: how far the level's rows are from being met.
    pub residual_norm: f64,
    /// The slack of each row, in stack order (`A·qdot − b` for equalities, the bound violation
    /// for inequalities).
    pub slacks: &'a [f64],
    /// `qdot` right after this level was solved.
    pub qdot: &'a [f64],
    /// Whether a QP was solved: `false` when the level has no equality rows and qdot = 0 met
    /// all its constraints, which makes (0, 0) its exact optimum.
    pub qp_solved: bool,
}

/// The hierarchical solver. Holds the task stack and a workspace that it reuses: once warm,
/// [`solve`](Self::solve) does not allocate, and adding or removing tasks only allocates
/// when the stack grows past its largest size so far.
///
/// ```
/// use sot_core::{HierarchicalSolver, tasks::LinearTask};
/// # fn demo(robot: &dyn sot_core::RobotModel) -> Result<(), Box<dyn std::error::Error>> {
/// let n = robot.dof();
/// let mut solver = HierarchicalSolver::new();
/// let mut a = vec![0.0; n];
/// a[0] = 1.0;
/// solver.add_task(1, Box::new(LinearTask::new("q0 ≤ 0.1", n, a.clone(),
///     vec![f64::NEG_INFINITY], vec![0.1])?));
/// solver.add_task(2, Box::new(LinearTask::new("q0 = 1", n, a, vec![1.0], vec![1.0])?));
/// let qdot = solver.solve(robot, &vec![0.0; n], 0.0)?;
/// assert!((qdot[0] - 0.1).abs() < 1e-8); // the higher level wins
/// # Ok(()) }
/// ```
pub struct HierarchicalSolver<B: QpBackend = ActiveSetBackend> {
    settings: SolverSettings,
    backend: B,
    entries: Vec<Entry>,
    next_id: u64,
    dirty: bool,
    levels: Vec<Level>,
    n: usize,
    kin: Option<KinematicsCache>,
    // Per stack row.
    a: Vec<f64>,
    lb: Vec<f64>,
    ub: Vec<f64>,
    kinds: Vec<RowKind>,
    hard: Vec<bool>,
    slack: Vec<f64>,
    // Per level.
    residuals: Vec<f64>,
    qp_solved: Vec<bool>,
    qdot_levels: Vec<f64>,
    // QP buffers, sized for the largest level.
    h: Vec<f64>,
    g: Vec<f64>,
    c: Vec<f64>,
    l: Vec<f64>,
    u: Vec<f64>,
    x: Vec<f64>,
    /// The level above's answer with this level's slack variables (see `settle`).
    x_prev: Vec<f64>,
    qdot: Vec<f64>,
    prev: Vec<f64>,
    // Slack elimination: per row, the side it is violated on (−1 below, 1 above, 2 neither;
    // 0 for an equality, which always counts).
    side: Vec<i8>,
    step: Vec<f64>,
    // Stacks of many rows (`cols`) also keep every row column by column (column j at
    // `j·rows`): `A·x` over many rows is then one pass of independent sums per column instead
    // of a dependent dot product per row, and vectorises. The sums are formed in the same
    // order either way, so the values are those of the row form.
    cols: bool,
    at: Vec<f64>,
    // `A·x` of stack rows (which ones and at which x: see each use); `vals[vals_ok]` are
    // `A·prev`, so a level's freeze need not compute them again.
    vals: Vec<f64>,
    vals_ok: std::ops::Range<usize>,
    /// `1/‖a_r‖₂` of each stack row (`f64::MAX` for a zero row), in stacks of many rows.
    inv_norm: Vec<f64>,
    // Lazy freezing (stacks of many rows, below a screened level): the frozen bounds of rows
    // `..lazy_rows` and whether they are in the QP hold for any qdot within `lazy_radius`
    // (2-norm) of `lazy_at`, except for the rows in the QP, whose bounds are recomputed. The
    // rows left out of the QP are then far enough inside their bounds that no point in that
    // ball can change their frozen bounds, make them tight, or miss them; so a level below
    // that moves qdot less than that (the usual case: the levels below a goal that many rows
    // oppose can barely move) needs no pass over them. `lazy_rows` 0: none kept.
    lazy_rows: usize,
    lazy_radius: f64,
    lazy_at: Vec<f64>,
    /// `qp_rows[..qp_count]` lists every row `r < qp_list` with `in_qp[r]` (`usize::MAX`:
    /// no valid list).
    qp_count: usize,
    qp_list: usize,
    /// Lazy freezes so far (for the tests: that the path is taken).
    #[cfg(test)]
    lazy_freezes: usize,
    /// Newton steps taken on the watched rows, and steps that left the ball (for the tests).
    #[cfg(test)]
    watched_steps: usize,
    #[cfg(test)]
    watch_exits: usize,
    /// Eliminated levels finished from their watched rows, and frozen so below.
    #[cfg(test)]
    watched_finishes: usize,
    #[cfg(test)]
    watched_freezes: usize,
    /// First Newton steps clipped at the frozen rows (for the tests).
    #[cfg(test)]
    clipped_steps: usize,
    // An eliminated level's `A·x` at its current point, and `A·d` along its Newton step.
    av: Vec<f64>,
    ad: Vec<f64>,
    /// Frozen rows tight at the level above's answer: the backend's hint.
    hint: Vec<usize>,
    /// An eliminated level's rows violated at its current point (the first ones: see
    /// `eliminated_model`).
    violated: Vec<usize>,
    /// An eliminated level's rows that count on the current Newton step's segment.
    cand: Vec<usize>,
    // An eliminated level's rows that can count anywhere within `watch_radius` (2-norm) of
    // `watch_at`: the equalities and the soft rows that are violated or near their bounds
    // there. While the Newton steps stay in that ball, only these rows are looked at.
    watch: Vec<usize>,
    watch_at: Vec<f64>,
    watch_radius: f64,
    /// Rows watched when the last eliminated level's Newton steps ended (0: none).
    watched_end: usize,
    /// An eliminated level finished from its watched rows (`finish_watched`): its rows, and
    /// how far qdot may move from its answer before one of the rows not watched could come
    /// near a bound. The next freeze takes it.
    sparse: Option<(usize, usize, f64)>,
    /// The equality and hard rows, in stack order: those a freeze treats apart.
    special: Vec<usize>,
    /// The frozen rows in the current QP, in stack order (`write_frozen`).
    qp_rows: Vec<usize>,
    // Per stack row, as numbers for passes without branches: 1 for a soft row (0 hard), 1 for
    // an equality (0 not); and an eliminated level's per-row scores (`violations_at_end`).
    soft_w: Vec<f64>,
    eq_w: Vec<f64>,
    score: Vec<f64>,
    /// Cholesky factor of an eliminated level's model (`n × n`).
    lchol: Vec<f64>,
    // Screening of frozen rows (`screen_frozen_above`), per stack row: the frozen bounds at
    // the current level, whether the row is in the level's QP, and whether a level above
    // needed it in this solve.
    fl: Vec<f64>,
    fu: Vec<f64>,
    in_qp: Vec<bool>,
    needed: Vec<bool>,
    tight: Vec<bool>,
}

impl HierarchicalSolver<ActiveSetBackend> {
    /// A solver with the native active-set backend and default settings.
    pub fn new() -> Self {
        Self::with_backend(ActiveSetBackend::default(), SolverSettings::default())
    }
}

impl Default for HierarchicalSolver<ActiveSetBackend> {
    fn default() -> Self {
        Self::new()
    }
}

impl<B: QpBackend> HierarchicalSolver<B> {
    /// A solver with the given backend and settings.
    pub fn with_backend(backend: B, settings: SolverSettings) -> Self {
        Self {
            settings,
            backend,
            entries: Vec::new(),
            next_id: 0,
            dirty: true,
            levels: Vec::new(),
            n: 0,
            kin: None,
            a: Vec::new(),
            lb: Vec::new(),
            ub: Vec::new(),
            kinds: Vec::new(),
            hard: Vec::new(),
            slack: Vec::new(),
            residuals: Vec::new(),
            qp_solved: Vec::new(),
            qdot_levels: Vec::new(),
            h: Vec::new(),
            g: Vec::new(),
            c: Vec::new(),
            l: Vec::new(),
            u: Vec::new(),
            x: Vec::new(),
            x_prev: Vec::new(),
            qdot: Vec::new(),
            prev: Vec::new(),
            side: Vec::new(),
            step: Vec::new(),
            cols: false,
            at: Vec::new(),
            vals: Vec::new(),
            vals_ok: 0..0,
            inv_norm: Vec::new(),
            lazy_rows: 0,
            lazy_radius: 0.0,
            lazy_at: Vec::new(),
            qp_count: 0,
            qp_list: usize::MAX,
            #[cfg(test)]
            lazy_freezes: 0,
            #[cfg(test)]
            watched_steps: 0,
            #[cfg(test)]
            watch_exits: 0,
            #[cfg(test)]
            watched_finishes: 0,
            #[cfg(test)]
            watched_freezes: 0,
            #[cfg(test)]
            clipped_steps: 0,
            av: Vec::new(),
            ad: Vec::new(),
            hint: Vec::new(),
            violated: Vec::new(),
            cand: Vec::new(),
            watch: Vec::new(),
            watch_at: Vec::new(),
            watch_radius: 0.0,
            watched_end: 0,
            sparse: None,
            special: Vec::new(),
            qp_rows: Vec::new(),
            soft_w: Vec::new(),
            eq_w: Vec::new(),
            score: Vec::new(),
            lchol: Vec::new(),
            fl: Vec::new(),
            fu: Vec::new(),
            in_qp: Vec::new(),
            needed: Vec::new(),
            tight: Vec::new(),
        }
    }

    /// The settings.
    pub fn settings(&self) -> &SolverSettings {
        &self.settings
    }

    /// Replaces the settings; takes effect at the next solve, without reallocating (unless
    /// `eliminate_slacks_above` changed, which rebuilds the workspace).
    pub fn set_settings(&mut self, settings: SolverSettings) {
        if settings.eliminate_slacks_above != self.settings.eliminate_slacks_above {
            self.dirty = true;
        }
        self.settings = settings;
    }

    /// The backend.
    pub fn backend(&self) -> &B {
        &self.backend
    }

    /// Adds a soft task at `priority` (1 = highest; equal priorities share a level).
    /// A level that cannot be met is relaxed by its slack.
    pub fn add_task(&mut self, priority: u32, task: Box<dyn Task>) -> TaskId {
        self.insert(priority, task, false)
    }

    /// Adds a hard task: its rows get no slack, so a level that cannot meet them makes
    /// [`solve`](Self::solve) fail with [`SolveError::Qp`] (infeasible).
    pub fn add_hard_task(&mut self, priority: u32, task: Box<dyn Task>) -> TaskId {
        self.insert(priority, task, true)
    }

    fn insert(&mut self, priority: u32, task: Box<dyn Task>, hard: bool) -> TaskId {
        let id = TaskId(self.next_id);
        self.next_id += 1;
        let dim = task.dim();
        self.entries.push(Entry {
            id,
            priority: priority.max(1),
            hard,
            task,
            dim,
            row: 0,
            error_norm: f64::NAN,
            all_upper: false,
            held: false,
            kept: false,
        });
        self.dirty = true;
        id
    }

    /// Removes a task and hands it back.
    pub fn remove_task(&mut self, id: TaskId) -> Option<Box<dyn Task>> {
        let i = self.index(id)?;
        self.dirty = true;
        Some(self.entries.remove(i).task)
    }

    /// Removes every task.
    pub fn clear(&mut self) {
        self.entries.clear();
        self.dirty = true;
    }

    /// Moves a task to another level.
    pub fn set_priority(&mut self, id: TaskId, priority: u32) -> bool {
        match self.index(id) {
            Some(i) => {
                self.entries[i].priority = priority.max(1);
                self.dirty = true;
                true
            }
            None => false,
        }
    }

    /// Number of tasks on the stack.
    pub fn len(&self) -> usize {
        self.entries.len()
    }

    /// Whether the stack is empty.
    pub fn is_empty(&self) -> bool {
        self.entries.is_empty()
    }

    /// Whether `id` is on the stack.
    pub fn contains(&self, id: TaskId) -> bool {
        self.index(id).is_some()
    }

    /// The ids on the stack with their priorities, highest priority first.
    pub fn task_ids(&self) -> impl Iterator<Item = (TaskId, u32)> + '_ {
        let mut order: Vec<(u32, TaskId)> =
            self.entries.iter().map(|e| (e.priority, e.id)).collect();
        order.sort();
        order.into_iter().map(|(p, id)| (id, p))
    }

    /// A task on the stack.
    pub fn task(&self, id: TaskId) -> Option<&dyn Task> {
        self.index(id).map(|i| &*self.entries[i].task)
    }

    /// A task on the stack, to change its parameters in place. Its next update writes its
    /// rows whole (it cannot [keep](TaskRows::keep_a) them), whatever was changed.
    pub fn task_mut(&mut self, id: TaskId) -> Option<&mut dyn Task> {
        let i = self.index(id)?;
        self.entries[i].held = false;
        Some(&mut *self.entries[i].task)
    }

    /// A task on the stack as its concrete type.
    ///
    /// ```
    /// # use sot_core::{HierarchicalSolver, tasks::Posture};
    /// let mut solver = HierarchicalSolver::new();
    /// let id = solver.add_task(1, Box::new(Posture::new(vec![0.0; 2], 1.0).unwrap()));
    /// solver.task_as_mut::<Posture>(id).unwrap().set_reference(&[0.1, 0.2]).unwrap();
    /// ```
    pub fn task_as_mut<T: Task>(&mut self, id: TaskId) -> Option<&mut T> {
        let i = self.index(id)?;
        self.entries[i].held = false;
        let any: &mut dyn std::any::Any = &mut *self.entries[i].task;
        any.downcast_mut::<T>()
    }

    /// `‖e‖` of a task as of the last solve.
    pub fn error_norm(&self, id: TaskId) -> Option<f64> {
        self.index(id).map(|i| self.entries[i].error_norm)
    }

    /// The priority of a task.
    pub fn priority(&self, id: TaskId) -> Option<u32> {
        self.index(id).map(|i| self.entries[i].priority)
    }

    /// `qdot` of the last solve (zero after a failed one).
    pub fn qdot(&self) -> &[f64] {
        &self.qdot
    }

    /// Per-level results of the last solve, highest priority first. After a failed solve only
    /// the levels before the failing one are current.
    pub fn levels(&self) -> impl ExactSizeIterator<Item = LevelReport<'_>> + '_ {
        let n = self.n;
        self.levels
            .iter()
            .enumerate()
            .map(move |(k, lv)| LevelReport {
                priority: lv.priority,
                residual_norm: self.residuals[k],
                slacks: &self.slack[lv.rows.0..lv.rows.1],
                qdot: &self.qdot_levels[k * n..(k + 1) * n],
                qp_solved: self.qp_solved[k],
            })
    }

    fn index(&self, id: TaskId) -> Option<usize> {
        self.entries.iter().position(|e| e.id == id)
    }

    fn rebuild(&mut self, n: usize) {
        self.entries.sort_unstable_by_key(|e| (e.priority, e.id));
        self.levels.clear();
        let mut rows = 0;
        for (i, e) in self.entries.iter_mut().enumerate() {
            e.dim = e.task.dim();
            e.row = rows;
            // Rows move, and the column form starts again.
            e.held = false;
            if self.levels.last().is_none_or(|l| l.priority != e.priority) {
                self.levels.push(Level {
                    priority: e.priority,
                    first_entry: i,
                    rows: (rows, rows),
                    n_soft_ineq: 0,
                    ineq_above: 0,
                    soft_eq_above: 0,
                    eliminate: false,
                });
            }
            rows += e.dim;
            if let Some(l) = self.levels.last_mut() {
                l.rows.1 = rows;
            }
        }
        self.a.resize(rows * n, 0.0);
        self.lb.resize(rows, 0.0);
        self.ub.resize(rows, 0.0);
        self.kinds.resize(rows, RowKind::Equality);
        self.hard.resize(rows, false);
        self.slack.resize(rows, 0.0);
        for e in &mut self.entries {
            for r in 0..e.dim {
                self.kinds[e.row + r] = e.task.row_kind(r);
                self.hard[e.row + r] = e.hard;
            }
            e.all_upper = self.kinds[e.row..e.row + e.dim]
                .iter()
                .all(|k| *k == RowKind::Upper);
        }
        let mut max_vars = n;
        let (mut ineq, mut soft_eq) = (0, 0);
        for lv in &mut self.levels {
            lv.ineq_above = ineq;
            lv.soft_eq_above = soft_eq;
            for r in lv.rows.0..lv.rows.1 {
                if self.kinds[r] != RowKind::Equality {
                    ineq += 1;
                } else if !self.hard[r] {
                    soft_eq += 1;
                }
            }
            lv.n_soft_ineq = (lv.rows.0..lv.rows.1)
                .filter(|&r| !self.hard[r] && self.kinds[r].is_inequality())
                .count();
            lv.eliminate = lv.n_soft_ineq > self.settings.eliminate_slacks_above;
            if !lv.eliminate {
                max_vars = max_vars.max(n + lv.n_soft_ineq);
            }
        }
        self.side.resize(rows, 0);
        self.fl.resize(rows, 0.0);
        self.fu.resize(rows, 0.0);
        self.in_qp.resize(rows, true);
        self.needed.resize(rows, false);
        self.tight.resize(rows, false);
        let nl = self.levels.len();
        self.residuals.resize(nl, 0.0);
        self.qp_solved.resize(nl, false);
        self.qdot_levels.resize(nl * n, 0.0);
        self.h.resize(max_vars * max_vars, 0.0);
        self.g.resize(max_vars, 0.0);
        self.c.resize(rows * max_vars, 0.0);
        self.l.resize(rows, 0.0);
        self.u.resize(rows, 0.0);
        self.x.resize(max_vars, 0.0);
        self.x_prev.resize(max_vars, 0.0);
        self.qdot.resize(n, 0.0);
        self.prev.resize(n, 0.0);
        self.step.resize(n, 0.0);
        self.lchol.resize(n * n, 0.0);
        let widest = self
            .levels
            .iter()
            .filter(|l| l.eliminate)
            .map(|l| l.rows.1 - l.rows.0)
            .max()
            .unwrap_or(0);
        self.cols = rows >= COLUMN_ROWS || widest > 0;
        self.at.clear();
        self.at.resize(
            if self.cols {
                column_stride(rows) * n
            } else {
                0
            },
            0.0,
        );
        self.inv_norm
            .resize(if self.cols { rows } else { 0 }, f64::MAX);
        self.lazy_at.resize(n, 0.0);
        self.vals.resize(rows, 0.0);
        self.ad.resize(widest, 0.0);
        self.hint.clear();
        self.hint.reserve(rows);
        self.violated.resize(widest, 0);
        self.cand.resize(widest, 0);
        self.watch.resize(widest, 0);
        self.watch_at.resize(n, 0.0);
        self.qp_rows.resize(rows, 0);
        self.soft_w.clear();
        self.soft_w
            .extend(self.hard.iter().map(|&h| if h { 0.0 } else { 1.0 }));
        self.eq_w.clear();
        self.eq_w.extend(
            self.kinds
                .iter()
                .map(|&k| if k == RowKind::Equality { 1.0 } else { 0.0 }),
        );
        self.score.resize(widest, 0.0);
        self.special.clear();
        self.special
            .extend((0..rows).filter(|&r| self.kinds[r] == RowKind::Equality || self.hard[r]));
        self.av.resize(widest, 0.0);
        self.n = n;
        self.dirty = false;
    }

    /// Runs one control cycle: updates every task at `q`, then solves the cascade.
    /// Returns `qdot`. On error, `qdot` is zero.
    pub fn solve(
        &mut self,
        robot: &dyn RobotModel,
        q: &[f64],
        time: f64,
    ) -> Result<&[f64], SolveError> {
        match self.solve_inner(robot, q, time) {
            Ok(()) => Ok(&self.qdot),
            Err(e) => {
                self.qdot.iter_mut().for_each(|v| *v = 0.0);
                Err(e)
            }
        }
    }

    fn solve_inner(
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
        let kin = match &mut self.kin {
            Some(k) if k.fits(robot) => k,
            slot => slot.insert(KinematicsCache::new(robot)),
        };
        kin.reset(q);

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
            e.task
                .update(&mut ctx, &mut rows)
                .map_err(|source| SolveError::Task {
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

    /// The column form and the norms of stack rows `range`.
    fn columns_of(&mut self, range: std::ops::Range<usize>, n: usize) {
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

    /// Freezes the rows of the levels above level `k` at the previous level's answer: their
    /// bounds go to `fl`/`fu`, and `in_qp` says which of them the level's QP holds (all of
    /// them, unless the level screens: see [`SolverSettings::screen_frozen_above`]). Returns
    /// whether the level screens.
    fn freeze_bounds(&mut self, k: usize, n: usize, widen_equalities: bool) -> bool {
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
            let (l, u) = self.special_bounds(r, n, widen_equalities);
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
    fn special_bounds(&self, r: usize, n: usize, widen_equalities: bool) -> (f64, f64) {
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
            let a = &self.a[r * n..(r + 1) * n];
            let t = tol * a.iter().map(|x| x * x).sum::<f64>().sqrt();
            (lower(lb - t, v), upper(ub + t, v))
        } else {
            // A widened soft equality: the general rule, already applied.
            (self.fl[r], self.fu[r])
        }
    }

    /// Row `r`'s frozen bounds at `vals[r]`, equalities not widened (the lazy freeze and the
    /// freeze of watched rows, which never retry).
    #[inline(always)]
    fn frozen_at(&self, r: usize, n: usize, before: f64, after: f64) -> (f64, f64) {
        if self.kinds[r] == RowKind::Equality || self.hard[r] {
            self.special_bounds(r, n, false)
        } else {
            let (lb, ub, w, v) = (self.lb[r], self.ub[r], self.slack[r], self.vals[r]);
            soft_frozen(lb, ub, w, v, before, after)
        }
    }

    /// The indices in `special` of the equality and hard rows within `rows`.
    fn special_span(&self, rows: std::ops::Range<usize>) -> std::ops::Range<usize> {
        let first = self.special.partition_point(|&r| r < rows.start);
        let end = self.special.partition_point(|&r| r < rows.end);
        first..end.max(first)
    }

    /// The lazy freeze's first part: the rows `..old` in the QP are frozen again at `prev`
    /// (the others keep their bounds, and stay out). Rows once in the QP stay in: a
    /// constraint of the level more or less does not change its optimum.
    fn refreeze_qp_rows(&mut self, old: usize, n: usize) {
        let tol = self.settings.freeze_tol;
        let (before, after) = widening(self.settings.freeze_rule, tol);
        if self.qp_list != old {
            self.list_qp_rows(old);
        }
        for idx in 0..self.qp_count {
            let r = self.qp_rows[idx];
            let v = dot(&self.a[r * n..(r + 1) * n], &self.prev);
            self.vals[r] = v;
            let (l, u) = self.frozen_at(r, n, before, after);
            self.fl[r] = l;
            self.fu[r] = u;
            self.tight[r] = is_tight(l, u, v, tol);
        }
    }

    /// Lists in `qp_rows` the rows `..r0` in the QP, in stack order (without branches).
    fn list_qp_rows(&mut self, r0: usize) {
        let mut count = 0;
        for (r, &inside) in self.in_qp[..r0].iter().enumerate() {
            self.qp_rows[count] = r;
            count += usize::from(inside);
        }
        self.qp_count = count;
        self.qp_list = r0;
    }

    /// `vals[range] = A·prev`, for the rows of `range` whose values are not there already.
    fn values_at_prev(&mut self, n: usize, range: std::ops::Range<usize>) {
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
                row_values(
                    self.cols,
                    &self.a,
                    &self.at,
                    n,
                    part,
                    &self.prev,
                    &mut self.vals,
                );
            }
        }
    }

    /// Writes the frozen rows in the QP (`in_qp`) of the levels above row `r0` as constraints
    /// of a QP with `nv` variables (the first `n` are qdot), with their hint. Returns how many.
    fn write_frozen(&mut self, r0: usize, n: usize, nv: usize) -> usize {
        let mut m = 0;
        self.hint.clear();
        if self.qp_list != r0 {
            self.list_qp_rows(r0);
        }
        let count = self.qp_count;
        for &r in &self.qp_rows[..count] {
            let crow = &mut self.c[m * nv..(m + 1) * nv];
            crow[..n].copy_from_slice(&self.a[r * n..(r + 1) * n]);
            if nv > n {
                crow[n..].fill(0.0);
            }
            self.l[m] = self.fl[r];
            self.u[m] = self.fu[r];
            if count >= HINT_ROWS && self.tight[r] {
                self.hint.push(m);
            }
            m += 1;
        }
        m
    }

    /// After a screened level's QP, whose answer is in `x`: true when it meets every frozen
    /// row left out (then `vals[..r0]` is `A·qdot` of that answer, unless the answer is within
    /// the lazy freeze's ball, which proves it without them); false when some joined.
    fn answer_meets_the_rest(&mut self, r0: usize, n: usize) -> bool {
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
    fn screen_misses(&mut self, r0: usize, n: usize, x: &[f64]) -> usize {
        let xmax = x.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        let mut joined = 0;
        row_values(self.cols, &self.a, &self.at, n, 0..r0, x, &mut self.vals);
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

    fn solve_level(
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
        let nv = n + lv.n_soft_ineq;
        let eps = self.settings.eps;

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
            let h = &mut self.h[..nv * nv];
            let g = &mut self.g[..nv];
            h.fill(0.0);
            g.fill(0.0);
            for i in 0..n {
                h[i * nv + i] = eps;
            }
            for i in n..nv {
                h[i * nv + i] = 1.0;
            }
            for r in r0..r1 {
                if self.hard[r] || self.kinds[r] != RowKind::Equality {
                    continue;
                }
                add_square(h, g, nv, &self.a[r * n..(r + 1) * n], self.lb[r]);
            }
            // Screened: again with the frozen rows the answer missed, until it misses none.
            loop {
                // Constraints: frozen higher levels, then this level's hard rows and soft
                // inequalities.
                let mut m = self.write_frozen(r0, n, nv);
                let mut w_col = n;
                for r in r0..r1 {
                    let soft_ineq = !self.hard[r] && self.kinds[r].is_inequality();
                    if !self.hard[r] && !soft_ineq {
                        continue;
                    }
                    let crow = &mut self.c[m * nv..(m + 1) * nv];
                    crow[..n].copy_from_slice(&self.a[r * n..(r + 1) * n]);
                    if nv > n {
                        crow[n..].fill(0.0);
                    }
                    if soft_ineq {
                        crow[w_col] = -1.0;
                        w_col += 1;
                    }
                    self.l[m] = self.lb[r];
                    self.u[m] = self.ub[r];
                    m += 1;
                }
                let qp = QpProblem {
                    n: nv,
                    h: &self.h[..nv * nv],
                    g: &self.g[..nv],
                    c: &self.c[..m * nv],
                    l: &self.l[..m],
                    u: &self.u[..m],
                };
                let x = &mut self.x[..nv];
                self.backend
                    .solve_hinted(&qp, x, &self.hint)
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
            self.settle(k, n, nv, false);
        }
        self.qdot.copy_from_slice(&self.x[..n]);
        self.finish_level(k, n);
        Ok(())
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
    fn settle(&mut self, k: usize, n: usize, nv: usize, eliminated: bool) {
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
            if !hard && (eliminated || !self.kinds[r].is_inequality()) {
                continue;
            }
            let v = dot(&self.a[r * n..(r + 1) * n], &self.prev);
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
            let a = &self.a[r * n..(r + 1) * n];
            let (vp, vx) = (dot(a, &self.prev), dot(a, &self.x[..n]));
            let (lb, ub) = (self.lb[r], self.ub[r]);
            // A frozen hard row's bounds, as `special_bounds` gives them at `p`.
            let (lo, hi) = if r < r0 {
                let m = tol * a.iter().map(|x| x * x).sum::<f64>().sqrt();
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
    fn costs_more(&self, nv: usize) -> bool {
        // f(x) − f(p) = dᵀ(H·(p + x)/2 + g) with d = x − p: one product, and no cancellation
        // between two nearly equal costs.
        let (h, g) = (&self.h[..nv * nv], &self.g[..nv]);
        let (x, p) = (&self.x[..nv], &self.x_prev[..nv]);
        let mut rise = 0.0;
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
    fn finish_level(&mut self, k: usize, n: usize) {
        let (r0, r1) = self.levels[k].rows;
        let mut r2 = 0.0;
        // The rows above are `A·qdot` already when the level's last check was at its answer;
        // if not, the next level's freeze computes those it needs.
        let above = self.vals_ok.start == 0 && self.vals_ok.end >= r0;
        row_values(
            self.cols,
            &self.a,
            &self.at,
            n,
            r0..r1,
            &self.qdot,
            &mut self.vals,
        );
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

    /// `½ε‖x‖² + ½‖A_E·x − b_E‖² + ½Σ dist(A_i·x, [lb_i, ub_i])²` over the level's soft rows:
    /// the level's objective once its inequality slacks are eliminated (each optimal slack is
    /// the row's violation). Leaves `A·x` of the level's rows in `av`, and lists in `cand` the
    /// soft rows that count at `x` (the equalities and the rows violated there). Returns the
    /// cost and how many are listed.
    fn eliminated_cost(&mut self, k: usize, x: &[f64]) -> (f64, usize) {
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
    fn eliminated_model(&mut self, k: usize, n: usize, n_cand: usize) -> bool {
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
    fn violations_at_end(&mut self, k: usize, watched: Option<usize>) -> (f64, usize) {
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
    fn check_unwatched(&mut self, k: usize, n: usize, n_watch: usize) {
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
    fn watch_rows(&mut self, k: usize, t: f64, radius: f64) -> usize {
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
    fn watch_reach(&self, radius: f64) -> (f64, f64) {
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
    fn shrink_watch(&mut self, k: usize, n_watch: usize, radius: f64) -> usize {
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
    fn violations_along(&self, k: usize, t: f64, n_cand: usize) -> f64 {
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
    fn solve_level_eliminated(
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
            let mut m = self.write_frozen(r0, n, n);
            // The level's hard rows, among the rows listed at rebuild as special.
            for idx in self.special_span(r0..r1) {
                let r = self.special[idx];
                if !self.hard[r] {
                    continue;
                }
                self.c[m * n..(m + 1) * n].copy_from_slice(&self.a[r * n..(r + 1) * n]);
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
        self.settle(k, n, n, true);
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
    fn finish_watched(&mut self, k: usize, n: usize, radius: f64) {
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
    fn finish_row(&mut self, r: usize, n: usize) {
        let v = dot(&self.a[r * n..(r + 1) * n], &self.qdot);
        self.vals[r] = v;
        self.slack[r] = v - v.clamp(self.lb[r], self.ub[r]);
    }

    /// For the tests: a finish from the watched rows leaves the slacks a full one would, and
    /// the rows not evaluated are inside their bounds by more than `2·freeze_tol`.
    #[cfg(test)]
    fn check_watched_finish(&self, k: usize, n: usize) {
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
    fn freeze_watched(&mut self, s0: usize, r0: usize, n: usize, screen: bool, radius: f64) -> f64 {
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
            let (l, u) = self.frozen_at(r, n, before, after);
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
                self.special_bounds(r, n, false)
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
    fn minimise_eliminated(&mut self, k: usize, n: usize, m: usize) -> Result<(), SolveError> {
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
fn unconstrained_minimiser(qp: &QpProblem<'_>, l: &mut [f64], x: &mut [f64]) -> Option<bool> {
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
fn feasible_fraction(qp: &QpProblem<'_>, x: &[f64], y: &[f64]) -> f64 {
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

/// From this many rows on, a stack keeps its rows column by column too (`cols`).
const COLUMN_ROWS: usize = 64;

/// `A·x` of the stack rows `range` into `out[range]`: from the column form when there is one.
fn row_values(
    cols: bool,
    a: &[f64],
    at: &[f64],
    n: usize,
    range: std::ops::Range<usize>,
    x: &[f64],
    out: &mut [f64],
) {
    let out = &mut out[range.clone()];
    if cols {
        matvec(at, at.len() / n.max(1), range, x, out);
    } else {
        for (v, row) in out
            .iter_mut()
            .zip(a[range.start * n..range.end * n].chunks_exact(n))
        {
            *v = row.iter().zip(x).map(|(p, q)| p * q).sum();
        }
    }
}

/// `out = A·x` over the stack rows `range`, from the column form `at` of a stack of `rows`
/// rows (`out` holds the range). Columns go up to four at a time, so `out` is read and
/// written once per four; each sum still adds its terms in column order, the order of the
/// row form's dot product, so the values are the same bit for bit.
fn matvec(at: &[f64], rows: usize, range: std::ops::Range<usize>, x: &[f64], out: &mut [f64]) {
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

/// From this many frozen rows in a level's QP on, the rows tight at the level above's answer
/// are passed to the backend as a hint ([`QpBackend::solve_hinted`]); smaller QPs (and a
/// screened level's QP is usually small) take the most violated row first, which costs a scan
/// of few rows and, measured, enters fewer rows.
const HINT_ROWS: usize = 64;

/// The error of a level's QP, naming the level and its first task.
fn level_error(entries: &[Entry], lv: &Level, source: crate::qp::QpError) -> SolveError {
    SolveError::Qp {
        level: lv.priority,
        task: Arc::from(entries[lv.first_entry].task.name()),
        source,
    }
}

/// `(before, after)` of a soft row's frozen bounds (see [`soft_frozen`]) under `rule`: the
/// reference rule widens after the min/max, the bounded rule before.
fn widening(rule: FreezeRule, tol: f64) -> (f64, f64) {
    match rule {
        FreezeRule::Reference => (0.0, tol),
        FreezeRule::Bounded => (tol, 0.0),
    }
}

/// A soft row's frozen bounds at value `v`, with slack `w`, widened by `before` and `after`
/// (see [`widening`]); `x − 0` is `x`, so one formula gives either rule bit for bit.
#[inline(always)]
fn soft_frozen(lb: f64, ub: f64, w: f64, v: f64, before: f64, after: f64) -> (f64, f64) {
    (
        lower(lb + w - before, v) - after,
        upper(ub + w + before, v) + after,
    )
}

/// Whether a frozen inequality `[l, u]` is tight at `v`: the level above ended on it, or next
/// to it (within `2·tol` and rounding).
#[inline(always)]
fn is_tight(l: f64, u: f64, v: f64, tol: f64) -> bool {
    let near = 2.0 * tol + 1e-12 * (1.0 + v.abs());
    (l != u) & ((u - v <= near) | (v - l <= near))
}

/// How far qdot may move (2-norm) before a row with value `v` and `1/‖a‖₂ = inv`, `room`
/// inside the interval where its frozen bounds do not depend on `v`, could leave it or come
/// within `2·tol` (and rounding) of its end, where it would be tight.
#[inline(always)]
fn reach_of(room: f64, v: f64, tol: f64, inv: f64) -> f64 {
    (room - 2.0 * tol - 2e-12 * (1.0 + v.abs())) * inv
}

/// Whether a row of an eliminated level, value `v`, counts somewhere within `reach` of its
/// point (`watch_rows`): an equality, or a soft row violated or within `reach·‖a‖₂` of a bound,
/// with `2·tol` and a rounding margin besides. 1 or 0.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn watched_row(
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
fn miss(v: f64, lb: f64, ub: f64) -> f64 {
    upper(v - ub, 0.0) + lower(v - lb, 0.0)
}

/// What the QP backend may miss a bound by, `1e-12·(1 + |bound|)`: the active-set
/// backend's violation tolerance.
#[inline(always)]
fn qp_margin(bound: f64) -> f64 {
    1e-12 * (1.0 + bound.abs())
}

/// The smaller of two numbers that are not NaN (the passes over rows never see one: rows are
/// checked finite, and no bound is NaN). One `minsd`, where `f64::min`'s NaN rule costs
/// several instructions more in every row of every pass.
#[inline(always)]
fn lower(a: f64, b: f64) -> f64 {
    if a < b { a } else { b }
}

/// The larger of two numbers that are not NaN (see [`lower`]).
#[inline(always)]
fn upper(a: f64, b: f64) -> f64 {
    if a > b { a } else { b }
}

/// Sums `term(i)` for `i < len` in four interleaved partial sums, combined pairwise: the
/// additions do not wait on each other, and the result does not depend on who calls.
// Always inlined, with its closure: called once per row otherwise, it costs more than the row.
#[inline(always)]
fn sum_in_lanes(len: usize, mut term: impl FnMut(usize) -> f64) -> f64 {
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

/// Where column `j + 1` of the column form starts after column `j`, for `rows` rows: `rows`,
/// unless the columns would then start 8·rows bytes apart within 256 bytes of a multiple of
/// 4 KiB. Stores that far apart alias in the load/store unit's address check, and a
/// transposition, which writes every column in turn, stalls on each.
fn column_stride(rows: usize) -> usize {
    let off = (rows * 8) % 4096;
    if !(256..=3840).contains(&off) {
        rows + 40
    } else {
        rows
    }
}

/// Rows `range` of `at` (`N` columns of `rows`, each `column_stride(rows)` apart) = the
/// transpose of those of the row-major `a` (`rows × N`).
fn transpose_fixed<const N: usize>(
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

/// [`add_square`] on the upper triangle of `H` only (`j ≥ i`), for a caller that mirrors it.
fn add_square_upper(h: &mut [f64], g: &mut [f64], nv: usize, a: &[f64], b: f64) {
    for (i, &ai) in a.iter().enumerate() {
        g[i] -= ai * b;
        for (hij, &aj) in h[i * nv + i..i * nv + a.len()].iter_mut().zip(&a[i..]) {
            *hij += ai * aj;
        }
    }
}

/// [`add_square_upper`] for `N` variables (`h` is `N × N`, `a` has `N` entries).
fn add_square_upper_fixed<const N: usize>(h: &mut [f64], g: &mut [f64], a: &[f64], b: f64) {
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

/// Adds the square `½(a·x − b)²` of one row to the objective `½xᵀHx + gᵀx` (H is `nv × nv`,
/// row-major; the row covers the first `a.len()` variables).
fn add_square(h: &mut [f64], g: &mut [f64], nv: usize, a: &[f64], b: f64) {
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
fn distance(x: &[f64], y: &[f64]) -> f64 {
    x.iter()
        .zip(y)
        .map(|(a, b)| (a - b) * (a - b))
        .sum::<f64>()
        .sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::error::KinematicsError;
    use crate::robot::{FrameId, JointLimits};
    use crate::tasks::LinearTask;
    use nalgebra::{Isometry3, Matrix6xX};
    use proptest::prelude::*;

    const N: usize = 7;

    /// Joints without frames: enough for linear tasks.
    struct Joints(JointLimits);

    impl RobotModel for Joints {
        fn name(&self) -> &str {
            "joints"
        }
        fn dof(&self) -> usize {
            N
        }
        fn limits(&self) -> &JointLimits {
            &self.0
        }
        fn frame_count(&self) -> usize {
            0
        }
        fn frame_name(&self, _: FrameId) -> Option<&str> {
            None
        }
        fn frame_kinematics(
            &self,
            _: &[f64],
            frame: FrameId,
            _: &mut Isometry3<f64>,
            _: Option<&mut Matrix6xX<f64>>,
        ) -> Result<(), KinematicsError> {
            Err(KinematicsError::UnknownFrame(frame))
        }
    }

    fn joints() -> Joints {
        Joints(JointLimits {
            q_min: vec![-3.0; N],
            q_max: vec![3.0; N],
            qd_max: vec![2.0; N],
        })
    }

    fn linear(name: &str, a: Vec<f64>, lb: Vec<f64>, ub: Vec<f64>) -> Box<dyn Task> {
        Box::new(LinearTask::new(name, N, a, lb, ub).expect("valid rows"))
    }

    /// A goal of `pull` rows pushed through many soft half-spaces at its own priority, then
    /// two goals below it: the shape of a point cloud around a reaching arm, whose lower
    /// levels can barely move once the half-spaces the goal violates are frozen (with no
    /// goal at level 1, the levels below move freely, up to the half-spaces).
    fn pinned(
        settings: SolverSettings,
        planes: &[([f64; N], f64)],
        pull: &[([f64; N], f64)],
        below: &[f64; N],
    ) -> HierarchicalSolver {
        pinned_below(settings, None, planes, pull, below)
    }

    /// A hard box `|qdot_i| ≤ b` at the half-spaces' own priority of a `pinned_below` stack.
    fn with_hard_box(mut s: HierarchicalSolver, limit: Option<f64>, b: f64) -> HierarchicalSolver {
        let mut eye = vec![0.0; N * N];
        for i in 0..N {
            eye[i * N + i] = 1.0;
        }
        let p = 1 + u32::from(limit.is_some());
        s.add_hard_task(p, linear("hard box", eye, vec![-b; N], vec![b; N]));
        s
    }

    /// [`pinned`], below a box `|qdot_i| ≤ limit` when one is given (velocity limits above
    /// the goal, which the goal's first Newton model overshoots).
    fn pinned_below(
        settings: SolverSettings,
        limit: Option<f64>,
        planes: &[([f64; N], f64)],
        pull: &[([f64; N], f64)],
        below: &[f64; N],
    ) -> HierarchicalSolver {
        let mut s = HierarchicalSolver::with_backend(ActiveSetBackend::default(), settings);
        let p = u32::from(limit.is_some());
        if let Some(b) = limit {
            let mut eye = vec![0.0; N * N];
            for i in 0..N {
                eye[i * N + i] = 1.0;
            }
            s.add_task(1, linear("limits", eye, vec![-b; N], vec![b; N]));
        }
        let mut a = Vec::new();
        let (mut lb, mut ub) = (Vec::new(), Vec::new());
        for (i, (row, b)) in planes.iter().enumerate() {
            a.extend_from_slice(row);
            // Some slabs among the half-spaces: rows with both bounds.
            lb.push(if i % 7 == 3 {
                -0.3 - b.abs()
            } else {
                f64::NEG_INFINITY
            });
            ub.push(*b);
        }
        let mut eye = vec![0.0; N * N];
        for i in 0..N {
            eye[i * N + i] = 1.0;
        }
        s.add_task(1 + p, linear("planes", a, lb, ub));
        let goal_rows = |goal: &[f64; N], rows: std::ops::Range<usize>| {
            let b = goal[rows.clone()].to_vec();
            linear(
                "goal",
                eye[rows.start * N..rows.end * N].to_vec(),
                b.clone(),
                b,
            )
        };
        if !pull.is_empty() {
            let a: Vec<f64> = pull.iter().flat_map(|(row, _)| *row).collect();
            let b: Vec<f64> = pull.iter().map(|(_, b)| *b).collect();
            s.add_task(1 + p, linear("pull", a, b.clone(), b));
        }
        s.add_task(2 + p, goal_rows(below, 3..6));
        s.add_task(3 + p, goal_rows(below, 0..N));
        s
    }

    /// The first `rows` joints pulled to `goal`.
    fn axes(rows: usize, goal: &[f64; N]) -> Vec<([f64; N], f64)> {
        (0..rows)
            .map(|i| {
                let mut row = [0.0; N];
                row[i] = 1.0;
                (row, goal[i])
            })
            .collect()
    }

    fn planes_from(seed: u64, m: usize) -> Vec<([f64; N], f64)> {
        let mut x = seed;
        let mut unit = move || {
            x = x
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (x >> 11) as f64 / (1u64 << 53) as f64
        };
        (0..m)
            .map(|i| {
                let mut row = [0.0; N];
                row.iter_mut().for_each(|v| *v = 2.0 * unit() - 1.0);
                (row, if i % 10 == 0 { 0.0 } else { 0.2 + 0.8 * unit() })
            })
            .collect()
    }

    /// Both solvers, at rest, give the same qdot and the same residual at every level, to
    /// `tol`.
    fn same_answer(
        a: &mut HierarchicalSolver,
        b: &mut HierarchicalSolver,
        robot: &Joints,
        tol: f64,
    ) -> Result<(), TestCaseError> {
        let qa = a.solve(robot, &[0.0; N], 0.0).expect("solves").to_vec();
        let qb = b.solve(robot, &[0.0; N], 0.0).expect("solves").to_vec();
        for (x, y) in qa.iter().zip(&qb) {
            prop_assert!((x - y).abs() < tol, "{qa:?} vs {qb:?}");
        }
        for (la, lb) in a.levels().zip(b.levels()) {
            let (x, y) = (la.residual_norm, lb.residual_norm);
            prop_assert!(
                (x - y).abs() < tol * (1.0 + y),
                "level {}: {x} vs {y}",
                la.priority
            );
        }
        Ok(())
    }

    fn unscreened() -> SolverSettings {
        SolverSettings {
            screen_frozen_above: usize::MAX,
            ..Default::default()
        }
    }

    /// Every soft inequality as a slack variable of its level's QP: what an eliminated level
    /// must agree with.
    fn slack_formulation() -> SolverSettings {
        SolverSettings {
            eliminate_slacks_above: usize::MAX,
            ..Default::default()
        }
    }

    /// The watched Newton steps are taken, and so are steps that leave the ball (then every
    /// row is looked at again), on stacks of the benchmark's shape: the answers are the slack
    /// formulation's, and at every watched step the rows not watched are checked to be
    /// strictly inside their bounds (`check_unwatched`).
    #[test]
    fn watched_steps_and_exits_are_both_exercised() {
        let robot = joints();
        let (mut watched, mut exits, mut finishes, mut freezes, mut clipped) = (0, 0, 0, 0, 0);
        for seed in 0..40u64 {
            let planes = planes_from(seed, 100 + 2 * seed as usize);
            let goal: [f64; N] =
                std::array::from_fn(|i| 2.5 * ((seed as f64 + 1.3 * i as f64).sin()));
            let below = [0.4; N];
            // A pull along three random directions, as a Jacobian's rows would be.
            let pull: Vec<_> = planes_from(seed ^ 0x5eed, 3)
                .into_iter()
                .zip(goal)
                .map(|((row, _), g)| (row, g))
                .collect();
            // One stack in four below velocity limits that the pull exceeds.
            let limit = (seed % 4 == 1).then_some(0.3);
            let mut a = pinned_below(SolverSettings::default(), limit, &planes, &pull, &below);
            let mut b = pinned_below(slack_formulation(), limit, &planes, &pull, &below);
            if let Err(e) = same_answer(&mut a, &mut b, &robot, 1e-6) {
                panic!("seed {seed}: {e}");
            }
            watched += a.watched_steps;
            exits += a.watch_exits;
            finishes += a.watched_finishes;
            freezes += a.watched_freezes;
            clipped += a.clipped_steps;
        }
        // The first Newton step is clipped at the limits.
        assert!(clipped > 0, "no first step clipped");
        assert!(
            watched > 0 && exits > 0,
            "watched steps {watched}, exits {exits}"
        );
        // The levels below freeze the eliminated level's rows from its watched rows alone.
        assert!(
            finishes > 0 && freezes > 0,
            "finishes {finishes}, freezes {freezes}"
        );
    }

    /// A clipped first step ends where the frozen rows stop it, which is not the model's
    /// minimiser: even when no row changes side on it, it is not the answer.
    #[test]
    fn a_clipped_first_step_is_not_taken_for_the_answer() {
        let robot = joints();
        // Half-spaces far away: no row is ever violated, only the limits matter.
        let planes: Vec<_> = planes_from(11, 80)
            .into_iter()
            .map(|(row, _)| (row, 50.0))
            .collect();
        let pull = vec![
            ([1.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0], 2.0),
            ([0.0, 1.0, -1.0, 0.0, 0.0, 0.0, 0.0], 1.0),
        ];
        let below = [0.0; N];
        let mut a = pinned_below(SolverSettings::default(), Some(0.3), &planes, &pull, &below);
        let mut b = pinned_below(slack_formulation(), Some(0.3), &planes, &pull, &below);
        if let Err(e) = same_answer(&mut a, &mut b, &robot, 1e-6) {
            panic!("{e}");
        }
        assert!(a.clipped_steps > 0, "the first step was not clipped");
    }

    /// Rows `range` transposed, and every other entry of the column form left as it was.
    fn check_transpose<const W: usize>(rows: usize, range: std::ops::Range<usize>) {
        let a: Vec<f64> = (0..rows * W).map(|i| i as f64).collect();
        let stride = column_stride(rows);
        let mut at = vec![f64::NAN; stride * W];
        transpose_fixed::<W>(&a, &mut at, rows, range.clone());
        for r in 0..stride {
            for j in 0..W {
                let v = at[j * stride + r];
                if range.contains(&r) {
                    assert_eq!(v, a[r * W + j], "{W} columns, row {r}, column {j}");
                } else {
                    assert!(v.is_nan(), "{W} columns, row {r} outside {range:?} written");
                }
            }
        }
    }

    #[test]
    fn fixed_width_transposes_are_transposes() {
        for rows in [1, 5, 64, 67, 511, 512] {
            for range in [0..rows, 0..rows / 2, rows / 3..rows, rows / 2..rows / 2] {
                check_transpose::<6>(rows, range.clone());
                check_transpose::<7>(rows, range.clone());
                check_transpose::<8>(rows, range);
            }
        }
    }

    /// The lazy freeze is taken where it should be: below a pinned goal, every cycle.
    #[test]
    fn pinned_levels_freeze_lazily() {
        let planes = planes_from(3, 300);
        let goal = [1.5, -1.0, 0.8, 0.6, -0.4, 0.9, 0.3];
        let below = [-0.3; N];
        let mut s = pinned(SolverSettings::default(), &planes, &axes(3, &goal), &below);
        let robot = joints();
        for _ in 0..10 {
            s.solve(&robot, &[0.0; N], 0.0).expect("solves");
        }
        // Levels 2 and 3 freeze below level 1's rows; level 3's freeze is the lazy one.
        assert_eq!(s.lazy_freezes, 10);
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(100))]

        /// Newton steps that look only at the rows watched near their point (while they stay
        /// in the ball those rows were chosen for) reach the slack formulation's optimum.
        #[test]
        fn watched_newton_steps_keep_the_answer(
            seed in any::<u64>(),
            m in 30usize..160,
            pull in 1usize..=7,
            goal in prop::array::uniform7(-3.0f64..3.0),
            below in prop::array::uniform7(-2.0f64..2.0),
            ub_scale in prop::sample::select(vec![0.01, 0.1, 1.0]),
            limit in prop::option::of(0.05f64..1.0),
            hard in prop::option::of(0.05f64..1.0),
        ) {
            let planes: Vec<_> = planes_from(seed, m)
                .into_iter()
                .map(|(row, b)| (row, b * ub_scale))
                .collect();
            let robot = joints();
            let pull = axes(pull, &goal);
            let mut a = pinned_below(SolverSettings::default(), limit, &planes, &pull, &below);
            let mut b = pinned_below(slack_formulation(), limit, &planes, &pull, &below);
            // Hard rows among the half-spaces: constraints of every Newton step's QP.
            if let Some(h) = hard {
                a = with_hard_box(a, limit, h);
                b = with_hard_box(b, limit, h);
            }
            same_answer(&mut a, &mut b, &robot, 1e-6)?;
        }
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(200))]

        /// Keeping frozen bounds across levels while qdot stays in the ball changes the work,
        /// not the answer: qdot and every level's residual are the unscreened solver's.
        #[test]
        fn lazy_freeze_keeps_the_answer(
            seed in any::<u64>(),
            m in 65usize..300,
            pull in 0usize..=3,
            goal in prop::array::uniform7(-2.0f64..2.0),
            below in prop::array::uniform7(-2.0f64..2.0),
            scale in prop::sample::select(vec![1e-3, 1.0, 1e3]),
        ) {
            let planes: Vec<_> = planes_from(seed, m)
                .into_iter()
                .map(|(row, b)| (row.map(|v| v * scale), b * scale))
                .collect();
            let robot = joints();
            let mut a = pinned(SolverSettings::default(), &planes, &axes(pull, &goal), &below);
            let mut b = pinned(unscreened(), &planes, &axes(pull, &goal), &below);
            same_answer(&mut a, &mut b, &robot, 1e-8)?;
        }
    }
}
