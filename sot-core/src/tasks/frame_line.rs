use nalgebra::Vector3;

use crate::error::TaskError;
use crate::robot::{FrameId, RobotModel};
use crate::task::{
    RowKind, Task, TaskContext, TaskKind, TaskRows, check_finite, check_gain, resolve_frame,
};

/// Keeps a frame origin on the line through `point` along `direction`: two equality rows,
/// `n_i·J_v·qdot = −Kp·n_i·(p − point)` for the two unit normals `n_1`, `n_2` of the line.
/// Motion along the line is left free. `‖e‖` is the distance to the line.
#[derive(Debug, Clone)]
pub struct FrameLine {
    name: String,
    frame: FrameId,
    point: Vector3<f64>,
    normals: [Vector3<f64>; 2],
    gain: f64,
    distance: f64,
}

fn normals_of(direction: [f64; 3]) -> Result<[Vector3<f64>; 2], TaskError> {
    check_finite("direction", &direction)?;
    let d = Vector3::from(direction);
    let len = d.norm();
    if len < 1e-12 {
        return Err(TaskError::Invalid {
            param: "direction",
            reason: "the direction is zero".into(),
        });
    }
    let d = d / len;
    // Any vector not parallel to d seeds the first normal.
    let seed = if d.x.abs() < 0.9 {
        Vector3::x()
    } else {
        Vector3::y()
    };
    let n1 = (seed - d * d.dot(&seed)).normalize();
    let n2 = d.cross(&n1);
    Ok([n1, n2])
}

impl FrameLine {
    /// A line constraint for the frame named `frame`.
    pub fn new(
        robot: &dyn RobotModel,
        frame: &str,
        point: [f64; 3],
        direction: [f64; 3],
        gain: f64,
    ) -> Result<Self, TaskError> {
        let id = resolve_frame(robot, frame)?;
        check_finite("point", &point)?;
        let normals = normals_of(direction)?;
        check_gain("gain", gain)?;
        Ok(Self {
            name: format!("line({frame})"),
            frame: id,
            point: Vector3::from(point),
            normals,
            gain,
            distance: f64::NAN,
        })
    }
    /// Renames the task.
    pub fn with_name(mut self, name: impl Into<String>) -> Self {
        self.name = name.into();
        self
    }
    /// Moves the line.
    pub fn set_line(&mut self, point: [f64; 3], direction: [f64; 3]) -> Result<(), TaskError> {
        check_finite("point", &point)?;
        self.normals = normals_of(direction)?;
        self.point = Vector3::from(point);
        Ok(())
    }
}

impl Task for FrameLine {
    fn name(&self) -> &str {
        &self.name
    }
    fn dim(&self) -> usize {
        2
    }
    fn row_kind(&self, _row: usize) -> RowKind {
        RowKind::Equality
    }
    fn kind(&self) -> TaskKind {
        // Equality rows, but a constraint in the paper's sense: it holds a region, it does not
        // drive to a goal.
        TaskKind::Constraint
    }
    fn update(
        &mut self,
        ctx: &mut TaskContext<'_>,
        rows: &mut TaskRows<'_>,
    ) -> Result<(), TaskError> {
        let (pose, jac) = ctx.frame(self.frame)?;
        let e = pose.translation.vector - self.point;
        let mut d2 = 0.0;
        for (i, n) in self.normals.iter().enumerate() {
            let en = n.dot(&e);
            d2 += en * en;
            crate::task::linear_row(jac, n, 1.0, rows.row_mut(i));
            rows.set_target(i, -self.gain * en);
        }
        self.distance = d2.sqrt();
        Ok(())
    }
    fn error_norm(&self) -> f64 {
        self.distance
    }
}
