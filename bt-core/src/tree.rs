//! The tree at run time: the node arena, the tick engine, halting, and status events.

use std::sync::Arc;
use std::time::{Duration, Instant};

use std::cell::Cell;

use crate::blackboard::{BbId, BlackboardGuard, EntryCache, ReadGuard, SharedBlackboards};
use crate::script::Script;
use crate::status::NodeStatus;
use crate::value::{PortType, Value, parse_as};

/// The time a tree's timers (`Sleep`, `Delay`, `Timeout`, every wake-up deadline) and its
/// loggers' timestamps read. The default is the wall clock ([`WallClock`]); a simulation gives
/// its own ([`Tree::set_clock`]), so that `<Timeout msec="1000">` means one second of simulated
/// time, however fast the simulation runs.
///
/// ```
/// use std::sync::Arc;
/// use std::sync::atomic::{AtomicU64, Ordering};
/// use std::time::Duration;
/// /// Simulated time in microseconds, advanced by the simulation loop.
/// struct SimTime(AtomicU64);
/// impl bt_core::tree::Clock for SimTime {
///     fn now(&self) -> Duration {
///         Duration::from_micros(self.0.load(Ordering::Relaxed))
///     }
/// }
/// let mut f = bt_core::Factory::new();
/// f.load_text(r#"<root BTCPP_format="4"><BehaviorTree ID="M">
///   <Sleep msec="1000"/></BehaviorTree></root>"#)?;
/// let mut tree = f.create_tree(None)?;
/// let sim = Arc::new(SimTime(AtomicU64::new(0)));
/// tree.set_clock(sim.clone());
/// use bt_core::{NodeStatus, TickMode};
/// assert_eq!(tree.tick(TickMode::ExactlyOnce)?, NodeStatus::Running);
/// sim.0.store(999_000, Ordering::Relaxed);
/// assert_eq!(tree.tick(TickMode::ExactlyOnce)?, NodeStatus::Running);
/// sim.0.store(1_000_000, Ordering::Relaxed);
/// assert_eq!(tree.tick(TickMode::ExactlyOnce)?, NodeStatus::Success);
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
pub trait Clock: Send + Sync {
    /// The time since the clock's own epoch; it never goes back.
    fn now(&self) -> Duration;
}

/// Wall time since the clock was made.
#[derive(Debug, Clone, Copy)]
pub struct WallClock(Instant);

impl WallClock {
    /// A clock at zero now.
    pub fn new() -> Self {
        Self(Instant::now())
    }
}

impl Default for WallClock {
    fn default() -> Self {
        Self::new()
    }
}

impl Clock for WallClock {
    fn now(&self) -> Duration {
        self.0.elapsed()
    }
}

/// Callbacks around a node's own tick: BehaviorTree.CPP's injected pre- and post-tick functions,
/// which Groot2's breakpoints use ([`crate::groot2`] with the `groot2` feature). They run on the
/// ticking thread and may block it (a breakpoint does, until released).
pub trait TickHooks: Send + Sync {
    /// Before the tick of node `uid` (after its pre-conditions, when it is not completed): a
    /// completed status replaces the tick.
    fn pre_tick(&self, uid: u32) -> Option<NodeStatus>;
    /// After the tick of node `uid` returned `status`: a completed status replaces it.
    fn post_tick(&self, uid: u32, status: NodeStatus) -> Option<NodeStatus>;
}

/// An error raised while ticking: the tree stops and reports it.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{0}")]
pub struct TickError(pub String);

/// What a node is, structurally.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum NodeKind {
    /// Has one or more children.
    Control,
    /// Has exactly one child.
    Decorator,
    /// A leaf that acts.
    Action,
    /// A leaf that checks.
    Condition,
    /// A reference to another tree.
    SubTree,
}

/// Direction of a port.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum PortDir {
    /// Read by the node.
    Input,
    /// Written by the node.
    Output,
    /// Both.
    InOut,
}

/// A declared port of a node type.
#[derive(Debug, Clone, PartialEq)]
pub struct PortDecl {
    /// Name, as the XML attribute.
    pub name: String,
    /// Direction.
    pub dir: PortDir,
    /// Type.
    pub ty: PortType,
    /// Default used when the attribute is absent.
    pub default: Option<String>,
    /// For TreeNodesModel.
    pub description: String,
}

impl PortDecl {
    /// An input port.
    pub fn input(name: &str, ty: PortType, default: Option<&str>, description: &str) -> Self {
        Self {
            name: name.into(),
            dir: PortDir::Input,
            ty,
            default: default.map(Into::into),
            description: description.into(),
        }
    }
    /// An output port.
    pub fn output(name: &str, ty: PortType, description: &str) -> Self {
        Self {
            name: name.into(),
            dir: PortDir::Output,
            ty,
            default: None,
            description: description.into(),
        }
    }
    /// An in/out port.
    pub fn inout(name: &str, ty: PortType, default: Option<&str>, description: &str) -> Self {
        Self {
            dir: PortDir::InOut,
            ..Self::input(name, ty, default, description)
        }
    }
}

/// A status change or other observable event.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Event<'a> {
    /// A node's stored status changed.
    Status {
        /// Node uid.
        uid: u32,
        /// Node path.
        path: &'a str,
        /// Previous status.
        prev: NodeStatus,
        /// New status.
        status: NodeStatus,
    },
    /// A node's own tick logic returned (before the result is stored).
    Ticked {
        /// Node uid.
        uid: u32,
        /// Node path.
        path: &'a str,
        /// What it returned.
        status: NodeStatus,
    },
    /// A free-form note from a node (for example "onHalted").
    Note {
        /// Node uid.
        uid: u32,
        /// Node path.
        path: &'a str,
        /// The text.
        text: &'a str,
    },
}

/// A node type's run-time logic. Built-ins and user nodes implement it.
pub trait Behavior: Send {
    /// One execution of the node's own logic.
    fn tick(&mut self, ctx: &mut Ctx<'_>) -> Result<NodeStatus, TickError>;
    /// Halt logic. The default resets the children (halting those that run); the engine then
    /// resets the node's status and runs its `_onHalted` script.
    fn halt(&mut self, ctx: &mut Ctx<'_>) -> Result<(), TickError> {
        ctx.reset_children()
    }
    /// Called between ticks when this node's timer ([`Ctx::arm_timer`]) expires, from
    /// [`Tree::poll_timers`]: what BehaviorTree.CPP does from its timer threads (`Timeout`
    /// halts its child at the deadline). The default does nothing; the next tick sees the
    /// timer fired.
    fn on_timer(&mut self, ctx: &mut Ctx<'_>) -> Result<(), TickError> {
        let _ = ctx;
        Ok(())
    }
}

pub(crate) const PRE_FAILURE_IF: usize = 0;
pub(crate) const PRE_SUCCESS_IF: usize = 1;
pub(crate) const PRE_SKIP_IF: usize = 2;
pub(crate) const PRE_WHILE: usize = 3;
pub(crate) const POST_ON_SUCCESS: usize = 0;
pub(crate) const POST_ON_FAILURE: usize = 1;
pub(crate) const POST_POST: usize = 2;
pub(crate) const POST_ON_HALTED: usize = 3;

/// A node's port: its declaration, shared with the node type's manifest, its raw text, the
/// blackboard key it names, and where that entry was last found. The tree keeps every node's
/// ports in one array and their texts in one string ([`Core::ports`], [`Core::texts`]): a
/// port read touches one record, and making a tree allocates per array, not per port.
pub(crate) struct Port {
    pub(crate) decl: Arc<PortDecl>,
    /// Its text (the attribute's value, or the declared default): a range of the texts.
    pub(crate) raw: (u32, u32),
    /// The blackboard key it names (`{key}`, `{=}`), resolved at creation so that reads do
    /// not parse the attribute on every tick (where in the raw text: an allocation per key
    /// was one more heap object among those a tick walks).
    pub(crate) key: Option<KeySpan>,
    /// Where the entry it reads was last found: the one its key names, or for
    /// [`Ctx::named_entry`] the one its literal text names.
    pub(crate) cache: Cell<EntryCache>,
    /// The value it read last, and the blackboards' write count then
    /// ([`SharedBlackboards::writes`]): while that count stands, the value stands, and the
    /// read takes no lock (a lock is two atomic read-modify-writes, most of what a port read
    /// cost).
    pub(crate) seen: Cell<u64>,
    pub(crate) value: Cell<Option<Value>>,
    /// Its node's blackboard.
    pub(crate) bb: u32,
}

impl std::fmt::Debug for Port {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Port")
            .field("decl", &self.decl.name)
            .field("raw", &self.raw)
            .finish_non_exhaustive()
    }
}

impl Port {
    /// Its text, in `texts`.
    #[inline]
    pub(crate) fn raw<'t>(&self, texts: &'t str) -> &'t str {
        span_text(texts, self.raw)
    }
}

/// The text at `span` (start, length) of one of the tree's strings ([`Core::paths`],
/// [`Core::texts`]).
#[inline]
pub(crate) fn span_text(text: &str, (p, l): (u32, u32)) -> &str {
    text.get(p as usize..(p + l) as usize).unwrap_or("")
}

/// The span of what was appended to `text` since byte `start`, as [`span_text`] reads it;
/// `None` past 4 GiB.
pub(crate) fn span_since(text: &str, start: usize) -> Option<(u32, u32)> {
    Some((
        u32::try_from(start).ok()?,
        u32::try_from(text.len() - start).ok()?,
    ))
}

/// A node's pre and post scripts ([`PRE_FAILURE_IF`]…, [`POST_ON_SUCCESS`]…), boxed: most
/// nodes have none, and their records stay small.
pub(crate) type Scripts = Box<[[Option<Arc<Script>>; 4]; 2]>;

/// What a tick reads of a node, apart from the rest ([`Node`]): 32 bytes, two nodes to a
/// cache line, so that a tick over a large tree walks a compact array rather than records of
/// a few hundred bytes.
pub(crate) struct Hot {
    pub behavior: Option<Box<dyn Behavior>>,
    /// The node's children: `Core::kids[first..first + count]`.
    pub first: u32,
    pub count: u32,
    /// Its ports: `Core::ports[ports..ports + n_ports]` (here rather than in the node's
    /// record, so that a port read touches no more than this and the port).
    pub ports: u32,
    pub n_ports: u16,
    pub status: NodeStatus,
    /// [`SCRIPTED`], [`RESETS_CHILD`].
    pub flags: u8,
}

/// The node has a pre or post script: most have none, and skip both checks.
pub(crate) const SCRIPTED: u8 = 1;
/// A decorator or SubTree: its completed child is reset once it has stored its own status.
pub(crate) const RESETS_CHILD: u8 = 2;

/// One node of an instantiated tree: what a tick does not read, or reads only for ports and
/// scripts.
pub(crate) struct Node {
    pub uid: u32,
    /// Its path: `Core::paths[path.0..path.0 + path.1]` (one string for all the tree's paths:
    /// a `String` each was an allocation per node).
    pub path: (u32, u32),
    /// Its name and type: `Core::names[name]`, `Core::names[type_id]`. A tree holds each
    /// type's name once (shared with the manifest), and a node without a `name` of its own
    /// (most) has its type's: no allocation, and no reference count touched, per node.
    pub name: u32,
    pub type_id: u32,
    pub kind: NodeKind,
    pub bb: BbId,
    /// `[pre, post]`, when the node has any.
    pub scripts: Option<Scripts>,
}

type Observer = Box<dyn FnMut(&Event<'_>) + Send>;

/// Everything the engine mutates while ticking.
pub(crate) struct Core {
    pub nodes: Vec<Node>,
    /// Beside `nodes`, index for index.
    pub hot: Vec<Hot>,
    /// Every node's children, node after node ([`Hot::first`]).
    pub kids: Vec<u32>,
    /// Every node's path, node after node ([`Node::path`]).
    pub paths: String,
    /// The nodes' names and types ([`Node::name`]).
    pub names: Vec<Arc<str>>,
    /// Every node's ports, node after node.
    pub ports: Vec<Port>,
    /// Every port's text, port after port ([`Port::raw`]).
    pub texts: String,
    pub bbs: SharedBlackboards,
    pub wake_up: bool,
    pub observers: Vec<Observer>,
    /// Armed timers: node and deadline, on `clock`.
    pub timers: Vec<(usize, Duration)>,
    pub clock: Arc<dyn Clock>,
    pub hooks: Option<Arc<dyn TickHooks>>,
    /// Whether there are observers or hooks: without, a node with no scripts takes
    /// [`Core::execute_tick`]'s short path.
    pub instrumented: bool,
    /// `clock`'s time when the tree was created (or given this clock).
    pub start: Duration,
}

impl Core {
    /// Node `idx`'s uid and path, and the observers to tell about it.
    fn for_event(&mut self, idx: usize) -> (u32, &str, &mut [Observer]) {
        let n = &self.nodes[idx];
        (n.uid, span_text(&self.paths, n.path), &mut self.observers)
    }

    /// Node `idx`'s children's indices.
    pub fn children(&self, idx: usize) -> &[u32] {
        let h = &self.hot[idx];
        self.kids
            .get(h.first as usize..(h.first + h.count) as usize)
            .unwrap_or(&[])
    }

    /// Node `idx`'s ports.
    pub fn ports(&self, idx: usize) -> &[Port] {
        let h = &self.hot[idx];
        let (p, l) = (h.ports as usize, h.n_ports as usize);
        self.ports.get(p..p + l).unwrap_or(&[])
    }

    /// Node `idx`'s name.
    pub fn name(&self, idx: usize) -> &str {
        self.names
            .get(self.nodes[idx].name as usize)
            .map_or("", |n| n)
    }

    /// Node `idx`'s type (for a SubTree, the tree it instantiates).
    pub fn type_id(&self, idx: usize) -> &str {
        self.names
            .get(self.nodes[idx].type_id as usize)
            .map_or("", |n| n)
    }

    /// Node `idx`'s path.
    pub fn path(&self, idx: usize) -> &str {
        span_text(&self.paths, self.nodes[idx].path)
    }

    /// Node `idx`'s script `which` of `side` (0: pre, 1: post), if it has one.
    fn script(&self, idx: usize, side: usize, which: usize) -> Option<Arc<Script>> {
        self.nodes[idx].scripts.as_ref()?[side][which].clone()
    }

    #[inline]
    pub fn set_status(&mut self, idx: usize, status: NodeStatus) {
        let h = &mut self.hot[idx];
        let prev = h.status;
        if prev == status {
            return;
        }
        h.status = status;
        if !self.observers.is_empty() {
            self.status_event(idx, prev, status);
        }
    }

    // Out of line, so that the status store above inlines into every tick.
    #[cold]
    #[inline(never)]
    fn status_event(&mut self, idx: usize, prev: NodeStatus, status: NodeStatus) {
        let (uid, path, observers) = self.for_event(idx);
        let ev = Event::Status {
            uid,
            path,
            prev,
            status,
        };
        observers.iter_mut().for_each(|o| o(&ev));
    }

    fn note(&mut self, idx: usize, text: &str) {
        let (uid, path, observers) = self.for_event(idx);
        let ev = Event::Note { uid, path, text };
        observers.iter_mut().for_each(|o| o(&ev));
    }

    fn run_script(&mut self, idx: usize, which: Arc<Script>) -> Result<Option<Value>, TickError> {
        let bb = self.nodes[idx].bb;
        which
            .eval(&mut self.bbs.lock(), bb)
            .map_err(|e| self.node_error(idx, &e.0))
    }

    #[cold]
    pub fn node_error(&self, idx: usize, msg: &str) -> TickError {
        // BehaviorTree.CPP names the node by its full path (`Script::3`, `sub1/goal`).
        TickError(format!(
            "Exception in node '{}' [{}]: {msg}",
            self.path(idx),
            self.type_id(idx)
        ))
    }

    #[inline(never)]
    fn check_pre(&mut self, idx: usize) -> Result<Option<NodeStatus>, TickError> {
        for which in 0..4 {
            let Some(script) = self.script(idx, 0, which) else {
                continue;
            };
            let status = self.hot[idx].status;
            let bb = self.nodes[idx].bb;
            let eval = |core: &mut Core| {
                script
                    .eval_bool(&mut core.bbs.lock(), bb)
                    .map_err(|e| core.node_error(idx, &e.0))
            };
            if status == NodeStatus::Idle || status == NodeStatus::Skipped {
                if eval(self)? {
                    match which {
                        PRE_FAILURE_IF => return Ok(Some(NodeStatus::Failure)),
                        PRE_SUCCESS_IF => return Ok(Some(NodeStatus::Success)),
                        PRE_SKIP_IF => return Ok(Some(NodeStatus::Skipped)),
                        _ => {}
                    }
                } else if which == PRE_WHILE {
                    return Ok(Some(NodeStatus::Skipped));
                }
            } else if status == NodeStatus::Running && which == PRE_WHILE && !eval(self)? {
                self.halt_node(idx)?;
                return Ok(Some(NodeStatus::Skipped));
            }
        }
        Ok(None)
    }

    #[inline(never)]
    fn check_post(&mut self, idx: usize, status: NodeStatus) -> Result<(), TickError> {
        let which = match status {
            NodeStatus::Success => Some(POST_ON_SUCCESS),
            NodeStatus::Failure => Some(POST_ON_FAILURE),
            _ => None,
        };
        for w in which.into_iter().chain([POST_POST]) {
            if let Some(s) = self.script(idx, 1, w) {
                self.run_script(idx, s)?;
            }
        }
        Ok(())
    }

    #[cold]
    #[inline(never)]
    fn ticked_event(&mut self, idx: usize, status: NodeStatus) {
        let (uid, path, observers) = self.for_event(idx);
        let ev = Event::Ticked { uid, path, status };
        observers.iter_mut().for_each(|o| o(&ev));
    }

    /// The injected pre-tick callback (Groot2): a completed status replaces the tick. Out of
    /// line: without hooks, the tick path pays one test.
    #[cold]
    #[inline(never)]
    fn pre_hook(&self, idx: usize) -> Option<NodeStatus> {
        let h = self.hooks.as_ref()?;
        if self.hot[idx].status.is_completed() {
            return None;
        }
        h.pre_tick(self.nodes[idx].uid).filter(|s| s.is_completed())
    }

    #[cold]
    #[inline(never)]
    fn post_hook(&self, idx: usize, status: NodeStatus) -> NodeStatus {
        match &self.hooks {
            Some(h) => h
                .post_tick(self.nodes[idx].uid, status)
                .filter(|s| s.is_completed())
                .unwrap_or(status),
            None => status,
        }
    }

    /// `executeTick`: pre-conditions, the node's logic, post-conditions, and the stored status.
    // Inlined into the controls' loops: one call per child (the child's own logic) instead of
    // two.
    #[inline(always)]
    pub fn execute_tick(&mut self, idx: usize) -> Result<NodeStatus, TickError> {
        // One read of the node's hot record for the whole tick: the children's range travels
        // in the `Ctx`, so the node's logic does not read it again per child.
        let h = &mut self.hot[idx];
        let (flags, first, count) = (h.flags, h.first, h.count);
        if flags & SCRIPTED != 0 || self.instrumented {
            return self.execute_tick_full(idx);
        }
        // Most nodes: no scripts, no observers, no hooks.
        let Some(mut b) = h.behavior.take() else {
            return Err(self.node_error(idx, "re-entrant tick"));
        };
        let r = b.tick(&mut Ctx {
            core: self,
            node: idx,
            first: first as usize,
            count: count as usize,
        });
        let h = &mut self.hot[idx];
        h.behavior = Some(b);
        let s = r?;
        match s {
            NodeStatus::Idle => return Err(self.node_error(idx, "a node must not return IDLE")),
            NodeStatus::Skipped => {}
            s => h.status = s,
        }
        if flags & RESETS_CHILD != 0 {
            self.reset_completed_child(first, count);
        }
        Ok(s)
    }

    /// As BehaviorTree.CPP's DecoratorNode::executeTick: a completed child is reset once the
    /// decorator has stored its own status.
    fn reset_completed_child(&mut self, first: u32, count: u32) {
        if count > 0
            && let Some(&child) = self.kids.get(first as usize)
            && self.hot[child as usize].status.is_completed()
        {
            self.set_status(child as usize, NodeStatus::Idle);
        }
    }

    /// [`Core::execute_tick`] with scripts, observers or hooks.
    #[inline(never)]
    fn execute_tick_full(&mut self, idx: usize) -> Result<NodeStatus, TickError> {
        let h = &self.hot[idx];
        let (flags, first, count) = (h.flags, h.first, h.count);
        let pre = if flags & SCRIPTED != 0 {
            self.check_pre(idx)?
        } else {
            None
        };
        let pre = match pre {
            None if self.hooks.is_some() => self.pre_hook(idx),
            p => p,
        };
        let mut new_status = match pre {
            Some(s) => s,
            None => {
                let Some(mut b) = self.hot[idx].behavior.take() else {
                    return Err(self.node_error(idx, "re-entrant tick"));
                };
                let r = b.tick(&mut Ctx {
                    core: self,
                    node: idx,
                    first: first as usize,
                    count: count as usize,
                });
                self.hot[idx].behavior = Some(b);
                let s = r?;
                if s == NodeStatus::Idle {
                    return Err(self.node_error(idx, "a node must not return IDLE"));
                }
                if !self.observers.is_empty() {
                    self.ticked_event(idx, s);
                }
                s
            }
        };
        if flags & SCRIPTED != 0 && new_status.is_completed() {
            self.check_post(idx, new_status)?;
        }
        if self.hooks.is_some() {
            new_status = self.post_hook(idx, new_status);
        }
        if new_status != NodeStatus::Skipped {
            self.set_status(idx, new_status);
        }
        if flags & RESETS_CHILD != 0 {
            self.reset_completed_child(first, count);
        }
        Ok(new_status)
    }

    /// The `Ctx` of node `idx`, outside a tick (halts, timers).
    fn ctx(&mut self, idx: usize) -> Ctx<'_> {
        let h = &self.hot[idx];
        let (first, count) = (h.first as usize, h.count as usize);
        Ctx {
            core: self,
            node: idx,
            first,
            count,
        }
    }

    /// `haltNode`: the node's halt logic, its status reset, then `_onHalted`.
    #[inline(never)]
    pub fn halt_node(&mut self, idx: usize) -> Result<(), TickError> {
        if let Some(mut b) = self.hot[idx].behavior.take() {
            let r = b.halt(&mut self.ctx(idx));
            self.hot[idx].behavior = Some(b);
            r?;
        }
        self.timers.retain(|(n, _)| *n != idx);
        self.set_status(idx, NodeStatus::Idle);
        if let Some(s) = self.script(idx, 1, POST_ON_HALTED) {
            self.run_script(idx, s)?;
        }
        Ok(())
    }

    /// A parent halting a child: halt it if it runs, then reset it.
    #[inline]
    pub fn halt_child(&mut self, child: usize) -> Result<(), TickError> {
        if self.hot[child].status == NodeStatus::Running {
            self.halt_node(child)?;
        }
        self.set_status(child, NodeStatus::Idle);
        Ok(())
    }
}

/// What a node's logic sees: its children, its ports, the blackboard, the wake-up flag.
pub struct Ctx<'a> {
    pub(crate) core: &'a mut Core,
    pub(crate) node: usize,
    /// The node's children: `core.kids[first..first + count]`.
    pub(crate) first: usize,
    pub(crate) count: usize,
}

impl Ctx<'_> {
    /// This node's stored status.
    pub fn status(&self) -> NodeStatus {
        self.core.hot[self.node].status
    }
    /// Changes this node's stored status (for example to RUNNING before ticking children).
    pub fn set_status(&mut self, s: NodeStatus) {
        self.core.set_status(self.node, s);
    }
    /// This node's uid (creation order, from 1): a stable identity for the node instance.
    pub fn uid(&self) -> u32 {
        self.core.nodes[self.node].uid
    }
    /// The node index of child `i`.
    ///
    /// # Panics
    /// If the node has no child `i`, as indexing a slice does.
    #[inline]
    fn child(&self, i: usize) -> usize {
        assert!(
            i < self.count,
            "child {i} of a node with {} children",
            self.count
        );
        self.core.kids[self.first + i] as usize
    }
    /// The uid of child `i`.
    pub fn child_uid(&self, i: usize) -> u32 {
        self.core.nodes[self.child(i)].uid
    }
    /// The kind of child `i`.
    pub fn child_kind(&self, i: usize) -> NodeKind {
        self.core.nodes[self.child(i)].kind
    }
    /// This node's name.
    pub fn name(&self) -> &str {
        self.core.name(self.node)
    }
    /// Number of children.
    #[inline]
    pub fn child_count(&self) -> usize {
        self.count
    }
    /// Status of child `i`.
    #[inline]
    pub fn child_status(&self, i: usize) -> NodeStatus {
        self.core.hot[self.child(i)].status
    }
    /// Executes child `i` once.
    // Inlined into each control's loop: each gets a call site of its own for its children's
    // logic, which the branch predictor tells apart.
    #[inline(always)]
    pub fn tick_child(&mut self, i: usize) -> Result<NodeStatus, TickError> {
        let c = self.child(i);
        self.core.execute_tick(c)
    }
    /// Halts child `i` if it runs, then resets it to IDLE.
    #[inline]
    pub fn halt_child(&mut self, i: usize) -> Result<(), TickError> {
        let c = self.child(i);
        self.core.halt_child(c)
    }
    /// Halts and resets every child, in order.
    pub fn reset_children(&mut self) -> Result<(), TickError> {
        let (first, end) = (self.first, self.first + self.count);
        let core = &mut *self.core;
        // Children that are not running are only reset: without observers, a store each,
        // without the halt's checks. The first running child (or any child, with observers)
        // goes the long way, and so do those after it, in order.
        let mut i = first;
        if !core.instrumented {
            for &c in &core.kids[first..end] {
                let h = &mut core.hot[c as usize];
                if h.status == NodeStatus::Running {
                    break;
                }
                h.status = NodeStatus::Idle;
                i += 1;
            }
        }
        for i in i..end {
            let c = self.core.kids[i] as usize;
            self.core.halt_child(c)?;
        }
        Ok(())
    }
    /// Sets the tree's wake-up flag: tick me again right away.
    pub fn wake_up(&mut self) {
        self.core.wake_up = true;
    }
    /// An error attributed to this node.
    pub fn error(&self, msg: &str) -> TickError {
        self.core.node_error(self.node, msg)
    }
    /// Emits a note event for this node.
    pub fn note(&mut self, text: &str) {
        self.core.note(self.node, text);
    }
    /// Time since the tree was created, on the tree's [`Clock`].
    pub fn now(&self) -> Duration {
        self.core.clock.now().saturating_sub(self.core.start)
    }
    /// Arms this node's timer: the wake-up flag is set once `after` has passed on the tree's
    /// [`Clock`].
    pub fn arm_timer(&mut self, after: Duration) {
        let at = self.core.clock.now().saturating_add(after);
        let me = self.node;
        self.core.timers.retain(|(n, _)| *n != me);
        self.core.timers.push((me, at));
    }
    /// Cancels this node's timer.
    pub fn cancel_timer(&mut self) {
        let me = self.node;
        self.core.timers.retain(|(n, _)| *n != me);
    }
    /// Whether this node's timer has fired (and is no longer armed).
    pub fn timer_fired(&mut self) -> bool {
        let me = self.node;
        let now = self.core.clock.now();
        let pending = self.core.timers.iter().any(|(n, at)| *n == me && *at > now);
        if !pending {
            self.core.timers.retain(|(n, _)| *n != me);
        }
        !pending
    }

    /// This node's port `name`, and its blackboard.
    // Inlined: with the port's name a constant at the call, the name compare folds.
    #[inline(always)]
    fn port(&self, name: &str) -> Option<(&Port, BbId)> {
        let h = &self.core.hot[self.node];
        let (p, l) = (h.ports as usize, h.n_ports as usize);
        let port = self
            .core
            .ports
            .get(p..p + l)?
            .iter()
            .find(|p| p.decl.name.len() == name.len() && p.decl.name == name)?;
        Some((port, port.bb as BbId))
    }

    /// A port's text, and the blackboard key it names, if any.
    #[inline(always)]
    fn port_text<'p>(&'p self, port: &'p Port) -> (&'p str, Option<&'p str>) {
        let raw = port.raw(&self.core.texts);
        (raw, port.key.and_then(|k| k.resolve(&port.decl.name, raw)))
    }

    /// The raw attribute text of a port (or its default).
    pub fn raw_port(&self, name: &str) -> Option<&str> {
        let (port, _) = self.port(name)?;
        Some(port.raw(&self.core.texts))
    }

    /// The blackboard key a port points to, if it is written `{key}` or `{=}`.
    pub fn port_key(&self, name: &str) -> Option<String> {
        let (port, _) = self.port(name)?;
        self.port_text(port).1.map(str::to_owned)
    }

    /// The value of entry `key` as `port` reads it from `bb`, through the port's
    /// [`EntryCache`] (`key` is asked for only when that cannot answer).
    #[inline]
    fn cached_value<'k>(
        &self,
        port: &Port,
        bb: BbId,
        key: impl FnOnce() -> &'k str,
    ) -> Option<Value> {
        if port.seen.get() == self.core.bbs.writes() {
            // No lock that could write was taken since the last read: its value stands.
            let v = port.value.take();
            let out = v.clone();
            port.value.set(v);
            return out;
        }
        let bbs = self.core.bbs.read();
        // Counted under the lock, where no writer can change it.
        let writes = self.core.bbs.writes();
        let v = bbs
            .get_cached(bb, key, &port.cache)
            .and_then(|e| e.value.clone());
        port.seen.set(writes);
        port.value.set(v.clone());
        v
    }

    /// Reads an input port: a literal is parsed as the port's type, a `{key}` is read from the
    /// blackboard (and converted). `Ok(None)`: the entry does not exist or holds no value.
    pub fn input(&self, name: &str) -> Result<Option<Value>, TickError> {
        let Some((port, bb)) = self.port(name) else {
            return Err(self.error(&format!("port [{name}] is not declared")));
        };
        let decl = &port.decl;
        match port.key {
            Some(_) => match self.cached_value(port, bb, || self.port_text(port).1.unwrap_or("")) {
                None => Ok(None),
                Some(v) => v
                    .convert_to(decl.ty)
                    .map(Some)
                    .map_err(|m| self.error(&format!("port [{name}]: {m}"))),
            },
            None => parse_as(decl.ty, port.raw(&self.core.texts))
                .map(Some)
                .map_err(|m| self.error(&format!("port [{name}]: {m}"))),
        }
    }

    /// The value of the blackboard entry whose *name* port `name` gives, as BehaviorTree.CPP's
    /// `getInput<std::string>(port)` followed by `getEntry(name)`: for a literal port
    /// (`key="door_open"`) the entry `door_open`, for `key="{k}"` the entry named by the text
    /// in `k`. `Ok(None)`: the entry does not exist or holds no value; with `{k}`, a `k` that
    /// does not exist or holds no value is an error, as `getInput`'s. The lookup of a literal
    /// name is remembered until an entry is created or removed.
    ///
    /// ```
    /// use bt_core::{Behavior, Ctx, Factory, NodeKind, NodeManifest, NodeStatus, PortDecl};
    /// use bt_core::{PortType, TickError, TickMode, Value};
    /// #[derive(Default)]
    /// struct IsSet;
    /// impl Behavior for IsSet {
    ///     fn tick(&mut self, ctx: &mut Ctx<'_>) -> Result<NodeStatus, TickError> {
    ///         Ok(match ctx.named_entry("entry")? {
    ///             Some(Value::Int(1)) => NodeStatus::Success,
    ///             _ => NodeStatus::Failure,
    ///         })
    ///     }
    /// }
    /// let mut f = Factory::new();
    /// f.register(NodeManifest::simple::<IsSet>(
    ///     "IsSet",
    ///     NodeKind::Condition,
    ///     vec![PortDecl::input("entry", PortType::String, None, "the entry's name")],
    /// ));
    /// f.load_text(r#"<root BTCPP_format="4"><BehaviorTree ID="M">
    ///   <IsSet entry="armed"/></BehaviorTree></root>"#)?;
    /// let mut tree = f.create_tree(None)?;
    /// assert_eq!(tree.tick(TickMode::ExactlyOnce)?, NodeStatus::Failure);
    /// tree.blackboards().set(0, "armed", Value::Int(1))?;
    /// assert_eq!(tree.tick(TickMode::ExactlyOnce)?, NodeStatus::Success);
    /// # Ok::<(), Box<dyn std::error::Error>>(())
    /// ```
    #[inline]
    pub fn named_entry(&self, name: &str) -> Result<Option<Value>, TickError> {
        let Some((port, bb)) = self.port(name) else {
            return Err(self.error(&format!("port [{name}] is not declared")));
        };
        match port.key {
            None => Ok(self.cached_value(port, bb, || port.raw(&self.core.texts))),
            Some(_) => self.entry_named_in(name),
        }
    }

    /// [`Ctx::named_entry`] for a port written `{k}`: the entry named by the text in `k`.
    #[inline(never)]
    fn entry_named_in(&self, name: &str) -> Result<Option<Value>, TickError> {
        let entry = self.require(name)?.to_text();
        let (bbs, bb) = self.blackboard();
        Ok(bbs.get(bb, &entry).and_then(|e| e.value.clone()))
    }

    /// Reads an input that must be present.
    pub fn require(&self, name: &str) -> Result<Value, TickError> {
        self.input(name)?
            .ok_or_else(|| self.error(&format!("missing input [{name}]")))
    }

    /// Writes an output port (it must point to the blackboard).
    pub fn output(&mut self, name: &str, value: Value) -> Result<(), TickError> {
        let Some(key) = self.port_key(name) else {
            return Err(self.error(&format!("output port [{name}] is not a blackboard entry")));
        };
        self.bb_set(&key, value)
    }

    /// Writes a blackboard entry, as seen from this node.
    pub fn bb_set(&mut self, key: &str, value: Value) -> Result<(), TickError> {
        let bb = self.core.nodes[self.node].bb;
        let r = self.core.bbs.lock().set(bb, key, value);
        r.map_err(|m| self.core.node_error(self.node, &m))
    }

    /// The blackboards, locked, and this node's blackboard id. Drop the guard before ticking
    /// a child: the borrow checker insists, since ticking needs `&mut self`.
    pub fn blackboard(&self) -> (BlackboardGuard<'_>, BbId) {
        (self.core.bbs.lock(), self.core.nodes[self.node].bb)
    }

    /// The blackboards locked for reading, and this node's blackboard id: unlike
    /// [`Ctx::blackboard`], this leaves the values the tree's ports remember valid.
    pub fn read_blackboard(&self) -> (ReadGuard<'_>, BbId) {
        (self.core.bbs.read(), self.core.nodes[self.node].bb)
    }
}

/// `{key}` → `key`, `{=}` → the port name; anything else is a literal.
pub fn blackboard_key<'a>(port: &'a str, raw: &'a str) -> Option<&'a str> {
    key_span(raw)?.resolve(port, raw)
}

/// Where a port's blackboard key is, as [`blackboard_key`] finds it: the port's own name
/// (`{=}`), or a range of the raw text (`{key}`). A node keeps this rather than a copy of the
/// key: one allocation less per port.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum KeySpan {
    PortName,
    Range(u32, u32),
}

impl KeySpan {
    /// The key, given the port's name and raw text.
    pub(crate) fn resolve<'a>(self, port: &'a str, raw: &'a str) -> Option<&'a str> {
        match self {
            KeySpan::PortName => Some(port),
            KeySpan::Range(s, l) => raw.get(s as usize..(s as usize + l as usize)),
        }
    }
}

/// The key span of a port's raw text (see [`blackboard_key`]).
pub(crate) fn key_span(raw: &str) -> Option<KeySpan> {
    // By bytes rather than `trim_matches`: this runs on every port read.
    let b = raw.as_bytes();
    let (mut s, mut e) = (0, b.len());
    while s < e && b[s] == b' ' {
        s += 1;
    }
    while e > s && b[e - 1] == b' ' {
        e -= 1;
    }
    let t = &b[s..e];
    if t == b"{=}" || t == b"=" {
        return Some(KeySpan::PortName);
    }
    if t.len() >= 3 && t[0] == b'{' && t[t.len() - 1] == b'}' {
        // Raw texts are attribute values, at most 1 MiB: the range fits in u32.
        return Some(KeySpan::Range((s + 1) as u32, (t.len() - 2) as u32));
    }
    None
}

/// A read-only view of one node.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NodeInfo<'a> {
    /// Creation-order id, from 1.
    pub uid: u32,
    /// Path, as `bt-trace` prints it.
    pub path: &'a str,
    /// The `name` attribute, or the type ID.
    pub name: &'a str,
    /// The node type (for a SubTree, the referenced tree's ID).
    pub type_id: &'a str,
    /// Stored status.
    pub status: NodeStatus,
}

/// How one tick executes the root.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TickMode {
    /// Exactly one root execution.
    ExactlyOnce,
    /// Execute again while the root is RUNNING and the wake-up flag is set.
    Once,
}

/// An instantiated behaviour tree.
pub struct Tree {
    pub(crate) core: Core,
    pub(crate) root: usize,
}

impl Tree {
    /// Subscribes to status changes and other events.
    pub fn observe(&mut self, f: impl FnMut(&Event<'_>) + Send + 'static) {
        self.core.observers.push(Box::new(f));
        self.core.instrumented = true;
    }

    /// Ticks the root once (or, in [`TickMode::Once`], again while it runs and was woken).
    /// A completed root is reset to IDLE; a SKIPPED root is not.
    pub fn tick(&mut self, mode: TickMode) -> Result<NodeStatus, TickError> {
        let mut status = self.core.execute_tick(self.root)?;
        while mode == TickMode::Once && status == NodeStatus::Running && self.take_wake_up() {
            status = self.core.execute_tick(self.root)?;
        }
        if status.is_completed() {
            self.core.set_status(self.root, NodeStatus::Idle);
        }
        Ok(status)
    }

    /// Reads and clears the wake-up flag.
    pub fn take_wake_up(&mut self) -> bool {
        std::mem::take(&mut self.core.wake_up)
    }

    /// The earliest armed timer, as a wall-clock instant: exact on the wall clock; on another
    /// clock, when the deadline would pass if that clock ran at real speed from now.
    pub fn next_timer(&self) -> Option<Instant> {
        let left = self.next_deadline()?.saturating_sub(self.core.clock.now());
        Some(Instant::now() + left)
    }

    /// The earliest armed timer's deadline, on the tree's clock ([`Tree::clock`]).
    pub fn next_deadline(&self) -> Option<Duration> {
        self.core.timers.iter().map(|(_, t)| *t).min()
    }

    /// Installs (or, with `None`, removes) the callbacks around every node's tick.
    pub fn set_hooks(&mut self, hooks: Option<Arc<dyn TickHooks>>) {
        self.core.hooks = hooks;
        self.core.instrumented = self.core.hooks.is_some() || !self.core.observers.is_empty();
    }

    /// The clock the tree's timers read.
    pub fn clock(&self) -> Arc<dyn Clock> {
        self.core.clock.clone()
    }

    /// Gives the tree another clock. Armed timers keep the time they have left, and
    /// [`Ctx::now`] counts from this moment's time on the new clock minus the time the tree
    /// has already run. Attach loggers after this, so that their timestamps read it too.
    pub fn set_clock(&mut self, clock: Arc<dyn Clock>) {
        let (old, new) = (self.core.clock.now(), clock.now());
        for (_, t) in &mut self.core.timers {
            *t = new.saturating_add(t.saturating_sub(old));
        }
        let ran = old.saturating_sub(self.core.start);
        self.core.start = new.saturating_sub(ran);
        self.core.clock = clock;
    }

    /// Runs the expired timers (a `Timeout` halts its child at its deadline here) and sets
    /// the wake-up flag if any had expired. Returns the flag. Call it while the tree sleeps
    /// between ticks, at [`Tree::next_timer`], as BehaviorTree.CPP's timer threads would.
    pub fn poll_timers(&mut self) -> Result<bool, TickError> {
        let now = self.core.clock.now();
        while let Some(i) = self.core.timers.iter().position(|(_, t)| *t <= now) {
            let (node, _) = self.core.timers.swap_remove(i);
            self.core.wake_up = true;
            if let Some(mut b) = self.core.hot[node].behavior.take() {
                let r = b.on_timer(&mut self.core.ctx(node));
                self.core.hot[node].behavior = Some(b);
                r?;
            }
        }
        Ok(self.core.wake_up)
    }

    /// Halts the whole tree: the root, then every node once more in uid order, then resets
    /// the root.
    pub fn halt_tree(&mut self) -> Result<(), TickError> {
        self.core.halt_node(self.root)?;
        for i in 0..self.core.nodes.len() {
            self.core.halt_node(i)?;
        }
        self.core.set_status(self.root, NodeStatus::Idle);
        Ok(())
    }

    /// The blackboards, locked for as long as the guard lives.
    pub fn blackboards(&self) -> BlackboardGuard<'_> {
        self.core.bbs.lock()
    }

    /// The blackboards, locked for reading ([`SharedBlackboards::read`]).
    pub fn read_blackboards(&self) -> ReadGuard<'_> {
        self.core.bbs.read()
    }

    /// A handle another thread can use to read (or write) the blackboards while this tree
    /// ticks. The tree locks them only for single entry accesses, never for a whole tick.
    pub fn shared_blackboards(&self) -> SharedBlackboards {
        self.core.bbs.clone()
    }

    /// Number of nodes.
    pub fn node_count(&self) -> usize {
        self.core.nodes.len()
    }

    /// Every node, in uid order.
    pub fn nodes(&self) -> impl ExactSizeIterator<Item = NodeInfo<'_>> + '_ {
        self.core
            .nodes
            .iter()
            .zip(&self.core.hot)
            .enumerate()
            .map(|(i, (n, h))| NodeInfo {
                uid: n.uid,
                path: span_text(&self.core.paths, n.path),
                name: self.core.name(i),
                type_id: self.core.type_id(i),
                status: h.status,
            })
    }

    /// The root's stored status.
    pub fn root_status(&self) -> NodeStatus {
        self.core.hot[self.root].status
    }
}
