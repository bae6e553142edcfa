//! # sot-zenoh
//!
//! The controller and the robot in different processes, or on different machines, over
//! [Zenoh](https://zenoh.io), speaking ROS 2 messages as ROS 2 puts them on the wire:
//!
//! - [`cdr`]: `sensor_msgs/JointState` (robot → controller), `std_msgs/Float64MultiArray`
//!   (controller → robot: what a ros2_control velocity forward-command controller takes),
//!   `geometry_msgs/PoseStamped` (a tracked object's pose), checked byte for byte against
//!   messages serialised by an independent implementation (`tests/data/ros2-cdr`);
//! - [`config`]: Zenoh mode, endpoints, scouting, topics and their key expressions (as
//!   zenoh-bridge-ros2dds maps them: `/ns/joint_states` is the key `ns/joint_states`), joint
//!   names, rates and watchdog limits;
//! - [`graph`]: rmw_zenoh's liveliness tokens and entity ids, by which ROS 2's tools and
//!   subscribers see sot-bt's node, publishers and subscriptions;
//! - [`link`]: what is decided about messages (mapping joints by name, rejecting unknown or
//!   missing joints, dropping stale and out-of-order states, the robot's command watchdog),
//!   testable without a network;
//! - with the `zenoh` feature, `ZenohRobot` (a [`RobotInterface`](sot_core::driver::RobotInterface)
//!   over Zenoh) and `serve` (any `RobotInterface` exposed over Zenoh).
//!
//! Safety across the network: while the joint states stop or are older than
//! [`config::LinkConfig::state_timeout_ms`], `ZenohRobot`'s health is not OK and the
//! runners command zero velocity; the robot side stops by itself when commands stop for
//! [`config::LinkConfig::command_timeout_ms`].

pub mod cdr;
pub mod config;
pub mod graph;
pub mod link;
#[cfg(feature = "zenoh")]
mod net;

#[cfg(feature = "zenoh")]
pub use net::{
    BenchPath, LinkError, LoopBench, NetTracker, ServeEvent, ServeReport, ZenohRobot, bench_loop,
    bench_loop_via, open, ros_graph, serve, zenoh_config,
};
