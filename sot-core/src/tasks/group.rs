use crate::error::TaskError;
use crate::task::{RowKind, Task, TaskContext, TaskKind, TaskRows};

/// Several tasks of one type acting as one: their rows stacked in order (for example one
/// constraint on several frames of the arm). `‖e‖` is the root of the sum of their squares.
///
/// ```
/// use sot_core::Task;
/// use sot_core::tasks::{Group, LinearTask};
/// let rows = |b: f64| LinearTask::new("row", 2, vec![1.0, 0.0], vec![b], vec![b]).unwrap();
/// let group = Group::new("both", vec![rows(0.1), rows(0.2)]);
/// assert_eq!(group.dim(), 2);
/// ```
#[derive(Debug, Clone)]
pub struct Group<T> {
    name: String,
    tasks: Vec<T>,
}

impl<T: Task> Group<T> {
    /// Groups `tasks` under one name.
    pub fn new(name: impl Into<String>, tasks: Vec<T>) -> Self {
        Self {
            name: name.into(),
            tasks,
        }
    }

    /// The grouped tasks, in row order.
    pub fn tasks(&self) -> &[T] {
        &self.tasks
    }

    /// The grouped tasks, mutably (to update their parameters in place).
    pub fn tasks_mut(&mut self) -> &mut [T] {
        &mut self.tasks
    }
}

impl<T: Task> Task for Group<T> {
    fn name(&self) -> &str {
        &self.name
    }
    fn dim(&self) -> usize {
        self.tasks.iter().map(Task::dim).sum()
    }
    fn row_kind(&self, mut row: usize) -> RowKind {
        for t in &self.tasks {
            if row < t.dim() {
                return t.row_kind(row);
            }
            row -= t.dim();
        }
        RowKind::Equality
    }
    fn kind(&self) -> TaskKind {
        self.tasks.first().map_or(TaskKind::Motion, Task::kind)
    }
    fn update(
        &mut self,
        ctx: &mut TaskContext<'_>,
        rows: &mut TaskRows<'_>,
    ) -> Result<(), TaskError> {
        let mut start = 0;
        for t in &mut self.tasks {
            let d = t.dim();
            t.update(ctx, &mut rows.sub_rows(start, d))?;
            start += d;
        }
        Ok(())
    }
    fn error_norm(&self) -> f64 {
        self.tasks
            .iter()
            .map(|t| t.error_norm().powi(2))
            .sum::<f64>()
            .sqrt()
    }
    fn margin(&self) -> Option<f64> {
        // The member closest to its bound decides: it is the one that limits the motion.
        self.tasks.iter().filter_map(Task::margin).reduce(f64::min)
    }
}
