//! The template's own tests: copy them with the crate. The row must be −∂d/∂q (checked by
//! central differences), the bound Kp·d, and bad parameters must name themselves.
#![allow(clippy::unwrap_used)] // a failed unwrap is a failed test

use custom_task_plugin::KeepInSphere;
use nalgebra::{Isometry3, Matrix6xX, Translation3, UnitQuaternion, Vector3};
use proptest::prelude::*;
use sot_core::{FrameId, JointLimits, KinematicsError, RobotModel};

/// A small robot of the test's own, so that the template needs only sot-core when it is
/// copied out of the repository: a 3-joint arm (yaw, then two pitches, links of 0.4 m), with
/// frames `base` and `tcp`. Its Jacobian's linear rows come from FK by central differences
/// (orientation rows are zero: KeepInSphere uses only the position).
struct Arm3 {
    limits: JointLimits,
}

impl Arm3 {
    const NEUTRAL: [f64; 3] = [0.2, 0.5, -0.9];
    fn new() -> Self {
        Self {
            limits: JointLimits {
                q_min: vec![-3.0; 3],
                q_max: vec![3.0; 3],
                qd_max: vec![2.0; 3],
            },
        }
    }
    fn tcp(q: &[f64]) -> Isometry3<f64> {
        let yaw = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), q[0]);
        let pitch = |a: f64| UnitQuaternion::from_axis_angle(&Vector3::y_axis(), a);
        let link =
            Isometry3::from_parts(Translation3::new(0.4, 0.0, 0.0), UnitQuaternion::identity());
        Isometry3::from_parts(Translation3::new(0.0, 0.0, 0.3), yaw)
            * Isometry3::from_parts(Translation3::identity(), pitch(q[1]))
            * link
            * Isometry3::from_parts(Translation3::identity(), pitch(q[2]))
            * link
    }
}

impl RobotModel for Arm3 {
    fn name(&self) -> &str {
        "arm3"
    }
    fn dof(&self) -> usize {
        3
    }
    fn limits(&self) -> &JointLimits {
        &self.limits
    }
    fn frame_count(&self) -> usize {
        2
    }
    fn frame_name(&self, id: FrameId) -> Option<&str> {
        ["base", "tcp"].get(id).copied()
    }
    fn frame_kinematics(
        &self,
        q: &[f64],
        frame: FrameId,
        pose: &mut Isometry3<f64>,
        jacobian: Option<&mut Matrix6xX<f64>>,
    ) -> Result<(), KinematicsError> {
        if q.len() != 3 {
            return Err(KinematicsError::Dimension {
                expected: 3,
                got: q.len(),
            });
        }
        *pose = match frame {
            0 => Isometry3::identity(),
            1 => Self::tcp(q),
            _ => return Err(KinematicsError::UnknownFrame(frame)),
        };
        if let Some(j) = jacobian {
            j.fill(0.0);
            if frame == 1 {
                let h = 1e-7;
                for i in 0..3 {
                    let (mut qp, mut qm) = ([q[0], q[1], q[2]], [q[0], q[1], q[2]]);
                    qp[i] += h;
                    qm[i] -= h;
                    let d = (Self::tcp(&qp).translation.vector - Self::tcp(&qm).translation.vector)
                        / (2.0 * h);
                    for r in 0..3 {
                        j[(r, i)] = d[r];
                    }
                }
            }
        }
        Ok(())
    }
}

/// (row, upper bound) of the task at `q`: `sot_core::rows_at` evaluates a task on its own.
fn update(task: &mut KeepInSphere, robot: &dyn RobotModel, q: &[f64]) -> (Vec<f64>, f64) {
    let r = sot_core::rows_at(task, robot, q, 0.0).unwrap();
    (r.a, r.ub[0])
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    /// With d = radius − ‖p − center‖, the row is −∂d/∂q and the bound is gain·d.
    #[test]
    fn row_is_minus_the_margin_gradient(
        dq in prop::collection::vec(-0.5f64..0.5, 3),
        center in prop::array::uniform3(-0.5f64..0.5),
        radius in 0.05f64..1.0,
        gain in 0.1f64..10.0,
    ) {
        let panda = Arm3::new();
        let q: Vec<f64> = Arm3::NEUTRAL.iter().zip(&dq).map(|(a, b)| a + b).collect();
        let mk = || KeepInSphere::new(&panda, "tcp", center, radius, gain).unwrap();
        let mut t = mk();
        let (a, ub) = update(&mut t, &panda, &q);
        prop_assert!((ub - gain * t.margin()).abs() < 1e-12);
        let h = 1e-6;
        for j in 0..3 {
            let (mut qp, mut qm) = (q.clone(), q.clone());
            qp[j] += h;
            qm[j] -= h;
            let (mut tp, mut tm) = (mk(), mk());
            update(&mut tp, &panda, &qp);
            update(&mut tm, &panda, &qm);
            let grad = (tp.margin() - tm.margin()) / (2.0 * h);
            prop_assert!((a[j] + grad).abs() < 1e-5, "joint {}: row {} vs −∂d/∂q {}", j, a[j], -grad);
        }
    }
}

#[test]
fn bad_parameters_name_themselves() {
    let panda = Arm3::new();
    for (center, radius, gain, name) in [
        ([0.0; 3], -1.0, 1.0, "radius"),
        ([0.0; 3], f64::NAN, 1.0, "radius"),
        ([f64::NAN, 0.0, 0.0], 0.1, 1.0, "center"),
        ([0.0; 3], 0.1, -1.0, "gain"),
    ] {
        let e = KeepInSphere::new(&panda, "tcp", center, radius, gain)
            .err()
            .unwrap();
        assert!(e.to_string().contains(name), "{name}: {e}");
    }
    let e = KeepInSphere::new(&panda, "nose", [0.0; 3], 0.1, 1.0)
        .err()
        .unwrap();
    assert!(e.to_string().contains("nose"), "{e}");
}
