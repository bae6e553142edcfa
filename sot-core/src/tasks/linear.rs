use crate::error::TaskError;
use crate::task::{RowKind, Task, TaskContext, TaskRows, check_finite};

/// Constant rows `lb ≤ A·qdot ≤ ub`. An infinite bound makes a row one-sided; `lb = ub`
/// makes it an equality.
///
/// Finite bounds may cross (`lb > ub`): no qdot meets such a row, and a soft task minimises
/// its violation, which puts `A·qdot` in the middle, `(lb + ub)/2`, as the equality there
/// would. A hard task with crossed bounds makes the solve fail, naming the task and level
/// ([`SolveError::CrossedBounds`](crate::SolveError::CrossedBounds)).
///
/// ```
/// use sot_core::tasks::LinearTask;
/// // qdot_0 + qdot_1 = 0.5, and qdot_2 ≤ 0.1, on a 3-joint robot.
/// let t = LinearTask::new("demo", 3, vec![1.0, 1.0, 0.0, 0.0, 0.0, 1.0],
///     vec![0.5, f64::NEG_INFINITY], vec![0.5, 0.1]).unwrap();
/// assert_eq!(sot_core::Task::dim(&t), 2);
/// ```
#[derive(Debug, Clone)]
pub struct LinearTask {
    name: String,
    ncols: usize,
    a: Vec<f64>,
    lb: Vec<f64>,
    ub: Vec<f64>,
    kinds: Vec<RowKind>,
}

impl LinearTask {
    /// `a` is `lb.len() × ncols`, row-major. Bounds may be infinite on their own side (`lb`
    /// −∞, `ub` +∞), not NaN; finite bounds may cross (see the type's documentation).
    pub fn new(
        name: impl Into<String>,
        ncols: usize,
        a: Vec<f64>,
        lb: Vec<f64>,
        ub: Vec<f64>,
    ) -> Result<Self, TaskError> {
        let m = lb.len();
        if ub.len() != m {
            return Err(TaskError::Dimension {
                param: "ub",
                expected: m,
                got: ub.len(),
            });
        }
        if a.len() != m * ncols {
            return Err(TaskError::Dimension {
                param: "A",
                expected: m * ncols,
                got: a.len(),
            });
        }
        if m == 0 {
            return Err(TaskError::Invalid {
                param: "A",
                reason: "a task needs at least one row".into(),
            });
        }
        check_finite("A", &a)?;
        let mut kinds = Vec::with_capacity(m);
        for i in 0..m {
            let (l, u) = (lb[i], ub[i]);
            if l.is_nan() {
                return Err(TaskError::NonFinite { param: "lb" });
            }
            if u.is_nan() {
                return Err(TaskError::NonFinite { param: "ub" });
            }
            // A bound infinite on the wrong side has no middle to meet.
            if l == f64::INFINITY {
                return Err(TaskError::Invalid {
                    param: "lb",
                    reason: format!("row {i}: lb is +∞, which no qdot meets"),
                });
            }
            if u == f64::NEG_INFINITY {
                return Err(TaskError::Invalid {
                    param: "ub",
                    reason: format!("row {i}: ub is −∞, which no qdot meets"),
                });
            }
            let kind = match (l.is_finite(), u.is_finite()) {
                _ if l == u => RowKind::Equality,
                (true, true) => RowKind::Double,
                (false, true) => RowKind::Upper,
                (true, false) => RowKind::Lower,
                (false, false) => {
                    return Err(TaskError::Invalid {
                        param: "lb",
                        reason: format!("row {i} has no finite bound"),
                    });
                }
            };
            kinds.push(kind);
        }
        Ok(Self {
            name: name.into(),
            ncols,
            a,
            lb,
            ub,
            kinds,
        })
    }
}

impl Task for LinearTask {
    fn name(&self) -> &str {
        &self.name
    }
    fn dim(&self) -> usize {
        self.lb.len()
    }
    fn row_kind(&self, row: usize) -> RowKind {
        self.kinds[row]
    }
    fn update(
        &mut self,
        ctx: &mut TaskContext<'_>,
        rows: &mut TaskRows<'_>,
    ) -> Result<(), TaskError> {
        if ctx.q.len() != self.ncols {
            return Err(TaskError::Dimension {
                param: "A",
                expected: ctx.q.len(),
                got: self.ncols,
            });
        }
        // The rows never change: copied only when the solver does not hold them already, and
        // then whole (one move, not one per row).
        if !rows.keep_a() {
            rows.a_rows_mut().copy_from_slice(&self.a);
        }
        let (lb, ub) = rows.bounds_mut();
        lb.copy_from_slice(&self.lb);
        ub.copy_from_slice(&self.ub);
        Ok(())
    }
    fn error_norm(&self) -> f64 {
        0.0
    }
}
