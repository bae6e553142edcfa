//! # sot-sim
//!
//! A physics world for sot-bt, on rapier3d-f64: the Franka Panda as a reduced-coordinate
//! multibody built from the project's URDF ([`sot_panda::URDF`]: Franka's identified link
//! inertials, capsule and box colliders), velocity-controlled joints capped at Franka's torque
//! limits, the Franka Hand (two mirrored, force-capped prismatic fingers with friction pads: a
//! cube is held by friction alone), a table, a ramp onto a platform, a 40 mm cube, and a camera
//! with a fiducial-marker tracker (rate, latency, noise, outliers, occlusion by the arm).
//!
//! [`SimWorld`] is a robot driver: it implements [`RobotInterface`](sot_core::driver::RobotInterface),
//! [`Gripper`](sot_core::driver::Gripper) and (through its camera)
//! [`ObjectTracker`](sot_core::driver::ObjectTracker), so a controller or a behaviour tree that
//! drives a kinematic robot drives this one unchanged.
//!
//! A run is a pure function of the scene, the commands and the seed: the same inputs give the
//! same trajectory bit for bit on one machine (rapier is deterministic without its `parallel`
//! feature, which is off).
//!
//! ```no_run
//! use sot_core::driver::{Gripper, RobotInterface};
//! let mut sim = sot_sim::SimWorld::new(sot_sim::Scene::embedded(), 1)?;
//! sim.close(20.0);
//! while sim.is_moving() {
//!     sim.idle(1e-3);
//! }
//! println!("closed to {:.4} m", sim.width());
//! # Ok::<(), sot_sim::SimError>(())
//! ```

pub mod camera;
pub mod draw;
pub mod floor;
pub mod scene;
pub mod world;

pub use camera::MarkerTracker;
pub use scene::{DEFAULT_SCENE, Scene, SceneError};
pub use world::{EnvContact, SimError, SimWorld, Tracking};
