//! Groot2 live monitoring (feature `groot2`): BehaviorTree.CPP's `Groot2Publisher`, protocol
//! version 2, over ZeroMQ (the pure-Rust `zeromq` crate, on a thread of its own).
//!
//! A REP socket on `port` answers Groot2's requests; a PUB socket on `port + 1` announces
//! breakpoints. Every request and reply is a multipart message whose first part is a header:
//!
//! | part | bytes |
//! |---|---|
//! | request header | protocol (`2`), request type (one ASCII letter), unique id (u32 LE): 6 |
//! | reply header | the request header, then the tree's UUID: 22 |
//!
//! Requests: `T` the tree XML with `_uid`s and the TreeNodesModel; `S` the status of every
//! node (3 bytes each: uid u16 LE, status, where 10 + the previous status marks a node reset to
//! IDLE); `B` the blackboards of the subtrees named in part 2 (`;`-separated), as MessagePack;
//! `I`, `R`, `U`, `A`, `X`, `D` insert, remove, unlock, remove all, disable all and dump the
//! hooks (breakpoints and replacements, JSON); `r` start or stop recording transitions, `t`
//! fetch them (9 bytes each: µs since the start u48 LE, uid u16 LE, status). Hooks are disabled
//! while no request has come for 5 s (a client that went away must not leave the tree paused).
//!
//! Nothing here runs in the tick itself except a hook's check (one atomic load when no hook is
//! set) and the status-buffer update, under a lock the server holds only to copy the buffer.
//!
//! ```no_run
//! # fn demo(tree: &mut bt_core::Tree, factory: &bt_core::Factory) -> Result<(), Box<dyn std::error::Error>> {
//! let _groot = bt_core::groot2::Groot2Publisher::attach(tree, factory, 1667)?;
//! loop {
//!     if tree.tick(bt_core::TickMode::ExactlyOnce)?.is_completed() {
//!         break;
//!     }
//!     std::thread::sleep(std::time::Duration::from_millis(10));
//! }
//! # Ok(()) }
//! ```

use std::collections::{HashMap, VecDeque};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::{Arc, Condvar, Mutex, PoisonError};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use zeromq::{Socket, SocketRecv, SocketSend, ZmqMessage};

mod nlohmann;

use crate::log::status_byte;
use crate::tree::{Event, TickHooks};
use crate::{Factory, NodeStatus, SharedBlackboards, Tree, Value};

/// The protocol version this publisher speaks.
pub const PROTOCOL: u8 = 2;
/// Groot2's default server port (the publisher uses the next one).
pub const DEFAULT_PORT: u16 = 1667;
/// By default, hooks are disabled when no request came for this long.
pub const HEARTBEAT: Duration = Duration::from_secs(5);
/// Transitions kept while recording (the oldest go first).
const MAX_TRANSITIONS: usize = 1000;

/// Request types (the second byte of a header).
pub mod request {
    /// The tree XML.
    pub const FULLTREE: u8 = b'T';
    /// Node statuses.
    pub const STATUS: u8 = b'S';
    /// Blackboards, MessagePack.
    pub const BLACKBOARD: u8 = b'B';
    /// Insert or update hooks.
    pub const HOOK_INSERT: u8 = b'I';
    /// Remove a hook.
    pub const HOOK_REMOVE: u8 = b'R';
    /// Published when a breakpoint is reached.
    pub const BREAKPOINT_REACHED: u8 = b'N';
    /// Release a breakpoint with a status.
    pub const BREAKPOINT_UNLOCK: u8 = b'U';
    /// List the hooks, JSON.
    pub const HOOKS_DUMP: u8 = b'D';
    /// Remove every hook.
    pub const REMOVE_ALL_HOOKS: u8 = b'A';
    /// Disable every hook.
    pub const DISABLE_ALL_HOOKS: u8 = b'X';
    /// `start` or `stop` recording transitions.
    pub const TOGGLE_RECORDING: u8 = b'r';
    /// The transitions recorded since the last call.
    pub const GET_TRANSITIONS: u8 = b't';
}

/// Why the publisher could not start.
#[derive(Debug, thiserror::Error)]
pub enum Groot2Error {
    /// The tree numbers nodes past what the protocol's 16-bit uids hold.
    #[error("Groot2 numbers nodes with 16 bits; this tree has {0} nodes")]
    TooManyNodes(usize),
    /// A socket could not be bound (the port is taken, for example).
    #[error("Groot2 publisher: cannot bind {address}: {reason}")]
    Bind {
        /// The address.
        address: String,
        /// What ZeroMQ said.
        reason: String,
    },
    /// The server thread could not be started.
    #[error("Groot2 publisher: {0}")]
    Runtime(String),
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
enum Position {
    Pre,
    Post,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Mode {
    Breakpoint,
    Replace,
}

#[derive(Debug)]
struct HookState {
    enabled: bool,
    mode: Mode,
    once: bool,
    desired: NodeStatus,
    /// Set to release a waiting breakpoint.
    ready: bool,
}

#[derive(Debug)]
struct Hook {
    uid: u16,
    position: Position,
    state: Mutex<HookState>,
    wakeup: Condvar,
}

struct Transition {
    us: u64,
    uid: u16,
    status: u8,
}

struct Recorder {
    start: Instant,
    transitions: VecDeque<Transition>,
}

/// State shared by the ticking thread, the server and the heartbeat.
struct Shared {
    status: Mutex<Vec<u8>>,
    recorder: Mutex<Recorder>,
    /// Whether transitions are recorded: while not, a status change takes no recorder lock.
    recording: AtomicBool,
    hooks: Mutex<HashMap<(Position, u16), Arc<Hook>>>,
    /// How many hooks are in `hooks`: the tick looks at nothing else while it is 0.
    hook_count: AtomicUsize,
    /// Breakpoints reached, for the PUB socket.
    reached: std::sync::mpsc::Sender<u16>,
    last_request: Mutex<Instant>,
    /// Requests answered so far: a client is there once it is above 0.
    requests: std::sync::atomic::AtomicU64,
    heartbeat: Mutex<Duration>,
    stop: AtomicBool,
}

fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(PoisonError::into_inner)
}

fn status_name(s: NodeStatus) -> &'static str {
    match s {
        NodeStatus::Idle => "IDLE",
        NodeStatus::Running => "RUNNING",
        NodeStatus::Success => "SUCCESS",
        NodeStatus::Failure => "FAILURE",
        NodeStatus::Skipped => "SKIPPED",
    }
}

impl Shared {
    fn hook(&self, position: Position, uid: u32) -> Option<Arc<Hook>> {
        if self.hook_count.load(Ordering::Acquire) == 0 {
            return None;
        }
        let uid = u16::try_from(uid).ok()?;
        lock(&self.hooks).get(&(position, uid)).cloned()
    }

    /// BehaviorTree.CPP's `runHook`: announce, wait if it is a breakpoint, return the status.
    fn run(&self, hook: &Hook) -> Option<NodeStatus> {
        if !lock(&hook.state).enabled {
            return None;
        }
        // Announced before waiting: the client learns where the tree stopped.
        let _ = self.reached.send(hook.uid);
        let (desired, once) = {
            let mut st = lock(&hook.state);
            if st.mode == Mode::Breakpoint {
                st = hook
                    .wakeup
                    .wait_while(st, |s| !s.ready && s.enabled)
                    .unwrap_or_else(PoisonError::into_inner);
                st.ready = false;
            }
            if !st.enabled {
                return None;
            }
            if st.once {
                st.enabled = false;
            }
            (st.desired, st.once)
        };
        if once {
            let mut hooks = lock(&self.hooks);
            if hooks
                .get(&(hook.position, hook.uid))
                .is_some_and(|h| std::ptr::eq(&**h, hook))
            {
                hooks.remove(&(hook.position, hook.uid));
                self.hook_count.store(hooks.len(), Ordering::Release);
            }
        }
        Some(desired)
    }

    fn enable_all(&self, enable: bool) {
        for h in lock(&self.hooks).values() {
            lock(&h.state).enabled = enable;
            h.wakeup.notify_all();
        }
    }

    fn remove_all(&self) {
        let mut hooks = lock(&self.hooks);
        for h in hooks.values() {
            lock(&h.state).enabled = false;
            h.wakeup.notify_all();
        }
        hooks.clear();
        self.hook_count.store(0, Ordering::Release);
    }
}

struct Hooks(Arc<Shared>);

impl TickHooks for Hooks {
    fn pre_tick(&self, uid: u32) -> Option<NodeStatus> {
        let h = self.0.hook(Position::Pre, uid)?;
        self.0.run(&h)
    }
    fn post_tick(&self, uid: u32, _status: NodeStatus) -> Option<NodeStatus> {
        let h = self.0.hook(Position::Post, uid)?;
        self.0.run(&h)
    }
}

/// Publishes a tree to Groot2 while it lives. Dropping it stops the server, releases every
/// breakpoint and removes the tree's hooks.
pub struct Groot2Publisher {
    shared: Arc<Shared>,
    server: Option<std::thread::JoinHandle<()>>,
    port: u16,
}

impl std::fmt::Debug for Groot2Publisher {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Groot2Publisher")
            .field("port", &self.port)
            .finish_non_exhaustive()
    }
}

/// What the server answers from.
struct Served {
    shared: Arc<Shared>,
    xml: String,
    uuid: [u8; 16],
    bbs: SharedBlackboards,
    uids: usize,
}

impl Groot2Publisher {
    /// Serves `tree` on every interface, REP on `port` and PUB on `port + 1`, as
    /// BehaviorTree.CPP's publisher does.
    pub fn attach(tree: &mut Tree, factory: &Factory, port: u16) -> Result<Self, Groot2Error> {
        Self::attach_on(tree, factory, "0.0.0.0", port)
    }

    /// [`attach`](Self::attach) on one host address (`127.0.0.1`: this machine only).
    pub fn attach_on(
        tree: &mut Tree,
        factory: &Factory,
        host: &str,
        port: u16,
    ) -> Result<Self, Groot2Error> {
        let n = tree.node_count();
        if n > usize::from(u16::MAX) {
            return Err(Groot2Error::TooManyNodes(n));
        }
        let pub_port = port.checked_add(1).ok_or_else(|| Groot2Error::Bind {
            address: format!("{host}:{port}"),
            reason: "the publisher needs port + 1".into(),
        })?;
        // BehaviorTree.CPP's order: tree instance by tree instance, as they were created
        // (their blackboards were too), each one's nodes in uid order.
        let mut order: Vec<(usize, u32, NodeStatus)> = tree
            .core
            .nodes
            .iter()
            .zip(&tree.core.hot)
            .map(|(node, h)| (node.bb, node.uid, h.status))
            .collect();
        order.sort_unstable_by_key(|&(bb, uid, _)| (bb, uid));
        let mut status = Vec::with_capacity(3 * n);
        // Where each uid's status byte is in `status`.
        let mut slot = vec![0usize; n];
        for (_, uid, st) in order {
            if let Some(s) = (uid as usize).checked_sub(1).and_then(|i| slot.get_mut(i)) {
                *s = status.len() + 2;
            }
            status.extend_from_slice(&(uid as u16).to_le_bytes());
            status.push(status_byte(st));
        }
        let (reached, reached_rx) = std::sync::mpsc::channel();
        let shared = Arc::new(Shared {
            status: Mutex::new(status),
            recorder: Mutex::new(Recorder {
                start: Instant::now(),
                transitions: VecDeque::new(),
            }),
            hooks: Mutex::new(HashMap::new()),
            recording: AtomicBool::new(false),
            hook_count: AtomicUsize::new(0),
            reached,
            last_request: Mutex::new(Instant::now()),
            requests: std::sync::atomic::AtomicU64::new(0),
            heartbeat: Mutex::new(HEARTBEAT),
            stop: AtomicBool::new(false),
        });
        let served = Served {
            shared: shared.clone(),
            xml: format!(
                "<root BTCPP_format=\"4\">\n{}{}</root>\n",
                tree.instance_xml(),
                factory.tree_nodes_model()
            ),
            uuid: random_uuid(),
            bbs: tree.shared_blackboards(),
            uids: n,
        };
        let rep_addr = format!("tcp://{host}:{port}");
        let pub_addr = format!("tcp://{host}:{pub_port}");
        let rt = tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()
            .map_err(|e| Groot2Error::Runtime(e.to_string()))?;
        // Bind here, so that a taken port is the caller's error, not a silent thread's.
        let (rep, publisher) = rt.block_on(async {
            let mut rep = zeromq::RepSocket::new();
            rep.bind(&rep_addr).await.map_err(|e| Groot2Error::Bind {
                address: rep_addr.clone(),
                reason: e.to_string(),
            })?;
            let mut publisher = zeromq::PubSocket::new();
            publisher
                .bind(&pub_addr)
                .await
                .map_err(|e| Groot2Error::Bind {
                    address: pub_addr.clone(),
                    reason: e.to_string(),
                })?;
            Ok::<_, Groot2Error>((rep, publisher))
        })?;
        let server = std::thread::Builder::new()
            .name("groot2".into())
            .spawn(move || serve(rt, rep, publisher, served, reached_rx))
            .map_err(|e| Groot2Error::Runtime(e.to_string()))?;

        let obs = shared.clone();
        tree.observe(move |ev| {
            if let Event::Status {
                uid, prev, status, ..
            } = ev
            {
                let Some(&at) = (*uid as usize).checked_sub(1).and_then(|i| slot.get(i)) else {
                    return;
                };
                let byte = if *status == NodeStatus::Idle {
                    10 + status_byte(*prev)
                } else {
                    status_byte(*status)
                };
                if let Some(b) = lock(&obs.status).get_mut(at) {
                    *b = byte;
                }
                if obs.recording.load(Ordering::Acquire) {
                    let mut rec = lock(&obs.recorder);
                    let us = rec.start.elapsed().as_micros() as u64;
                    rec.transitions.push_back(Transition {
                        us,
                        uid: *uid as u16,
                        status: status_byte(*status),
                    });
                    while rec.transitions.len() > MAX_TRANSITIONS {
                        rec.transitions.pop_front();
                    }
                }
            }
        });
        tree.set_hooks(Some(Arc::new(Hooks(shared.clone()))));
        Ok(Self {
            shared,
            server: Some(server),
            port,
        })
    }

    /// How long without a request disables every hook (default [`HEARTBEAT`]), as
    /// BehaviorTree.CPP's `setMaxHeartbeatDelay`. A request enables them again.
    pub fn set_max_heartbeat_delay(&self, delay: Duration) {
        *lock(&self.shared.heartbeat) = delay;
    }

    /// The REP port (the PUB port is the next one).
    pub fn port(&self) -> u16 {
        self.port
    }

    /// Requests answered so far (Groot2 sends several as it connects, then a status request
    /// every few hundred ms).
    pub fn requests(&self) -> u64 {
        self.shared.requests.load(Ordering::Acquire)
    }

    /// Waits until a client has sent its first request, or `give_up` returns true (checked
    /// every 50 ms: a stop signal, a deadline). Returns whether a client came. A run that
    /// would end before Groot2 connects calls this before its first tick.
    pub fn wait_for_client(&self, mut give_up: impl FnMut() -> bool) -> bool {
        loop {
            if self.requests() > 0 {
                return true;
            }
            if give_up() {
                return false;
            }
            std::thread::sleep(Duration::from_millis(50));
        }
    }
}

impl Drop for Groot2Publisher {
    fn drop(&mut self) {
        self.shared.stop.store(true, Ordering::Release);
        // A tree paused at a breakpoint goes on.
        self.shared.remove_all();
        if let Some(h) = self.server.take() {
            let _ = h.join();
        }
    }
}

/// A version-4 UUID (random), as BehaviorTree.CPP makes the tree's id. Randomness from the
/// standard library's hasher seed and the time: the id only tells one publication from another.
fn random_uuid() -> [u8; 16] {
    use std::hash::{BuildHasher, Hasher};
    let mut out = [0u8; 16];
    for (i, chunk) in out.chunks_mut(8).enumerate() {
        let mut h = std::collections::hash_map::RandomState::new().build_hasher();
        h.write_usize(i);
        h.write_u128(
            SystemTime::now()
                .duration_since(UNIX_EPOCH)
                .map(|d| d.as_nanos())
                .unwrap_or(0),
        );
        chunk.copy_from_slice(&h.finish().to_le_bytes());
    }
    out[6] = (out[6] & 0x4F) | 0x40;
    out[8] = (out[8] & 0xBF) | 0x80;
    out
}

fn serve(
    rt: tokio::runtime::Runtime,
    mut rep: zeromq::RepSocket,
    mut publisher: zeromq::PubSocket,
    served: Served,
    reached: std::sync::mpsc::Receiver<u16>,
) {
    let shared = served.shared.clone();
    rt.block_on(async move {
        let stop = shared.clone();
        let stopped = async move {
            while !stop.stop.load(Ordering::Acquire) {
                tokio::time::sleep(Duration::from_millis(20)).await;
            }
        };
        // Breakpoint announcements and the heartbeat, every 10 ms, as BehaviorTree.CPP's
        // heartbeat loop.
        let beat = shared.clone();
        let announce = async move {
            let mut had_heartbeat = true;
            loop {
                tokio::time::sleep(Duration::from_millis(10)).await;
                while let Ok(uid) = reached.try_recv() {
                    let mut msg = ZmqMessage::from(header(request::BREAKPOINT_REACHED, rand_id()));
                    msg.push_back(uid.to_string().into_bytes().into());
                    let _ = publisher.send(msg).await;
                }
                let limit = *lock(&beat.heartbeat);
                let has = lock(&beat.last_request).elapsed() < limit;
                if has != had_heartbeat {
                    beat.enable_all(has);
                    had_heartbeat = has;
                }
            }
        };
        let answer = async move {
            loop {
                let Ok(req) = rep.recv().await else {
                    continue;
                };
                *lock(&served.shared.last_request) = Instant::now();
                served.shared.requests.fetch_add(1, Ordering::AcqRel);
                let reply = served.reply(&req);
                if rep.send(reply).await.is_err() {
                    continue;
                }
            }
        };
        tokio::select! {
            _ = stopped => {}
            _ = announce => {}
            _ = answer => {}
        }
    });
}

fn header(kind: u8, id: u32) -> Vec<u8> {
    let mut h = vec![PROTOCOL, kind];
    h.extend_from_slice(&id.to_le_bytes());
    h
}

fn rand_id() -> u32 {
    let b = random_uuid();
    u32::from_le_bytes([b[0], b[1], b[2], b[3]])
}

fn error_reply(msg: &str) -> ZmqMessage {
    let mut m = ZmqMessage::from("error");
    m.push_back(msg.to_owned().into_bytes().into());
    m
}

impl Served {
    fn reply(&self, req: &ZmqMessage) -> ZmqMessage {
        let Some(head) = req.get(0).filter(|h| h.len() == 6) else {
            return error_reply("wrong request header");
        };
        let kind = head[1];
        let id = u32::from_le_bytes([head[2], head[3], head[4], head[5]]);
        let body = match self.body(kind, req) {
            Ok(b) => b,
            Err(e) => return error_reply(&e),
        };
        let mut h = header(kind, id);
        h.extend_from_slice(&self.uuid);
        let mut msg = ZmqMessage::from(h);
        if let Some(b) = body {
            msg.push_back(b.into());
        }
        msg
    }

    fn part2(req: &ZmqMessage) -> Result<String, String> {
        match (req.len(), req.get(1)) {
            (2, Some(p)) => Ok(String::from_utf8_lossy(p).into_owned()),
            _ => Err("must be 2 parts message".into()),
        }
    }

    fn json(req: &ZmqMessage) -> Result<serde_json::Value, String> {
        nlohmann::parse(&Self::part2(req)?)
    }

    /// Whether `uid` names a node of the tree.
    fn known(&self, uid: u16) -> bool {
        (1..=self.uids).contains(&usize::from(uid))
    }

    /// `uid` and `position` of a request, read (and their errors worded) as BehaviorTree.CPP
    /// reads them: `json.at("uid").get<uint16_t>()`, then the position; any position but 0
    /// is a post-tick hook there.
    fn hook_key(j: &serde_json::Value) -> Result<(Position, u16), String> {
        let uid = nlohmann::get_u16(nlohmann::at(j, "uid")?)?;
        let position = Self::position(nlohmann::at(j, "position")?)?;
        Ok((position, uid))
    }

    fn position(v: &serde_json::Value) -> Result<Position, String> {
        Ok(match nlohmann::get_int(v)? {
            0 => Position::Pre,
            _ => Position::Post,
        })
    }

    fn body(&self, kind: u8, req: &ZmqMessage) -> Result<Option<Vec<u8>>, String> {
        let shared = &self.shared;
        Ok(match kind {
            request::FULLTREE => Some(self.xml.clone().into_bytes()),
            request::STATUS => Some(lock(&shared.status).clone()),
            request::BLACKBOARD => Some(self.blackboards(&Self::part2(req)?)?),
            request::HOOK_INSERT => {
                let j = Self::json(req)?;
                match j.as_array() {
                    Some(all) => {
                        for h in all {
                            self.insert_hook(h)?;
                        }
                    }
                    None => self.insert_hook(&j)?,
                }
                None
            }
            request::HOOK_REMOVE => {
                let j = Self::json(req)?;
                let (position, uid) = Self::hook_key(&j)?;
                if !self.known(uid) {
                    return Err("Node ID not found".into());
                }
                let key = (position, uid);
                let mut hooks = lock(&shared.hooks);
                let h = hooks.remove(&key).ok_or("Node ID not found")?;
                shared.hook_count.store(hooks.len(), Ordering::Release);
                lock(&h.state).enabled = false;
                h.wakeup.notify_all();
                None
            }
            request::BREAKPOINT_UNLOCK => {
                let j = Self::json(req)?;
                // In BehaviorTree.CPP's order: uid, desired status, position, removal.
                let uid = nlohmann::get_u16(nlohmann::at(&j, "uid")?)?;
                let desired = match nlohmann::get_str(nlohmann::at(&j, "desired_status")?)? {
                    "SUCCESS" => NodeStatus::Success,
                    "FAILURE" => NodeStatus::Failure,
                    _ => NodeStatus::Skipped,
                };
                let position = Self::position(nlohmann::at(&j, "position")?)?;
                let remove = nlohmann::get_bool(nlohmann::at(&j, "remove_when_done")?)?;
                if !self.known(uid) {
                    return Err("Node ID not found".into());
                }
                let key = (position, uid);
                let h = lock(&shared.hooks)
                    .get(&key)
                    .cloned()
                    .ok_or("Node ID not found")?;
                let mut st = lock(&h.state);
                st.desired = desired;
                st.once |= remove;
                if st.mode == Mode::Breakpoint {
                    st.ready = true;
                    drop(st);
                    h.wakeup.notify_all();
                }
                None
            }
            request::REMOVE_ALL_HOOKS => {
                shared.remove_all();
                None
            }
            request::DISABLE_ALL_HOOKS => {
                shared.enable_all(false);
                None
            }
            request::HOOKS_DUMP => {
                let hooks = lock(&shared.hooks);
                let mut all: Vec<_> = hooks.values().collect();
                all.sort_by_key(|h| (h.position == Position::Post, h.uid));
                let list: Vec<serde_json::Value> = all
                    .into_iter()
                    .map(|h| {
                        let st = lock(&h.state);
                        serde_json::json!({
                            "enabled": st.enabled,
                            "uid": h.uid,
                            "mode": if st.mode == Mode::Breakpoint { 0 } else { 1 },
                            "once": st.once,
                            "desired_status": status_name(st.desired),
                            "position": if h.position == Position::Pre { 0 } else { 1 },
                        })
                    })
                    .collect();
                Some(serde_json::Value::Array(list).to_string().into_bytes())
            }
            request::TOGGLE_RECORDING => match Self::part2(req)?.as_str() {
                "start" => {
                    let mut rec = lock(&shared.recorder);
                    rec.start = Instant::now();
                    rec.transitions.clear();
                    shared.recording.store(true, Ordering::Release);
                    // The client's time origin for the transitions: now, in µs since 1970.
                    let now = SystemTime::now()
                        .duration_since(UNIX_EPOCH)
                        .map(|d| d.as_micros())
                        .unwrap_or(0);
                    Some(now.to_string().into_bytes())
                }
                "stop" => {
                    shared.recording.store(false, Ordering::Release);
                    None
                }
                _ => None,
            },
            request::GET_TRANSITIONS => {
                let taken = std::mem::take(&mut lock(&shared.recorder).transitions);
                let mut out = Vec::with_capacity(9 * taken.len());
                for t in taken {
                    out.extend_from_slice(&t.us.to_le_bytes()[..6]);
                    out.extend_from_slice(&t.uid.to_le_bytes());
                    out.push(t.status);
                }
                Some(out)
            }
            _ => return Err("Request not recognized".into()),
        })
    }

    /// One hook of a `HOOK_INSERT`, as BehaviorTree.CPP's: uid and position read first, then
    /// every field (`enabled`, `uid`, `once`, `mode`, `position`, `desired_status`, errors
    /// worded as nlohmann's); a hook on a uid the tree does not have is accepted and dropped.
    fn insert_hook(&self, j: &serde_json::Value) -> Result<(), String> {
        let (position, uid) = Self::hook_key(j)?;
        let enabled = nlohmann::get_bool(nlohmann::at(j, "enabled")?)?;
        nlohmann::get_u16(nlohmann::at(j, "uid")?)?;
        let once = nlohmann::get_bool(nlohmann::at(j, "once")?)?;
        let mode = match nlohmann::get_int(nlohmann::at(j, "mode")?)? {
            0 => Mode::Breakpoint,
            _ => Mode::Replace,
        };
        Self::position(nlohmann::at(j, "position")?)?;
        let text = nlohmann::get_str(nlohmann::at(j, "desired_status")?)?;
        let desired = NodeStatus::parse(text)
            .ok_or_else(|| format!("Cannot convert this to NodeStatus: {text}"))?;
        if !self.known(uid) {
            return Ok(());
        }
        let mut hooks = lock(&self.shared.hooks);
        if let Some(h) = hooks.get(&(position, uid)) {
            let mut st = lock(&h.state);
            let was_breakpoint = st.mode == Mode::Breakpoint;
            *st = HookState {
                enabled,
                mode,
                once,
                desired,
                ready: st.ready,
            };
            // A breakpoint turned into a replacement releases the waiting tick.
            if was_breakpoint && mode == Mode::Replace {
                st.ready = true;
                drop(st);
                h.wakeup.notify_all();
            }
        } else {
            hooks.insert(
                (position, uid),
                Arc::new(Hook {
                    uid,
                    position,
                    state: Mutex::new(HookState {
                        enabled,
                        mode,
                        once,
                        desired,
                        ready: false,
                    }),
                    wakeup: Condvar::new(),
                }),
            );
        }
        self.shared.hook_count.store(hooks.len(), Ordering::Release);
        Ok(())
    }

    /// The named blackboards as MessagePack: `{name: {key: value, …}, …}`, names that are
    /// not blackboards of this tree left out.
    /// The blackboards named in `names` (`;`-separated), MessagePack, as BehaviorTree.CPP's
    /// `generateBlackboardsDump`: one map from name to entries, keys sorted (nlohmann's
    /// objects are), unknown names left out, `nil` when none is known; a subtree's blackboard
    /// brings its root blackboard along as `ROOT`.
    fn blackboards(&self, names: &str) -> Result<Vec<u8>, String> {
        const ROOT: &str = "ROOT";
        let bbs = self.bbs.read();
        let mut boards: std::collections::BTreeMap<String, Vec<(String, Option<Value>)>> =
            std::collections::BTreeMap::new();
        let mut root_exported = false;
        for name in crate::value::split_list(names) {
            let (Some(entries), Some(has_parent)) =
                (bbs.board_entries(name), bbs.board_has_parent(name))
            else {
                continue;
            };
            if name == ROOT && (has_parent || root_exported) {
                return Err("blackboard dump request uses reserved name [ROOT] together with                             an external root blackboard export"
                    .into());
            }
            boards.insert(name.to_owned(), entries);
            if has_parent && !root_exported {
                if boards.contains_key(ROOT) {
                    return Err("blackboard dump request would overwrite subtree [ROOT] with                                 an external root blackboard export"
                        .into());
                }
                let root = bbs.name(0).to_owned();
                boards.insert(
                    ROOT.to_owned(),
                    bbs.board_entries(&root).unwrap_or_default(),
                );
                root_exported = true;
            }
        }
        drop(bbs);
        // Writing into a Vec cannot fail; the errors are mapped all the same.
        fn w<T, E: std::fmt::Display>(r: Result<T, E>) -> Result<(), String> {
            r.map(|_| ()).map_err(|e| e.to_string())
        }
        let mut out = Vec::new();
        if boards.is_empty() {
            // nlohmann's empty `json()` is null.
            w(rmp::encode::write_nil(&mut out))?;
            return Ok(out);
        }
        w(rmp::encode::write_map_len(&mut out, boards.len() as u32))?;
        for (name, entries) in boards {
            w(rmp::encode::write_str(&mut out, &name))?;
            w(rmp::encode::write_map_len(&mut out, entries.len() as u32))?;
            for (k, v) in entries {
                w(rmp::encode::write_str(&mut out, &k))?;
                match v {
                    None => w(rmp::encode::write_nil(&mut out))?,
                    Some(Value::Int(i)) => w(rmp::encode::write_sint(&mut out, i))?,
                    Some(Value::Double(d)) => w(rmp::encode::write_f64(&mut out, d))?,
                    Some(Value::Str(s)) => w(rmp::encode::write_str(&mut out, &s))?,
                }
            }
        }
        Ok(out)
    }
}
