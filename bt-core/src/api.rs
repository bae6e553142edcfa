//! The Rust side of user nodes: typed port values, stateful actions, and registration helpers
//! for closures.
//!
//! ```
//! use bt_core::{Factory, NodeStatus, PortDecl, PortType, TickMode, Value};
//! use bt_core::api::{FromValue, StatefulAction};
//!
//! // A synchronous action from a closure, with a typed input port.
//! let mut f = Factory::new();
//! f.register_simple_action(
//!     "SayHello",
//!     vec![PortDecl::input("times", PortType::Int, Some("1"), "how often")],
//!     |ctx| {
//!         let n: i64 = ctx.get("times")?.unwrap_or(1);
//!         ctx.bb_set("said", Value::Int(n))?;
//!         Ok(NodeStatus::Success)
//!     },
//! ).unwrap();
//!
//! // A stateful action: RUNNING for three ticks.
//! #[derive(Default)]
//! struct Wait3(u32);
//! impl StatefulAction for Wait3 {
//!     fn on_start(&mut self, _: &mut bt_core::Ctx<'_>) -> Result<NodeStatus, bt_core::TickError> {
//!         self.0 = 0;
//!         Ok(NodeStatus::Running)
//!     }
//!     fn on_running(&mut self, _: &mut bt_core::Ctx<'_>) -> Result<NodeStatus, bt_core::TickError> {
//!         self.0 += 1;
//!         Ok(if self.0 >= 3 { NodeStatus::Success } else { NodeStatus::Running })
//!     }
//! }
//! f.register_stateful_action::<Wait3>("Wait3", vec![]).unwrap();
//!
//! f.load_text(r#"<root BTCPP_format="4"><BehaviorTree ID="M">
//!   <Sequence><SayHello times="2"/><Wait3/></Sequence></BehaviorTree></root>"#).unwrap();
//! let mut tree = f.create_tree(None).unwrap();
//! let mut ticks = 1;
//! while tree.tick(TickMode::ExactlyOnce).unwrap() == NodeStatus::Running {
//!     ticks += 1;
//! }
//! assert_eq!(ticks, 4);
//! assert_eq!(i64::from_value(&tree.blackboards().get(0, "said").unwrap().value.clone().unwrap()), Ok(2));
//! ```

use crate::nodes::NodeManifest;
use crate::status::NodeStatus;
use crate::tree::{Behavior, Ctx, NodeKind, PortDecl, TickError};
use crate::value::{Value, parse_bool, parse_double_prefix};
use crate::xml::{Factory, LoadError};

/// Converts a port or blackboard value to a Rust type, with BehaviorTree.CPP's string rules
/// (`"1;2;3"` for vectors, `true`/`1` for bools, status names).
pub trait FromValue: Sized {
    /// The conversion.
    fn from_value(v: &Value) -> Result<Self, String>;
}

impl FromValue for i64 {
    fn from_value(v: &Value) -> Result<Self, String> {
        match v {
            Value::Int(i) => Ok(*i),
            Value::Double(d) if d.fract() == 0.0 => Ok(*d as i64),
            Value::Double(d) => Err(format!("{d} is not an integer")),
            Value::Str(s) => crate::value::parse_int_prefix(s),
        }
    }
}

impl FromValue for i32 {
    fn from_value(v: &Value) -> Result<Self, String> {
        let i = i64::from_value(v)?;
        i32::try_from(i).map_err(|_| format!("{i} does not fit in 32 bits"))
    }
}

impl FromValue for u32 {
    fn from_value(v: &Value) -> Result<Self, String> {
        let i = i64::from_value(v)?;
        u32::try_from(i).map_err(|_| format!("{i} is not an unsigned 32-bit integer"))
    }
}

impl FromValue for f64 {
    fn from_value(v: &Value) -> Result<Self, String> {
        match v {
            Value::Int(i) => Ok(*i as f64),
            Value::Double(d) => Ok(*d),
            Value::Str(s) => parse_double_prefix(s),
        }
    }
}

impl FromValue for bool {
    fn from_value(v: &Value) -> Result<Self, String> {
        match v {
            Value::Int(i) => Ok(*i != 0),
            Value::Double(d) => Ok(*d != 0.0),
            Value::Str(s) => parse_bool(s),
        }
    }
}

impl FromValue for String {
    fn from_value(v: &Value) -> Result<Self, String> {
        Ok(v.to_text())
    }
}

impl FromValue for NodeStatus {
    fn from_value(v: &Value) -> Result<Self, String> {
        let s = v.to_text();
        NodeStatus::parse(&s).ok_or_else(|| format!("`{s}` is not a node status"))
    }
}

impl FromValue for Vec<f64> {
    fn from_value(v: &Value) -> Result<Self, String> {
        match v {
            Value::Str(s) => crate::value::split_list(s)
                .map(|p| {
                    p.trim()
                        .parse::<f64>()
                        .map_err(|_| format!("`{p}` in `{s}` is not a number"))
                })
                .collect(),
            other => f64::from_value(other).map(|d| vec![d]),
        }
    }
}

impl Ctx<'_> {
    /// Reads an input port as `T`. `Ok(None)`: a blackboard entry that does not exist or holds
    /// no value.
    pub fn get<T: FromValue>(&self, port: &str) -> Result<Option<T>, TickError> {
        match self.input(port)? {
            None => Ok(None),
            Some(v) => T::from_value(&v)
                .map(Some)
                .map_err(|m| self.error(&format!("port [{port}]: {m}"))),
        }
    }
}

/// An action that starts, runs over several ticks, and can be halted, with BehaviorTree.CPP's
/// `StatefulActionNode` rules: `on_start` when ticked while IDLE, `on_running` while RUNNING,
/// `on_halted` when halted while RUNNING.
pub trait StatefulAction: Send {
    /// First tick.
    fn on_start(&mut self, ctx: &mut Ctx<'_>) -> Result<NodeStatus, TickError>;
    /// Later ticks, while RUNNING.
    fn on_running(&mut self, ctx: &mut Ctx<'_>) -> Result<NodeStatus, TickError>;
    /// Halted while RUNNING. Does nothing by default.
    fn on_halted(&mut self, _ctx: &mut Ctx<'_>) {}
}

/// Adapts a [`StatefulAction`] to a [`Behavior`].
pub struct Stateful<T>(pub T);

impl<T: StatefulAction> Behavior for Stateful<T> {
    fn tick(&mut self, ctx: &mut Ctx<'_>) -> Result<NodeStatus, TickError> {
        match ctx.status() {
            NodeStatus::Idle => {
                let s = self.0.on_start(ctx)?;
                if s == NodeStatus::Idle {
                    return Err(ctx.error("on_start must not return IDLE"));
                }
                Ok(s)
            }
            NodeStatus::Running => {
                let s = self.0.on_running(ctx)?;
                if s == NodeStatus::Idle {
                    return Err(ctx.error("on_running must not return IDLE"));
                }
                Ok(s)
            }
            s => Ok(s),
        }
    }
    fn halt(&mut self, ctx: &mut Ctx<'_>) -> Result<(), TickError> {
        if ctx.status() == NodeStatus::Running {
            self.0.on_halted(ctx);
        }
        Ok(())
    }
}

struct Closure<F>(F);

impl<F> Behavior for Closure<F>
where
    F: FnMut(&mut Ctx<'_>) -> Result<NodeStatus, TickError> + Send,
{
    fn tick(&mut self, ctx: &mut Ctx<'_>) -> Result<NodeStatus, TickError> {
        (self.0)(ctx)
    }
}

/// The manifest of a node type made from a closure, cloned for each node instance (the
/// factory's and a plugin registrar's `simple_action`).
pub(crate) fn closure_manifest<F>(
    id: &str,
    kind: NodeKind,
    ports: Vec<PortDecl>,
    f: F,
) -> NodeManifest
where
    F: FnMut(&mut Ctx<'_>) -> Result<NodeStatus, TickError> + Clone + Send + Sync + 'static,
{
    NodeManifest {
        id: id.into(),
        kind,
        ports,
        builder: Box::new(move |_| Ok(Box::new(Closure(f.clone())))),
    }
}

/// The manifest of a condition made from a closure returning true (SUCCESS) or false
/// (FAILURE).
pub(crate) fn condition_manifest<F>(id: &str, ports: Vec<PortDecl>, f: F) -> NodeManifest
where
    F: Fn(&Ctx<'_>) -> Result<bool, TickError> + Clone + Send + Sync + 'static,
{
    closure_manifest(id, NodeKind::Condition, ports, move |ctx: &mut Ctx<'_>| {
        Ok(if f(ctx)? {
            NodeStatus::Success
        } else {
            NodeStatus::Failure
        })
    })
}

/// The manifest of a stateful action type, one `T::default()` per node instance.
pub(crate) fn stateful_manifest<T: StatefulAction + Default + 'static>(
    id: &str,
    ports: Vec<PortDecl>,
) -> NodeManifest {
    NodeManifest {
        id: id.into(),
        kind: NodeKind::Action,
        ports,
        builder: Box::new(|_| Ok(Box::new(Stateful(T::default())))),
    }
}

impl Factory {
    /// Registers a synchronous action made from a closure (cloned for each node instance).
    pub fn register_simple_action<F>(
        &mut self,
        id: &str,
        ports: Vec<PortDecl>,
        f: F,
    ) -> Result<(), LoadError>
    where
        F: FnMut(&mut Ctx<'_>) -> Result<NodeStatus, TickError> + Clone + Send + Sync + 'static,
    {
        self.register(closure_manifest(id, NodeKind::Action, ports, f))
    }

    /// Registers a condition made from a closure returning true (SUCCESS) or false (FAILURE).
    pub fn register_simple_condition<F>(
        &mut self,
        id: &str,
        ports: Vec<PortDecl>,
        f: F,
    ) -> Result<(), LoadError>
    where
        F: Fn(&Ctx<'_>) -> Result<bool, TickError> + Clone + Send + Sync + 'static,
    {
        self.register(condition_manifest(id, ports, f))
    }

    /// Registers a stateful action type, one `T::default()` per node instance.
    pub fn register_stateful_action<T: StatefulAction + Default + 'static>(
        &mut self,
        id: &str,
        ports: Vec<PortDecl>,
    ) -> Result<(), LoadError> {
        self.register(stateful_manifest::<T>(id, ports))
    }

    /// Registers any node type (action, condition, decorator or control) implementing
    /// [`Behavior`], one `B::default()` per instance.
    pub fn register_node<B: Behavior + Default + 'static>(
        &mut self,
        id: &str,
        kind: NodeKind,
        ports: Vec<PortDecl>,
    ) -> Result<(), LoadError> {
        self.register(NodeManifest::simple::<B>(id, kind, ports))
    }
}
