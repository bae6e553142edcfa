//! The task trait: a task writes rows `lb ≤ A·qdot ≤ ub` in place each cycle.

use std::any::Any;

use nalgebra::{DMatrixViewMut, Dyn, Isometry3, Matrix6xX};

use crate::error::{KinematicsError, TaskError};
use crate::robot::{FrameId, KinematicsCache, RobotModel};

/// The kind of one task row. It fixes the row's structure: it must not change while the task
/// is on the stack.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum RowKind {
    /// `A·qdot = b`, written as `lb = ub = b`. A soft equality's slack is eliminated
    /// (least-squares objective).
    Equality,
    /// `A·qdot ≤ ub`; `lb` is ignored and read as −∞.
    Upper,
    /// `A·qdot ≥ lb`; `ub` is ignored and read as +∞.
    Lower,
    /// `lb ≤ A·qdot ≤ ub`.
    Double,
}

impl RowKind {
    /// Whether the row is an inequality.
    pub fn is_inequality(self) -> bool {
        !matches!(self, RowKind::Equality)
    }
}

/// Whether a task drives the robot somewhere or keeps it inside a region.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum TaskKind {
    /// A goal: rows are equalities of the form `J·qdot = −Kp·e`.
    Motion,
    /// A constraint: rows are inequalities in velocity-damper form.
    Constraint,
}

/// The rows a task writes into: a `dim × dof` row-major block of `A` and its bounds.
#[derive(Debug)]
pub struct TaskRows<'a> {
    a: &'a mut [f64],
    lb: &'a mut [f64],
    ub: &'a mut [f64],
    ncols: usize,
    /// The block holds what this task wrote at its last update (the solver says so).
    held: bool,
    /// The task asked to keep it ([`keep_a`](Self::keep_a)) and has not written to it since.
    kept: bool,
}

impl<'a> TaskRows<'a> {
    /// Wraps caller buffers: `a` is `lb.len() × ncols`, row-major.
    ///
    /// # Panics
    /// If the lengths disagree; this is a programming error, not user input.
    pub fn new(a: &'a mut [f64], lb: &'a mut [f64], ub: &'a mut [f64], ncols: usize) -> Self {
        assert_eq!(lb.len(), ub.len(), "lb and ub lengths differ");
        assert_eq!(a.len(), lb.len() * ncols, "A has the wrong size");
        Self {
            a,
            lb,
            ub,
            ncols,
            held: false,
            kept: false,
        }
    }

    /// [`new`](Self::new), for a block that holds what the task wrote at its last update
    /// when `held`: the task may then [`keep_a`](Self::keep_a) it.
    pub(crate) fn holding(
        a: &'a mut [f64],
        lb: &'a mut [f64],
        ub: &'a mut [f64],
        ncols: usize,
        held: bool,
    ) -> Self {
        let mut rows = Self::new(a, lb, ub, ncols);
        rows.held = held;
        rows
    }

    /// Keeps `A` as this task wrote it at its last update, if the solver still holds it, and
    /// says whether it does. When it returns `true`, the task need not write `A` this cycle,
    /// and the solver reuses what it derived from it (its checks, its column form); when it
    /// returns `false` (the first update, a stack that changed, `task_mut` since, a cycle whose
    /// task updates or row checks failed, or rows not held by a solver), the task must write
    /// `A`. Writing `A` after keeping it is allowed and cancels the keep. The bounds are
    /// written every cycle either way.
    ///
    /// For a task whose rows do not change between cycles (joint-space half-spaces, static
    /// obstacles between camera frames), this saves copying, checking and transposing them
    /// every cycle. A task whose own rows changed since its last update must write them.
    ///
    /// ```
    /// # use sot_core::TaskRows;
    /// let (mut a, mut lb, mut ub) = (vec![0.0; 2], vec![0.0; 1], vec![0.0; 1]);
    /// let mut rows = TaskRows::new(&mut a, &mut lb, &mut ub, 2);
    /// // Buffers of the caller's own hold nothing of the task's: A must be written.
    /// if !rows.keep_a() {
    ///     rows.a_rows_mut().copy_from_slice(&[1.0, -1.0]);
    /// }
    /// rows.set_bounds(0, f64::NEG_INFINITY, 0.5);
    /// assert_eq!(rows.row_mut(0), &[1.0, -1.0]);
    /// ```
    pub fn keep_a(&mut self) -> bool {
        self.kept = self.held;
        self.kept
    }

    /// Whether `A` was kept ([`keep_a`](Self::keep_a)) and not written since.
    pub fn a_kept(&self) -> bool {
        self.kept
    }
    /// Number of rows.
    pub fn nrows(&self) -> usize {
        self.lb.len()
    }
    /// Number of columns (the robot's dof).
    pub fn ncols(&self) -> usize {
        self.ncols
    }
    /// Coefficients of row `i`.
    pub fn row_mut(&mut self, i: usize) -> &mut [f64] {
        self.kept = false;
        &mut self.a[i * self.ncols..(i + 1) * self.ncols]
    }
    /// All of `A` at once, row-major (`nrows × ncols`): one copy for a task whose rows are
    /// stored whole.
    ///
    /// ```
    /// # use sot_core::TaskRows;
    /// let (mut a, mut lb, mut ub) = (vec![0.0; 4], vec![0.0; 2], vec![0.0; 2]);
    /// let mut rows = TaskRows::new(&mut a, &mut lb, &mut ub, 2);
    /// rows.a_rows_mut().copy_from_slice(&[1.0, 0.0, 0.0, 1.0]);
    /// assert_eq!(rows.row_mut(1), &[0.0, 1.0]);
    /// ```
    pub fn a_rows_mut(&mut self) -> &mut [f64] {
        self.kept = false;
        self.a
    }
    /// All bounds at once.
    pub fn bounds_mut(&mut self) -> (&mut [f64], &mut [f64]) {
        (self.lb, self.ub)
    }
    /// Sets both bounds of row `i`.
    pub fn set_bounds(&mut self, i: usize, lb: f64, ub: f64) {
        self.lb[i] = lb;
        self.ub[i] = ub;
    }
    /// Sets the target of equality row `i` (`lb = ub = b`).
    pub fn set_target(&mut self, i: usize, b: f64) {
        self.lb[i] = b;
        self.ub[i] = b;
    }
    /// Rows `start .. start + len` as their own `TaskRows`, for tasks made of sub-tasks. The
    /// sub-tasks write their `A` (they cannot keep it), and this block is no longer kept.
    ///
    /// # Panics
    /// If the range is outside the block; this is a programming error.
    pub fn sub_rows(&mut self, start: usize, len: usize) -> TaskRows<'_> {
        let c = self.ncols;
        self.kept = false;
        TaskRows::new(
            &mut self.a[start * c..(start + len) * c],
            &mut self.lb[start..start + len],
            &mut self.ub[start..start + len],
            c,
        )
    }
    /// Writes `A` from rows `first .. first + nrows` of a frame Jacobian (rows `[v; ω]`, as
    /// [`RobotModel::frame_kinematics`](crate::RobotModel::frame_kinematics) gives it): the
    /// position rows of a frame task are `first = 0`, its orientation rows `first = 3`. One
    /// pass over the Jacobian's contiguous columns, where a copy between the two matrix views
    /// (column-major into row-major) goes entry by entry through strides.
    ///
    /// A Jacobian as wide as the robot has joints, and rows that fit in its six, or
    /// [`TaskError::Dimension`] (`A` then untouched).
    ///
    /// ```
    /// # use sot_core::TaskRows;
    /// let jac = nalgebra::Matrix6xX::from_fn(2, |r, c| (10 * r + c) as f64);
    /// let (mut a, mut lb, mut ub) = (vec![0.0; 4], vec![0.0; 2], vec![0.0; 2]);
    /// let mut rows = TaskRows::new(&mut a, &mut lb, &mut ub, 2);
    /// rows.copy_jacobian_rows(&jac, 3)?;
    /// assert_eq!(rows.row_mut(1), &[40.0, 41.0]);
    /// assert!(rows.copy_jacobian_rows(&jac, 5).is_err()); // rows 5 and 6 of six
    /// # Ok::<(), sot_core::TaskError>(())
    /// ```
    pub fn copy_jacobian_rows(
        &mut self,
        jac: &Matrix6xX<f64>,
        first: usize,
    ) -> Result<(), TaskError> {
        let (r, c) = (self.lb.len(), self.ncols);
        if jac.ncols() != c {
            return Err(TaskError::Dimension {
                param: "jacobian",
                expected: c,
                got: jac.ncols(),
            });
        }
        if first + r > 6 {
            return Err(TaskError::Dimension {
                param: "jacobian rows",
                expected: 6,
                got: first + r,
            });
        }
        self.kept = false;
        for (col, jc) in jac.as_slice().chunks_exact(6).enumerate() {
            for i in 0..r {
                self.a[i * c + col] = jc[first + i];
            }
        }
        Ok(())
    }
    /// `A` as an nalgebra view, for writing whole blocks such as `rows.a_mut().copy_from(&jac)`.
    pub fn a_mut(&mut self) -> DMatrixViewMut<'_, f64, Dyn, Dyn> {
        self.kept = false;
        let (r, c) = (self.lb.len(), self.ncols);
        DMatrixViewMut::from_slice_with_strides_mut(self.a, r, c, c, 1)
    }
}

/// What a task sees when it updates: the configuration, the time and the kinematics cache.
pub struct TaskContext<'a> {
    /// Joint configuration.
    pub q: &'a [f64],
    /// Controller time in seconds.
    pub time: f64,
    /// The robot model.
    pub robot: &'a dyn RobotModel,
    /// Kinematics memoised for `q`.
    pub kinematics: &'a mut KinematicsCache,
}

impl TaskContext<'_> {
    /// Pose and Jacobian of a frame at the current configuration (memoised).
    pub fn frame(
        &mut self,
        frame: FrameId,
    ) -> Result<(&Isometry3<f64>, &Matrix6xX<f64>), KinematicsError> {
        self.kinematics.frame(self.robot, frame)
    }
}

/// A task `x = (e(q), p, Kp)` contributing rows `lb ≤ A·qdot ≤ ub` to one priority level.
///
/// `update` runs every control cycle: it must write in place and not allocate. Parameters
/// (a goal, a plane) may change between cycles while the task is on the stack; reach the
/// concrete type with [`HierarchicalSolver::task_as_mut`](crate::HierarchicalSolver::task_as_mut).
pub trait Task: Any + Send {
    /// A name for messages and tables.
    fn name(&self) -> &str;
    /// Number of rows.
    fn dim(&self) -> usize;
    /// Kind of row `row` (`row < dim`). Must not change while the task is on the stack.
    fn row_kind(&self, row: usize) -> RowKind;
    /// Whether this is a motion task or a constraint.
    fn kind(&self) -> TaskKind {
        if (0..self.dim()).all(|r| self.row_kind(r) == RowKind::Equality) {
            TaskKind::Motion
        } else {
            TaskKind::Constraint
        }
    }
    /// Writes `A`, `lb` and `ub` for the current configuration.
    fn update(
        &mut self,
        ctx: &mut TaskContext<'_>,
        rows: &mut TaskRows<'_>,
    ) -> Result<(), TaskError>;
    /// `‖e‖` as of the last [`update`](Self::update). For constraints it is the size of the
    /// violation (0 when satisfied); tasks with no configuration error report 0.
    fn error_norm(&self) -> f64;
    /// For a constraint: how far the configuration of the last [`update`](Self::update) is
    /// inside its bound, in the task's own unit (m for distances, rad for angles); negative
    /// when violated, the smallest over the rows for a task of several. `None` (the default)
    /// for tasks with no single bound, such as motion tasks. Reports and plots use it, to
    /// show how close a run came to a bound that `error_norm` (0 while satisfied) hides.
    fn margin(&self) -> Option<f64> {
        None
    }
}

/// Writes `scale · dirᵀ·J_v` into `out`: the row of the frame origin's velocity along `dir`
/// (`J_v` the first three rows of the geometric Jacobian `jac`).
///
/// ```
/// let mut jac = nalgebra::Matrix6xX::zeros(2);
/// jac[(2, 0)] = 1.0; // joint 0 moves the frame up
/// let mut row = [0.0; 2];
/// sot_core::linear_row(&jac, &nalgebra::Vector3::z(), -1.0, &mut row);
/// assert_eq!(row, [-1.0, 0.0]);
/// ```
pub fn linear_row(
    jac: &nalgebra::Matrix6xX<f64>,
    dir: &nalgebra::Vector3<f64>,
    scale: f64,
    out: &mut [f64],
) {
    for (j, r) in out.iter_mut().enumerate() {
        *r = scale * (dir.x * jac[(0, j)] + dir.y * jac[(1, j)] + dir.z * jac[(2, j)]);
    }
}

/// The largest magnitude a task parameter may have. A robot's targets, gains and normals are
/// far below it; a value above it (a target of 1e300) is a mistake, and would overflow the
/// rows it makes.
pub const MAX_MAGNITUDE: f64 = 1e12;

/// Fails with [`TaskError::NonFinite`] if any entry is NaN or infinite, and with
/// [`TaskError::Invalid`] if one is beyond [`MAX_MAGNITUDE`].
pub fn check_finite(param: &'static str, values: &[f64]) -> Result<(), TaskError> {
    if !values.iter().all(|v| v.is_finite()) {
        return Err(TaskError::NonFinite { param });
    }
    match values.iter().find(|v| v.abs() > MAX_MAGNITUDE) {
        Some(v) => Err(TaskError::Invalid {
            param,
            reason: format!("{v:e} is beyond {MAX_MAGNITUDE:e}"),
        }),
        None => Ok(()),
    }
}

/// Fails with [`TaskError::Dimension`] unless `values.len() == expected`.
pub fn check_len(param: &'static str, values: &[f64], expected: usize) -> Result<(), TaskError> {
    if values.len() == expected {
        Ok(())
    } else {
        Err(TaskError::Dimension {
            param,
            expected,
            got: values.len(),
        })
    }
}

/// Fails unless `gain` is finite and strictly positive.
pub fn check_gain(param: &'static str, gain: f64) -> Result<(), TaskError> {
    if !gain.is_finite() {
        return Err(TaskError::NonFinite { param });
    }
    if gain <= 0.0 {
        return Err(TaskError::Invalid {
            param,
            reason: format!("must be > 0, got {gain}"),
        });
    }
    Ok(())
}

/// Resolves a frame name on `robot`.
pub fn resolve_frame(robot: &dyn RobotModel, name: &str) -> Result<FrameId, TaskError> {
    robot.frame_id(name).ok_or_else(|| {
        let n = robot.frame_count();
        let mut known: Vec<&str> = (0..n.min(40)).filter_map(|i| robot.frame_name(i)).collect();
        if n > 40 {
            known.push("…");
        }
        TaskError::UnknownFrame {
            name: clip(name, 80),
            known: known.join(", "),
        }
    })
}

impl std::fmt::Debug for dyn Task {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Task")
            .field("name", &self.name())
            .field("dim", &self.dim())
            .finish_non_exhaustive()
    }
}

/// `text`, cut to at most `max` characters (with an ellipsis) so that an error never echoes a
/// whole huge input.
pub fn clip(text: &str, max: usize) -> String {
    if text.chars().count() <= max {
        text.to_owned()
    } else {
        let cut: String = text.chars().take(max).collect();
        format!("{cut}… ({} bytes)", text.len())
    }
}

/// A task's rows at one configuration, as [`rows_at`] returns them.
#[derive(Debug, Clone, PartialEq)]
pub struct Rows {
    /// `A`, row-major, `dim × dof`.
    pub a: Vec<f64>,
    /// Lower bounds (`−∞` for upper-bounded rows).
    pub lb: Vec<f64>,
    /// Upper bounds (`+∞` for lower-bounded rows; `= lb` for equalities).
    pub ub: Vec<f64>,
    /// Columns of `A` (the robot's joints).
    pub dof: usize,
}

impl Rows {
    /// Row `i` of `A`.
    pub fn row(&self, i: usize) -> &[f64] {
        &self.a[i * self.dof..(i + 1) * self.dof]
    }
}

/// Evaluates `task` alone at `q` (and `time`): its rows, with the bounds its row kinds
/// ignore set as the solver reads them. For tests and tools: it allocates, unlike the
/// solver's own path. A plugin's test compares these rows with finite differences of its
/// error, as `examples/custom-task-plugin/tests` does.
///
/// ```
/// use sot_core::tasks::LinearTask;
/// # use sot_core::RobotModel;
/// # struct Two;
/// # impl RobotModel for Two {
/// #     fn name(&self) -> &str { "two" }
/// #     fn dof(&self) -> usize { 2 }
/// #     fn limits(&self) -> &sot_core::JointLimits {
/// #         static L: std::sync::OnceLock<sot_core::JointLimits> = std::sync::OnceLock::new();
/// #         L.get_or_init(|| sot_core::JointLimits { q_min: vec![-1.0; 2], q_max: vec![1.0; 2],
/// #             qd_max: vec![1.0; 2] })
/// #     }
/// #     fn frame_count(&self) -> usize { 0 }
/// #     fn frame_name(&self, _: usize) -> Option<&str> { None }
/// #     fn frame_kinematics(&self, _: &[f64], f: usize, _: &mut nalgebra::Isometry3<f64>,
/// #         _: Option<&mut nalgebra::Matrix6xX<f64>>) -> Result<(), sot_core::KinematicsError> {
/// #         Err(sot_core::KinematicsError::UnknownFrame(f)) }
/// # }
/// let mut cap = LinearTask::new("cap", 2, vec![1.0, 1.0], vec![f64::NEG_INFINITY], vec![1.0]).unwrap();
/// let rows = sot_core::rows_at(&mut cap, &Two, &[0.0, 0.0], 0.0).unwrap();
/// assert_eq!((rows.row(0), rows.ub[0]), (&[1.0, 1.0][..], 1.0));
/// ```
pub fn rows_at(
    task: &mut dyn Task,
    robot: &dyn RobotModel,
    q: &[f64],
    time: f64,
) -> Result<Rows, TaskError> {
    let (n, d) = (robot.dof(), task.dim());
    let (mut a, mut lb, mut ub) = (vec![0.0; d * n], vec![0.0; d], vec![0.0; d]);
    let mut kin = KinematicsCache::new(robot);
    kin.reset(q);
    let mut ctx = TaskContext {
        q,
        time,
        robot,
        kinematics: &mut kin,
    };
    task.update(&mut ctx, &mut TaskRows::new(&mut a, &mut lb, &mut ub, n))?;
    for r in 0..d {
        match task.row_kind(r) {
            RowKind::Upper => lb[r] = f64::NEG_INFINITY,
            RowKind::Lower => ub[r] = f64::INFINITY,
            RowKind::Equality => ub[r] = lb[r],
            RowKind::Double => {}
        }
    }
    Ok(Rows { a, lb, ub, dof: n })
}
