//! The paper's nodes: Non-Blocking and Blocking Action nodes for every task type, and the
//! SoT-Control nodes that remove their Action children's tasks.
//!
//! - **Non-Blocking** `<T>`: sets its task and returns SUCCESS in the same tick; FAILURE if the
//!   task cannot be set (bad parameters, unknown frame).
//! - **Blocking** `<TBlocking>`: sets its task; SUCCESS once the controller's ‖e‖ ≤ `threshold`,
//!   RUNNING before, FAILURE when it is not set or `timeout` seconds have passed since the
//!   tick that set it.
//! - Ticking a node again updates its task in place (its identity is the node's uid); it never
//!   duplicates it. A halted Action node keeps its task.
//! - **SoT-Control** nodes (`SoTSequence`, `SoTFallback`, `SoTParallel`,
//!   `SoTReactiveSequence`, `SoTReactiveFallback`) behave exactly like their twins and, just
//!   before returning SUCCESS or FAILURE, and when halted while RUNNING, remove the tasks of
//!   their direct children. Standard control nodes never remove tasks.

use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};

use bt_core::api::FromValue;
use bt_core::nodes::{BuildInfo, Builder, NodeManifest, builtins};
use bt_core::tree::blackboard_key;
use bt_core::{
    Behavior, Ctx, Factory, LoadError, NodeKind, NodeStatus, PortDecl, PortType, TickError,
};
use sot_core::RobotModel;
use sot_core::registry::{ParamType, ParamValue, Params, Registry, TaskTypeDecl};

use crate::diagnostics::fail;
use crate::spec::TaskSpec;
use crate::stack::SharedStack;

/// The BT-side clock (seconds), set by the runner before each tick.
#[derive(Debug, Default)]
pub struct BtClock(AtomicU64);

impl BtClock {
    /// A clock at 0 s.
    pub fn new() -> Arc<Self> {
        Arc::new(Self::default())
    }
    /// Sets the time.
    pub fn set(&self, t: f64) {
        self.0.store(t.to_bits(), Ordering::Relaxed);
    }
    /// Reads the time.
    pub fn now(&self) -> f64 {
        f64::from_bits(self.0.load(Ordering::Relaxed))
    }
}

/// The tree's timers read BT time: simulated time in lockstep, so that `<Sleep>`, `<Delay>`
/// and `<Timeout>` count simulated seconds however fast the simulation runs; wall time since
/// the start in threaded runs (the runner sets it before each tick).
impl bt_core::Clock for BtClock {
    fn now(&self) -> std::time::Duration {
        std::time::Duration::try_from_secs_f64(self.now()).unwrap_or_default()
    }
}

/// What the nodes share: the stack, the robot (to validate tasks when they are set), the clock,
/// and the task types.
#[derive(Clone)]
pub struct Bridge {
    /// The shared stack.
    pub stack: Arc<SharedStack>,
    /// The robot model.
    pub robot: Arc<dyn RobotModel>,
    /// BT time.
    pub clock: Arc<BtClock>,
    /// The task types that get nodes.
    pub registry: Arc<Registry>,
}

struct SotAction {
    ty: TaskTypeDecl,
    blocking: bool,
    bridge: Bridge,
    started: f64,
}

/// Reads the parameters of `ty` from the node's ports (literals or blackboard entries).
fn read_params(ctx: &Ctx<'_>, ty: &TaskTypeDecl) -> Result<Params, String> {
    let mut p = Params::default();
    for d in &ty.params {
        let text = match ctx.get::<String>(d.name) {
            Ok(Some(t)) => t,
            Ok(None) => {
                return Err(match ctx.raw_port(d.name) {
                    Some(raw) if blackboard_key(d.name, raw).is_some() => format!(
                        "port [{}]: the blackboard entry {raw} does not exist or holds no value",
                        d.name
                    ),
                    _ => format!("port [{}] has no value", d.name),
                });
            }
            Err(e) => return Err(e.0),
        };
        p.set(d.name, ParamValue::parse(d.ty, &text)?);
    }
    Ok(p)
}

impl Behavior for SotAction {
    fn tick(&mut self, ctx: &mut Ctx<'_>) -> Result<NodeStatus, TickError> {
        let gain = ctx.get::<f64>("gain")?.unwrap_or(self.ty.default_gain);
        if !(gain.is_finite() && gain >= 0.0) {
            return fail(ctx, &format!("port [gain]: {gain} is not a gain ≥ 0"));
        }
        let priority = ctx
            .get::<i64>("priority")?
            .unwrap_or(i64::from(self.ty.default_priority));
        let Some(priority) = u32::try_from(priority).ok().filter(|p| *p >= 1) else {
            return fail(
                ctx,
                &format!("port [priority]: {priority} is not a priority (1 is the highest)"),
            );
        };
        let uid = ctx.uid();
        // A parameter that cannot be read (a missing blackboard entry, a bad vector) means the
        // task cannot be set: FAILURE, as the paper's nodes do, with the reason recorded.
        let params = match read_params(ctx, &self.ty) {
            Ok(p) => p,
            Err(e) => return fail(ctx, &e),
        };
        let spec = match TaskSpec::new(&self.ty, params, gain) {
            Ok(s) => s,
            Err(e) => return fail(ctx, &e.to_string()),
        };
        if let Err(e) = spec.build(&*self.bridge.robot, ctx.name()) {
            return fail(ctx, &format!("{} task: {e}", self.ty.name));
        }
        let feedback = self.bridge.stack.set(uid, ctx.name(), priority, spec);
        if !self.blocking {
            return Ok(NodeStatus::Success);
        }
        let threshold = ctx.get::<f64>("threshold")?.unwrap_or(0.01);
        if threshold.is_nan() || threshold < 0.0 {
            return fail(ctx, &format!("port [threshold]: {threshold} is not ≥ 0"));
        }
        feedback.set_threshold(threshold);
        let now = self.bridge.clock.now();
        if ctx.status() == NodeStatus::Idle {
            self.started = now;
            return Ok(NodeStatus::Running);
        }
        if feedback.failed() {
            return fail(ctx, "the controller could not set the task");
        }
        let health = self.bridge.stack.robot_health();
        if !health.is_ok() {
            return fail(
                ctx,
                &format!("the robot is not available ({health}): zero velocity commanded"),
            );
        }
        let timeout = ctx.get::<f64>("timeout")?.unwrap_or(f64::INFINITY);
        if now - self.started > timeout {
            let e = feedback.error_norm().unwrap_or(f64::NAN);
            return fail(
                ctx,
                &format!("timed out after {timeout} s with ‖e‖ = {e:.4} > threshold {threshold}"),
            );
        }
        match feedback.error_norm() {
            Some(e) if e <= threshold => Ok(NodeStatus::Success),
            _ => Ok(NodeStatus::Running),
        }
    }
}

struct SotControl {
    inner: Box<dyn Behavior>,
    stack: Arc<SharedStack>,
}

impl SotControl {
    fn remove_children_tasks(&self, ctx: &Ctx<'_>) {
        for i in 0..ctx.child_count() {
            if matches!(ctx.child_kind(i), NodeKind::Action) {
                self.stack.remove(ctx.child_uid(i));
            }
        }
    }
}

impl Behavior for SotControl {
    fn tick(&mut self, ctx: &mut Ctx<'_>) -> Result<NodeStatus, TickError> {
        let st = self.inner.tick(ctx)?;
        if st.is_completed() {
            self.remove_children_tasks(ctx);
        }
        Ok(st)
    }
    fn halt(&mut self, ctx: &mut Ctx<'_>) -> Result<(), TickError> {
        if ctx.status() == NodeStatus::Running {
            self.remove_children_tasks(ctx);
        }
        self.inner.halt(ctx)
    }
}

/// `CheckFlag key="name"`: SUCCESS if the blackboard entry exists and is true (a number ≠ 0,
/// or `true`/`1`), FAILURE otherwise.
#[derive(Default)]
struct CheckFlag;

impl Behavior for CheckFlag {
    fn tick(&mut self, ctx: &mut Ctx<'_>) -> Result<NodeStatus, TickError> {
        let key = ctx.get::<String>("key")?.unwrap_or_default();
        let (bbs, bb) = ctx.blackboard();
        let v = bbs.get(bb, &key).and_then(|e| e.value.clone());
        drop(bbs);
        let on = v.is_some_and(|v| bool::from_value(&v).unwrap_or(false));
        Ok(if on {
            NodeStatus::Success
        } else {
            NodeStatus::Failure
        })
    }
}

fn port_type(t: ParamType) -> PortType {
    match t {
        ParamType::Number => PortType::Double,
        ParamType::Vector(_) | ParamType::Text => PortType::String,
    }
}

fn action_ports(ty: &TaskTypeDecl, blocking: bool) -> Vec<PortDecl> {
    let mut ports: Vec<PortDecl> = ty
        .params
        .iter()
        .map(|p| PortDecl::input(p.name, port_type(p.ty), p.default, p.description))
        .collect();
    ports.push(PortDecl::input(
        "priority",
        PortType::Int,
        Some(&ty.default_priority.to_string()),
        "priority level (1 = highest)",
    ));
    ports.push(PortDecl::input(
        "gain",
        PortType::Double,
        Some(&ty.default_gain.to_string()),
        "task gain Kp",
    ));
    if blocking {
        ports.push(PortDecl::input(
            "threshold",
            PortType::Double,
            Some("0.01"),
            "SUCCESS once the controller's ‖e‖ is at most this",
        ));
        ports.push(PortDecl::input(
            "timeout",
            PortType::Double,
            Some("30"),
            "FAILURE after this many seconds",
        ));
    }
    ports
}

/// Checks a node at tree creation, so that a bad tree fails when it is created, naming the
/// node and the attribute: required parameters present, literal values parsed, and, when
/// every parameter is a literal, the task built for the robot (a zero normal or an unknown
/// frame is then a creation error).
fn check_node(
    ty: &TaskTypeDecl,
    info: &BuildInfo<'_>,
    robot: &dyn RobotModel,
) -> Result<(), String> {
    let mut params = Params::default();
    let mut all_literal = true;
    for d in &ty.params {
        let Some(raw) = info.raw(d.name) else {
            return Err(format!(
                "node '{}' misses the required attribute `{}`",
                info.name, d.name
            ));
        };
        if blackboard_key(d.name, raw).is_some() {
            all_literal = false;
            continue;
        }
        let v = ParamValue::parse(d.ty, raw)
            .map_err(|e| format!("node '{}' attribute `{}`: {e}", info.name, d.name))?;
        params.set(d.name, v);
    }
    let gain = match info.raw("gain") {
        Some(raw) if blackboard_key("gain", raw).is_none() => {
            raw.trim().parse::<f64>().map_err(|_| {
                format!(
                    "node '{}' attribute `gain`: `{}` is not a number",
                    info.name,
                    sot_core::clip(raw, 80)
                )
            })?
        }
        _ => {
            all_literal = false;
            ty.default_gain
        }
    };
    for (port, min, what) in [
        ("priority", 1.0, "a priority (an integer, 1 is the highest)"),
        ("threshold", 0.0, "a threshold ≥ 0"),
        ("timeout", 0.0, "a timeout ≥ 0 s"),
    ] {
        if let Some(raw) = info.raw(port)
            && blackboard_key(port, raw).is_none()
        {
            let v = raw.trim().parse::<f64>().ok();
            let integer = port != "priority" || v.is_some_and(|v| v.fract() == 0.0);
            if !v.is_some_and(|v| v >= min && !v.is_nan() && integer) {
                return Err(format!(
                    "node '{}' attribute `{port}`: `{}` is not {what}",
                    info.name,
                    sot_core::clip(raw, 80)
                ));
            }
        }
    }
    if !(gain.is_finite() && gain >= 0.0) {
        return Err(format!(
            "node '{}' attribute `gain`: {gain} is not a gain ≥ 0",
            info.name
        ));
    }
    if all_literal {
        let spec =
            TaskSpec::new(ty, params, gain).map_err(|e| format!("node '{}': {e}", info.name))?;
        spec.build(robot, info.name)
            .map_err(|e| format!("node '{}' ({} task): {e}", info.name, ty.name))?;
    }
    Ok(())
}

/// Registers the SoT nodes of every task type, the SoT-Control nodes and `CheckFlag`.
pub fn register(factory: &mut Factory, bridge: &Bridge) -> Result<(), LoadError> {
    for ty in bridge.registry.task_types() {
        for blocking in [false, true] {
            let id = if blocking {
                format!("{}Blocking", ty.name)
            } else {
                ty.name.to_owned()
            };
            let bridge = bridge.clone();
            let decl = ty.clone();
            let builder: Builder = Box::new(move |info| {
                check_node(&decl, info, &*bridge.robot)?;
                Ok(Box::new(SotAction {
                    ty: decl.clone(),
                    blocking,
                    bridge: bridge.clone(),
                    started: 0.0,
                }))
            });
            factory.register(NodeManifest {
                id,
                kind: NodeKind::Action,
                ports: action_ports(ty, blocking),
                builder,
            })?;
        }
    }
    let mut twins: Vec<NodeManifest> = builtins();
    for (sot, twin) in [
        ("SoTSequence", "Sequence"),
        ("SoTFallback", "Fallback"),
        ("SoTParallel", "Parallel"),
        ("SoTReactiveSequence", "ReactiveSequence"),
        ("SoTReactiveFallback", "ReactiveFallback"),
    ] {
        let i = twins
            .iter()
            .position(|m| m.id == twin)
            .ok_or_else(|| LoadError {
                message: format!("built-in {twin} is missing"),
            })?;
        let m = twins.swap_remove(i);
        let inner = m.builder;
        let stack = bridge.stack.clone();
        factory.register(NodeManifest {
            id: sot.into(),
            kind: NodeKind::Control,
            ports: m.ports,
            builder: Box::new(move |info| {
                Ok(Box::new(SotControl {
                    inner: inner(info)?,
                    stack: stack.clone(),
                }))
            }),
        })?;
    }
    factory.register(NodeManifest::simple::<CheckFlag>(
        "CheckFlag",
        NodeKind::Condition,
        vec![PortDecl::input(
            "key",
            PortType::String,
            None,
            "blackboard entry name",
        )],
    ))?;
    Ok(())
}
