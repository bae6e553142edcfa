//! The transport: a [`RobotInterface`] whose joint states come from a Zenoh subscription and
//! whose commands go to a Zenoh publication ([`ZenohRobot`]), and the robot's side that
//! exposes any `RobotInterface` over the same keys ([`serve`]).
//!
//! The control thread never touches Zenoh: it reads the latest state from a
//! [`StateInbox`] and writes its command into a [`CommandSlot`]; a sender thread of this
//! crate encodes and publishes. So the control loop neither blocks on the network nor
//! allocates.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, PoisonError};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use arc_swap::ArcSwapOption;
use sot_core::driver::{Gripper, Health, ObjectEstimate, ObjectTracker, RobotInterface};
use zenoh::Wait;
use zenoh::qos::{CongestionControl, Priority};

use crate::cdr::{Header, JointState, Message, PoseStamped, StringMsg};
use crate::config::{LinkConfig, Mode, ros_types};
use crate::graph::EntityKind;
use crate::link::{
    Attachment, CommandInbox, CommandSlot, Counts, GripperCommand, GripperSlot, LinkStatus,
    StateInbox, encode_command, stamp, unix_now,
};

/// A link that could not be made or broke.
#[derive(Debug, thiserror::Error)]
pub enum LinkError {
    /// Zenoh refused the configuration or could not open the session.
    #[error("zenoh: {0}")]
    Zenoh(String),
    /// No joint state arrived in time.
    #[error(
        "no joint state on `{key}` within {waited_ms:.0} ms: is the robot (`sotbt serve`) running, and do the endpoints and scouting settings meet?"
    )]
    NoState {
        /// The key expression.
        key: String,
        /// How long it waited.
        waited_ms: f64,
    },
    /// The configuration does not fit the robot.
    #[error("{0}")]
    Config(String),
}

fn zerr(what: &str) -> impl FnOnce(zenoh::Error) -> LinkError + '_ {
    move |e| LinkError::Zenoh(format!("{what}: {e}"))
}

/// Each leaf of a JSON object with its `/`-separated path, as Zenoh's `insert_json5` takes
/// them: setting leaves, not whole sections, keeps Zenoh's defaults for what is not named.
fn leaves(
    prefix: &str,
    m: &serde_json::Map<String, serde_json::Value>,
    out: &mut Vec<(String, String)>,
) {
    for (k, v) in m {
        let path = if prefix.is_empty() {
            k.clone()
        } else {
            format!("{prefix}/{k}")
        };
        match v {
            serde_json::Value::Object(inner) if !inner.is_empty() => leaves(&path, inner, out),
            _ => out.push((path, v.to_string())),
        }
    }
}

/// Zenoh's session configuration for `cfg`: Zenoh's own defaults, or the
/// [`zenoh_config`](LinkConfig::zenoh_config) file, with the [`zenoh`](LinkConfig::zenoh)
/// fields set over it, then the mode, endpoints and scouting.
///
/// ```
/// use sot_zenoh::config::LinkConfig;
/// let cfg = LinkConfig::from_json(
///     r#"{ "zenoh": { "transport": { "link": { "tls": { "enable_mtls": true } } } } }"#,
///     "inline",
/// )
/// .unwrap();
/// let z = sot_zenoh::zenoh_config(&cfg).unwrap();
/// assert_eq!(z.get_json("transport/link/tls/enable_mtls").unwrap(), "true");
/// let bad = LinkConfig::from_json(r#"{ "zenoh": { "transport": { "nope": 1 } } }"#, "l.json")
///     .unwrap();
/// let e = sot_zenoh::zenoh_config(&bad).unwrap_err().to_string();
/// assert!(e.contains("zenoh.transport/nope"), "{e}");
/// ```
pub fn zenoh_config(cfg: &LinkConfig) -> Result<zenoh::Config, LinkError> {
    let mut c = match &cfg.zenoh_config {
        Some(path) => {
            let text = sot_core::files::read_text(path, sot_core::files::CONFIG_MAX_BYTES)
                .map_err(|e| LinkError::Config(format!("zenoh_config {}: {e}", path.display())))?;
            zenoh::Config::from_json5(&text)
                .map_err(|e| LinkError::Config(format!("zenoh_config {}: {e}", path.display())))?
        }
        None => zenoh::Config::default(),
    };
    let mut set = Vec::new();
    leaves("", &cfg.zenoh, &mut set);
    for (path, value) in set {
        c.insert_json5(&path, &value)
            .map_err(|e| LinkError::Config(format!("zenoh.{path}: {e}")))?;
    }
    let mode = match cfg.mode {
        Mode::Peer => "\"peer\"",
        Mode::Client => "\"client\"",
    };
    c.insert_json5("mode", mode).map_err(zerr("mode"))?;
    let list = |v: &[String]| serde_json::to_string(v).unwrap_or_else(|_| "[]".into());
    if !cfg.listen.is_empty() {
        c.insert_json5("listen/endpoints", &list(&cfg.listen))
            .map_err(zerr("listen"))?;
    }
    if !cfg.connect.is_empty() {
        c.insert_json5("connect/endpoints", &list(&cfg.connect))
            .map_err(zerr("connect"))?;
    }
    c.insert_json5(
        "scouting/multicast/enabled",
        if cfg.scouting { "true" } else { "false" },
    )
    .map_err(zerr("scouting"))?;
    Ok(c)
}

/// Opens a Zenoh session for `cfg`. A `tls/` endpoint is warned about on stderr here, where
/// every session of the link is opened (the controller's, the robot's, `sotbt ros-graph`'s):
/// see [`LinkConfig::tls_link_warning`].
pub fn open(cfg: &LinkConfig) -> Result<zenoh::Session, LinkError> {
    if let Some(w) = cfg.tls_link_warning() {
        eprintln!("sot-zenoh: warning: {w}");
    }
    zenoh::open(zenoh_config(cfg)?)
        .wait()
        .map_err(zerr("opening the session"))
}

/// The entities this process declares in the ROS 2 graph: with rmw_zenoh keys, a liveliness
/// token for the node and for each publisher and subscription (so that `ros2 topic list` and
/// rmw_zenoh's subscribers see them; dropping the tokens withdraws them, and the router
/// withdraws them too when the session dies); with either format, each publisher's GID for
/// its samples' attachment.
struct Graph {
    node: Option<crate::graph::RosNode>,
    zid: String,
    next_id: u64,
    tokens: Vec<zenoh::liveliness::LivelinessToken>,
}

impl Graph {
    fn new(
        session: &zenoh::Session,
        cfg: &LinkConfig,
        default_name: &str,
    ) -> Result<Self, LinkError> {
        let zid = session.zid().to_string();
        let mut g = Self {
            node: None,
            zid: zid.clone(),
            next_id: 1,
            tokens: Vec::new(),
        };
        if cfg.key_format == crate::config::KeyFormat::RmwZenoh {
            let name = cfg.node_name.as_deref().unwrap_or(default_name);
            let node = crate::graph::RosNode::new(cfg.domain_id, &zid, &cfg.namespace, name)
                .map_err(LinkError::Config)?;
            g.declare(session, node.node_token())?;
            g.node = Some(node);
        }
        Ok(g)
    }

    fn declare(&mut self, session: &zenoh::Session, key: String) -> Result<(), LinkError> {
        let t = session
            .liveliness()
            .declare_token(&key)
            .wait()
            .map_err(|e| {
                LinkError::Zenoh(format!("declaring the liveliness token `{key}`: {e}"))
            })?;
        self.tokens.push(t);
        Ok(())
    }

    /// Declares the next entity, on ROS 2 topic `topic` (without the namespace), and gives
    /// its GID.
    fn entity(
        &mut self,
        session: &zenoh::Session,
        cfg: &LinkConfig,
        kind: crate::graph::EntityKind,
        topic: &str,
        ty: crate::config::RosType,
    ) -> Result<[u8; 16], LinkError> {
        let id = self.next_id;
        self.next_id += 1;
        match self.node.clone() {
            Some(node) => {
                let token = node.endpoint_token(
                    id,
                    kind,
                    &cfg.ros_topic(topic),
                    ty,
                    crate::graph::Qos::LATEST,
                );
                let g = crate::graph::gid(&token);
                self.declare(session, token)?;
                Ok(g)
            }
            None => Ok(crate::graph::gid(&format!("{}/{id}", self.zid))),
        }
    }
}

/// A publisher's attachments: its GID, and sequence numbers from 1.
struct Stamper {
    gid: [u8; 16],
    seq: i64,
}

impl Stamper {
    fn new(gid: [u8; 16]) -> Self {
        Self { gid, seq: 0 }
    }
    /// The next sample's attachment (numbered one past the last).
    fn next(&mut self) -> [u8; 33] {
        self.seq += 1;
        self.at(self.seq)
    }
    /// The attachment of sample `seq` (for a publisher whose numbers come from elsewhere).
    fn at(&mut self, seq: i64) -> [u8; 33] {
        self.seq = seq;
        Attachment {
            seq,
            stamp_ns: (unix_now() * 1e9) as i64,
            source: self.gid,
        }
        .to_bytes()
    }
}

/// The ROS 2 graph of domain `domain` as rmw_zenoh peers see it: every liveliness token
/// that answers within `timeout` (nodes, publishers, subscriptions, services), parsed;
/// tokens that are not rmw_zenoh's are left out.
pub fn ros_graph(
    session: &zenoh::Session,
    domain: u32,
    timeout: Duration,
) -> Result<Vec<crate::graph::ParsedToken>, LinkError> {
    let replies = session
        .liveliness()
        .get(format!("{}/{domain}/**", crate::graph::ADMIN_SPACE))
        .timeout(timeout)
        .wait()
        .map_err(zerr("asking for the ROS 2 graph"))?;
    let mut out = Vec::new();
    while let Ok(r) = replies.recv() {
        if let Ok(s) = r.result()
            && let Some(t) = crate::graph::parse_token(s.key_expr().as_str())
        {
            out.push(t);
        }
    }
    Ok(out)
}

/// An object's pose as it arrived: the message's stamp (seconds since the epoch) and pose.
#[derive(Debug, Clone, Copy)]
struct PoseSample {
    stamp_unix: f64,
    position: [f64; 3],
    orientation_wxyz: [f64; 4],
}

/// A tracked object's pose from a `PoseStamped` subscription.
pub struct NetTracker {
    object: String,
    latest: Arc<ArcSwapOption<PoseSample>>,
    _sub: zenoh::pubsub::Subscriber<()>,
}

impl ObjectTracker for NetTracker {
    fn object(&self) -> &str {
        &self.object
    }
    fn latest(&self, t: f64) -> Option<ObjectEstimate> {
        let g = self.latest.load();
        let s = (*g).as_deref()?;
        // The stamp is the robot's clock; the estimate's is the controller's: shift by the
        // pose's age.
        let age = (unix_now() - s.stamp_unix).max(0.0);
        Some(ObjectEstimate {
            stamp: t - age,
            position: s.position,
            orientation: s.orientation_wxyz,
            position_covariance: None,
        })
    }
}

/// The robot's gripper behind Zenoh: commands go out through the sender thread, the finger
/// joints come in on their own topic.
pub struct NetGripper {
    slot: Arc<GripperSlot>,
    state: Arc<StateInbox>,
    sender: std::thread::Thread,
    last_command: Option<Instant>,
    _sub: zenoh::pubsub::Subscriber<()>,
}

/// After a command, the gripper counts as moving this long even before a state shows it:
/// the command and the state that reflects it take a round trip.
const GRIPPER_SETTLE: Duration = Duration::from_millis(60);

impl NetGripper {
    fn post(&mut self, c: GripperCommand) {
        self.slot.post(c);
        self.sender.unpark();
        self.last_command = Some(Instant::now());
    }
    fn fingers(&self) -> Option<([f64; 2], [f64; 2])> {
        let (mut q, mut qd) = ([0.0; 2], [0.0; 2]);
        self.state.read(&mut q, &mut qd).then_some((q, qd))
    }
}

impl Gripper for NetGripper {
    fn open(&mut self) {
        self.post(GripperCommand::Open);
    }
    fn close(&mut self, force: f64) {
        self.post(GripperCommand::Close(force));
    }
    fn width(&self) -> f64 {
        self.fingers().map_or(0.0, |(q, _)| q[0] + q[1])
    }
    fn is_moving(&self) -> bool {
        if self
            .last_command
            .is_some_and(|t| t.elapsed() < GRIPPER_SETTLE)
        {
            return true;
        }
        self.fingers()
            .is_some_and(|(_, qd)| qd.iter().any(|v| v.abs() > 1e-3))
    }
}

/// The robot behind Zenoh, as the controller sees it.
///
/// ```no_run
/// use sot_core::driver::RobotInterface;
/// use sot_zenoh::{config::LinkConfig, ZenohRobot};
/// let mut robot = ZenohRobot::connect(&LinkConfig::default(), 7).unwrap();
/// let mut q = [0.0; 7];
/// robot.read_q(&mut q);
/// robot.command(&[0.0; 7], 1e-3);
/// ```
pub struct ZenohRobot {
    state_key: String,
    command_key: String,
    inbox: Arc<StateInbox>,
    slot: Arc<CommandSlot>,
    stop: Arc<AtomicBool>,
    sender: Option<JoinHandle<()>>,
    sender_thread: std::thread::Thread,
    tracker: Option<NetTracker>,
    gripper: Option<NetGripper>,
    q: Vec<f64>,
    robot_status: Arc<ArcSwapOption<LinkStatus>>,
    session: zenoh::Session,
    _graph: Graph,
    _sub: zenoh::pubsub::Subscriber<()>,
    _status_sub: zenoh::pubsub::Subscriber<()>,
}

impl ZenohRobot {
    /// Opens the link for a robot with `dof` joints and waits (up to
    /// [`LinkConfig::connect_timeout_ms`]) for the first joint state.
    pub fn connect(cfg: &LinkConfig, dof: usize) -> Result<Self, LinkError> {
        cfg.check().map_err(LinkError::Config)?;
        let names = cfg.joint_names(dof).map_err(LinkError::Config)?;
        let session = open(cfg)?;
        let mut graph = Graph::new(&session, cfg, "sotbt_controller")?;
        let state_key = cfg.state_key();
        let command_key = cfg.command_key();
        let inbox = Arc::new(
            StateInbox::new(
                &names,
                cfg.state_timeout_s(),
                cfg.check_stamp_age,
                &state_key,
            )
            .with_admission(cfg.admission(cfg.state_timeout_s())),
        );
        let sub = {
            let inbox = inbox.clone();
            // One line per new kind of rejection, so that a wrong joint name is seen at once
            // and a stream of them does not flood the log.
            let reported = Mutex::new(String::new());
            session
                .declare_subscriber(&state_key)
                .callback(move |sample| {
                    let bytes = sample.payload().to_bytes();
                    let att = sample.attachment().map(|a| a.to_bytes());
                    if let Err(e) =
                        inbox.accept_from(&bytes, att.as_deref(), unix_now(), Instant::now())
                        && matches!(
                            e,
                            crate::link::Dropped::Rejected { .. }
                                | crate::link::Dropped::Malformed { .. }
                        )
                    {
                        let msg = e.to_string();
                        let mut r = reported.lock().unwrap_or_else(PoisonError::into_inner);
                        if *r != msg {
                            eprintln!("sot-zenoh: rejected: {msg}");
                            *r = msg;
                        }
                    }
                })
                .wait()
                .map_err(zerr("subscribing to the joint states"))?
        };
        graph.entity(
            &session,
            cfg,
            EntityKind::Subscription,
            &cfg.state_topic,
            ros_types::JOINT_STATE,
        )?;
        let publisher = session
            .declare_publisher(command_key.clone())
            .congestion_control(CongestionControl::Drop)
            .priority(Priority::RealTime)
            .express(true)
            .wait()
            .map_err(zerr("declaring the command publisher"))?;
        // Distinguishes this controller from a restarted one (the robot then accepts
        // sequence numbers from 1 again).
        let source = graph.entity(
            &session,
            cfg,
            EntityKind::Publisher,
            &cfg.command_topic,
            ros_types::FLOAT64_MULTI_ARRAY,
        )?;
        let gripper_pub = session
            .declare_publisher(cfg.gripper_command_key())
            .wait()
            .map_err(zerr("declaring the gripper publisher"))?;
        let mut gripper_stamp = Stamper::new(graph.entity(
            &session,
            cfg,
            EntityKind::Publisher,
            &cfg.gripper_command_topic,
            ros_types::FLOAT64_MULTI_ARRAY,
        )?);
        let slot = Arc::new(CommandSlot::new(dof));
        let gslot = Arc::new(GripperSlot::default());
        let stop = Arc::new(AtomicBool::new(false));
        let sender = {
            let slot = slot.clone();
            let gslot = gslot.clone();
            let stop = stop.clone();
            let inbox = inbox.clone();
            std::thread::Builder::new()
                .name("sot-zenoh-send".into())
                .spawn(move || {
                    let mut qdot = vec![0.0; dof];
                    let mut buf = Vec::with_capacity(16 + 8 * dof);
                    let mut sent = 0;
                    let mut gripper_sent = 0;
                    // This thread, not the control thread, tells of every stop the link
                    // causes: it wakes with every command, and every 100 ms without.
                    let mut stopped_at: Option<Instant> = None;
                    let began = Instant::now();
                    loop {
                        let stopping = stop.load(Ordering::Acquire);
                        let now = Instant::now();
                        match (inbox.health(now), stopped_at) {
                            (Health::Ok, Some(t)) => {
                                eprintln!(
                                    "sot-zenoh: t={:.3} s: joint states current again after {:.1} ms: the controller resumes",
                                    now.saturating_duration_since(began).as_secs_f64(),
                                    now.saturating_duration_since(t).as_secs_f64() * 1e3
                                );
                                stopped_at = None;
                            }
                            (h, None) if !h.is_ok() && sent > 0 => {
                                eprintln!(
                                    "sot-zenoh: t={:.3} s: the controller holds zero velocity: {h}",
                                    now.saturating_duration_since(began).as_secs_f64()
                                );
                                stopped_at = Some(now);
                            }
                            _ => {}
                        }
                        for n in inbox.drain_notices() {
                            eprintln!("sot-zenoh: {n}");
                        }
                        let (gseq, gc) = gslot.latest();
                        if gseq != gripper_sent {
                            let _ = gripper_pub
                                .put(gc.to_cdr())
                                .attachment(gripper_stamp.next().to_vec())
                                .wait();
                            gripper_sent = gseq;
                        }
                        let seq = slot.read(&mut qdot);
                        if seq != sent {
                            encode_command(&qdot, &mut buf);
                            let a = Attachment {
                                seq: seq as i64,
                                stamp_ns: (unix_now() * 1e9) as i64,
                                source,
                            };
                            // A failed put is a lost command: the robot's watchdog covers it.
                            let _ = publisher
                                .put(buf.clone())
                                .attachment(a.to_bytes().to_vec())
                                .wait();
                            sent = seq;
                        }
                        if stopping {
                            break;
                        }
                        std::thread::park_timeout(Duration::from_millis(100));
                    }
                })
                .map_err(|e| LinkError::Zenoh(format!("starting the sender thread: {e}")))?
        };
        let sender_thread = sender.thread().clone();
        let tracker = match &cfg.object {
            Some(object) => {
                let latest = Arc::new(ArcSwapOption::<PoseSample>::empty());
                let l = latest.clone();
                let sub = session
                    .declare_subscriber(cfg.object_key(object))
                    .callback(move |sample| {
                        if let Ok(m) = PoseStamped::from_cdr(&sample.payload().to_bytes()) {
                            let o = m.orientation;
                            l.store(Some(Arc::new(PoseSample {
                                stamp_unix: m.header.stamp.as_secs_f64(),
                                position: m.position,
                                orientation_wxyz: [o[3], o[0], o[1], o[2]],
                            })));
                        }
                    })
                    .wait()
                    .map_err(zerr("subscribing to the object pose"))?;
                graph.entity(
                    &session,
                    cfg,
                    EntityKind::Subscription,
                    &cfg.object_topic.replace("{object}", object),
                    ros_types::POSE_STAMPED,
                )?;
                Some(NetTracker {
                    object: object.clone(),
                    latest,
                    _sub: sub,
                })
            }
            None => None,
        };
        let robot_status = Arc::new(ArcSwapOption::<LinkStatus>::empty());
        let status_sub = {
            let latest = robot_status.clone();
            let key = cfg.status_key();
            session
                .declare_subscriber(&key)
                .callback(move |sample| {
                    let Ok(m) = StringMsg::from_cdr(&sample.payload().to_bytes()) else {
                        return;
                    };
                    let Ok(st) = LinkStatus::from_json(&m.data) else {
                        return;
                    };
                    let prev = latest.load();
                    let before = (*prev).as_deref().map(|p| p.commands).unwrap_or_default();
                    let dropped = |c: &Counts| {
                        c.out_of_order + c.out_of_window + c.stale + c.future + c.rejected
                    };
                    // Commands the robot dropped that were not a stranger's: ours.
                    let ours = dropped(&st.commands).saturating_sub(dropped(&before));
                    if ours > 0 && (*prev).is_some() {
                        eprintln!(
                            "sot-zenoh: robot: dropped {ours} commands since its last report ({} out of order, {} out of window, {} stale, {} from the future, {} rejected in all)",
                            st.commands.out_of_order,
                            st.commands.out_of_window,
                            st.commands.stale,
                            st.commands.future,
                            st.commands.rejected
                        );
                    }
                    for n in &st.notices {
                        eprintln!("sot-zenoh: robot: {n}");
                    }
                    latest.store(Some(Arc::new(st)));
                })
                .wait()
                .map_err(zerr("subscribing to the link status"))?
        };
        graph.entity(
            &session,
            cfg,
            EntityKind::Subscription,
            &cfg.status_topic,
            ros_types::STRING,
        )?;
        let gripper_state = Arc::new(StateInbox::new(
            &cfg.gripper_joints,
            1.0,
            false,
            &cfg.gripper_state_key(),
        ));
        let gripper_sub = {
            let g = gripper_state.clone();
            session
                .declare_subscriber(cfg.gripper_state_key())
                .callback(move |sample| {
                    let _ = g.accept(&sample.payload().to_bytes(), unix_now(), Instant::now());
                })
                .wait()
                .map_err(zerr("subscribing to the gripper state"))?
        };
        graph.entity(
            &session,
            cfg,
            EntityKind::Subscription,
            &cfg.gripper_state_topic,
            ros_types::JOINT_STATE,
        )?;
        let mut robot = Self {
            state_key,
            command_key,
            inbox,
            slot,
            stop,
            sender: Some(sender),
            sender_thread,
            tracker,
            gripper: None,
            q: vec![0.0; dof],
            robot_status,
            session,
            _graph: graph,
            _sub: sub,
            _status_sub: status_sub,
        };
        let t0 = Instant::now();
        let wait = Duration::from_secs_f64(cfg.connect_timeout_ms * 1e-3);
        while !robot.inbox.read_q(&mut robot.q) {
            if t0.elapsed() > wait {
                if let Some(e) = robot.inbox.last_error() {
                    return Err(LinkError::Config(e));
                }
                return Err(LinkError::NoState {
                    key: robot.state_key.clone(),
                    waited_ms: t0.elapsed().as_secs_f64() * 1e3,
                });
            }
            std::thread::sleep(Duration::from_millis(2));
        }
        // Unset: the robot has a gripper if its finger joints arrive while the link settles
        // (`sotbt serve` publishes them every cycle with its joint states).
        let has_gripper = cfg.gripper.unwrap_or_else(|| {
            let t = Instant::now();
            while t.elapsed() < Duration::from_millis(200) {
                if gripper_state.latest().is_some() {
                    return true;
                }
                std::thread::sleep(Duration::from_millis(2));
            }
            false
        });
        if has_gripper {
            robot.gripper = Some(NetGripper {
                slot: gslot,
                state: gripper_state,
                sender: robot.sender_thread.clone(),
                last_command: None,
                _sub: gripper_sub,
            });
        }
        Ok(robot)
    }

    /// The key expression of the joint states.
    pub fn state_key(&self) -> &str {
        &self.state_key
    }
    /// The key expression of the commands.
    pub fn command_key(&self) -> &str {
        &self.command_key
    }
    /// What arrived on the joint-state key.
    pub fn counts(&self) -> Counts {
        self.inbox.counts()
    }
    /// The last rejected joint state, in words.
    pub fn last_error(&self) -> Option<String> {
        self.inbox.last_error()
    }
    /// The latest joint state, with its velocities and stamps.
    pub fn latest(&self) -> Option<Arc<crate::link::StateSample>> {
        self.inbox.latest()
    }
    /// The robot's last report of the link (`sotbt serve` publishes one every second, and
    /// at once when something happens), if one arrived.
    pub fn robot_status(&self) -> Option<Arc<LinkStatus>> {
        self.robot_status.load_full()
    }
    /// The Zenoh session.
    pub fn session(&self) -> &zenoh::Session {
        &self.session
    }
}

impl RobotInterface for ZenohRobot {
    fn read_q(&mut self, q: &mut [f64]) {
        // With no fresh state, the last one: `health` says it is stale.
        self.inbox.read_q(&mut self.q);
        q.copy_from_slice(&self.q);
    }
    fn command(&mut self, qdot: &[f64], _dt: f64) {
        self.slot.write(qdot);
        self.sender_thread.unpark();
    }
    fn health(&self) -> Health {
        self.inbox.health(Instant::now())
    }
    fn tracker(&mut self) -> Option<&mut dyn ObjectTracker> {
        self.tracker.as_mut().map(|t| t as &mut dyn ObjectTracker)
    }
    fn gripper(&mut self) -> Option<&mut dyn Gripper> {
        self.gripper.as_mut().map(|g| g as &mut dyn Gripper)
    }
    fn as_any(&self) -> Option<&dyn std::any::Any> {
        Some(self)
    }
    fn as_any_mut(&mut self) -> Option<&mut dyn std::any::Any> {
        Some(self)
    }
}

impl Drop for ZenohRobot {
    fn drop(&mut self) {
        // The last command written (the runners' zero velocity) goes out before the thread
        // ends.
        self.stop.store(true, Ordering::Release);
        self.sender_thread.unpark();
        if let Some(h) = self.sender.take() {
            let _ = h.join();
        }
    }
}

/// What [`serve`] reports as it runs.
#[derive(Debug, Clone, PartialEq)]
pub enum ServeEvent {
    /// Commands arrive (again).
    Commanded,
    /// No command for longer than the limit: the robot stopped.
    Watchdog {
        /// How long since the last command, ms.
        silent_ms: f64,
    },
    /// A command was rejected (wrong length, not finite, not CDR).
    Rejected(String),
    /// The loop published two joint states this far apart (more than ten periods): the
    /// robot's own process was late (a starved CPU, a slow step), which a controller with
    /// a tight state limit sees as a stale state.
    Overrun {
        /// The gap, ms.
        gap_ms: f64,
        /// When it ended, s after the start.
        at_s: f64,
    },
    /// Something about who commands the robot: a foreign source's commands dropped, a new
    /// source taking over from a silent one, forged-looking sequence numbers or stamps.
    Notice(String),
}

/// `serve` reports the link's status this often when nothing happens…
const STATUS_PERIOD: Duration = Duration::from_secs(1);
/// …and at most this often when things do (a flood of drops is summed, not one report each).
const STATUS_MIN_GAP: Duration = Duration::from_millis(100);

/// What a [`serve`] run did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ServeReport {
    /// Cycles (joint states published).
    pub cycles: u64,
    /// Commands received.
    pub commands: Counts,
    /// Times the watchdog stopped the robot.
    pub watchdog_stops: u64,
    /// Wall time, s.
    pub time_s: f64,
    /// The longest time between two joint states published, ms: a loop that overran
    /// (a slow physics step, a starved process) shows here before the controller calls
    /// the state stale.
    pub max_gap_ms: f64,
    /// When that longest gap ended, s after the start.
    pub max_gap_at_s: f64,
}

/// The robot's side: exposes `robot` (joints `names`) over the keys of `cfg` until `stop`
/// is set or `duration` passes. Every cycle it applies the latest command (zero when there
/// is none or it is older than [`LinkConfig::command_timeout_ms`]) for one period, and
/// publishes the joint state; a tracker's new estimates go out as `PoseStamped`.
pub fn serve(
    robot: &mut dyn RobotInterface,
    names: &[String],
    cfg: &LinkConfig,
    stop: &AtomicBool,
    duration: Option<Duration>,
    mut on_event: impl FnMut(ServeEvent),
) -> Result<ServeReport, LinkError> {
    cfg.check().map_err(LinkError::Config)?;
    let n = names.len();
    let session = open(cfg)?;
    let mut graph = Graph::new(&session, cfg, "sotbt_robot")?;
    let command_key = cfg.command_key();
    let inbox = Arc::new(
        CommandInbox::new(n, cfg.command_timeout_s(), &command_key)
            .with_stamp_check(cfg.check_stamp_age)
            .with_admission(cfg.admission(cfg.command_timeout_s())),
    );
    let rejected = Arc::new(Mutex::new(Vec::<String>::new()));
    let _sub = {
        let inbox = inbox.clone();
        let rejected = rejected.clone();
        session
            .declare_subscriber(&command_key)
            .callback(move |sample| {
                let bytes = sample.payload().to_bytes();
                let att = sample.attachment().map(|a| a.to_bytes());
                if let Err(
                    e @ (crate::link::Dropped::Rejected { .. }
                    | crate::link::Dropped::Malformed { .. }),
                ) = inbox.accept(&bytes, att.as_deref(), unix_now(), Instant::now())
                {
                    let mut r = rejected.lock().unwrap_or_else(PoisonError::into_inner);
                    if r.len() < 16 {
                        r.push(e.to_string());
                    }
                }
            })
            .wait()
            .map_err(zerr("subscribing to the commands"))?
    };
    graph.entity(
        &session,
        cfg,
        EntityKind::Subscription,
        &cfg.command_topic,
        ros_types::FLOAT64_MULTI_ARRAY,
    )?;
    let status_pub = session
        .declare_publisher(cfg.status_key())
        .wait()
        .map_err(zerr("declaring the link-status publisher"))?;
    let mut status_stamp = Stamper::new(graph.entity(
        &session,
        cfg,
        EntityKind::Publisher,
        &cfg.status_topic,
        ros_types::STRING,
    )?);
    let state_pub = session
        .declare_publisher(cfg.state_key())
        .congestion_control(CongestionControl::Drop)
        .priority(Priority::RealTime)
        .express(true)
        .wait()
        .map_err(zerr("declaring the joint-state publisher"))?;
    let mut state_stamp = Stamper::new(graph.entity(
        &session,
        cfg,
        EntityKind::Publisher,
        &cfg.state_topic,
        ros_types::JOINT_STATE,
    )?);
    // The gripper, if the robot has one: commands in, finger joints out every cycle.
    let has_gripper = robot.gripper().is_some();
    let gripper_cmd = Arc::new(ArcSwapOption::<(u64, GripperCommand)>::empty());
    let gripper_count = Arc::new(std::sync::atomic::AtomicU64::new(0));
    let _gripper_sub = if has_gripper {
        let latest = gripper_cmd.clone();
        let count = gripper_count.clone();
        let rejected = rejected.clone();
        let key = cfg.gripper_command_key();
        Some(
            session
                .declare_subscriber(cfg.gripper_command_key())
                .callback(move |sample| {
                    match GripperCommand::from_cdr(&sample.payload().to_bytes(), &key) {
                        Ok(c) => {
                            let k = count.fetch_add(1, Ordering::AcqRel) + 1;
                            latest.store(Some(Arc::new((k, c))));
                        }
                        Err(e) => {
                            let mut r = rejected.lock().unwrap_or_else(PoisonError::into_inner);
                            if r.len() < 16 {
                                r.push(e.to_string());
                            }
                        }
                    }
                })
                .wait()
                .map_err(zerr("subscribing to the gripper commands"))?,
        )
    } else {
        None
    };
    if has_gripper {
        graph.entity(
            &session,
            cfg,
            EntityKind::Subscription,
            &cfg.gripper_command_topic,
            ros_types::FLOAT64_MULTI_ARRAY,
        )?;
    }
    let gripper_pub = if has_gripper {
        Some(
            session
                .declare_publisher(cfg.gripper_state_key())
                .congestion_control(CongestionControl::Drop)
                .wait()
                .map_err(zerr("declaring the gripper-state publisher"))?,
        )
    } else {
        None
    };
    let mut gripper_stamp = if has_gripper {
        Some(Stamper::new(graph.entity(
            &session,
            cfg,
            EntityKind::Publisher,
            &cfg.gripper_state_topic,
            ros_types::JOINT_STATE,
        )?))
    } else {
        None
    };
    let mut gripper_applied = 0u64;
    let mut gripper_width_prev = f64::NAN;
    let mut gmsg = JointState {
        header: Header::default(),
        name: cfg.gripper_joints.clone(),
        position: vec![0.0; 2],
        velocity: vec![0.0; 2],
        effort: Vec::new(),
    };
    let mut pose_pub = match robot.tracker() {
        Some(t) => {
            let object = t.object().to_owned();
            let p = session
                .declare_publisher(cfg.object_key(&object))
                .wait()
                .map_err(zerr("declaring the object-pose publisher"))?;
            let stamp = Stamper::new(graph.entity(
                &session,
                cfg,
                EntityKind::Publisher,
                &cfg.object_topic.replace("{object}", &object),
                ros_types::POSE_STAMPED,
            )?);
            Some((p, stamp))
        }
        None => None,
    };
    let period = Duration::from_secs_f64(1.0 / cfg.rate_hz);
    let dt = period.as_secs_f64();
    let start = Instant::now();
    let unix_start = unix_now();
    let mut q = vec![0.0; n];
    let mut qdot = vec![0.0; n];
    let mut live = false;
    let mut watchdog_stops = 0;
    let mut cycles = 0u64;
    let mut last_pose_stamp = f64::NAN;
    let mut msg = JointState {
        header: Header {
            stamp: stamp(unix_now()),
            frame_id: String::new(),
        },
        name: names.to_vec(),
        position: vec![0.0; n],
        velocity: vec![0.0; n],
        effort: Vec::new(),
    };
    let mut buf;
    let mut status = LinkStatus::default();
    let mut last_published: Option<Instant> = None;
    let (mut max_gap_ms, mut max_gap_at_s) = (0.0f64, 0.0f64);
    let overrun_ms = 10.0 * period.as_secs_f64() * 1e3;
    let mut status_sent: Option<Instant> = None;
    while !stop.load(Ordering::Relaxed) && duration.is_none_or(|d| start.elapsed() < d) {
        let now = Instant::now();
        let now_live = inbox.take(now, &mut qdot);
        if now_live != live {
            if now_live {
                on_event(ServeEvent::Commanded);
            } else {
                watchdog_stops += 1;
                let silent_ms = inbox.age(now).unwrap_or(0.0) * 1e3;
                status.notices.push(format!(
                    "the watchdog stopped the robot (stop {watchdog_stops}): no command accepted for {silent_ms:.1} ms"
                ));
                on_event(ServeEvent::Watchdog { silent_ms });
            }
            live = now_live;
            // A stop or a start is reported at once, not at the next periodic report.
            status_sent = None;
        }
        for e in rejected
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
            .drain(..)
        {
            status.notices.push(e.clone());
            on_event(ServeEvent::Rejected(e));
        }
        for e in inbox.drain_notices() {
            status.notices.push(e.clone());
            on_event(ServeEvent::Notice(e));
        }
        let since = status_sent.map(|t| now.saturating_duration_since(t));
        if since.is_none_or(|d| {
            d >= STATUS_PERIOD || (!status.notices.is_empty() && d >= STATUS_MIN_GAP)
        }) {
            status.report += 1;
            status.owner = inbox.owner().map(|o| o.to_string());
            status.commanded = live;
            status.watchdog_stops = watchdog_stops;
            status.commands = inbox.counts();
            let text = status.to_json();
            let _ = status_pub
                .put(StringMsg { data: text }.to_cdr())
                .attachment(status_stamp.next().to_vec())
                .wait();
            status.notices.clear();
            status_sent = Some(now);
        }
        if let Some(g) = robot.gripper()
            && let Some(c) = gripper_cmd.load_full()
            && c.0 != gripper_applied
        {
            gripper_applied = c.0;
            match c.1 {
                GripperCommand::Open => g.open(),
                GripperCommand::Close(f) => g.close(f),
            }
        }
        robot.command(&qdot, dt);
        robot.read_q(&mut q);
        cycles += 1;
        if let (Some(p), Some(g)) = (&gripper_pub, robot.gripper()) {
            let w = g.width();
            let v = if gripper_width_prev.is_nan() {
                0.0
            } else {
                (w - gripper_width_prev) / dt * 0.5
            };
            gripper_width_prev = w;
            gmsg.header.stamp = stamp(unix_now());
            gmsg.position.fill(w * 0.5);
            gmsg.velocity.fill(v);
            let a = gripper_stamp.as_mut().map(|s| s.next().to_vec());
            let _ = p.put(gmsg.to_cdr()).attachment(a).wait();
        }
        msg.header.stamp = stamp(unix_now());
        msg.position.copy_from_slice(&q);
        msg.velocity.copy_from_slice(&qdot);
        buf = msg.to_cdr();
        let a = state_stamp.at(cycles as i64);
        let _ = state_pub.put(buf).attachment(a.to_vec()).wait();
        let published = Instant::now();
        if let Some(p) = last_published {
            let gap = published.saturating_duration_since(p).as_secs_f64() * 1e3;
            let at_s = published.saturating_duration_since(start).as_secs_f64();
            if gap > max_gap_ms {
                max_gap_ms = gap;
                max_gap_at_s = at_s;
            }
            if gap > overrun_ms {
                on_event(ServeEvent::Overrun { gap_ms: gap, at_s });
            }
        }
        last_published = Some(published);
        if let Some((p, pose_stamp)) = &mut pose_pub {
            let t = cycles as f64 * dt;
            if let Some(e) = robot.tracker().and_then(|tr| {
                tr.poll(t);
                tr.latest(t)
            }) && e.stamp != last_pose_stamp
            {
                last_pose_stamp = e.stamp;
                let o = e.orientation;
                let m = PoseStamped {
                    header: Header {
                        stamp: stamp(unix_start + e.stamp),
                        frame_id: "world".into(),
                    },
                    position: e.position,
                    orientation: [o[1], o[2], o[3], o[0]],
                };
                let _ = p
                    .put(m.to_cdr())
                    .attachment(pose_stamp.next().to_vec())
                    .wait();
            }
        }
        let due = start + period.mul_f64(cycles as f64);
        let now = Instant::now();
        if due > now {
            std::thread::sleep(due - now);
        }
    }
    // Whatever ends the serving, the robot is left at zero velocity.
    qdot.fill(0.0);
    robot.command(&qdot, dt);
    Ok(ServeReport {
        cycles,
        commands: inbox.counts(),
        watchdog_stops,
        time_s: start.elapsed().as_secs_f64(),
        max_gap_ms,
        max_gap_at_s,
    })
}

/// What [`bench_loop`] measured.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LoopBench {
    /// Round trips timed.
    pub samples: usize,
    /// Median command-to-state round trip, µs.
    pub rtt_p50_us: f64,
    /// 99th percentile, µs.
    pub rtt_p99_us: f64,
    /// Median one-way latency of a joint state (publication on the robot's side to arrival in
    /// the controller's subscriber; one machine, one clock), µs.
    pub state_p50_us: f64,
    /// 99th percentile, µs.
    pub state_p99_us: f64,
    /// The control rate the controller's loop achieved with the link, Hz (1 kHz asked).
    pub rate_hz: f64,
    /// Joint states received per second during that loop.
    pub state_hz: f64,
    /// Times the state went stale during that loop.
    pub stale_stops: u64,
}

/// A robot that integrates its command: the far end of [`bench_loop`].
struct Integrator(Vec<f64>);

impl RobotInterface for Integrator {
    fn read_q(&mut self, q: &mut [f64]) {
        q.copy_from_slice(&self.0);
    }
    fn command(&mut self, qdot: &[f64], dt: f64) {
        for (q, v) in self.0.iter_mut().zip(qdot) {
            *q += v * dt;
        }
    }
}

/// Times the link over loopback TCP: a robot [`serve`]d at 1 kHz on its own session in this
/// process, a [`ZenohRobot`] on another.
///
/// - Round trip: a command with a velocity unique to the sample, until the joint state that
///   reports that velocity arrives in the controller's subscriber; it includes the wait for
///   the robot's next cycle (up to one 1 ms period), as on a real robot. Each command is sent
///   at a pseudo-random phase of the robot's period, so that this wait is uniform (sent
///   right after a state, it would always be a whole period). `samples` of them.
/// - One-way: each state's arrival minus its stamp (both ends read this machine's clock).
/// - Rate: a 1 kHz control loop (read, health, command) for `window`.
pub fn bench_loop(samples: usize, window: Duration) -> Result<LoopBench, LinkError> {
    bench_loop_via(samples, window, &BenchPath::Direct)
}

/// How [`bench_loop_via`]'s two sessions meet.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum BenchPath {
    /// The controller connects to the robot's session (loopback TCP).
    Direct,
    /// Both connect to a Zenoh router at this endpoint. As peers (rmw_zenoh's deployment)
    /// they learn of each other through it and then talk directly; as clients every sample
    /// crosses the router.
    Router {
        /// The router's endpoint, `tcp/127.0.0.1:7447`.
        endpoint: String,
        /// Client mode: through the router.
        client: bool,
    },
}

/// [`bench_loop`] with the sessions meeting as `path` says.
pub fn bench_loop_via(
    samples: usize,
    window: Duration,
    path: &BenchPath,
) -> Result<LoopBench, LinkError> {
    const DOF: usize = 7;
    let (robot_cfg, ctrl_cfg) = match path {
        BenchPath::Direct => {
            let port = std::net::TcpListener::bind("127.0.0.1:0")
                .and_then(|l| l.local_addr())
                .map_err(|e| LinkError::Zenoh(format!("finding a free port: {e}")))?
                .port();
            let endpoint = format!("tcp/127.0.0.1:{port}");
            (
                LinkConfig {
                    listen: vec![endpoint.clone()],
                    scouting: false,
                    command_timeout_ms: 1000.0,
                    ..LinkConfig::default()
                },
                LinkConfig {
                    connect: vec![endpoint],
                    scouting: false,
                    ..LinkConfig::default()
                },
            )
        }
        BenchPath::Router { endpoint, client } => {
            let side = LinkConfig {
                mode: if *client { Mode::Client } else { Mode::Peer },
                connect: vec![endpoint.clone()],
                // A peer listens on loopback only, for the direct link it makes to the other.
                listen: if *client {
                    Vec::new()
                } else {
                    vec!["tcp/127.0.0.1:0".into()]
                },
                scouting: false,
                ..LinkConfig::default()
            };
            (
                LinkConfig {
                    command_timeout_ms: 1000.0,
                    ..side.clone()
                },
                side,
            )
        }
    };
    let names = robot_cfg.joint_names(DOF).map_err(LinkError::Config)?;
    let stop = Arc::new(AtomicBool::new(false));
    let server = {
        let stop = stop.clone();
        std::thread::spawn(move || {
            let mut r = Integrator(vec![0.0; DOF]);
            serve(&mut r, &names, &robot_cfg, &stop, None, |_| {})
        })
    };
    let result = (|| {
        let mut robot = ZenohRobot::connect(&ctrl_cfg, DOF)?;
        let mut qdot = [0.0; DOF];
        let mut rtts = Vec::with_capacity(samples);
        let mut one_way = Vec::with_capacity(samples);
        let mut phase = 0x2545_f491_4f6c_dd1du64;
        for i in 0..samples {
            phase ^= phase << 13;
            phase ^= phase >> 7;
            phase ^= phase << 17;
            std::thread::sleep(Duration::from_micros(phase % 1000));
            // Unique per sample, and tiny: the robot barely moves.
            let v = 1e-6 * (i as f64 + 1.0);
            qdot[0] = v;
            let t0 = Instant::now();
            robot.command(&qdot, 1e-3);
            loop {
                if let Some(s) = robot.latest()
                    && s.qd[0] == v
                    && s.received >= t0
                {
                    rtts.push((s.received - t0).as_secs_f64() * 1e6);
                    one_way.push((s.received_unix - s.stamp) * 1e6);
                    break;
                }
                if t0.elapsed() > Duration::from_secs(1) {
                    return Err(LinkError::Zenoh(format!(
                        "round trip {i}: no joint state with the command within 1 s"
                    )));
                }
                std::thread::yield_now();
            }
        }
        let pct = |v: &mut Vec<f64>, p: f64| {
            v.sort_by(f64::total_cmp);
            if v.is_empty() {
                f64::NAN
            } else {
                v[((v.len() - 1) as f64 * p).round() as usize]
            }
        };
        let (p50, p99) = (pct(&mut rtts, 0.5), pct(&mut rtts, 0.99));
        let (s50, s99) = (pct(&mut one_way, 0.5), pct(&mut one_way, 0.99));
        let period = Duration::from_millis(1);
        let mut q = [0.0; DOF];
        let mut healthy = true;
        let mut stale_stops = 0;
        let before = robot.counts().accepted;
        let start = Instant::now();
        let mut cycles = 0u64;
        qdot = [0.0; DOF];
        while start.elapsed() < window {
            robot.read_q(&mut q);
            let ok = robot.health().is_ok();
            if healthy && !ok {
                stale_stops += 1;
            }
            healthy = ok;
            robot.command(&qdot, 1e-3);
            cycles += 1;
            let due = start + period.mul_f64(cycles as f64);
            let now = Instant::now();
            if due > now {
                std::thread::sleep(due - now);
            }
        }
        let elapsed = start.elapsed().as_secs_f64();
        let states = robot.counts().accepted - before;
        Ok(LoopBench {
            samples: rtts.len(),
            rtt_p50_us: p50,
            rtt_p99_us: p99,
            state_p50_us: s50,
            state_p99_us: s99,
            rate_hz: cycles as f64 / elapsed,
            state_hz: states as f64 / elapsed,
            stale_stops,
        })
    })();
    stop.store(true, Ordering::Relaxed);
    let served = server
        .join()
        .map_err(|_| LinkError::Zenoh("the bench's robot thread panicked".into()))?;
    served?;
    result
}
