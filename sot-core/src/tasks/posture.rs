use crate::error::TaskError;
use crate::task::{RowKind, Task, TaskContext, TaskRows, check_finite, check_gain};

/// Joint-space goal: `qdot = −Kp·(q − q_ref)`.
#[derive(Debug, Clone)]
pub struct Posture {
    q_ref: Vec<f64>,
    gain: f64,
    error: f64,
}

impl Posture {
    /// A posture goal with one reference per joint.
    pub fn new(q_ref: Vec<f64>, gain: f64) -> Result<Self, TaskError> {
        check_finite("q_ref", &q_ref)?;
        check_gain("gain", gain)?;
        Ok(Self {
            q_ref,
            gain,
            error: 0.0,
        })
    }
    /// Moves the reference while the task is active. The length must not change.
    pub fn set_reference(&mut self, q_ref: &[f64]) -> Result<(), TaskError> {
        crate::task::check_len("q_ref", q_ref, self.q_ref.len())?;
        check_finite("q_ref", q_ref)?;
        self.q_ref.copy_from_slice(q_ref);
        Ok(())
    }
}

impl Task for Posture {
    fn name(&self) -> &str {
        "posture"
    }
    fn dim(&self) -> usize {
        self.q_ref.len()
    }
    fn row_kind(&self, _row: usize) -> RowKind {
        RowKind::Equality
    }
    fn update(
        &mut self,
        ctx: &mut TaskContext<'_>,
        rows: &mut TaskRows<'_>,
    ) -> Result<(), TaskError> {
        crate::task::check_len("q_ref", &self.q_ref, ctx.q.len())?;
        let mut e2 = 0.0;
        // Identity rows: written only when the solver does not hold them already.
        let write = !rows.keep_a();
        for i in 0..self.q_ref.len() {
            let e = ctx.q[i] - self.q_ref[i];
            e2 += e * e;
            if write {
                let r = rows.row_mut(i);
                r.fill(0.0);
                r[i] = 1.0;
            }
            rows.set_target(i, -self.gain * e);
        }
        self.error = e2.sqrt();
        Ok(())
    }
    fn error_norm(&self) -> f64 {
        self.error
    }
}
