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
//!
//! One file per mechanism, each saying at its top what it does and what it relies on: this
//! one holds the public solver, its settings and the stack (`rebuild` lays the rows out);
//! `rows.rs` the tasks' rows, kept rows and the column form; `cascade.rs` the level loop and
//! freezing; `screening.rs` the frozen rows a QP leaves out; `eliminated.rs` levels of many
//! soft rows by finite Newton; `numerics.rs` the small kernels they share.

use crate::error::SolveError;
use crate::qp::{ActiveSetBackend, QpBackend};
use crate::robot::{KinematicsCache, RobotModel};
use crate::task::{RowKind, Task};

mod cascade;
mod eliminated;
mod numerics;
mod rows;
mod screening;
#[cfg(test)]
mod tests;

use cascade::EQ_SLACK_ROWS;
use rows::{COLUMN_ROWS, column_stride};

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
    /// Soft equality rows: squares in the objective, or constraints with their own slack
    /// variables when their scale would spoil `H` (see `cascade.rs`, `equality_slacks`).
    n_soft_eq: usize,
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
    /// `‖a_r‖₂` of each hard row, as of its last write (`update_rows`).
    hard_norm: Vec<f64>,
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
    /// Rows with at most `n/4` nonzeros (a joint's limit, a posture's row): their
    /// columns at `nz_idx[r·nz_cap..]`, `nz_len[r]` of them (`u32::MAX`: a dense row), so that
    /// a product with one costs its nonzeros (`row_dot`). Kept with a held block.
    nz_idx: Vec<u32>,
    nz_len: Vec<u32>,
    nz_cap: usize,
    /// Whether the current level's `H` is diagonal (`solve_level`, for `costs_more`).
    h_diagonal: bool,
    /// The `nv` for which every entry of `h` is zero but the diagonal of the `nv × nv`
    /// layout, so that the next diagonal `H` need not clear the whole matrix (`usize::MAX`:
    /// not known).
    h_clean: usize,
    /// Every entry of `h` from this one on is zero.
    h_dirty: usize,
    /// What the current QP's rows are known to hold, for [`QpBackend::solve_known`]: per row
    /// its nonzeros' count (`u32::MAX`: a dense row of the stack), and their columns.
    qp_nz: Vec<u32>,
    qp_cols: Vec<u32>,
    /// Per stack row, the cycle (`stamp`) its task last wrote it in; and per row of `c`, the
    /// stack row, the width `nv` and the stamp it was copied with (`NO_COPY`: none), so that
    /// a frozen row kept from cycle to cycle (a joint's limit) is not copied into the same
    /// place again.
    a_stamp: Vec<u64>,
    stamp: u64,
    c_tag: Vec<(usize, usize, u64)>,
    /// The width of the rows last written into `c` (rows of another width lie elsewhere,
    /// over several of the old ones), and how many tags from the start may be set.
    c_width: usize,
    c_tagged: usize,
}

/// A `c_tag` that matches no row.
pub(super) const NO_COPY: (usize, usize, u64) = (usize::MAX, 0, 0);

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
            hard_norm: Vec::new(),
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
            nz_idx: Vec::new(),
            nz_len: Vec::new(),
            nz_cap: 0,
            h_diagonal: false,
            h_clean: usize::MAX,
            h_dirty: 0,
            qp_nz: Vec::new(),
            qp_cols: Vec::new(),
            a_stamp: Vec::new(),
            stamp: 0,
            c_tag: Vec::new(),
            c_width: 0,
            c_tagged: 0,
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

    /// The backend, to change its settings between solves (or, for a backend that records,
    /// to read what it kept).
    pub fn backend_mut(&mut self) -> &mut B {
        &mut self.backend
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
    /// rows whole (it cannot [keep](crate::task::TaskRows::keep_a) them), whatever was changed.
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

    /// Whether a task was added hard ([`add_hard_task`](Self::add_hard_task)): its rows get
    /// no slack. A tool that rebuilds the stack elsewhere (a reference cascade) needs it.
    pub fn is_hard(&self, id: TaskId) -> Option<bool> {
        self.index(id).map(|i| self.entries[i].hard)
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
                    n_soft_eq: 0,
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
        self.hard_norm.resize(rows, 0.0);
        // A quarter of the row, and the spare slot `index_row` writes into.
        self.nz_cap = n / 4 + 1;
        self.nz_idx.resize(rows * self.nz_cap, 0);
        // No row's list survives a rebuild (`index_row` keeps a list it finds still right).
        self.nz_len.clear();
        self.nz_len.resize(rows, u32::MAX);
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
            lv.n_soft_eq = (lv.rows.0..lv.rows.1)
                .filter(|&r| !self.hard[r] && self.kinds[r] == RowKind::Equality)
                .count();
            lv.eliminate = lv.n_soft_ineq > self.settings.eliminate_slacks_above;
            if !lv.eliminate {
                let eq_slacks = if lv.n_soft_eq <= EQ_SLACK_ROWS {
                    lv.n_soft_eq
                } else {
                    0
                };
                max_vars = max_vars.max(n + lv.n_soft_ineq + eq_slacks);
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
        self.h_clean = usize::MAX;
        self.h_dirty = self.h.len();
        self.qp_nz.resize(rows, u32::MAX);
        // Rows move: no copy in `c` is of the row now at its place.
        self.a_stamp.clear();
        self.a_stamp.resize(rows, u64::MAX);
        self.c_tag.clear();
        self.c_tag.resize(rows, NO_COPY);
        self.c_tagged = 0;
        // Every row's list, and the slack column of a soft row: reserved here, so that
        // writing them at each level never allocates.
        self.qp_cols.clear();
        self.qp_cols.reserve(rows * (self.nz_cap + 1));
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
}
