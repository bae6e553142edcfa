//! Every link of a URDF placed in the world from the joint positions: what `/tf` carries and
//! what the replay draws. The robot model's FK covers the chain the controller drives; the
//! URDF also has branches off it (a hand, its fingers) that a viewer needs to draw the arm.

use nalgebra::{Isometry3, Translation3, Unit, UnitQuaternion, Vector3};

/// Where a movable joint's value comes from.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Source {
    /// The robot's joint `i`.
    Q(usize),
    /// Half the gripper's opening, times a mimic multiplier (a finger).
    Gripper(f64),
    /// Not driven: left at zero.
    Zero,
}

#[derive(Debug, Clone)]
struct Link {
    name: String,
    joint: String,
    parent: Option<usize>,
    origin: Isometry3<f64>,
    axis: Unit<Vector3<f64>>,
    prismatic: bool,
    source: Option<Source>,
}

/// A URDF's links in an order where every parent comes before its children.
///
/// ```
/// use bt_sot_bridge::mcap_log::UrdfTf;
/// let tf = UrdfTf::parse(sot_panda::URDF, Some("panda_tcp"), 7).unwrap();
/// let mut poses = Vec::new();
/// tf.poses(&[0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785], Some(0.08), &mut poses);
/// assert_eq!(poses.len(), tf.names().count());
/// ```
#[derive(Debug, Clone)]
pub struct UrdfTf {
    links: Vec<Link>,
}

/// A URDF that cannot be placed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum UrdfTfError {
    /// Not URDF.
    #[error("robot description: {0}")]
    Parse(String),
    /// No link, or more than one link with no parent.
    #[error("robot description: {0}")]
    Tree(String),
}

impl UrdfTf {
    /// Parses `urdf`. The movable joints on the path from the root to `tip` take the robot's
    /// `dof` joint positions in order (with no `tip`, the first `dof` movable joints in the
    /// file do); other prismatic joints are fingers (half the gripper's opening, with their
    /// mimic multiplier); any other joint stays at zero.
    pub fn parse(urdf: &str, tip: Option<&str>, dof: usize) -> Result<Self, UrdfTfError> {
        let robot =
            urdf_rs::read_from_string(urdf).map_err(|e| UrdfTfError::Parse(e.to_string()))?;
        let children: std::collections::BTreeSet<&str> =
            robot.joints.iter().map(|j| j.child.link.as_str()).collect();
        let roots: Vec<&str> = robot
            .links
            .iter()
            .map(|l| l.name.as_str())
            .filter(|n| !children.contains(n))
            .collect();
        let [root] = roots[..] else {
            return Err(UrdfTfError::Tree(format!(
                "expected one root link, found {}: {}",
                roots.len(),
                roots.join(", ")
            )));
        };
        let mut links = vec![Link {
            name: root.to_owned(),
            joint: String::new(),
            parent: None,
            origin: Isometry3::identity(),
            axis: Vector3::z_axis(),
            prismatic: false,
            source: None,
        }];
        let mut joint_of = Vec::new();
        // Breadth first: a parent is placed before its children.
        let mut i = 0;
        while i < links.len() {
            let name = links[i].name.clone();
            for j in robot.joints.iter().filter(|j| j.parent.link == name) {
                if links.iter().any(|l| l.name == j.child.link) {
                    return Err(UrdfTfError::Tree(format!(
                        "link `{}` has two parents",
                        j.child.link
                    )));
                }
                let [ax, ay, az] = j.axis.xyz.0;
                let movable = !matches!(
                    j.joint_type,
                    urdf_rs::JointType::Fixed | urdf_rs::JointType::Floating
                );
                links.push(Link {
                    name: j.child.link.clone(),
                    joint: j.name.clone(),
                    parent: Some(i),
                    origin: sot_urdf::pose(&j.origin),
                    axis: Unit::try_new(Vector3::new(ax, ay, az), 1e-12)
                        .unwrap_or(Vector3::z_axis()),
                    prismatic: j.joint_type == urdf_rs::JointType::Prismatic,
                    source: movable.then_some(Source::Zero),
                });
                joint_of.push((links.len() - 1, j));
            }
            i += 1;
        }
        // The chain to the tip, root first.
        let mut chain = Vec::new();
        if let Some(tip) = tip {
            let Some(mut k) = links.iter().position(|l| l.name == tip) else {
                return Err(UrdfTfError::Tree(format!("no link `{tip}`")));
            };
            while let Some(p) = links[k].parent {
                chain.push(k);
                k = p;
            }
            chain.reverse();
        } else {
            let mut by_file: Vec<(usize, usize)> = joint_of
                .iter()
                .map(|(k, j)| {
                    let pos = robot
                        .joints
                        .iter()
                        .position(|x| x.name == j.name)
                        .unwrap_or(usize::MAX);
                    (pos, *k)
                })
                .collect();
            by_file.sort();
            chain = by_file.into_iter().map(|(_, k)| k).collect();
        }
        let mut next = 0;
        for k in chain {
            if links[k].source.is_some() && next < dof {
                links[k].source = Some(Source::Q(next));
                next += 1;
            }
        }
        for (k, j) in &joint_of {
            if links[*k].source == Some(Source::Zero) && links[*k].prismatic {
                let m = j
                    .mimic
                    .as_ref()
                    .map_or(1.0, |m| m.multiplier.unwrap_or(1.0));
                links[*k].source = Some(Source::Gripper(m));
            }
        }
        Ok(Self { links })
    }

    /// The names of the joints that take the robot's positions, in the robot's order.
    pub fn joint_names(&self) -> Vec<String> {
        let mut v: Vec<(usize, &str)> = self
            .links
            .iter()
            .filter_map(|l| match l.source {
                Some(Source::Q(i)) => Some((i, l.joint.as_str())),
                _ => None,
            })
            .collect();
        v.sort();
        v.into_iter().map(|(_, n)| n.to_owned()).collect()
    }

    /// Link names, in the order of [`poses`](Self::poses).
    pub fn names(&self) -> impl Iterator<Item = &str> {
        self.links.iter().map(|l| l.name.as_str())
    }

    /// The world pose of every link at joint positions `q` and gripper opening `width` (m;
    /// fingers closed when `None`), into `out` (cleared first). The root is the world frame.
    pub fn poses(&self, q: &[f64], width: Option<f64>, out: &mut Vec<Isometry3<f64>>) {
        out.clear();
        for l in &self.links {
            let v = match l.source {
                Some(Source::Q(i)) => q.get(i).copied().unwrap_or(0.0),
                Some(Source::Gripper(m)) => m * width.unwrap_or(0.0).max(0.0) / 2.0,
                Some(Source::Zero) | None => 0.0,
            };
            let motion = if l.source.is_none() {
                Isometry3::identity()
            } else if l.prismatic {
                Isometry3::from_parts(
                    Translation3::from(l.axis.into_inner() * v),
                    UnitQuaternion::identity(),
                )
            } else {
                Isometry3::from_parts(
                    Translation3::identity(),
                    UnitQuaternion::from_axis_angle(&l.axis, v),
                )
            };
            let local = l.origin * motion;
            let pose = match l.parent {
                Some(p) => out[p] * local,
                None => local,
            };
            out.push(pose);
        }
    }
}
