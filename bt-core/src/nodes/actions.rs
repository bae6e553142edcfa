//! Leaf nodes: actions and conditions.

use std::time::Duration;

use super::{NodeManifest, int_input, port};
use crate::script::Script;
use crate::status::NodeStatus as S;
use crate::tree::{Behavior, Ctx, NodeKind, PortDecl, TickError, blackboard_key};
use crate::value::{PortType, Value, parse_as};

pub(super) fn register(v: &mut Vec<NodeManifest>) {
    let a = NodeKind::Action;
    v.push(NodeManifest::simple::<Always<true>>(
        "AlwaysSuccess",
        a,
        vec![],
    ));
    v.push(NodeManifest::simple::<Always<false>>(
        "AlwaysFailure",
        a,
        vec![],
    ));
    // BehaviorTree.CPP declares ScriptCondition's `code` without a type.
    for (id, kind, condition, ty) in [
        ("Script", a, false, PortType::String),
        ("ScriptCondition", NodeKind::Condition, true, PortType::Any),
    ] {
        v.push(NodeManifest {
            id: id.into(),
            kind,
            ports: vec![port("code", ty, None, "the script to run")],
            builder: Box::new(move |info| {
                // As BehaviorTree.CPP: a missing `code` is an error when the tree is made (an
                // empty one is a script that does nothing).
                let code = info
                    .raw("code")
                    .ok_or_else(|| format!("Missing port [code] in {id}"))?;
                let script = info.parse_script(code)?;
                Ok(Box::new(ScriptNode { script, condition }))
            }),
        });
    }
    v.push(NodeManifest::simple::<SetBlackboard>(
        "SetBlackboard",
        a,
        vec![
            port(
                "value",
                PortType::Any,
                None,
                "a literal, or {entry} to copy",
            ),
            PortDecl::inout("output_key", PortType::Any, None, "entry to write"),
        ],
    ));
    v.push(NodeManifest::simple::<UnsetBlackboard>(
        "UnsetBlackboard",
        a,
        vec![port("key", PortType::String, None, "the entry to remove")],
    ));
    v.push(NodeManifest::simple::<Sleep>(
        "Sleep",
        a,
        vec![port(
            "msec",
            PortType::UInt,
            None,
            "how long to stay RUNNING (ms)",
        )],
    ));
    v.push(NodeManifest::simple::<WasEntryUpdated>(
        "WasEntryUpdated",
        // An Action in BehaviorTree.CPP (a SyncActionNode), whatever its name suggests.
        NodeKind::Action,
        vec![port(
            "entry",
            PortType::AnyValue,
            None,
            "the entry to watch",
        )],
    ));
}

/// `AlwaysSuccess` / `AlwaysFailure`.
#[derive(Default)]
struct Always<const OK: bool>;

impl<const OK: bool> Behavior for Always<OK> {
    fn tick(&mut self, _ctx: &mut Ctx<'_>) -> Result<S, TickError> {
        Ok(if OK { S::Success } else { S::Failure })
    }
}

/// `Script` (always SUCCESS) and `ScriptCondition` (SUCCESS if the script is true).
struct ScriptNode {
    script: Script,
    condition: bool,
}

impl Behavior for ScriptNode {
    fn tick(&mut self, ctx: &mut Ctx<'_>) -> Result<S, TickError> {
        let (mut bbs, bb) = ctx.blackboard();
        let r = if self.condition {
            self.script
                .eval_bool(&mut bbs, bb)
                .map(|ok| if ok { S::Success } else { S::Failure })
        } else {
            self.script.eval(&mut bbs, bb).map(|_| S::Success)
        };
        drop(bbs);
        r.map_err(|e| {
            // BehaviorTree.CPP throws these two from its `Any` conversions, not as the
            // script's own errors, so they reach the node without the script's prefix.
            if e.0.starts_with("Implicit casting to bool")
                || e.0.starts_with("Loss of precision when converting")
            {
                ctx.error(&e.0)
            } else {
                ctx.error(&format!(
                    "Error in script [{}] {}",
                    self.script.source(),
                    e.0
                ))
            }
        })
    }
}

/// `SetBlackboard`: writes `value` (a literal, or a copy of another entry) to `output_key`.
#[derive(Default)]
struct SetBlackboard;

impl Behavior for SetBlackboard {
    fn tick(&mut self, ctx: &mut Ctx<'_>) -> Result<S, TickError> {
        let out_key = match ctx.input("output_key")? {
            Some(v) => v.to_text(),
            None => return Err(ctx.error("missing port [output_key]")),
        };
        let raw = ctx.raw_port("value").unwrap_or("").to_owned();
        let (mut bbs, bb) = ctx.blackboard();
        let value = match blackboard_key("value", &raw) {
            Some(src) => {
                let Some(e) = bbs.get(bb, src).cloned() else {
                    return Err(ctx.error("Can't find the port referred by [value]"));
                };
                if bbs.get(bb, &out_key).is_none() {
                    bbs.create(bb, &out_key, e.ty).map_err(|m| ctx.error(&m))?;
                }
                e.value
            }
            None => Some(Value::Str(raw)),
        };
        let Some(mut value) = value else {
            return Ok(S::Failure);
        };
        if let (Some(dst), Value::Str(s)) = (bbs.get(bb, &out_key), &value)
            && dst.ty != PortType::String
        {
            if dst.ty == PortType::Any {
                // An untyped entry has no converter: the reference stores an empty value.
                if let Some(d) = bbs.get_mut(bb, &out_key) {
                    d.value = None;
                    d.sequence += 1;
                }
                return Ok(S::Success);
            }
            value = parse_as(dst.ty, s).map_err(|m| ctx.error(&m))?;
        }
        drop(bbs);
        ctx.bb_set(&out_key, value)?;
        Ok(S::Success)
    }
}

/// `UnsetBlackboard`: removes `key`.
#[derive(Default)]
struct UnsetBlackboard;

impl Behavior for UnsetBlackboard {
    fn tick(&mut self, ctx: &mut Ctx<'_>) -> Result<S, TickError> {
        let key = ctx.require("key")?.to_text();
        let (mut bbs, bb) = ctx.blackboard();
        bbs.unset(bb, &key);
        Ok(S::Success)
    }
}

/// `Sleep`: RUNNING for `msec`, then SUCCESS. The timer sets the wake-up flag when it fires.
#[derive(Default)]
struct Sleep;

impl Behavior for Sleep {
    fn tick(&mut self, ctx: &mut Ctx<'_>) -> Result<S, TickError> {
        if ctx.status() == S::Idle {
            let msec = int_input(ctx, "msec")?;
            if msec <= 0 {
                return Ok(S::Success);
            }
            ctx.set_status(S::Running);
            ctx.arm_timer(Duration::from_millis(msec as u64));
            return Ok(S::Running);
        }
        Ok(if ctx.timer_fired() {
            S::Success
        } else {
            S::Running
        })
    }
    fn halt(&mut self, ctx: &mut Ctx<'_>) -> Result<(), TickError> {
        ctx.cancel_timer();
        Ok(())
    }
}

/// `WasEntryUpdated`: SUCCESS if `entry` was written since the last check.
#[derive(Default)]
struct WasEntryUpdated {
    sequence: u64,
}

impl Behavior for WasEntryUpdated {
    fn tick(&mut self, ctx: &mut Ctx<'_>) -> Result<S, TickError> {
        let raw = ctx.raw_port("entry").unwrap_or("").to_owned();
        let key = blackboard_key("entry", &raw).unwrap_or(&raw);
        let (bbs, bb) = ctx.blackboard();
        let Some(seq) = bbs.get(bb, key).map(|e| e.sequence) else {
            return Ok(S::Failure);
        };
        let prev = std::mem::replace(&mut self.sequence, seq);
        Ok(if prev != seq { S::Success } else { S::Failure })
    }
}
