//! The link's settings: Zenoh's session (mode, endpoints, scouting), the ROS 2 topics and the
//! key expressions they map to, the joint names, the rates and the watchdog limits.
//!
//! Every field has a default, so `LinkConfig::default()` (or an empty JSON object) is a
//! working configuration on one machine: Zenoh's own peer defaults (multicast scouting on),
//! the topics a ros2_control velocity controller uses, the Panda's joint names.
//!
//! ```
//! use sot_zenoh::config::LinkConfig;
//! let c = LinkConfig::from_json(r#"{ "namespace": "/panda", "state_timeout_ms": 50 }"#, "inline")
//!     .unwrap();
//! assert_eq!(c.state_key(), "panda/joint_states");
//! assert_eq!(c.command_key(), "panda/velocity_controller/commands");
//! assert_eq!(c.state_timeout_s(), 0.05);
//! let e = LinkConfig::from_json(r#"{ "rate_hz": -1 }"#, "cfg.json").unwrap_err();
//! assert!(e.to_string().starts_with("cfg.json: rate_hz"), "{e}");
//! ```

use std::path::{Path, PathBuf};

use serde::Deserialize;

/// The Zenoh mode of the session.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum Mode {
    /// A peer (Zenoh's default): finds other peers by scouting or connects to endpoints.
    #[default]
    Peer,
    /// A client of a Zenoh router (`connect` names it).
    Client,
}

/// How ROS 2 topic names become Zenoh key expressions.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum KeyFormat {
    /// zenoh-bridge-ros2dds's default: the topic name without its leading `/`
    /// (`/joint_states` → `joint_states`).
    #[default]
    Ros2dds,
    /// rmw_zenoh's data keys: `<domain>/<topic>/<DDS type name>/<type hash>`
    /// (`0/joint_states/sensor_msgs::msg::dds_::JointState_/RIHS01_a13e…`), so that ROS 2
    /// nodes on rmw_zenoh are reached with no bridge.
    RmwZenoh,
}

/// A ROS 2 message type as rmw_zenoh names it in its keys.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RosType {
    /// The DDS type name.
    pub dds_name: &'static str,
    /// The REP-2011 type hash (RIHS01) of the type description.
    pub hash: &'static str,
}

/// The three types the link carries. The hashes are those ROS 2 (Jazzy and later) computes
/// for these definitions; each was found identical in several independent public sources
/// (`ros2 topic info -v` output, keys captured from rmw_zenoh, and type tables of other
/// rmw_zenoh-compatible libraries). They change only if the message definitions do.
pub mod ros_types {
    use super::RosType;
    /// `sensor_msgs/msg/JointState`.
    pub const JOINT_STATE: RosType = RosType {
        dds_name: "sensor_msgs::msg::dds_::JointState_",
        hash: "RIHS01_a13ee3a330e346c9d87b5aa18d24e11690752bd33a0350f11c5882bc9179260e",
    };
    /// `std_msgs/msg/Float64MultiArray`.
    pub const FLOAT64_MULTI_ARRAY: RosType = RosType {
        dds_name: "std_msgs::msg::dds_::Float64MultiArray_",
        hash: "RIHS01_1025ddc6b9552d191f89ef1a8d2f60f3d373e28b283d8891ddcc974e8c55397f",
    };
    /// `std_msgs/msg/String`.
    pub const STRING: RosType = RosType {
        dds_name: "std_msgs::msg::dds_::String_",
        hash: "RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18",
    };
    /// `geometry_msgs/msg/PoseStamped`.
    pub const POSE_STAMPED: RosType = RosType {
        dds_name: "geometry_msgs::msg::dds_::PoseStamped_",
        hash: "RIHS01_10f3786d7d40fd2b54367835614bff85d4ad3b5dab62bf8bca0cc232d73b4cd8",
    };
}

/// The link's settings (a JSON file; every field optional).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LinkConfig {
    /// `peer` (default) or `client`.
    pub mode: Mode,
    /// Endpoints to listen on, for example `tcp/127.0.0.1:7447`. Empty: Zenoh's default.
    pub listen: Vec<String>,
    /// Endpoints to connect to. Empty: none (scouting finds peers).
    pub connect: Vec<String>,
    /// Multicast scouting (Zenoh's default: on). Off for tests and across networks that
    /// drop multicast; then `connect`/`listen` must meet.
    pub scouting: bool,
    /// `ros2dds` (default: zenoh-bridge-ros2dds's keys) or `rmw_zenoh`.
    pub key_format: KeyFormat,
    /// The ROS domain (with `rmw_zenoh` keys).
    pub domain_id: u32,
    /// The ROS 2 node that sot-bt's publishers and subscriptions belong to, as `ros2 node
    /// list` shows it (with `rmw_zenoh` keys). Unset: `sotbt_controller` on the controller's
    /// side, `sotbt_robot` on the robot's (`sotbt serve`).
    pub node_name: Option<String>,
    /// A ROS namespace put before every topic (`/panda` turns `/joint_states` into
    /// `/panda/joint_states`).
    pub namespace: String,
    /// The joint states the robot publishes (`sensor_msgs/msg/JointState`).
    pub state_topic: String,
    /// The velocity command the robot takes (`std_msgs/msg/Float64MultiArray`).
    pub command_topic: String,
    /// The pose of a tracked object (`geometry_msgs/msg/PoseStamped`); `{object}` is
    /// replaced by the object's name.
    pub object_topic: String,
    /// The tracked object whose pose the controller subscribes to (none by default).
    pub object: Option<String>,
    /// The gripper's command (`std_msgs/msg/Float64MultiArray` `[0]` to open, `[1, force]` to
    /// close with `force` N per finger: sot-bt's own convention, as ROS 2 has no standard
    /// topic for a force-limited grasp; franka_ros2 uses actions).
    pub gripper_command_topic: String,
    /// The gripper's finger joints (`sensor_msgs/msg/JointState`, each finger's position is
    /// half the opening, as the Franka Hand's joints are).
    pub gripper_state_topic: String,
    /// The finger joints' names on the gripper's state topic.
    pub gripper_joints: Vec<String>,
    /// Controller side: whether the robot has a gripper. Unset: it has one if its gripper
    /// state arrives while the link connects.
    pub gripper: Option<bool>,
    /// The robot model on the controller's side: `panda`, or `TYPE:ARG` of a registered type.
    pub model: String,
    /// Joint names in the model's order, as the robot names them in its JointState. Empty:
    /// `panda_joint1` … `panda_jointN`.
    pub joints: Vec<String>,
    /// Control rate, Hz: the controller's cycle, and the rate at which `sotbt serve`
    /// publishes joint states.
    pub rate_hz: f64,
    /// Controller side: the joint state may be this old before it commands zero velocity.
    pub state_timeout_ms: f64,
    /// Robot side: with no command for this long, the robot stops (zero velocity).
    pub command_timeout_ms: f64,
    /// Controller side: how long to wait for the first joint state before giving up.
    pub connect_timeout_ms: f64,
    /// Drop joint states whose header stamp is older than `state_timeout_ms` by this
    /// machine's clock (needs clocks synchronised across machines, by chrony or PTP). Off:
    /// only the arrival time counts. Out-of-order states are dropped either way.
    pub check_stamp_age: bool,
    /// How far ahead of this machine's clock a stamp may be (ms) when stamps are checked;
    /// unchecked, how far ahead of its stream's own progress. Further is dropped as from
    /// the future, and reported: it cannot hold the controller.
    pub clock_tolerance_ms: f64,
    /// How far past a source's last sequence number the next may be. A number further ahead
    /// (forged, or corrupt) is dropped, and does not block the source's next ones.
    pub seq_window: u64,
    /// A Zenoh configuration file (JSON5; relative to this file), for what the link's own
    /// fields do not cover: TLS and mutual TLS, user-password authentication, access
    /// control. `mode`, `listen`, `connect` and `scouting` above are applied over it.
    pub zenoh_config: Option<PathBuf>,
    /// Zenoh configuration fields, as in Zenoh's own file (for example
    /// `{"transport": {"auth": {"usrpwd": {"user": "ctrl", "password": "…"}}}}`): each leaf
    /// is set over `zenoh_config`, under its path.
    pub zenoh: serde_json::Map<String, serde_json::Value>,
    /// sot-bt's own topic on which `sotbt serve` reports the link's state (std_msgs/String,
    /// JSON): who owns it, its watchdog stops, the commands it dropped and why. The
    /// controller subscribes, so that every stop and rejection on the robot's side is
    /// reported on the controller's side as well.
    pub status_topic: String,
}

impl Default for LinkConfig {
    fn default() -> Self {
        Self {
            mode: Mode::Peer,
            listen: Vec::new(),
            connect: Vec::new(),
            scouting: true,
            key_format: KeyFormat::Ros2dds,
            domain_id: 0,
            node_name: None,
            namespace: String::new(),
            state_topic: "/joint_states".into(),
            command_topic: "/velocity_controller/commands".into(),
            object_topic: "/{object}/pose".into(),
            object: None,
            gripper_command_topic: "/gripper/command".into(),
            gripper_state_topic: "/gripper/joint_states".into(),
            gripper_joints: vec!["panda_finger_joint1".into(), "panda_finger_joint2".into()],
            gripper: None,
            model: "panda".into(),
            joints: Vec::new(),
            rate_hz: 1000.0,
            state_timeout_ms: 20.0,
            command_timeout_ms: 50.0,
            connect_timeout_ms: 5000.0,
            check_stamp_age: true,
            clock_tolerance_ms: crate::link::CLOCK_TOLERANCE_S * 1e3,
            seq_window: crate::link::SEQ_WINDOW,
            zenoh_config: None,
            zenoh: serde_json::Map::new(),
            status_topic: "/sotbt/link_status".into(),
        }
    }
}

/// A configuration that cannot be used: the file and what is wrong.
#[derive(Debug, thiserror::Error)]
#[error("{origin}: {message}")]
pub struct ConfigError {
    /// The file (or `inline`).
    pub origin: String,
    /// What is wrong, with the line and column for JSON syntax.
    pub message: String,
}

/// A ROS 2 topic name as zenoh-bridge-ros2dds maps it to a key expression: the namespace
/// and the topic joined, without the leading and trailing `/`.
pub fn topic_key(namespace: &str, topic: &str) -> String {
    let ns = namespace.trim_matches('/');
    let t = topic.trim_matches('/');
    if ns.is_empty() {
        t.to_owned()
    } else {
        format!("{ns}/{t}")
    }
}

impl LinkConfig {
    /// Reads a JSON file.
    pub fn from_file(path: &Path) -> Result<Self, ConfigError> {
        let text = sot_core::files::read_text(path, sot_core::files::CONFIG_MAX_BYTES).map_err(
            |message| ConfigError {
                origin: path.display().to_string(),
                message,
            },
        )?;
        let mut c = Self::from_json(&text, &path.display().to_string())?;
        // A Zenoh file named relative to this one is found beside it, wherever the program
        // runs from.
        if let Some(z) = &c.zenoh_config
            && z.is_relative()
            && let Some(dir) = path.parent()
        {
            c.zenoh_config = Some(dir.join(z));
        }
        Ok(c)
    }

    /// Parses JSON text; `origin` names it in errors.
    pub fn from_json(text: &str, origin: &str) -> Result<Self, ConfigError> {
        let c: Self = serde_json::from_str(text).map_err(|e| ConfigError {
            origin: origin.to_owned(),
            message: e.to_string(),
        })?;
        c.check().map_err(|message| ConfigError {
            origin: origin.to_owned(),
            message,
        })?;
        Ok(c)
    }

    /// Checks the values (positive rates and limits, valid topic names).
    pub fn check(&self) -> Result<(), String> {
        for (name, v) in [
            ("rate_hz", self.rate_hz),
            ("state_timeout_ms", self.state_timeout_ms),
            ("command_timeout_ms", self.command_timeout_ms),
            ("connect_timeout_ms", self.connect_timeout_ms),
            ("clock_tolerance_ms", self.clock_tolerance_ms),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(format!("{name}: {v} is not a positive number"));
            }
        }
        for (name, t) in [
            ("state_topic", &self.state_topic),
            ("command_topic", &self.command_topic),
            ("object_topic", &self.object_topic),
            ("gripper_command_topic", &self.gripper_command_topic),
            ("gripper_state_topic", &self.gripper_state_topic),
            ("status_topic", &self.status_topic),
            ("namespace", &self.namespace),
        ] {
            if let Some(c) = t.chars().find(|c| matches!(c, '*' | '$' | '?' | '#' | ' ')) {
                return Err(format!(
                    "{name}: `{t}` has `{c}`, which a ROS 2 name cannot have"
                ));
            }
            if name != "namespace" && t.trim_matches('/').is_empty() {
                return Err(format!("{name}: empty"));
            }
        }
        // Past these, a Duration or a period cannot hold the value, or the link would wait
        // for longer than a run lasts: a typo, not a setting.
        for (name, v, max) in [
            ("rate_hz", self.rate_hz, 1e6),
            ("state_timeout_ms", self.state_timeout_ms, 3.6e6),
            ("command_timeout_ms", self.command_timeout_ms, 3.6e6),
            ("connect_timeout_ms", self.connect_timeout_ms, 3.6e6),
            ("clock_tolerance_ms", self.clock_tolerance_ms, 3.6e6),
        ] {
            if v > max {
                return Err(format!("{name}: {v} is more than {max}"));
            }
        }
        if self.rate_hz < 1e-3 {
            return Err(format!(
                "rate_hz: {} is below 0.001 Hz (one cycle in more than 16 minutes)",
                self.rate_hz
            ));
        }
        if self.seq_window == 0 {
            return Err("seq_window: 0 would drop every message after the first".into());
        }
        if self.gripper_joints.len() != 2 {
            return Err(format!(
                "gripper_joints: {} names; a two-finger gripper has 2",
                self.gripper_joints.len()
            ));
        }
        if let Some(n) = &self.node_name {
            crate::graph::check_node_name(n).map_err(|e| format!("node_name: {e}"))?;
        }
        // rmw_zenoh's graph names the node's namespace, which must then be a ROS 2 one.
        if self.key_format == KeyFormat::RmwZenoh {
            crate::graph::normalize_namespace(&self.namespace)?;
        }
        let mut seen = std::collections::BTreeSet::new();
        for j in &self.joints {
            if j.is_empty() {
                return Err("joints: an empty joint name".into());
            }
            if !seen.insert(j) {
                return Err(format!("joints: `{j}` twice"));
            }
        }
        Ok(())
    }

    /// The joint names for a robot with `dof` joints: [`joints`](Self::joints), or
    /// `panda_joint1` … when it is empty.
    pub fn joint_names(&self, dof: usize) -> Result<Vec<String>, String> {
        if self.joints.is_empty() {
            return Ok((1..=dof).map(|i| format!("panda_joint{i}")).collect());
        }
        if self.joints.len() != dof {
            return Err(format!(
                "joints: {} names for a robot with {dof} joints",
                self.joints.len()
            ));
        }
        Ok(self.joints.clone())
    }

    fn key(&self, topic: &str, ty: RosType) -> String {
        let k = topic_key(&self.namespace, topic);
        match self.key_format {
            KeyFormat::Ros2dds => k,
            KeyFormat::RmwZenoh => format!("{}/{k}/{}/{}", self.domain_id, ty.dds_name, ty.hash),
        }
    }
    /// The key expression of the joint states.
    pub fn state_key(&self) -> String {
        self.key(&self.state_topic, ros_types::JOINT_STATE)
    }
    /// The key expression of the velocity command.
    pub fn command_key(&self) -> String {
        self.key(&self.command_topic, ros_types::FLOAT64_MULTI_ARRAY)
    }
    /// The key expression of `object`'s pose.
    pub fn object_key(&self, object: &str) -> String {
        self.key(
            &self.object_topic.replace("{object}", object),
            ros_types::POSE_STAMPED,
        )
    }
    /// The key expression of the gripper's command.
    pub fn gripper_command_key(&self) -> String {
        self.key(&self.gripper_command_topic, ros_types::FLOAT64_MULTI_ARRAY)
    }
    /// The key expression of the gripper's finger joints.
    pub fn gripper_state_key(&self) -> String {
        self.key(&self.gripper_state_topic, ros_types::JOINT_STATE)
    }
    /// Why anyone on the network could command a robot served with this configuration, if
    /// they could: a plain-TCP endpoint on a non-loopback address (or none named: Zenoh
    /// then listens on every interface), with no Zenoh file or authentication set.
    ///
    /// ```
    /// use sot_zenoh::config::LinkConfig;
    /// let open = LinkConfig::from_json(r#"{ "listen": ["tcp/0.0.0.0:7447"] }"#, "i").unwrap();
    /// assert!(open.exposure_warning().is_some());
    /// let local = LinkConfig::from_json(r#"{ "listen": ["tcp/127.0.0.1:7447"] }"#, "i").unwrap();
    /// assert!(local.exposure_warning().is_none());
    /// ```
    pub fn exposure_warning(&self) -> Option<String> {
        if self.zenoh_config.is_some() || self.zenoh.contains_key("transport") {
            return None;
        }
        let loopback = |e: &str| {
            let addr = e.split_once('/').map_or(e, |(_, a)| a);
            addr.starts_with("127.") || addr.starts_with("[::1]") || addr.starts_with("localhost:")
        };
        let secure = |e: &str| e.starts_with("tls/") || e.starts_with("quic/");
        let exposed: Vec<&str> = self
            .listen
            .iter()
            .map(String::as_str)
            .filter(|e| !loopback(e) && !secure(e))
            .collect();
        let what = if self.listen.is_empty() {
            "Zenoh's default endpoint (every interface)".to_owned()
        } else if exposed.is_empty() {
            return None;
        } else {
            exposed.join(", ")
        };
        Some(format!(
            "listening on {what} with neither TLS nor authentication: whoever reaches it can command the robot (the first to send owns it). Listen on tcp/127.0.0.1:PORT, or set zenoh_config for TLS and authentication"
        ))
    }
    /// A warning when the link names a `tls/` endpoint (TLS over TCP).
    ///
    /// Zenoh 1.10's TLS-over-TCP link reads and writes one rustls stream from two tasks at
    /// once, which rustls does not support (eclipse-zenoh/zenoh#2557, open). A robot link
    /// carries traffic both ways all the time: in 28 runs of the mutual-TLS test here, a
    /// debug-built controller on that link died of memory corruption twice and lost its joint
    /// states for over 250 ms in at least 3 more; over `quic/` (the same mutual TLS 1.3, the
    /// same `transport/link/tls` settings) 14 of 14 ran clean. So the warning names `quic/` as
    /// the secure endpoint to use.
    ///
    /// ```
    /// use sot_zenoh::config::LinkConfig;
    /// let tls = LinkConfig::from_json(r#"{ "connect": ["tls/robot.local:7447"] }"#, "i").unwrap();
    /// assert!(tls.tls_link_warning().unwrap().contains("quic/robot.local:7447"));
    /// let quic = LinkConfig::from_json(r#"{ "connect": ["quic/robot.local:7447"] }"#, "i").unwrap();
    /// assert!(quic.tls_link_warning().is_none());
    /// ```
    pub fn tls_link_warning(&self) -> Option<String> {
        let tls: Vec<&str> = self
            .listen
            .iter()
            .chain(&self.connect)
            .map(String::as_str)
            .filter(|e| e.starts_with("tls/"))
            .collect();
        let first = tls.first()?;
        Some(format!(
            "{}: Zenoh's TLS-over-TCP link is not memory-safe under traffic both ways (eclipse-zenoh/zenoh#2557: it crashed or stalled a controller here); use {} instead: the same mutual TLS and the same transport/link/tls settings, over QUIC",
            tls.join(", "),
            first.replacen("tls/", "quic/", 1)
        ))
    }
    /// The key expression of the link's status (`sotbt serve`'s reports).
    pub fn status_key(&self) -> String {
        self.key(&self.status_topic, ros_types::STRING)
    }
    /// How sources, sequence numbers and stamps are judged, with `silence_s` as the time
    /// after which a silent source loses the link.
    pub fn admission(&self, silence_s: f64) -> crate::link::Admission {
        crate::link::Admission {
            silence_s,
            seq_window: self.seq_window,
            clock_tolerance_s: self.clock_tolerance_ms * 1e-3,
        }
    }
    /// The ROS 2 topic names (with the namespace) of state, command, and `object`'s pose.
    pub fn ros_topic(&self, topic: &str) -> String {
        format!("/{}", topic_key(&self.namespace, topic))
    }

    /// [`state_timeout_ms`](Self::state_timeout_ms), seconds.
    pub fn state_timeout_s(&self) -> f64 {
        self.state_timeout_ms * 1e-3
    }
    /// [`command_timeout_ms`](Self::command_timeout_ms), seconds.
    pub fn command_timeout_s(&self) -> f64 {
        self.command_timeout_ms * 1e-3
    }
}
