//! Control nodes. Each type's rule per child status is written on its struct.

use super::{NodeManifest, bool_input, int_input, port};
use crate::status::NodeStatus as S;
use crate::tree::{Behavior, Ctx, NodeKind, TickError};
use crate::value::{PortType, Value};

pub(super) fn register(v: &mut Vec<NodeManifest>) {
    let c = NodeKind::Control;
    v.push(NodeManifest::simple::<Chain<true>>("Sequence", c, vec![]));
    v.push(NodeManifest {
        id: "AsyncSequence".into(),
        kind: c,
        ports: vec![],
        builder: Box::new(|_| {
            Ok(Box::new(Chain::<true> {
                asynch: true,
                ..Chain::default()
            }))
        }),
    });
    v.push(NodeManifest::simple::<SequenceWithMemory>(
        "SequenceWithMemory",
        c,
        vec![],
    ));
    v.push(NodeManifest::simple::<Chain<false>>("Fallback", c, vec![]));
    v.push(NodeManifest {
        id: "AsyncFallback".into(),
        kind: c,
        ports: vec![],
        builder: Box::new(|_| {
            Ok(Box::new(Chain::<false> {
                asynch: true,
                ..Chain::default()
            }))
        }),
    });
    v.push(NodeManifest::simple::<Reactive<true>>(
        "ReactiveSequence",
        c,
        vec![],
    ));
    v.push(NodeManifest::simple::<Reactive<false>>(
        "ReactiveFallback",
        c,
        vec![],
    ));
    v.push(NodeManifest::simple::<Parallel>(
        "Parallel",
        c,
        vec![
            port(
                "success_count",
                PortType::Int,
                Some("-1"),
                "children that must succeed (negative: counted from the total, -1 = all)",
            ),
            port(
                "failure_count",
                PortType::Int,
                Some("1"),
                "children whose failure makes the node fail (negative: from the total)",
            ),
        ],
    ));
    v.push(NodeManifest::simple::<ParallelAll>(
        "ParallelAll",
        c,
        vec![port(
            "max_failures",
            PortType::Int,
            Some("1"),
            "failures at or above which the node fails once all children are done",
        )],
    ));
    v.push(NodeManifest::simple::<IfThenElse>("IfThenElse", c, vec![]));
    v.push(NodeManifest::simple::<WhileDoElse>(
        "WhileDoElse",
        c,
        vec![],
    ));
    v.push(NodeManifest::simple::<TryCatch>(
        "TryCatch",
        c,
        vec![port(
            "catch_on_halt",
            PortType::Bool,
            Some("false"),
            "run the catch child when halted during the try block",
        )],
    ));
    for n in 2..=6usize {
        let mut ports = vec![port(
            "variable",
            PortType::String,
            None,
            "the value compared with the cases",
        )];
        for k in 1..=n {
            ports.push(port(
                &format!("case_{k}"),
                PortType::String,
                None,
                "a value of `variable` that selects this case",
            ));
        }
        v.push(NodeManifest {
            id: format!("Switch{n}"),
            kind: c,
            ports,
            builder: Box::new(move |_| {
                Ok(Box::new(Switch {
                    cases: n,
                    running: None,
                }))
            }),
        });
    }
}

fn idle_error(ctx: &Ctx<'_>) -> TickError {
    ctx.error("A children should not return IDLE")
}

/// `Sequence` / `AsyncSequence` (SEQ = true) and their mirror `Fallback` / `AsyncFallback`:
/// tick children in order, resuming at the running one. RUNNING → RUNNING; the deciding status
/// (FAILURE for a sequence, SUCCESS for a fallback) → reset children and return it; the other
/// → next child (the async variants return RUNNING with the wake-up flag after a child that
/// completed at once); all done → reset, SUCCESS for a sequence, FAILURE for a fallback
/// (SKIPPED if every child skipped).
#[derive(Default)]
struct Chain<const SEQ: bool> {
    asynch: bool,
    current: usize,
    skipped: usize,
}

impl<const SEQ: bool> Behavior for Chain<SEQ> {
    fn tick(&mut self, ctx: &mut Ctx<'_>) -> Result<S, TickError> {
        let (decisive, onward) = if SEQ {
            (S::Failure, S::Success)
        } else {
            (S::Success, S::Failure)
        };
        let n = ctx.child_count();
        if !ctx.status().is_active() {
            self.skipped = 0;
        }
        ctx.set_status(S::Running);
        while self.current < n {
            // Only the async variants look at the child's status before its tick.
            let fresh = self.asynch && ctx.child_status(self.current) == S::Idle;
            match ctx.tick_child(self.current)? {
                S::Running => return Ok(S::Running),
                S::Skipped => {
                    self.current += 1;
                    self.skipped += 1;
                }
                S::Idle => return Err(idle_error(ctx)),
                s if s == decisive => {
                    ctx.reset_children()?;
                    self.current = 0;
                    return Ok(decisive);
                }
                _ => {
                    self.current += 1;
                    if fresh && self.current < n {
                        ctx.wake_up();
                        return Ok(S::Running);
                    }
                }
            }
        }
        let all_skipped = self.skipped == n;
        ctx.reset_children()?;
        self.current = 0;
        self.skipped = 0;
        Ok(if all_skipped { S::Skipped } else { onward })
    }
    fn halt(&mut self, ctx: &mut Ctx<'_>) -> Result<(), TickError> {
        self.current = 0;
        self.skipped = 0;
        ctx.reset_children()
    }
}

/// `SequenceWithMemory`: like `AsyncSequence`, but a failure keeps the position (the failed
/// child and those after it are halted) and so does a halt.
#[derive(Default)]
struct SequenceWithMemory {
    current: usize,
    skipped: usize,
}

impl Behavior for SequenceWithMemory {
    fn tick(&mut self, ctx: &mut Ctx<'_>) -> Result<S, TickError> {
        let n = ctx.child_count();
        if !ctx.status().is_active() {
            self.skipped = 0;
        }
        ctx.set_status(S::Running);
        while self.current < n {
            let prev = ctx.child_status(self.current);
            match ctx.tick_child(self.current)? {
                S::Running => return Ok(S::Running),
                S::Failure => {
                    for i in self.current..n {
                        ctx.halt_child(i)?;
                    }
                    return Ok(S::Failure);
                }
                S::Success => {
                    self.current += 1;
                    if prev == S::Idle && self.current < n {
                        ctx.wake_up();
                        return Ok(S::Running);
                    }
                }
                S::Skipped => {
                    self.current += 1;
                    self.skipped += 1;
                }
                S::Idle => return Err(idle_error(ctx)),
            }
        }
        let all_skipped = self.skipped == n;
        ctx.reset_children()?;
        self.current = 0;
        Ok(if all_skipped { S::Skipped } else { S::Success })
    }
}

/// `ReactiveSequence` (SEQ = true) / `ReactiveFallback`: tick every child from the first,
/// each tick. A RUNNING child halts every other child and makes the node RUNNING; the
/// deciding status (FAILURE for the sequence, SUCCESS for the fallback) resets the children
/// and is returned; a skipped child is reset so that it can be skipped again.
#[derive(Default)]
struct Reactive<const SEQ: bool>;

impl<const SEQ: bool> Behavior for Reactive<SEQ> {
    fn tick(&mut self, ctx: &mut Ctx<'_>) -> Result<S, TickError> {
        let (decisive, fallthrough) = if SEQ {
            (S::Failure, S::Success)
        } else {
            (S::Success, S::Failure)
        };
        let mut all_skipped = true;
        ctx.set_status(S::Running);
        for i in 0..ctx.child_count() {
            let st = ctx.tick_child(i)?;
            all_skipped &= st == S::Skipped;
            match st {
                S::Running => {
                    for j in 0..ctx.child_count() {
                        if j != i {
                            ctx.halt_child(j)?;
                        }
                    }
                    return Ok(S::Running);
                }
                S::Skipped => ctx.halt_child(i)?,
                S::Idle => return Err(idle_error(ctx)),
                s if s == decisive => {
                    ctx.reset_children()?;
                    return Ok(decisive);
                }
                _ => {}
            }
        }
        ctx.reset_children()?;
        Ok(if all_skipped { S::Skipped } else { fallthrough })
    }
}

/// `Parallel`: ticks every child that has not completed yet. SUCCESS once `success_count`
/// children succeeded (negative counts from the end: −1 is all); FAILURE once `failure_count`
/// failed or success became impossible. Fewer children than a threshold is a tick error.
#[derive(Default)]
struct Parallel {
    completed: Vec<bool>,
    successes: usize,
    failures: usize,
}

fn threshold(t: i64, n: usize) -> usize {
    if t < 0 {
        (n as i64 + t + 1).max(0) as usize
    } else {
        t as usize
    }
}

impl Parallel {
    fn clear(&mut self) {
        self.completed.iter_mut().for_each(|c| *c = false);
        self.successes = 0;
        self.failures = 0;
    }
}

impl Behavior for Parallel {
    fn tick(&mut self, ctx: &mut Ctx<'_>) -> Result<S, TickError> {
        let n = ctx.child_count();
        let success_t = int_input(ctx, "success_count")?;
        let failure_t = int_input(ctx, "failure_count")?;
        let (need_s, need_f) = (threshold(success_t, n), threshold(failure_t, n));
        if n < need_s {
            return Err(ctx.error("Number of children is less than threshold. Can never succeed."));
        }
        if n < need_f {
            return Err(ctx.error("Number of children is less than threshold. Can never fail."));
        }
        self.completed.resize(n, false);
        ctx.set_status(S::Running);
        // Skipped children are counted afresh on every tick (they are ticked again).
        let mut skipped = 0;
        for i in 0..n {
            if !self.completed[i] {
                match ctx.tick_child(i)? {
                    S::Skipped => skipped += 1,
                    S::Success => {
                        self.completed[i] = true;
                        self.successes += 1;
                    }
                    S::Failure => {
                        self.completed[i] = true;
                        self.failures += 1;
                    }
                    S::Running => {}
                    S::Idle => return Err(idle_error(ctx)),
                }
            }
            if self.successes >= need_s || (success_t < 0 && self.successes + skipped >= need_s) {
                self.clear();
                ctx.reset_children()?;
                return Ok(S::Success);
            }
            if n - self.failures < need_s || self.failures == need_f {
                self.clear();
                ctx.reset_children()?;
                return Ok(S::Failure);
            }
        }
        Ok(if skipped == n { S::Skipped } else { S::Running })
    }
    fn halt(&mut self, ctx: &mut Ctx<'_>) -> Result<(), TickError> {
        self.clear();
        ctx.reset_children()
    }
}

/// `ParallelAll`: ticks every child until all completed; FAILURE if at least `max_failures`
/// failed, otherwise SUCCESS.
#[derive(Default)]
struct ParallelAll {
    completed: Vec<bool>,
    failures: usize,
}

impl Behavior for ParallelAll {
    fn tick(&mut self, ctx: &mut Ctx<'_>) -> Result<S, TickError> {
        let n = ctx.child_count();
        let need_f = threshold(int_input(ctx, "max_failures")?, n);
        if n < need_f {
            return Err(ctx.error("Number of children is less than threshold. Can never fail."));
        }
        self.completed.resize(n, false);
        ctx.set_status(S::Running);
        let mut skipped = 0;
        for i in 0..n {
            if self.completed[i] {
                continue;
            }
            match ctx.tick_child(i)? {
                S::Success => self.completed[i] = true,
                S::Failure => {
                    self.completed[i] = true;
                    self.failures += 1;
                }
                S::Running => {}
                S::Skipped => skipped += 1,
                S::Idle => return Err(idle_error(ctx)),
            }
        }
        if skipped == n {
            return Ok(S::Skipped);
        }
        let done = self.completed.iter().filter(|c| **c).count();
        if skipped + done >= n {
            ctx.reset_children()?;
            self.completed.iter_mut().for_each(|c| *c = false);
            let st = if self.failures >= need_f {
                S::Failure
            } else {
                S::Success
            };
            self.failures = 0;
            return Ok(st);
        }
        Ok(S::Running)
    }
    fn halt(&mut self, ctx: &mut Ctx<'_>) -> Result<(), TickError> {
        self.completed.iter_mut().for_each(|c| *c = false);
        self.failures = 0;
        ctx.reset_children()
    }
}

/// `IfThenElse`: child 1 is the condition; SUCCESS → child 2, FAILURE → child 3 (or FAILURE
/// with two children). The chosen branch is remembered while it runs.
#[derive(Default)]
struct IfThenElse {
    branch: usize,
}

impl Behavior for IfThenElse {
    fn tick(&mut self, ctx: &mut Ctx<'_>) -> Result<S, TickError> {
        let n = ctx.child_count();
        if n != 2 && n != 3 {
            return Err(ctx.error("IfThenElseNode must have either 2 or 3 children"));
        }
        ctx.set_status(S::Running);
        if self.branch == 0 {
            match ctx.tick_child(0)? {
                S::Running => return Ok(S::Running),
                S::Success => self.branch = 1,
                S::Failure if n == 3 => self.branch = 2,
                S::Failure => return Ok(S::Failure),
                // BehaviorTree.CPP has no branch for a skipped (or idle) condition.
                _ => {
                    return Err(ctx.error("Something unexpected happened in IfThenElseNode"));
                }
            }
        }
        let st = ctx.tick_child(self.branch)?;
        if st == S::Running {
            return Ok(S::Running);
        }
        ctx.reset_children()?;
        self.branch = 0;
        Ok(st)
    }
    fn halt(&mut self, ctx: &mut Ctx<'_>) -> Result<(), TickError> {
        self.branch = 0;
        ctx.reset_children()
    }
}

/// `WhileDoElse`: the condition is re-evaluated every tick; switching branch halts the other.
#[derive(Default)]
struct WhileDoElse;

impl Behavior for WhileDoElse {
    fn tick(&mut self, ctx: &mut Ctx<'_>) -> Result<S, TickError> {
        let n = ctx.child_count();
        if n != 2 && n != 3 {
            return Err(ctx.error("WhileDoElseNode must have either 2 or 3 children"));
        }
        ctx.set_status(S::Running);
        let cond = ctx.tick_child(0)?;
        if cond == S::Running {
            return Ok(S::Running);
        }
        let st = match cond {
            S::Success => {
                if n == 3 {
                    ctx.halt_child(2)?;
                }
                ctx.tick_child(1)?
            }
            S::Failure if n == 3 => {
                ctx.halt_child(1)?;
                ctx.tick_child(2)?
            }
            S::Failure => S::Failure,
            _ => S::Idle,
        };
        if st == S::Running {
            return Ok(S::Running);
        }
        ctx.reset_children()?;
        Ok(st)
    }
}

/// `TryCatch`: children 1..n−1 run as a sequence; on a failure the last child (the catch
/// branch) runs and the node fails. With `catch_on_halt`, halting it during the try block
/// runs the catch branch too.
#[derive(Default)]
struct TryCatch {
    current: usize,
    skipped: usize,
    in_catch: bool,
}

impl Behavior for TryCatch {
    fn tick(&mut self, ctx: &mut Ctx<'_>) -> Result<S, TickError> {
        let n = ctx.child_count();
        if n < 2 {
            return Err(ctx.error("TryCatch requires at least 2 children"));
        }
        if !ctx.status().is_active() {
            self.skipped = 0;
            self.in_catch = false;
        }
        ctx.set_status(S::Running);
        let tries = n - 1;
        loop {
            if self.in_catch {
                if ctx.tick_child(n - 1)? == S::Running {
                    return Ok(S::Running);
                }
                ctx.reset_children()?;
                self.current = 0;
                self.in_catch = false;
                return Ok(S::Failure);
            }
            let mut failed = false;
            while self.current < tries {
                match ctx.tick_child(self.current)? {
                    S::Running => return Ok(S::Running),
                    S::Failure => {
                        ctx.reset_children()?;
                        self.current = 0;
                        self.in_catch = true;
                        failed = true;
                        break;
                    }
                    S::Success => self.current += 1,
                    S::Skipped => {
                        self.current += 1;
                        self.skipped += 1;
                    }
                    S::Idle => return Err(idle_error(ctx)),
                }
            }
            if failed {
                continue;
            }
            let all_skipped = self.skipped == tries;
            ctx.reset_children()?;
            self.current = 0;
            self.skipped = 0;
            return Ok(if all_skipped { S::Skipped } else { S::Success });
        }
    }
    fn halt(&mut self, ctx: &mut Ctx<'_>) -> Result<(), TickError> {
        let catch_on_halt = bool_input(ctx, "catch_on_halt").unwrap_or(false);
        let n = ctx.child_count();
        if catch_on_halt && !self.in_catch && ctx.status().is_active() && n >= 2 {
            for i in 0..n - 1 {
                ctx.halt_child(i)?;
            }
            if ctx.tick_child(n - 1)? == S::Running {
                ctx.halt_child(n - 1)?;
            }
        }
        self.current = 0;
        self.skipped = 0;
        self.in_catch = false;
        ctx.reset_children()
    }
}

/// `Switch2`..`Switch6`: ticks the child whose `case_K` equals `variable` (compared as
/// strings, then integers, then numbers), else the last (default) child. Does not mark
/// itself RUNNING first.
struct Switch {
    cases: usize,
    running: Option<usize>,
}

fn same_case(a: &str, b: &str) -> bool {
    if a == b {
        return true;
    }
    if let (Ok(x), Ok(y)) = (a.parse::<i64>(), b.parse::<i64>()) {
        return x == y;
    }
    if let (Ok(x), Ok(y)) = (a.parse::<f64>(), b.parse::<f64>()) {
        return (x - y).abs() <= f64::from(f32::EPSILON);
    }
    false
}

impl Behavior for Switch {
    fn tick(&mut self, ctx: &mut Ctx<'_>) -> Result<S, TickError> {
        if ctx.child_count() != self.cases + 1 {
            return Err(
                ctx.error("Wrong number of children in SwitchNode; must be (num_cases + default)")
            );
        }
        let mut chosen = self.cases;
        if let Ok(Some(var)) = ctx.input("variable") {
            let var = var.to_text();
            for k in 0..self.cases {
                if let Ok(Some(Value::Str(c))) = ctx.input(&format!("case_{}", k + 1))
                    && same_case(&var, &c)
                {
                    chosen = k;
                    break;
                }
            }
        }
        if let Some(r) = self.running
            && r != chosen
        {
            ctx.halt_child(r)?;
        }
        let st = ctx.tick_child(chosen)?;
        match st {
            S::Skipped => self.running = None,
            S::Running => self.running = Some(chosen),
            _ => {
                ctx.reset_children()?;
                self.running = None;
            }
        }
        Ok(st)
    }
    fn halt(&mut self, ctx: &mut Ctx<'_>) -> Result<(), TickError> {
        self.running = None;
        ctx.reset_children()
    }
}
