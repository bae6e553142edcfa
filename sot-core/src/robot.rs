//! The robot-model trait and the per-cycle kinematics cache.

use nalgebra::{Isometry3, Matrix6xX};

use crate::error::KinematicsError;

/// Index of a frame within a [`RobotModel`]. Resolve names once with [`RobotModel::frame_id`].
pub type FrameId = usize;

/// Joint position and velocity limits of a robot, one entry per joint.
#[derive(Debug, Clone, PartialEq)]
pub struct JointLimits {
    /// Lower position limits (rad or m).
    pub q_min: Vec<f64>,
    /// Upper position limits (rad or m).
    pub q_max: Vec<f64>,
    /// Symmetric velocity limits (rad/s or m/s), all positive.
    pub qd_max: Vec<f64>,
}

/// A kinematic robot model: joints, limits, named frames, forward kinematics and Jacobians.
///
/// Jacobians are geometric, of the frame origin, rows `[v; ω]`, expressed in the base frame,
/// which is the world frame.
///
/// Implementations write into caller-provided buffers and must not allocate in
/// [`frame_kinematics`](Self::frame_kinematics): it runs in the control loop.
pub trait RobotModel: Send + Sync {
    /// A short name, for messages.
    fn name(&self) -> &str;
    /// Number of joints.
    fn dof(&self) -> usize;
    /// Joint limits.
    fn limits(&self) -> &JointLimits;
    /// Number of named frames.
    fn frame_count(&self) -> usize;
    /// Name of frame `id`; `None` when out of range.
    fn frame_name(&self, id: FrameId) -> Option<&str>;
    /// Looks a frame up by name.
    fn frame_id(&self, name: &str) -> Option<FrameId> {
        (0..self.frame_count()).find(|&i| self.frame_name(i) == Some(name))
    }
    /// Pose of `frame` at `q` and, if `jacobian` is given, its 6×dof geometric Jacobian.
    fn frame_kinematics(
        &self,
        q: &[f64],
        frame: FrameId,
        pose: &mut Isometry3<f64>,
        jacobian: Option<&mut Matrix6xX<f64>>,
    ) -> Result<(), KinematicsError>;
}

/// Memoises frame poses and Jacobians for one configuration, so that several tasks on one frame
/// cost one forward-kinematics pass per cycle.
///
/// ```
/// # use sot_core::{KinematicsCache, RobotModel};
/// # fn demo(robot: &dyn RobotModel, q: &[f64]) -> Result<(), sot_core::KinematicsError> {
/// let mut cache = KinematicsCache::new(robot);
/// cache.reset(q);
/// let tcp = robot.frame_id("tcp").unwrap_or(0);
/// let (pose, jac) = cache.frame(robot, tcp)?;
/// println!("{} {}", pose.translation.vector, jac.nrows());
/// # Ok(()) }
/// ```
#[derive(Debug, Clone)]
pub struct KinematicsCache {
    q: Vec<f64>,
    poses: Vec<Isometry3<f64>>,
    jacobians: Vec<Matrix6xX<f64>>,
    valid: Vec<bool>,
}

impl KinematicsCache {
    /// Allocates a cache for every frame of `robot`.
    pub fn new(robot: &dyn RobotModel) -> Self {
        let n = robot.dof();
        let f = robot.frame_count();
        Self {
            q: vec![0.0; n],
            poses: vec![Isometry3::identity(); f],
            jacobians: vec![Matrix6xX::zeros(n); f],
            valid: vec![false; f],
        }
    }

    /// Whether this cache fits `robot` (same dof and frame count).
    pub fn fits(&self, robot: &dyn RobotModel) -> bool {
        self.q.len() == robot.dof() && self.valid.len() == robot.frame_count()
    }

    /// Sets the configuration and forgets every memoised frame. Does not allocate.
    ///
    /// `q` must have the robot's dof; extra entries are ignored and missing ones are left as
    /// they were (the solver checks the length before calling this).
    pub fn reset(&mut self, q: &[f64]) {
        let k = q.len().min(self.q.len());
        self.q[..k].copy_from_slice(&q[..k]);
        self.valid.iter_mut().for_each(|v| *v = false);
    }

    /// The configuration this cache is for.
    pub fn q(&self) -> &[f64] {
        &self.q
    }

    /// Pose and Jacobian of `frame`, computed at most once per [`reset`](Self::reset).
    pub fn frame(
        &mut self,
        robot: &dyn RobotModel,
        frame: FrameId,
    ) -> Result<(&Isometry3<f64>, &Matrix6xX<f64>), KinematicsError> {
        if frame >= self.valid.len() {
            return Err(KinematicsError::UnknownFrame(frame));
        }
        if !self.valid[frame] {
            robot.frame_kinematics(
                &self.q,
                frame,
                &mut self.poses[frame],
                Some(&mut self.jacobians[frame]),
            )?;
            self.valid[frame] = true;
        }
        Ok((&self.poses[frame], &self.jacobians[frame]))
    }
}
