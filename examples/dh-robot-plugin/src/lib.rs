//! An example robot plugin: a serial arm of revolute joints given by its standard
//! Denavit–Hartenberg table.
//!
//! Built as a cdylib, it registers the robot type `dh`:
//!
//! ```sh
//! cargo build --release -p dh-robot-plugin
//! sotbt run my_tree.xml --plugin target/release/libdh_robot_plugin.so --robot dh:arm.dh
//! sotbt run my_tree.xml --plugin target/release/libdh_robot_plugin.so --robot dh:   # a UR5e
//! ```
//!
//! The file has one line per joint, `a d alpha offset [q_min q_max qd_max]` (metres, radians,
//! rad/s; `#` starts a comment); the limits default to ±2π and π rad/s. Joint i's transform is
//! `Rz(q_i + offset_i) · Tz(d_i) · Tx(a_i) · Rx(alpha_i)`. The frames are `base`, `link1` …
//! `linkN`, and `tcp` (= `linkN`). With no file, the table is the UR5e's, as Universal Robots
//! publishes it ("DH parameters for calculations of kinematics and dynamics").

use std::f64::consts::{FRAC_PI_2, PI, TAU};

use nalgebra::{Isometry3, Matrix6xX, Translation3, UnitQuaternion, Vector3};
use sot_core::plugin::PluginRegistrar;
use sot_core::registry::RobotTypeDecl;
use sot_core::{FrameId, JointLimits, KinematicsError, RobotModel};

/// One joint's row of the table.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DhRow {
    /// Link length, m.
    pub a: f64,
    /// Link offset, m.
    pub d: f64,
    /// Link twist, rad.
    pub alpha: f64,
    /// Joint angle offset, rad.
    pub offset: f64,
}

/// The UR5e's table (Universal Robots).
pub const UR5E: [DhRow; 6] = [
    DhRow {
        a: 0.0,
        d: 0.1625,
        alpha: FRAC_PI_2,
        offset: 0.0,
    },
    DhRow {
        a: -0.425,
        d: 0.0,
        alpha: 0.0,
        offset: 0.0,
    },
    DhRow {
        a: -0.3922,
        d: 0.0,
        alpha: 0.0,
        offset: 0.0,
    },
    DhRow {
        a: 0.0,
        d: 0.1333,
        alpha: FRAC_PI_2,
        offset: 0.0,
    },
    DhRow {
        a: 0.0,
        d: 0.0997,
        alpha: -FRAC_PI_2,
        offset: 0.0,
    },
    DhRow {
        a: 0.0,
        d: 0.0996,
        alpha: 0.0,
        offset: 0.0,
    },
];

/// A serial arm from a DH table.
#[derive(Debug, Clone)]
pub struct DhRobot {
    name: String,
    rows: Vec<DhRow>,
    limits: JointLimits,
    frames: Vec<String>,
}

impl DhRobot {
    /// An arm of `rows`, with the given limits (one entry per row each).
    pub fn new(name: &str, rows: Vec<DhRow>, limits: JointLimits) -> Result<Self, String> {
        let n = rows.len();
        if n == 0 {
            return Err("the table has no joint".into());
        }
        if limits.q_min.len() != n || limits.q_max.len() != n || limits.qd_max.len() != n {
            return Err(format!("limits for {n} joints needed"));
        }
        let mut frames = vec!["base".to_owned()];
        frames.extend((1..=n).map(|i| format!("link{i}")));
        frames.push("tcp".into());
        Ok(Self {
            name: name.to_owned(),
            rows,
            limits,
            frames,
        })
    }

    /// The UR5e.
    pub fn ur5e() -> Self {
        let n = UR5E.len();
        let limits = JointLimits {
            q_min: vec![-TAU; n],
            q_max: vec![TAU; n],
            qd_max: vec![PI; n],
        };
        // A fixed table of six rows and six limits: cannot fail.
        Self {
            name: "ur5e (DH)".into(),
            rows: UR5E.to_vec(),
            limits,
            frames: [
                "base", "link1", "link2", "link3", "link4", "link5", "link6", "tcp",
            ]
            .map(str::to_owned)
            .to_vec(),
        }
    }

    /// Parses a table (see the crate docs); errors name the line.
    pub fn parse(name: &str, text: &str) -> Result<Self, String> {
        let mut rows = Vec::new();
        let mut limits = JointLimits {
            q_min: Vec::new(),
            q_max: Vec::new(),
            qd_max: Vec::new(),
        };
        for (i, line) in text.lines().enumerate() {
            let line = line.split('#').next().unwrap_or("").trim();
            if line.is_empty() {
                continue;
            }
            let v: Vec<f64> = line
                .split_whitespace()
                .map(|w| {
                    w.parse::<f64>()
                        .ok()
                        .filter(|x| x.is_finite())
                        .ok_or_else(|| format!("line {}: `{w}` is not a finite number", i + 1))
                })
                .collect::<Result<_, _>>()?;
            if v.len() != 4 && v.len() != 7 {
                return Err(format!(
                    "line {}: {} numbers; a row is `a d alpha offset [q_min q_max qd_max]`",
                    i + 1,
                    v.len()
                ));
            }
            rows.push(DhRow {
                a: v[0],
                d: v[1],
                alpha: v[2],
                offset: v[3],
            });
            let (lo, hi, vel) = if v.len() == 7 {
                (v[4], v[5], v[6])
            } else {
                (-TAU, TAU, PI)
            };
            if lo > hi || vel <= 0.0 {
                return Err(format!(
                    "line {}: limits [{lo}, {hi}] and {vel} rad/s are not usable",
                    i + 1
                ));
            }
            limits.q_min.push(lo);
            limits.q_max.push(hi);
            limits.qd_max.push(vel);
        }
        Self::new(name, rows, limits)
    }

    fn joint(row: &DhRow, q: f64) -> Isometry3<f64> {
        let rz = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), q + row.offset);
        let rx = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), row.alpha);
        Isometry3::from_parts(Translation3::new(0.0, 0.0, row.d), rz)
            * Isometry3::from_parts(Translation3::new(row.a, 0.0, 0.0), rx)
    }
}

impl RobotModel for DhRobot {
    fn name(&self) -> &str {
        &self.name
    }
    fn dof(&self) -> usize {
        self.rows.len()
    }
    fn limits(&self) -> &JointLimits {
        &self.limits
    }
    fn frame_count(&self) -> usize {
        self.frames.len()
    }
    fn frame_name(&self, id: FrameId) -> Option<&str> {
        self.frames.get(id).map(String::as_str)
    }
    fn frame_kinematics(
        &self,
        q: &[f64],
        frame: FrameId,
        pose: &mut Isometry3<f64>,
        jacobian: Option<&mut Matrix6xX<f64>>,
    ) -> Result<(), KinematicsError> {
        let n = self.rows.len();
        if q.len() != n {
            return Err(KinematicsError::Dimension {
                expected: n,
                got: q.len(),
            });
        }
        if frame >= self.frames.len() {
            return Err(KinematicsError::UnknownFrame(frame));
        }
        // Frame k (1..=n) is after joint k; `tcp` is the last link.
        let k = frame.min(n);
        let mut t = Isometry3::identity();
        for (row, qi) in self.rows.iter().zip(q).take(k) {
            t *= Self::joint(row, *qi);
        }
        *pose = t;
        if let Some(j) = jacobian {
            j.fill(0.0);
            let p = t.translation.vector;
            // Joint i turns about z of frame i − 1, through that frame's origin.
            let mut before = Isometry3::identity();
            for (i, (row, qi)) in self.rows.iter().zip(q).take(k).enumerate() {
                let z = before.rotation * Vector3::z();
                let v = z.cross(&(p - before.translation.vector));
                for r in 0..3 {
                    j[(r, i)] = v[r];
                    j[(r + 3, i)] = z[r];
                }
                before *= Self::joint(row, *qi);
            }
        }
        Ok(())
    }
}

fn build(arg: &str) -> Result<Box<dyn RobotModel>, String> {
    if arg.trim().is_empty() {
        return Ok(Box::new(DhRobot::ur5e()));
    }
    let text = std::fs::read_to_string(arg).map_err(|e| format!("{arg}: {e}"))?;
    let name = std::path::Path::new(arg)
        .file_stem()
        .map_or_else(|| "dh".to_owned(), |s| s.to_string_lossy().into_owned());
    DhRobot::parse(&name, &text)
        .map(|r| Box::new(r) as Box<dyn RobotModel>)
        .map_err(|e| format!("{arg}: {e}"))
}

/// The robot type this plugin registers.
pub fn robot_type() -> RobotTypeDecl {
    RobotTypeDecl { name: "dh", build }
}

fn register(r: &mut PluginRegistrar) {
    r.add_robot_type(robot_type());
}

sot_core::export_plugin!(register);

#[cfg(test)]
mod tests {
    use super::*;

    proptest::proptest! {
        /// The Jacobian's linear rows are the derivative of the TCP position (central
        /// differences), at any configuration.
        #[test]
        fn the_jacobian_is_the_derivative_of_the_tcp_position(
            q in proptest::array::uniform6(-3.0f64..3.0),
        ) {
            jacobian_matches_differences(q);
        }
    }

    fn jacobian_matches_differences(q: [f64; 6]) {
        let robot = DhRobot::ur5e();
        let tcp = robot.frame_id("tcp").unwrap();
        let mut pose = Isometry3::identity();
        let mut jac = Matrix6xX::zeros(6);
        robot
            .frame_kinematics(&q, tcp, &mut pose, Some(&mut jac))
            .unwrap();
        let h = 1e-6;
        for i in 0..6 {
            let (mut qp, mut qm) = (q, q);
            qp[i] += h;
            qm[i] -= h;
            let (mut pp, mut pm) = (Isometry3::identity(), Isometry3::identity());
            robot.frame_kinematics(&qp, tcp, &mut pp, None).unwrap();
            robot.frame_kinematics(&qm, tcp, &mut pm, None).unwrap();
            let d = (pp.translation.vector - pm.translation.vector) / (2.0 * h);
            for r in 0..3 {
                assert!((d[r] - jac[(r, i)]).abs() < 1e-7, "J[{r},{i}]");
            }
        }
    }

    #[test]
    fn the_ur5e_reaches_its_published_zero_pose() {
        // At q = 0 the UR5e's flange is at x = a2 + a3, y = −(d4 + d6), z = d1 − d5.
        let robot = DhRobot::ur5e();
        let mut pose = Isometry3::identity();
        robot
            .frame_kinematics(&[0.0; 6], robot.frame_id("tcp").unwrap(), &mut pose, None)
            .unwrap();
        let p = pose.translation.vector;
        assert!((p.x - (-0.425 - 0.3922)).abs() < 1e-12);
        assert!((p.y - (-(0.1333 + 0.0996))).abs() < 1e-12);
        assert!((p.z - (0.1625 - 0.0997)).abs() < 1e-12);
    }

    #[test]
    fn bad_tables_name_the_line() {
        assert!(
            DhRobot::parse("x", "0 0.1 0 0\n0 0 x 0\n")
                .unwrap_err()
                .contains("line 2")
        );
        assert!(
            DhRobot::parse("x", "0 0.1 0\n")
                .unwrap_err()
                .contains("line 1")
        );
        assert!(DhRobot::parse("x", "# nothing\n").is_err());
    }
}
