//! A joint task built for one robot and used with another (or with a `q` of the wrong length)
//! is a dimension error naming the parameter, never an index panic.
#![allow(clippy::unwrap_used)] // a failed unwrap is a failed test

use sot_core::tasks::{JointPositionLimits, JointVelocityLimits, Posture};
use sot_core::{RobotModel, Task, TaskError, rows_at};
use sot_panda::Panda;
use sot_planar::Planar;

fn assert_dimension_error(task: &mut dyn Task, robot: &dyn RobotModel, q: &[f64]) {
    match rows_at(task, robot, q, 0.0) {
        Err(TaskError::Dimension { .. }) => {}
        other => panic!("{}: expected a dimension error, got {other:?}", task.name()),
    }
}

#[test]
fn joint_tasks_refuse_another_robot_or_a_wrong_q() {
    let panda = Panda::new();
    let planar = Planar::new(3, 0.3);
    let tasks: Vec<Box<dyn Task>> = vec![
        Box::new(JointPositionLimits::new(&panda, 0.0, 1.0).unwrap()),
        Box::new(JointVelocityLimits::new(&panda, 1.0).unwrap()),
        Box::new(Posture::new(Panda::NEUTRAL.to_vec(), 1.0).unwrap()),
    ];
    for mut t in tasks {
        // A 7-joint task on a 3-joint robot.
        assert_dimension_error(&mut *t, &planar, &[0.0; 3]);
        // The right robot, a 3-entry q.
        assert_dimension_error(&mut *t, &panda, &[0.0; 3]);
        // And it still works where it belongs.
        rows_at(&mut *t, &panda, &Panda::NEUTRAL, 0.0).unwrap();
    }
    // The other way round: a 3-joint task on the 7-joint Panda.
    let mut small = JointPositionLimits::new(&planar, 0.0, 1.0).unwrap();
    assert_dimension_error(&mut small, &panda, &Panda::NEUTRAL);
    let mut small = JointVelocityLimits::new(&planar, 1.0).unwrap();
    assert_dimension_error(&mut small, &panda, &Panda::NEUTRAL);
}
