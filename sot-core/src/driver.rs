//! The robot side of a control loop: what a driver (a simulator, a real robot, a robot behind a
//! network) provides to whoever runs the controller.
//!
//! These traits live here, beside [`RobotModel`](crate::RobotModel), so that a driver crate
//! needs only `sot-core`, and a user who runs `sot-core` alone as a controller can drive the
//! same robots as the behaviour-tree bridge does.
//!
//! - [`RobotInterface`]: read joint positions, command joint velocities;
//! - [`Gripper`]: a two-finger gripper (open, close with a force, width, moving);
//! - [`ObjectTracker`]: a perception source that estimates the pose of an object (a marker
//!   tracker on a camera, say).
//!
//! ```
//! use sot_core::driver::RobotInterface;
//! struct Integrator(Vec<f64>);
//! impl RobotInterface for Integrator {
//!     fn read_q(&mut self, q: &mut [f64]) { q.copy_from_slice(&self.0); }
//!     fn command(&mut self, qdot: &[f64], dt: f64) {
//!         for (q, v) in self.0.iter_mut().zip(qdot) { *q += v * dt; }
//!     }
//! }
//! let mut r = Integrator(vec![0.0; 2]);
//! r.command(&[1.0, -1.0], 0.1);
//! let mut q = [0.0; 2];
//! r.read_q(&mut q);
//! assert_eq!(q, [0.1, -0.1]);
//! assert!(r.gripper().is_none(), "no gripper unless the driver has one");
//! ```

/// A robot the controller drives: read the joint state, command joint velocities.
///
/// `command` is called once per control cycle, from the control thread: an implementation
/// must not block for long or allocate there.
pub trait RobotInterface: Send {
    /// Current joint positions.
    fn read_q(&mut self, q: &mut [f64]);
    /// Commands joint velocities for the next `dt` seconds.
    fn command(&mut self, qdot: &[f64], dt: f64);
    /// The robot's gripper, if it has one.
    fn gripper(&mut self) -> Option<&mut dyn Gripper> {
        None
    }
    /// The robot's object tracker (a camera with a marker tracker), if it has one.
    fn tracker(&mut self) -> Option<&mut dyn ObjectTracker> {
        None
    }
    /// Whether the joint state [`read_q`](Self::read_q) gives can be controlled from. A robot
    /// linked into the process always can (the default); a robot behind a network cannot when
    /// its states stop or go stale. While it is not [`Health::Ok`], a runner commands zero
    /// velocity instead of solving, and resumes when it is again. Called once per control
    /// cycle, on the control thread: it must not block or allocate.
    fn health(&self) -> Health {
        Health::Ok
    }
    /// Why the robot is at [`Health::Fault`], in words (`None` when it is not). Called once,
    /// when a runner ends the run, not in the control loop.
    fn fault(&self) -> Option<String> {
        None
    }
    /// The driver as [`Any`](std::any::Any), so that whoever owns it behind a
    /// `Box<dyn RobotInterface>` (a runner, a session) can reach its own API after a run.
    fn as_any(&self) -> Option<&dyn std::any::Any> {
        None
    }
    /// [`as_any`](Self::as_any), mutable: to reach into a simulated world during a run (move
    /// an object, read its true state).
    fn as_any_mut(&mut self) -> Option<&mut dyn std::any::Any> {
        None
    }
}

/// What [`RobotInterface::health`] reports.
///
/// ```
/// use sot_core::driver::Health;
/// let h = Health::Stale { age_s: 0.035, limit_s: 0.02 };
/// assert!(!h.is_ok());
/// assert_eq!(h.to_string(), "the last joint state is 35.0 ms old (limit 20.0 ms)");
/// ```
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Health {
    /// The joint state is current.
    Ok,
    /// No joint state has arrived yet.
    NoState,
    /// The last joint state is older than the driver's limit.
    Stale {
        /// Its age, seconds.
        age_s: f64,
        /// The limit, seconds.
        limit_s: f64,
    },
    /// The joint states that arrive are rejected (unknown or missing joints, say); the driver
    /// says why in its own log.
    Rejected,
    /// The robot cannot go on (a simulated world whose state is no longer a number, a
    /// hardware error); [`RobotInterface::fault`] says why. A runner ends the run: zero
    /// velocity, the tree halted, an error naming the fault.
    Fault,
}

impl Health {
    /// Whether the state can be controlled from.
    pub fn is_ok(&self) -> bool {
        matches!(self, Health::Ok)
    }
}

impl std::fmt::Display for Health {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Health::Ok => f.write_str("the joint state is current"),
            Health::NoState => f.write_str("no joint state has arrived"),
            Health::Stale { age_s, limit_s } => write!(
                f,
                "the last joint state is {:.1} ms old (limit {:.1} ms)",
                age_s * 1e3,
                limit_s * 1e3
            ),
            Health::Rejected => f.write_str("the robot's joint states are rejected"),
            Health::Fault => f.write_str("the robot reports a fault"),
        }
    }
}

/// A parallel two-finger gripper, as the Franka Hand: commands return at once, the fingers
/// move over the following control cycles.
pub trait Gripper: Send {
    /// Opens to the full width at the nominal speed.
    fn open(&mut self);
    /// Closes at the nominal speed until the fingers stop, pressing with at most `force`
    /// newtons per finger.
    fn close(&mut self, force: f64);
    /// The opening between the finger pads, metres.
    fn width(&self) -> f64;
    /// Whether the fingers are still moving toward their command.
    fn is_moving(&self) -> bool;
}

/// One pose estimate of a tracked object.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ObjectEstimate {
    /// When the image it came from was taken (seconds, the controller's clock).
    pub stamp: f64,
    /// Position, world frame, metres.
    pub position: [f64; 3],
    /// Orientation as a unit quaternion `w, x, y, z`.
    pub orientation: [f64; 4],
    /// The position's covariance (m²) as `[xx, xy, xz, yy, yz, zz]`, when the tracker knows
    /// it (a filter does; a camera model may).
    pub position_covariance: Option<[f64; 6]>,
}

impl ObjectEstimate {
    /// An estimate at `position` with the identity orientation and no covariance.
    pub fn at(stamp: f64, position: [f64; 3]) -> Self {
        Self {
            stamp,
            position,
            orientation: [1.0, 0.0, 0.0, 0.0],
            position_covariance: None,
        }
    }
}

/// A perception source: the latest estimate of an object's pose, published with latency.
pub trait ObjectTracker: Send {
    /// The tracked object's name (the prefix of its blackboard entries).
    fn object(&self) -> &str;
    /// The latest estimate published at or before time `t`, or `None` if the object has
    /// never been seen.
    fn latest(&self, t: f64) -> Option<ObjectEstimate>;
    /// Called once per control cycle, before [`latest`](Self::latest), on the control
    /// thread: a tracker that processes estimates (a [filter](crate::perception)) does it
    /// here. It must not block or allocate. The default does nothing.
    fn poll(&mut self, t: f64) {
        let _ = t;
    }
}

impl<R: RobotInterface + ?Sized> RobotInterface for Box<R> {
    fn read_q(&mut self, q: &mut [f64]) {
        (**self).read_q(q);
    }
    fn command(&mut self, qdot: &[f64], dt: f64) {
        (**self).command(qdot, dt);
    }
    fn gripper(&mut self) -> Option<&mut dyn Gripper> {
        (**self).gripper()
    }
    fn tracker(&mut self) -> Option<&mut dyn ObjectTracker> {
        (**self).tracker()
    }
    fn health(&self) -> Health {
        (**self).health()
    }
    fn as_any(&self) -> Option<&dyn std::any::Any> {
        (**self).as_any()
    }
    fn as_any_mut(&mut self) -> Option<&mut dyn std::any::Any> {
        (**self).as_any_mut()
    }
}
