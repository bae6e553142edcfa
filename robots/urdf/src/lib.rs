//! # sot-urdf
//!
//! A [`RobotModel`] built from a URDF file: the serial chain from a base link to a tip link.
//! Revolute, continuous, prismatic and fixed joints are supported; every link of the chain
//! becomes a frame named after it, and more frames can be added on any chain link.
//!
//! What it does not do: branching trees (only one chain), floating, planar or spherical joints
//! (an error names the joint), mimic joints, and geometry (visual and collision elements are
//! ignored).
//!
//! ```no_run
//! let robot = sot_urdf::UrdfRobot::from_file("panda.urdf".as_ref(), "panda_link0", "panda_tcp")?;
//! # Ok::<(), sot_urdf::UrdfError>(())
//! ```

use std::path::{Path, PathBuf};

use nalgebra::{Isometry3, Matrix6xX, Translation3, UnitQuaternion, Vector3};
use sot_core::registry::{RobotTypeDecl, RobotTypeRegistration};
use sot_core::{FrameId, JointLimits, KinematicsError, RobotModel};

/// Why a URDF could not be turned into a robot.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum UrdfError {
    /// Reading or parsing failed.
    #[error("{path}: {message}")]
    Parse {
        /// The file.
        path: PathBuf,
        /// What went wrong.
        message: String,
    },
    /// The chain is not what was asked.
    #[error("{path}: {message}")]
    Chain {
        /// The file.
        path: PathBuf,
        /// What went wrong.
        message: String,
    },
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Motion {
    Revolute,
    Prismatic,
    Fixed,
}

#[derive(Debug, Clone)]
struct ChainJoint {
    origin: Isometry3<f64>,
    motion: Motion,
    axis: Vector3<f64>,
    q: Option<usize>,
}

#[derive(Debug, Clone)]
struct Frame {
    name: String,
    /// Chain joints applied to reach it.
    depth: usize,
    offset: Isometry3<f64>,
}

/// A serial robot from a URDF file.
#[derive(Debug, Clone)]
pub struct UrdfRobot {
    name: String,
    chain: Vec<ChainJoint>,
    frames: Vec<Frame>,
    limits: JointLimits,
}

/// A URDF `<origin>` as an isometry (the physics world builds its bodies with the same
/// convention).
pub fn pose(p: &urdf_rs::Pose) -> Isometry3<f64> {
    let [x, y, z] = p.xyz.0;
    let [r, pi, ya] = p.rpy.0;
    // URDF rpy: fixed-axis roll, pitch, yaw: R = Rz(yaw)·Ry(pitch)·Rx(roll).
    Isometry3::from_parts(
        Translation3::new(x, y, z),
        UnitQuaternion::from_euler_angles(r, pi, ya),
    )
}

impl UrdfRobot {
    /// Reads `path` and takes the chain from `base` to `tip`.
    pub fn from_file(path: &Path, base: &str, tip: &str) -> Result<Self, UrdfError> {
        let text = sot_core::files::read_text(path, sot_core::files::DOCUMENT_MAX_BYTES).map_err(
            |message| UrdfError::Parse {
                path: path.to_owned(),
                message,
            },
        )?;
        Self::from_str_at(&text, path, base, tip)
    }

    /// Parses URDF text (errors name `path`) and takes the chain from `base` to `tip`.
    pub fn from_str_at(text: &str, path: &Path, base: &str, tip: &str) -> Result<Self, UrdfError> {
        let p = || path.to_owned();
        let robot = urdf_rs::read_from_string(text).map_err(|e| UrdfError::Parse {
            path: p(),
            message: e.to_string(),
        })?;
        let chain_err = |message: String| UrdfError::Chain { path: p(), message };
        let links = || {
            let names: Vec<&str> = robot
                .links
                .iter()
                .take(40)
                .map(|l| l.name.as_str())
                .collect();
            names.join(", ")
        };
        for (what, name) in [("base", base), ("tip", tip)] {
            if !robot.links.iter().any(|l| l.name == name) {
                return Err(chain_err(format!(
                    "no {what} link named `{name}` (its links: {})",
                    links()
                )));
            }
        }
        // Walk up from the tip to the base.
        let mut joints = Vec::new();
        let mut link = tip.to_owned();
        while link != base {
            let j = robot
                .joints
                .iter()
                .find(|j| j.child.link == link)
                .ok_or_else(|| chain_err(format!("link `{link}` is not below `{base}`")))?;
            joints.push(j);
            link = j.parent.link.clone();
            if joints.len() > robot.joints.len() {
                return Err(chain_err("the joints form a cycle".into()));
            }
        }
        joints.reverse();
        let mut chain = Vec::new();
        let mut frames = vec![Frame {
            name: base.to_owned(),
            depth: 0,
            offset: Isometry3::identity(),
        }];
        let (mut q_min, mut q_max, mut qd_max) = (Vec::new(), Vec::new(), Vec::new());
        for j in joints {
            let motion = match j.joint_type {
                urdf_rs::JointType::Revolute | urdf_rs::JointType::Continuous => Motion::Revolute,
                urdf_rs::JointType::Prismatic => Motion::Prismatic,
                urdf_rs::JointType::Fixed => Motion::Fixed,
                ref other => {
                    return Err(chain_err(format!(
                        "joint `{}` is {other:?}; only revolute, continuous, prismatic and fixed joints are supported",
                        j.name
                    )));
                }
            };
            let axis = Vector3::from(j.axis.xyz.0);
            let q = if motion == Motion::Fixed {
                None
            } else {
                if axis.norm() < 1e-12 {
                    return Err(chain_err(format!("joint `{}` has a zero axis", j.name)));
                }
                let continuous = j.joint_type == urdf_rs::JointType::Continuous;
                let usable = j.limit.lower.is_finite() && j.limit.lower < j.limit.upper;
                let (lo, hi) = if continuous || !usable {
                    (-std::f64::consts::PI * 2.0, std::f64::consts::PI * 2.0)
                } else {
                    (j.limit.lower, j.limit.upper)
                };
                q_min.push(lo);
                q_max.push(hi);
                qd_max.push(if j.limit.velocity > 0.0 {
                    j.limit.velocity
                } else {
                    1.0
                });
                Some(q_min.len() - 1)
            };
            chain.push(ChainJoint {
                origin: pose(&j.origin),
                motion,
                axis: if axis.norm() > 0.0 {
                    axis.normalize()
                } else {
                    axis
                },
                q,
            });
            frames.push(Frame {
                name: j.child.link.clone(),
                depth: chain.len(),
                offset: Isometry3::identity(),
            });
        }
        Ok(Self {
            name: robot.name,
            chain,
            frames,
            limits: JointLimits {
                q_min,
                q_max,
                qd_max,
            },
        })
    }

    /// Adds a frame `name` at `offset` from the chain link `link`.
    pub fn with_frame(
        mut self,
        name: &str,
        link: &str,
        offset: Isometry3<f64>,
    ) -> Result<Self, String> {
        let depth = self
            .frames
            .iter()
            .find(|f| f.name == link)
            .map(|f| f.depth)
            .ok_or_else(|| format!("no chain link named `{link}`"))?;
        if self.frames.iter().any(|f| f.name == name) {
            return Err(format!("a frame named `{name}` exists"));
        }
        self.frames.push(Frame {
            name: name.to_owned(),
            depth,
            offset,
        });
        Ok(self)
    }
}

impl RobotModel for UrdfRobot {
    fn name(&self) -> &str {
        &self.name
    }
    fn dof(&self) -> usize {
        self.limits.qd_max.len()
    }
    fn limits(&self) -> &JointLimits {
        &self.limits
    }
    fn frame_count(&self) -> usize {
        self.frames.len()
    }
    fn frame_name(&self, id: FrameId) -> Option<&str> {
        self.frames.get(id).map(|f| f.name.as_str())
    }
    fn frame_kinematics(
        &self,
        q: &[f64],
        frame: FrameId,
        out: &mut Isometry3<f64>,
        jacobian: Option<&mut Matrix6xX<f64>>,
    ) -> Result<(), KinematicsError> {
        let n = self.dof();
        if q.len() != n {
            return Err(KinematicsError::Dimension {
                expected: n,
                got: q.len(),
            });
        }
        let f = self
            .frames
            .get(frame)
            .ok_or(KinematicsError::UnknownFrame(frame))?;
        // Two passes instead of a list of axes, because the control loop calls this and it
        // must not allocate: the first finds the frame, the second fills the columns.
        let t = self.transform(q, f);
        *out = t;
        if let Some(jac) = jacobian {
            if jac.ncols() != n {
                return Err(KinematicsError::Dimension {
                    expected: n,
                    got: jac.ncols(),
                });
            }
            jac.fill(0.0);
            let p = t.translation.vector;
            let mut tj = Isometry3::identity();
            for j in &self.chain[..f.depth] {
                tj *= j.origin;
                let Some(i) = j.q else {
                    continue;
                };
                let z = tj.rotation * j.axis;
                match j.motion {
                    Motion::Prismatic => {
                        jac.fixed_view_mut::<3, 1>(0, i).copy_from(&z);
                        tj *= Translation3::from(j.axis * q[i]);
                    }
                    _ => {
                        let o = tj.translation.vector;
                        jac.fixed_view_mut::<3, 1>(0, i)
                            .copy_from(&z.cross(&(p - o)));
                        jac.fixed_view_mut::<3, 1>(3, i).copy_from(&z);
                        tj *= UnitQuaternion::from_axis_angle(
                            &nalgebra::Unit::new_unchecked(j.axis),
                            q[i],
                        );
                    }
                }
            }
        }
        Ok(())
    }
}

impl UrdfRobot {
    fn transform(&self, q: &[f64], f: &Frame) -> Isometry3<f64> {
        let mut t = Isometry3::identity();
        for j in &self.chain[..f.depth] {
            t *= j.origin;
            if let Some(i) = j.q {
                match j.motion {
                    Motion::Revolute => {
                        t *= UnitQuaternion::from_axis_angle(
                            &nalgebra::Unit::new_unchecked(j.axis),
                            q[i],
                        );
                    }
                    Motion::Prismatic => t *= Translation3::from(j.axis * q[i]),
                    Motion::Fixed => {}
                }
            }
        }
        t * f.offset
    }
}

fn build_robot(arg: &str) -> Result<Box<dyn RobotModel>, String> {
    let parts: Vec<&str> = arg.split(';').collect();
    let [path, base, tip] = parts[..] else {
        return Err(format!("expected PATH;BASE_LINK;TIP_LINK, got `{arg}`"));
    };
    UrdfRobot::from_file(Path::new(path), base, tip)
        .map(|r| Box::new(r) as Box<dyn RobotModel>)
        .map_err(|e| e.to_string())
}

fn robot_type() -> RobotTypeDecl {
    RobotTypeDecl {
        name: "urdf",
        build: build_robot,
    }
}

inventory::submit! { RobotTypeRegistration(robot_type) }

/// Keeps this crate in the final binary, so that
/// [`Registry::with_linked`](sot_core::registry::Registry::with_linked) finds the `urdf` robot
/// type: `inventory` registrations of a crate nothing references can be dropped.
pub fn link() {}
