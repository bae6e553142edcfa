//! # sot-planar
//!
//! A chain of `n` revolute joints about the world z axis, each link `length` long along its x
//! axis, moving in the xy plane. Frames: `link1` … `linkN` (the joint frames) and `tip`.
//!
//! ```
//! use sot_core::RobotModel;
//! let arm = sot_planar::Planar::new(3, 0.5);
//! let mut pose = nalgebra::Isometry3::identity();
//! arm.frame_kinematics(&[0.0; 3], arm.frame_id("tip").unwrap(), &mut pose, None).unwrap();
//! assert!((pose.translation.x - 1.5).abs() < 1e-12);
//! ```
//!
//! Linked into a program, it registers the robot type `planar`: `--robot planar:N` (links of
//! 0.1 m) or `planar:N;LENGTH` in `sotbt`, for stacks of any size.

use nalgebra::{Isometry3, Matrix6xX, Translation3, UnitQuaternion, Vector3};
use sot_core::{FrameId, JointLimits, KinematicsError, RobotModel};

/// The planar chain.
#[derive(Debug, Clone)]
pub struct Planar {
    length: f64,
    limits: JointLimits,
    names: Vec<String>,
}

impl Planar {
    /// `n` joints (n ≥ 1), links of `length` m, limits ±π rad and ±2 rad/s.
    pub fn new(n: usize, length: f64) -> Self {
        let n = n.max(1);
        let mut names: Vec<String> = (1..=n).map(|i| format!("link{i}")).collect();
        names.push("tip".into());
        Self {
            length,
            limits: JointLimits {
                q_min: vec![-std::f64::consts::PI; n],
                q_max: vec![std::f64::consts::PI; n],
                qd_max: vec![2.0; n],
            },
            names,
        }
    }
}

impl RobotModel for Planar {
    fn name(&self) -> &str {
        "planar"
    }
    fn dof(&self) -> usize {
        self.limits.qd_max.len()
    }
    fn limits(&self) -> &JointLimits {
        &self.limits
    }
    fn frame_count(&self) -> usize {
        self.names.len()
    }
    fn frame_name(&self, id: FrameId) -> Option<&str> {
        self.names.get(id).map(String::as_str)
    }
    fn frame_kinematics(
        &self,
        q: &[f64],
        frame: FrameId,
        pose: &mut Isometry3<f64>,
        jacobian: Option<&mut Matrix6xX<f64>>,
    ) -> Result<(), KinematicsError> {
        let n = self.dof();
        if q.len() != n {
            return Err(KinematicsError::Dimension {
                expected: n,
                got: q.len(),
            });
        }
        if frame > n {
            return Err(KinematicsError::UnknownFrame(frame));
        }
        // Frame k (k < n) is joint k+1, at the end of k links; `tip` is after all n links.
        let joints = if frame == n { n } else { frame + 1 };
        let mut jacobian = jacobian;
        if let Some(jac) = &mut jacobian {
            if jac.ncols() != n {
                return Err(KinematicsError::Dimension {
                    expected: n,
                    got: jac.ncols(),
                });
            }
            jac.fill(0.0);
        }
        // Each link's direction, (cos, sin) of the angle before it, is kept in the Jacobian's
        // rows 3 and 4 of its column (zero in a planar arm's Jacobian, and zeroed again
        // below) so that the Jacobian's pass reuses it: half the trigonometry, no buffer,
        // and the same sums in the same order as the pose's.
        let mut angle = 0.0_f64;
        let mut pos = Vector3::zeros();
        let links = if frame == n { n } else { joints - 1 };
        for i in 0..links {
            angle += q[i];
            let (s, c) = angle.sin_cos();
            pos += Vector3::new(c, s, 0.0) * self.length;
            if let Some(jac) = &mut jacobian {
                jac[(3, i)] = c;
                jac[(4, i)] = s;
            }
        }
        if frame != n {
            angle += q[joints - 1];
        }
        *pose = Isometry3::from_parts(
            Translation3::from(pos),
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), angle),
        );
        if let Some(jac) = jacobian {
            // Joint i sits at the end of i links.
            let mut o = Vector3::zeros();
            for i in 0..joints {
                let r = pos - o;
                jac[(0, i)] = -r.y;
                jac[(1, i)] = r.x;
                jac[(5, i)] = 1.0;
                if i < links {
                    o += Vector3::new(jac[(3, i)], jac[(4, i)], 0.0) * self.length;
                    jac[(3, i)] = 0.0;
                    jac[(4, i)] = 0.0;
                }
            }
        }
        Ok(())
    }
}

/// `N` or `N;LENGTH` (N joints, 1 to 10,000; links of LENGTH m, 0.1 by default).
fn build_robot(arg: &str) -> Result<Box<dyn RobotModel>, String> {
    let (n, length) = match arg.split_once(';') {
        Some((n, l)) => (n, l),
        None => (arg, "0.1"),
    };
    let n: usize = n
        .trim()
        .parse()
        .map_err(|_| format!("expected N or N;LENGTH with N a number of joints, got `{arg}`"))?;
    if !(1..=10_000).contains(&n) {
        return Err(format!("{n} joints: expected 1 to 10000"));
    }
    let length: f64 = length
        .trim()
        .parse()
        .map_err(|_| format!("expected a link length in m, got `{length}`"))?;
    if !(length.is_finite() && length > 0.0) {
        return Err(format!("link length {length}: expected a positive number"));
    }
    Ok(Box::new(Planar::new(n, length)))
}

fn robot_type() -> sot_core::registry::RobotTypeDecl {
    sot_core::registry::RobotTypeDecl {
        name: "planar",
        build: build_robot,
    }
}

inventory::submit! { sot_core::registry::RobotTypeRegistration(robot_type) }

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_robot_type_builds_chains_and_names_bad_arguments() {
        let arm = build_robot("5;0.2").map_err(|e| e.to_string());
        assert_eq!(arm.as_ref().map(|a| a.dof()), Ok(5));
        assert_eq!(build_robot(" 12 ").map(|a| a.dof()).ok(), Some(12));
        for (arg, says) in [
            ("x", "number of joints"),
            ("0", "expected 1 to 10000"),
            ("10001", "expected 1 to 10000"),
            ("3;-1", "positive"),
            ("3;inf", "positive"),
            ("3;m", "link length"),
        ] {
            match build_robot(arg) {
                Err(e) => assert!(e.contains(says), "`{arg}`: {e}"),
                Ok(_) => panic!("`{arg}` was accepted"),
            }
        }
    }
}
