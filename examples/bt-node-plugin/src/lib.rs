//! Node types for bt-core from a shared library: one of each kind, with ports, as a
//! BehaviorTree.CPP user writes them for `registerFromPlugin`.
//!
//! - `CountTo` (action, stateful): RUNNING for `n` ticks, writing the count to `count`, then
//!   SUCCESS; halted, it starts again from zero.
//! - `IsMultipleOf` (condition): SUCCESS when `value` is a multiple of `of`.
//! - `Negate` (decorator): the child's SUCCESS becomes FAILURE and FAILURE SUCCESS.
//! - `RoundRobin` (control): each tick goes to the next child in turn; the node returns that
//!   child's status, and ends (SUCCESS) once every child has succeeded once, or fails with
//!   the first child that fails.
//!
//! Build it with `cargo build -p bt-node-plugin` (it lands in `target/debug/libbt_node_plugin.so`)
//! and load it with `bt-trace run tree.xml --plugin target/debug/libbt_node_plugin.so`, or
//! `sotbt run tree.xml --plugin …`. `bt-trace models --plugin …` lists the nodes.
//!
//! Register the same types on a factory linked into a program with [`register_on`].

use bt_core::api::StatefulAction;
use bt_core::plugin::NodeRegistrar;
use bt_core::{Behavior, Ctx, NodeKind, NodeStatus, PortDecl, PortType, TickError, Value};

/// `CountTo`: RUNNING until it has been ticked `n` times.
#[derive(Default)]
pub struct CountTo {
    count: i64,
}

impl StatefulAction for CountTo {
    fn on_start(&mut self, ctx: &mut Ctx<'_>) -> Result<NodeStatus, TickError> {
        self.count = 0;
        self.on_running(ctx)
    }
    fn on_running(&mut self, ctx: &mut Ctx<'_>) -> Result<NodeStatus, TickError> {
        let n: i64 = ctx.get("n")?.unwrap_or(3);
        if n < 0 {
            return Err(ctx.error(&format!("port [n]: {n} is negative")));
        }
        self.count += 1;
        ctx.output("count", Value::Int(self.count))?;
        Ok(if self.count >= n {
            NodeStatus::Success
        } else {
            NodeStatus::Running
        })
    }
    fn on_halted(&mut self, _ctx: &mut Ctx<'_>) {
        self.count = 0;
    }
}

/// `IsMultipleOf`: `value % of == 0`.
pub fn is_multiple_of(ctx: &Ctx<'_>) -> Result<bool, TickError> {
    let value: i64 = ctx
        .get("value")?
        .ok_or_else(|| ctx.error("port [value]: no value"))?;
    let of: i64 = ctx.get("of")?.unwrap_or(2);
    if of == 0 {
        return Err(ctx.error("port [of]: must not be 0"));
    }
    Ok(value % of == 0)
}

/// `Negate`: flips a completed child's status.
#[derive(Default)]
pub struct Negate;

impl Behavior for Negate {
    fn tick(&mut self, ctx: &mut Ctx<'_>) -> Result<NodeStatus, TickError> {
        if ctx.child_count() != 1 {
            return Err(ctx.error("Negate takes exactly one child"));
        }
        ctx.set_status(NodeStatus::Running);
        Ok(match ctx.tick_child(0)? {
            NodeStatus::Success => {
                ctx.reset_children()?;
                NodeStatus::Failure
            }
            NodeStatus::Failure => {
                ctx.reset_children()?;
                NodeStatus::Success
            }
            s => s,
        })
    }
}

/// `RoundRobin`: one child per tick, in turn.
#[derive(Default)]
pub struct RoundRobin {
    next: usize,
    succeeded: usize,
}

impl Behavior for RoundRobin {
    fn tick(&mut self, ctx: &mut Ctx<'_>) -> Result<NodeStatus, TickError> {
        let n = ctx.child_count();
        if n == 0 {
            return Err(ctx.error("RoundRobin needs at least one child"));
        }
        ctx.set_status(NodeStatus::Running);
        let i = self.next % n;
        let st = ctx.tick_child(i)?;
        match st {
            NodeStatus::Running => return Ok(NodeStatus::Running),
            NodeStatus::Failure => {
                self.reset(ctx)?;
                return Ok(NodeStatus::Failure);
            }
            _ => {}
        }
        self.succeeded += 1;
        self.next = i + 1;
        if self.succeeded >= n {
            self.reset(ctx)?;
            return Ok(NodeStatus::Success);
        }
        Ok(NodeStatus::Running)
    }
    fn halt(&mut self, ctx: &mut Ctx<'_>) -> Result<(), TickError> {
        self.reset(ctx)
    }
}

impl RoundRobin {
    fn reset(&mut self, ctx: &mut Ctx<'_>) -> Result<(), TickError> {
        self.next = 0;
        self.succeeded = 0;
        ctx.reset_children()
    }
}

/// The plugin's node types, on a registrar.
pub fn register(r: &mut NodeRegistrar) {
    r.add_stateful_action::<CountTo>(
        "CountTo",
        vec![
            PortDecl::input("n", PortType::Int, Some("3"), "ticks until SUCCESS"),
            PortDecl::output("count", PortType::Int, "ticks so far"),
        ],
    );
    r.add_simple_condition(
        "IsMultipleOf",
        vec![
            PortDecl::input("value", PortType::Int, None, "the number"),
            PortDecl::input("of", PortType::Int, Some("2"), "the divisor"),
        ],
        is_multiple_of,
    );
    r.add_node::<Negate>("Negate", NodeKind::Decorator, vec![]);
    r.add_node::<RoundRobin>("RoundRobin", NodeKind::Control, vec![]);
}

/// The same node types on a factory, for a program that links this crate instead of loading
/// it.
pub fn register_on(f: &mut bt_core::Factory) -> Result<(), bt_core::plugin::PluginError> {
    let mut r = NodeRegistrar::default();
    register(&mut r);
    f.add_plugin(r, std::path::Path::new("(linked) bt-node-plugin"))
        .map(drop)
}

bt_core::export_bt_plugin!(register);
