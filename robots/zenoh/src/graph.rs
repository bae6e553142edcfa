//! rmw_zenoh's ROS graph: the liveliness tokens by which ROS 2 tools (`ros2 topic list`,
//! `ros2 node list`, a subscriber's matching) learn that a node, a publisher or a
//! subscription exists, and the id (GID) each publisher puts in its samples' attachment.
//!
//! The formats are those of rmw_zenoh 0.2 (ROS 2 Jazzy) and later (Kilted, Rolling), as its
//! `docs/design.md` and an independent implementation (ros-z) document them:
//!
//! ```text
//! @ros2_lv/<domain>/<zid>/<nid>/<nid>/NN/<enclave>/<namespace>/<node>
//! @ros2_lv/<domain>/<zid>/<nid>/<eid>/MP/<enclave>/<namespace>/<node>/<topic>/<type>/<hash>/<qos>
//! ```
//!
//! Names are written with `/` as `%` (a Zenoh key cannot have empty chunks), so the root
//! namespace `/` is `%` and `/panda/joint_states` is `%panda%joint_states`. Nothing here
//! needs Zenoh; the transport declares the tokens ([`RosNode::node_token`],
//! [`RosNode::endpoint_token`]) with its session.
//!
//! ```
//! use sot_zenoh::config::ros_types::JOINT_STATE;
//! use sot_zenoh::graph::{EntityKind, Qos, RosNode};
//! let node = RosNode::new(0, "1f2e3d", "/panda", "sotbt_robot").unwrap();
//! assert_eq!(node.node_token(), "@ros2_lv/0/1f2e3d/0/0/NN/%/%panda/sotbt_robot");
//! let t = node.endpoint_token(1, EntityKind::Publisher, "/panda/joint_states", JOINT_STATE, Qos::LATEST);
//! assert!(t.starts_with("@ros2_lv/0/1f2e3d/0/1/MP/%/%panda/sotbt_robot/%panda%joint_states/"));
//! assert!(t.ends_with("/::,1:,:,:,,"));
//! ```

use crate::config::RosType;

/// The key space of rmw_zenoh's liveliness tokens.
pub const ADMIN_SPACE: &str = "@ros2_lv";

/// What a token declares.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum EntityKind {
    /// A node (`NN`).
    Node,
    /// A publisher (`MP`).
    Publisher,
    /// A subscription (`MS`).
    Subscription,
}

impl EntityKind {
    /// The two letters in the token.
    pub fn code(self) -> &'static str {
        match self {
            EntityKind::Node => "NN",
            EntityKind::Publisher => "MP",
            EntityKind::Subscription => "MS",
        }
    }
}

/// A name with `/` written as `%`; the empty name and `/` are `%`.
///
/// ```
/// use sot_zenoh::graph::mangle;
/// assert_eq!(mangle("/"), "%");
/// assert_eq!(mangle(""), "%");
/// assert_eq!(mangle("/a/b"), "%a%b");
/// ```
pub fn mangle(name: &str) -> String {
    if name.is_empty() || name == "/" {
        "%".to_owned()
    } else {
        name.replace('/', "%")
    }
}

/// The QoS of an entity, as far as sot-bt's endpoints use it: reliability, durability and a
/// keep-last depth (deadline, lifespan and liveliness are ROS 2's defaults, infinite and
/// automatic).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Qos {
    /// Reliable (true) or best effort.
    pub reliable: bool,
    /// Transient local (true) or volatile.
    pub transient_local: bool,
    /// Keep the last `depth` messages.
    pub depth: u32,
}

impl Qos {
    /// rmw_zenoh's default profile: reliable, volatile, keep last 42.
    pub const RMW_ZENOH_DEFAULT: Qos = Qos {
        reliable: true,
        transient_local: false,
        depth: 42,
    };
    /// What sot-bt's endpoints are: reliable and volatile, and only the latest message
    /// counts (a joint state or a command replaces the one before it).
    pub const LATEST: Qos = Qos {
        reliable: true,
        transient_local: false,
        depth: 1,
    };

    /// The string in the token, as rmw_zenoh writes it: six `:`-separated fields
    /// (reliability, durability, `history,depth`, `deadline s,ns`, `lifespan s,ns`,
    /// `liveliness,lease s,ns`), each value left empty where it equals rmw_zenoh's default.
    /// The numbers are ROS 2's enums (`rmw_qos_reliability_policy_e` and the like).
    ///
    /// ```
    /// use sot_zenoh::graph::Qos;
    /// assert_eq!(Qos::RMW_ZENOH_DEFAULT.encode(), "::,:,:,:,,");
    /// let best_effort = Qos { reliable: false, transient_local: true, depth: 5 };
    /// assert_eq!(best_effort.encode(), "2:1:,5:,:,:,,");
    /// ```
    pub fn encode(&self) -> String {
        let d = Self::RMW_ZENOH_DEFAULT;
        // RMW_QOS_POLICY_RELIABILITY_RELIABLE = 1, _BEST_EFFORT = 2;
        // RMW_QOS_POLICY_DURABILITY_TRANSIENT_LOCAL = 1, _VOLATILE = 2.
        let rel = if self.reliable == d.reliable {
            String::new()
        } else if self.reliable {
            "1".into()
        } else {
            "2".into()
        };
        let dur = if self.transient_local == d.transient_local {
            String::new()
        } else if self.transient_local {
            "1".into()
        } else {
            "2".into()
        };
        let depth = if self.depth == d.depth {
            String::new()
        } else {
            self.depth.to_string()
        };
        // History stays keep-last (the default), so its kind is empty.
        format!("{rel}:{dur}:,{depth}:,:,:,,")
    }
}

/// A ROS 2 node on rmw_zenoh: the domain, the Zenoh session's id, the node's id in the
/// session, and its namespace and name.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RosNode {
    domain: u32,
    zid: String,
    nid: u64,
    namespace: String,
    name: String,
}

/// Checks a ROS 2 node name: letters, digits and `_`, not starting with a digit.
pub fn check_node_name(name: &str) -> Result<(), String> {
    let mut chars = name.chars();
    match chars.next() {
        None => return Err("a node name cannot be empty".into()),
        Some(c) if c.is_ascii_digit() => {
            return Err(format!("`{name}`: a node name cannot start with a digit"));
        }
        _ => {}
    }
    if let Some(c) = name
        .chars()
        .find(|c| !(c.is_ascii_alphanumeric() || *c == '_'))
    {
        return Err(format!(
            "`{name}` has `{c}`: a node name has only letters, digits and `_`"
        ));
    }
    Ok(())
}

/// Checks a ROS 2 namespace (`/`, or `/a/b`: tokens of letters, digits and `_`, the first
/// character of each not a digit) and gives it with its leading `/` (a relative one is taken
/// from the root, as `ros2 run --ros-args -r __ns:=` does).
pub fn normalize_namespace(ns: &str) -> Result<String, String> {
    let trimmed = ns.trim_matches('/');
    if trimmed.is_empty() {
        return Ok("/".into());
    }
    for token in trimmed.split('/') {
        check_node_name(token).map_err(|e| format!("namespace `{ns}`: {e}"))?;
    }
    Ok(format!("/{trimmed}"))
}

impl RosNode {
    /// Node `name` in `namespace`, node id 0 of session `zid` (Zenoh's id as it prints it).
    pub fn new(domain: u32, zid: &str, namespace: &str, name: &str) -> Result<Self, String> {
        check_node_name(name)?;
        Ok(Self {
            domain,
            zid: zid.to_owned(),
            nid: 0,
            namespace: normalize_namespace(namespace)?,
            name: name.to_owned(),
        })
    }

    /// The node's namespace, with its leading `/`.
    pub fn namespace(&self) -> &str {
        &self.namespace
    }
    /// The node's name.
    pub fn name(&self) -> &str {
        &self.name
    }

    fn prefix(&self, id: u64, kind: EntityKind) -> String {
        // The enclave is ROS 2's default, `/` (SROS 2 enclaves are not supported).
        format!(
            "{ADMIN_SPACE}/{}/{}/{}/{id}/{}/%/{}/{}",
            self.domain,
            self.zid,
            self.nid,
            kind.code(),
            mangle(&self.namespace),
            mangle(&self.name)
        )
    }

    /// The node's own token.
    pub fn node_token(&self) -> String {
        self.prefix(self.nid, EntityKind::Node)
    }

    /// The token of entity `id` of this node (ids are unique in the session; the node has
    /// 0): a publisher or subscription on the fully qualified `topic` of type `ty`.
    pub fn endpoint_token(
        &self,
        id: u64,
        kind: EntityKind,
        topic: &str,
        ty: RosType,
        qos: Qos,
    ) -> String {
        format!(
            "{}/{}/{}/{}/{}",
            self.prefix(id, kind),
            mangle(topic),
            mangle(ty.dds_name),
            ty.hash,
            qos.encode()
        )
    }
}

/// The 16-byte GID of the entity whose token is `token`: a 128-bit FNV-1a hash of it.
/// rmw_zenoh too derives an entity's GID from its token (with xxHash3); no peer recomputes
/// it, so the hash only has to make GIDs unique, which the token (with the session's
/// random id in it) already is. Ten lines rather than a hashing crate.
///
/// ```
/// use sot_zenoh::graph::gid;
/// assert_ne!(gid("@ros2_lv/0/a/0/1/MP"), gid("@ros2_lv/0/a/0/2/MP"));
/// assert_eq!(gid("x"), gid("x"));
/// ```
pub fn gid(token: &str) -> [u8; 16] {
    const OFFSET: u128 = 0x6c62_272e_07bb_0142_62b8_2175_6295_c58d;
    const PRIME: u128 = 0x0000_0000_0100_0000_0000_0000_0000_013b;
    let mut h = OFFSET;
    for b in token.bytes() {
        h ^= u128::from(b);
        h = h.wrapping_mul(PRIME);
    }
    h.to_le_bytes()
}

/// A token split back into its fields (what a ROS 2 graph cache reads), for checks.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ParsedToken {
    /// The domain.
    pub domain: u32,
    /// The session's id.
    pub zid: String,
    /// The node's id.
    pub nid: u64,
    /// The entity's id.
    pub id: u64,
    /// `NN`, `MP`, `MS`, …
    pub kind: String,
    /// The namespace, with `/`.
    pub namespace: String,
    /// The node's name.
    pub node: String,
    /// For a publisher or subscription: the topic (with `/`), the DDS type, its hash and
    /// the QoS string.
    pub topic: Option<(String, String, String, String)>,
}

/// Splits a token; `None` if it is not one.
pub fn parse_token(token: &str) -> Option<ParsedToken> {
    let demangle = |s: &str| s.replace('%', "/");
    let f: Vec<&str> = token.split('/').collect();
    if f.len() != 9 && f.len() != 13 || f[0] != ADMIN_SPACE {
        return None;
    }
    Some(ParsedToken {
        domain: f[1].parse().ok()?,
        zid: f[2].to_owned(),
        nid: f[3].parse().ok()?,
        id: f[4].parse().ok()?,
        kind: f[5].to_owned(),
        namespace: demangle(f[7]),
        node: demangle(f[8]),
        topic: (f.len() == 13).then(|| {
            (
                demangle(f[9]),
                demangle(f[10]),
                f[11].to_owned(),
                f[12].to_owned(),
            )
        }),
    })
}

/// A DDS type name as ROS 2 writes the type (`sensor_msgs::msg::dds_::JointState_` is
/// `sensor_msgs/msg/JointState`); a name not of that form is given as it is.
pub fn ros_type_name(dds: &str) -> String {
    match dds.split_once("::msg::dds_::") {
        Some((pkg, ty)) => format!("{pkg}/msg/{}", ty.strip_suffix('_').unwrap_or(ty)),
        None => dds.to_owned(),
    }
}

/// One topic of the graph, as `ros2 topic list -t` and `ros2 topic info` show it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TopicEntry {
    /// The topic, with its leading `/`.
    pub name: String,
    /// Its ROS 2 types (one, unless publishers disagree).
    pub types: Vec<String>,
    /// How many publishers.
    pub publishers: usize,
    /// How many subscriptions.
    pub subscribers: usize,
}

/// The nodes (`/ns/name`, sorted) and the topics (sorted by name) that `tokens` declare.
pub fn summarize(tokens: &[ParsedToken]) -> (Vec<String>, Vec<TopicEntry>) {
    let mut nodes = std::collections::BTreeSet::new();
    let mut topics = std::collections::BTreeMap::<String, TopicEntry>::new();
    for t in tokens {
        if t.kind == EntityKind::Node.code() {
            let ns = t.namespace.trim_end_matches('/');
            nodes.insert(format!("{ns}/{}", t.node));
        }
        let Some((name, ty, _, _)) = &t.topic else {
            continue;
        };
        let e = topics.entry(name.clone()).or_insert_with(|| TopicEntry {
            name: name.clone(),
            types: Vec::new(),
            publishers: 0,
            subscribers: 0,
        });
        let ty = ros_type_name(ty);
        if !e.types.contains(&ty) {
            e.types.push(ty);
        }
        if t.kind == EntityKind::Publisher.code() {
            e.publishers += 1;
        } else if t.kind == EntityKind::Subscription.code() {
            e.subscribers += 1;
        }
    }
    (nodes.into_iter().collect(), topics.into_values().collect())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::ros_types;
    use proptest::prelude::*;

    fn ros_name() -> impl Strategy<Value = String> {
        "[a-z_][a-z0-9_]{0,8}"
    }

    proptest! {
        /// A token read back gives the node, the entity and the topic it was made from
        /// (mangling loses nothing for valid ROS 2 names, which have no `%`).
        #[test]
        fn tokens_round_trip(
            domain in 0u32..233,
            ns in proptest::collection::vec(ros_name(), 0..3),
            node in ros_name(),
            topic in proptest::collection::vec(ros_name(), 1..4),
            id in 1u64..1000,
            publisher in any::<bool>(),
        ) {
            let ns = format!("/{}", ns.join("/"));
            let topic = format!("/{}", topic.join("/"));
            let n = RosNode::new(domain, "a1b2c3", &ns, &node).unwrap();
            let kind = if publisher { EntityKind::Publisher } else { EntityKind::Subscription };
            let t = n.endpoint_token(id, kind, &topic, ros_types::JOINT_STATE, Qos::LATEST);
            let p = parse_token(&t).unwrap();
            prop_assert_eq!(p.domain, domain);
            prop_assert_eq!(p.id, id);
            prop_assert_eq!(p.nid, 0);
            prop_assert_eq!(&p.kind, kind.code());
            prop_assert_eq!(&p.namespace, n.namespace());
            prop_assert_eq!(&p.node, &node);
            let (tp, ty, hash, qos) = p.topic.unwrap();
            prop_assert_eq!(tp, topic);
            prop_assert_eq!(ty, ros_types::JOINT_STATE.dds_name);
            prop_assert_eq!(hash, ros_types::JOINT_STATE.hash);
            prop_assert_eq!(qos, "::,1:,:,:,,");
            let nt = parse_token(&n.node_token()).unwrap();
            prop_assert_eq!(nt.topic, None);
            prop_assert_eq!(&nt.kind, "NN");
            // No empty chunk, which Zenoh refuses in a key.
            prop_assert!(!t.contains("//") && !t.ends_with('/'));
        }

        /// Distinct tokens give distinct GIDs (no collision among a node's entities).
        #[test]
        fn gids_differ_per_entity(a in 0u64..10_000, b in 0u64..10_000) {
            prop_assume!(a != b);
            let n = RosNode::new(0, "ff", "/", "n").unwrap();
            let ta = n.endpoint_token(a, EntityKind::Publisher, "/t", ros_types::STRING, Qos::LATEST);
            let tb = n.endpoint_token(b, EntityKind::Publisher, "/t", ros_types::STRING, Qos::LATEST);
            prop_assert_ne!(gid(&ta), gid(&tb));
        }
    }

    #[test]
    fn a_graph_is_summarised_as_ros2_lists_it() {
        let robot = RosNode::new(0, "aa", "/panda", "sotbt_robot").unwrap();
        let ctrl = RosNode::new(0, "bb", "/", "sotbt_controller").unwrap();
        let js = ros_types::JOINT_STATE;
        let tokens: Vec<ParsedToken> = [
            robot.node_token(),
            ctrl.node_token(),
            robot.endpoint_token(
                1,
                EntityKind::Publisher,
                "/panda/joint_states",
                js,
                Qos::LATEST,
            ),
            ctrl.endpoint_token(
                1,
                EntityKind::Subscription,
                "/panda/joint_states",
                js,
                Qos::LATEST,
            ),
            ctrl.endpoint_token(
                2,
                EntityKind::Subscription,
                "/panda/joint_states",
                js,
                Qos::LATEST,
            ),
        ]
        .iter()
        .map(|t| parse_token(t).unwrap())
        .collect();
        let (nodes, topics) = summarize(&tokens);
        assert_eq!(nodes, ["/panda/sotbt_robot", "/sotbt_controller"]);
        assert_eq!(
            topics,
            [TopicEntry {
                name: "/panda/joint_states".into(),
                types: vec!["sensor_msgs/msg/JointState".into()],
                publishers: 1,
                subscribers: 2,
            }]
        );
        assert_eq!(
            ros_type_name("std_msgs::msg::dds_::Float64MultiArray_"),
            "std_msgs/msg/Float64MultiArray"
        );
        assert_eq!(ros_type_name("odd"), "odd");
    }

    #[test]
    fn the_root_namespace_and_names_are_checked() {
        assert_eq!(normalize_namespace("").unwrap(), "/");
        assert_eq!(normalize_namespace("panda/").unwrap(), "/panda");
        assert!(normalize_namespace("/a b").is_err());
        assert!(normalize_namespace("/1a").is_err());
        assert!(check_node_name("sotbt-robot").is_err());
        assert!(check_node_name("").is_err());
        let n = RosNode::new(7, "z", "", "ctrl").unwrap();
        assert_eq!(n.node_token(), "@ros2_lv/7/z/0/0/NN/%/%/ctrl");
        // rmw_zenoh's default QoS is all empty fields; each departure shows in its field.
        assert_eq!(Qos::RMW_ZENOH_DEFAULT.encode(), "::,:,:,:,,");
        assert_eq!(
            Qos {
                reliable: false,
                ..Qos::RMW_ZENOH_DEFAULT
            }
            .encode(),
            "2::,:,:,:,,"
        );
    }
}
