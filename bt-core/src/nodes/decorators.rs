//! Decorator nodes: exactly one child.

use std::time::Duration;

use super::{NodeManifest, bool_input, int_input, port, status_input};
use crate::script::Script;
use crate::status::NodeStatus as S;
use crate::tree::{Behavior, Ctx, NodeKind, PortDecl, TickError, blackboard_key};
use crate::value::{PortType, Value, parse_as};

pub(super) fn register(v: &mut Vec<NodeManifest>) {
    let d = NodeKind::Decorator;
    v.push(NodeManifest::simple::<Inverter>("Inverter", d, vec![]));
    v.push(NodeManifest::simple::<Force<true>>(
        "ForceSuccess",
        d,
        vec![],
    ));
    v.push(NodeManifest::simple::<Force<false>>(
        "ForceFailure",
        d,
        vec![],
    ));
    v.push(NodeManifest::simple::<Repeat<false>>(
        "Repeat",
        d,
        vec![port(
            "num_cycles",
            PortType::Int,
            None,
            "times to repeat a succeeding child (-1: forever)",
        )],
    ));
    v.push(NodeManifest::simple::<Repeat<true>>(
        "RetryUntilSuccessful",
        d,
        vec![port(
            "num_attempts",
            PortType::Int,
            None,
            "attempts for a failing child (-1: forever)",
        )],
    ));
    v.push(NodeManifest::simple::<KeepRunningUntilFailure>(
        "KeepRunningUntilFailure",
        d,
        vec![],
    ));
    v.push(NodeManifest::simple::<Timeout>(
        "Timeout",
        d,
        vec![port(
            "msec",
            PortType::UInt,
            None,
            "halt the child and fail after this long (ms)",
        )],
    ));
    v.push(NodeManifest::simple::<Delay>(
        "Delay",
        d,
        vec![port(
            "delay_msec",
            PortType::UInt,
            None,
            "wait this long before ticking the child (ms)",
        )],
    ));
    v.push(NodeManifest::simple::<RunOnce>(
        "RunOnce",
        d,
        vec![port(
            "then_skip",
            PortType::Bool,
            Some("true"),
            "after the first run, return SKIPPED (true) or the first result (false)",
        )],
    ));
    v.push(NodeManifest {
        id: "Precondition".into(),
        kind: d,
        ports: vec![
            port("if", PortType::String, None, "the condition script"),
            port(
                "else",
                PortType::Status,
                Some("FAILURE"),
                "returned when the condition is false",
            ),
        ],
        builder: Box::new(|info| {
            let code = info
                .raw("if")
                .ok_or("Missing parameter [if] in Precondition")?;
            let script = info.parse_script(code)?;
            Ok(Box::new(Precondition {
                script,
                running: false,
            }))
        }),
    });
    for (id, ty) in [
        ("LoopInt", PortType::Int),
        ("LoopBool", PortType::Bool),
        ("LoopDouble", PortType::Double),
        ("LoopString", PortType::String),
    ] {
        v.push(NodeManifest {
            id: id.into(),
            kind: d,
            ports: vec![
                PortDecl::inout("queue", PortType::Any, None, "values to loop over"),
                port(
                    "if_empty",
                    PortType::Status,
                    Some("SUCCESS"),
                    "returned when the queue is empty",
                ),
                PortDecl::output("value", ty, "the current value"),
            ],
            builder: Box::new(move |info| {
                let raw = info.raw("queue").unwrap_or("");
                let static_queue = if blackboard_key("queue", raw).is_some() {
                    None
                } else {
                    Some(parse_queue(raw, ty)?)
                };
                Ok(Box::new(Loop {
                    ty,
                    static_queue,
                    current: Vec::new(),
                    child_running: false,
                }))
            }),
        });
    }
    for (id, if_not_updated) in [
        ("SkipUnlessUpdated", S::Skipped),
        ("WaitValueUpdate", S::Running),
    ] {
        v.push(NodeManifest {
            id: id.into(),
            kind: d,
            ports: vec![port(
                "entry",
                PortType::AnyValue,
                None,
                "the entry to watch",
            )],
            builder: Box::new(move |_| {
                Ok(Box::new(EntryUpdated {
                    if_not_updated,
                    sequence: 0,
                    running: false,
                }))
            }),
        });
    }
}

/// Splits `a;b;c` into values of `ty` ([`split_list`](crate::value::split_list)'s parts).
pub(crate) fn parse_queue(raw: &str, ty: PortType) -> Result<Vec<Value>, String> {
    crate::value::split_list(raw)
        .map(|p| parse_as(ty, p))
        .collect()
}

/// `Inverter`: SUCCESS ↔ FAILURE (the child is reset); RUNNING and SKIPPED pass through.
#[derive(Default)]
struct Inverter;

impl Behavior for Inverter {
    fn tick(&mut self, ctx: &mut Ctx<'_>) -> Result<S, TickError> {
        ctx.set_status(S::Running);
        let st = ctx.tick_child(0)?;
        Ok(match st {
            S::Success => {
                ctx.reset_children()?;
                S::Failure
            }
            S::Failure => {
                ctx.reset_children()?;
                S::Success
            }
            s => s,
        })
    }
}

/// `ForceSuccess` (OK = true) / `ForceFailure`: a completed child becomes SUCCESS / FAILURE.
#[derive(Default)]
struct Force<const OK: bool>;

impl<const OK: bool> Behavior for Force<OK> {
    fn tick(&mut self, ctx: &mut Ctx<'_>) -> Result<S, TickError> {
        ctx.set_status(S::Running);
        let st = ctx.tick_child(0)?;
        if st.is_completed() {
            ctx.reset_children()?;
            return Ok(if OK { S::Success } else { S::Failure });
        }
        Ok(st)
    }
}

/// `Repeat` (`RETRY = false`): runs the child `num_cycles` times (−1: forever) while it
/// succeeds. `RetryUntilSuccessful` (`RETRY = true`): its mirror image, retrying a failing child
/// up to `num_attempts` times. After a round that completed at once the node returns RUNNING
/// with the wake-up flag.
#[derive(Default)]
struct Repeat<const RETRY: bool> {
    rounds: i64,
}

impl<const RETRY: bool> Behavior for Repeat<RETRY> {
    fn tick(&mut self, ctx: &mut Ctx<'_>) -> Result<S, TickError> {
        // The outcome that starts another round, and the one that ends the node at once.
        let (again, stop) = if RETRY {
            (S::Failure, S::Success)
        } else {
            (S::Success, S::Failure)
        };
        let limit = int_input(ctx, if RETRY { "num_attempts" } else { "num_cycles" })?;
        let mut do_loop = self.rounds < limit || limit == -1;
        ctx.set_status(S::Running);
        while do_loop {
            let prev = ctx.child_status(0);
            match ctx.tick_child(0)? {
                s if s == again => {
                    self.rounds += 1;
                    do_loop = self.rounds < limit || limit == -1;
                    ctx.reset_children()?;
                    if prev == S::Idle && do_loop {
                        ctx.wake_up();
                        return Ok(S::Running);
                    }
                }
                s if s == stop => {
                    self.rounds = 0;
                    ctx.reset_children()?;
                    return Ok(stop);
                }
                S::Running => return Ok(S::Running),
                S::Skipped => {
                    ctx.reset_children()?;
                    return Ok(S::Skipped);
                }
                _ => return Err(ctx.error("A child should not return IDLE")),
            }
        }
        self.rounds = 0;
        Ok(again)
    }
    fn halt(&mut self, ctx: &mut Ctx<'_>) -> Result<(), TickError> {
        self.rounds = 0;
        ctx.reset_children()
    }
}

/// `KeepRunningUntilFailure`: SUCCESS → RUNNING (child reset), FAILURE → FAILURE.
#[derive(Default)]
struct KeepRunningUntilFailure;

impl Behavior for KeepRunningUntilFailure {
    fn tick(&mut self, ctx: &mut Ctx<'_>) -> Result<S, TickError> {
        ctx.set_status(S::Running);
        match ctx.tick_child(0)? {
            S::Failure => {
                ctx.reset_children()?;
                Ok(S::Failure)
            }
            S::Success => {
                ctx.reset_children()?;
                Ok(S::Running)
            }
            S::Running => Ok(S::Running),
            _ => Ok(ctx.status()),
        }
    }
}

/// `Timeout`: halts the child and fails if it runs longer than `msec`. Uses the tree's timer
/// list, not a thread: the expiry is noticed at the next tick (the wake-up flag is set when
/// the timer fires).
#[derive(Default)]
struct Timeout {
    started: bool,
    /// The timer halted the running child between ticks: the next tick fails.
    child_halted: bool,
}

impl Behavior for Timeout {
    fn tick(&mut self, ctx: &mut Ctx<'_>) -> Result<S, TickError> {
        let msec = int_input(ctx, "msec")?;
        if !self.started {
            self.started = true;
            self.child_halted = false;
            ctx.set_status(S::Running);
            if msec > 0 {
                ctx.arm_timer(Duration::from_millis(msec as u64));
            }
        } else if self.child_halted {
            self.started = false;
            return Ok(S::Failure);
        } else if msec > 0 && ctx.timer_fired() && ctx.child_status(0) == S::Running {
            // Nobody polled the timers between ticks: halt at this tick instead.
            ctx.halt_child(0)?;
            self.started = false;
            return Ok(S::Failure);
        }
        let st = ctx.tick_child(0)?;
        if st.is_completed() {
            self.started = false;
            ctx.cancel_timer();
            ctx.reset_children()?;
        }
        Ok(st)
    }
    fn halt(&mut self, ctx: &mut Ctx<'_>) -> Result<(), TickError> {
        self.started = false;
        ctx.cancel_timer();
        ctx.reset_children()
    }
    fn on_timer(&mut self, ctx: &mut Ctx<'_>) -> Result<(), TickError> {
        if ctx.child_status(0) == S::Running {
            self.child_halted = true;
            ctx.halt_child(0)?;
            ctx.wake_up();
        }
        Ok(())
    }
}

/// `Delay`: waits `delay_msec` (RUNNING), then runs the child.
#[derive(Default)]
struct Delay {
    started: bool,
}

impl Behavior for Delay {
    fn tick(&mut self, ctx: &mut Ctx<'_>) -> Result<S, TickError> {
        let msec = int_input(ctx, "delay_msec")?;
        if !self.started {
            self.started = true;
            ctx.set_status(S::Running);
            ctx.arm_timer(Duration::from_millis(msec as u64));
            return Ok(S::Running);
        }
        if !ctx.timer_fired() {
            return Ok(S::Running);
        }
        let st = ctx.tick_child(0)?;
        if st.is_completed() {
            self.started = false;
            ctx.reset_children()?;
        }
        Ok(st)
    }
    fn halt(&mut self, ctx: &mut Ctx<'_>) -> Result<(), TickError> {
        self.started = false;
        ctx.cancel_timer();
        ctx.reset_children()
    }
}

/// `RunOnce`: runs the child to completion once; afterwards SKIPPED (or, with
/// `then_skip="false"`, the status it returned).
#[derive(Default)]
struct RunOnce {
    done: Option<S>,
}

impl Behavior for RunOnce {
    fn tick(&mut self, ctx: &mut Ctx<'_>) -> Result<S, TickError> {
        let skip = bool_input(ctx, "then_skip").unwrap_or(true);
        if let Some(st) = self.done {
            return Ok(if skip { S::Skipped } else { st });
        }
        ctx.set_status(S::Running);
        let st = ctx.tick_child(0)?;
        if st.is_completed() {
            self.done = Some(st);
            ctx.reset_children()?;
        }
        Ok(st)
    }
}

/// `Precondition`: if the `if` script holds, ticks the child, and keeps ticking it without
/// re-checking until it completes; otherwise returns `else`.
struct Precondition {
    script: Script,
    running: bool,
}

impl Behavior for Precondition {
    fn tick(&mut self, ctx: &mut Ctx<'_>) -> Result<S, TickError> {
        let else_status = status_input(ctx, "else")?;
        if !self.running {
            let (mut bbs, bb) = ctx.blackboard();
            let r = self.script.eval_bool(&mut bbs, bb);
            drop(bbs);
            self.running = r.map_err(|e| ctx.error(&e.0))?;
        }
        if !self.running {
            return Ok(else_status);
        }
        let st = ctx.tick_child(0)?;
        if st.is_completed() {
            ctx.reset_children()?;
            self.running = false;
        }
        Ok(st)
    }
}

/// `LoopInt`/`LoopBool`/`LoopDouble`/`LoopString`: pops one value of `queue` into `value`
/// per child run and returns RUNNING; when the queue is empty, returns `if_empty`. A literal
/// queue is copied afresh each time the node starts, so the loop runs again inside a Repeat or
/// after a halt, as in BehaviorTree.CPP 4.10.
struct Loop {
    ty: PortType,
    static_queue: Option<Vec<Value>>,
    current: Vec<Value>,
    child_running: bool,
}

impl Behavior for Loop {
    fn tick(&mut self, ctx: &mut Ctx<'_>) -> Result<S, TickError> {
        let mut popped = false;
        if ctx.status() == S::Idle {
            self.child_running = false;
            match &mut self.static_queue {
                Some(q) => {
                    self.current.clone_from(q);
                }
                None => {
                    self.current = match ctx.input("queue")? {
                        Some(v) => parse_queue(&v.to_text(), self.ty).map_err(|m| ctx.error(&m))?,
                        None => Vec::new(),
                    };
                }
            }
            self.current.reverse();
        }
        if !self.child_running
            && let Some(v) = self.current.pop()
        {
            popped = true;
            // An unconnected `value` is no error: the loop still runs its child per value.
            if ctx.port_key("value").is_some() {
                ctx.output("value", v)?;
            }
        }
        if !popped && !self.child_running {
            return status_input(ctx, "if_empty");
        }
        if ctx.status() == S::Idle {
            ctx.set_status(S::Running);
        }
        let st = ctx.tick_child(0)?;
        self.child_running = st == S::Running;
        if st.is_completed() {
            ctx.reset_children()?;
        }
        if st == S::Failure {
            return Ok(S::Failure);
        }
        Ok(S::Running)
    }
}

/// `SkipUnlessUpdated` / `WaitValueUpdate`: run the child only if `entry` was written since
/// the last check; otherwise SKIPPED / RUNNING.
struct EntryUpdated {
    if_not_updated: S,
    sequence: u64,
    running: bool,
}

impl Behavior for EntryUpdated {
    fn tick(&mut self, ctx: &mut Ctx<'_>) -> Result<S, TickError> {
        if self.running {
            let st = ctx.tick_child(0)?;
            self.running = st == S::Running;
            return Ok(st);
        }
        let raw = ctx.raw_port("entry").unwrap_or("").to_owned();
        let key = blackboard_key("entry", &raw).unwrap_or(&raw);
        let (bbs, bb) = ctx.blackboard();
        let seq = bbs.get(bb, key).map(|e| e.sequence);
        drop(bbs);
        let Some(seq) = seq else {
            return Ok(self.if_not_updated);
        };
        let prev = std::mem::replace(&mut self.sequence, seq);
        if prev == seq {
            return Ok(self.if_not_updated);
        }
        let st = ctx.tick_child(0)?;
        self.running = st == S::Running;
        Ok(st)
    }
    fn halt(&mut self, ctx: &mut Ctx<'_>) -> Result<(), TickError> {
        self.running = false;
        ctx.reset_children()
    }
}
