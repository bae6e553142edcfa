//! # sot-zenoh
//!
//! The controller and the robot in different processes. So far: the ROS 2 messages the robot
//! link speaks, encoded as ROS 2 puts them on the wire ([`cdr`]): `sensor_msgs/JointState` in,
//! `std_msgs/Float64MultiArray` out (what a ros2_control velocity forward-command controller
//! takes), `geometry_msgs/PoseStamped` for tracked objects. Checked byte for byte against
//! messages serialised by an independent implementation (`tests/data/ros2-cdr`).
//!
//! **Status:** the Zenoh transport (`RobotInterface` over Zenoh, `sotbt serve`) is not built yet.

pub mod cdr;
