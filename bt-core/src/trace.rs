//! The conformance tracer behind `bt-trace run` and `bt-trace bench`, as a library so that
//! tests can run the conformance cases in-process. Its output format is the contract of
//! `tests/conformance/README.md` (a copy of `shared/conformance/bt`); its five test leaf nodes (`BBCondition`, `CheckBool`,
//! `RunningN`, `Counter`, `StatusFromBB`) are registered by [`register_test_nodes`].

use std::fmt::Write as _;
use std::path::Path;
use std::sync::atomic::{AtomicBool, AtomicI64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use crate::nodes::NodeManifest;
use crate::value::{PortType, Value, parse_bool};
use crate::{Behavior, Ctx, Event, Factory, NodeKind, NodeStatus, PortDecl, TickError, TickMode};

/// Output lines, shared with the tree's observer.
#[derive(Clone, Default)]
struct Out(Arc<Mutex<String>>);

impl Out {
    fn line(&self, l: &str) {
        let mut g = self
            .0
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner);
        g.push_str(l);
        g.push('\n');
    }
    fn take(&self) -> String {
        std::mem::take(
            &mut *self
                .0
                .lock()
                .unwrap_or_else(std::sync::PoisonError::into_inner),
        )
    }
}

#[derive(Default)]
struct Options {
    max_ticks: i64,
    tree: Option<String>,
    once: bool,
    bb: Vec<String>,
    set: Vec<(i64, String)>,
    sleep_ms: Option<u64>,
    keep_going: bool,
    no_idle: bool,
    trace: bool,
    dump_bb: bool,
    halt_at_end: bool,
    btlog: Option<String>,
    groot2: Option<u16>,
    max_nodes: Option<usize>,
    plugins: Vec<String>,
}

fn parse_options(args: &[String]) -> Result<Options, String> {
    let mut o = Options {
        max_ticks: 100,
        ..Options::default()
    };
    let mut i = 0;
    while i < args.len() {
        let a = args[i].as_str();
        let mut value = || {
            i += 1;
            args.get(i)
                .cloned()
                .ok_or_else(|| format!("{a} needs a value"))
        };
        match a {
            "--max-ticks" => {
                o.max_ticks = value()?.parse().map_err(|_| "--max-ticks: not a number")?;
            }
            "--tree" => o.tree = Some(value()?),
            "--plugin" => o.plugins.push(value()?),
            "--max-nodes" => {
                o.max_nodes = Some(
                    value()?
                        .parse()
                        .map_err(|_| "--max-nodes: not a whole number")?,
                );
            }
            "--mode" => {
                o.once = match value()?.as_str() {
                    "once" => true,
                    "exactly" => false,
                    m => return Err(format!("--mode: unknown mode {m}")),
                }
            }
            "--bb" => o.bb.push(value()?),
            "--set" => {
                let v = value()?;
                let (n, kv) = v.split_once(':').ok_or("--set takes N:KEY=VALUE")?;
                o.set.push((
                    n.parse().map_err(|_| "--set: bad tick number")?,
                    kv.to_owned(),
                ));
            }
            "--sleep-ms" => {
                o.sleep_ms = Some(value()?.parse().map_err(|_| "--sleep-ms: not a number")?);
            }
            "--keep-going" => o.keep_going = true,
            "--no-idle" => o.no_idle = true,
            "--trace" => o.trace = true,
            "--dump-bb" => o.dump_bb = true,
            "--halt-at-end" => o.halt_at_end = true,
            "--btlog" => o.btlog = Some(value()?),
            "--groot2" => {
                let v = value()?;
                o.groot2 = Some(v.parse().map_err(|_| format!("--groot2 {v}: not a port"))?);
            }
            other => return Err(format!("unknown option {other}")),
        }
        i += 1;
    }
    Ok(o)
}

/// `KEY=VALUE` typed as the conformance README says.
fn typed(kv: &str) -> Result<(String, Value), String> {
    let (k, v) = kv
        .split_once('=')
        .ok_or_else(|| format!("`{kv}` is not KEY=VALUE"))?;
    let value = if let Some(t) = v.strip_prefix("str:") {
        Value::Str(t.into())
    } else if let Some(t) = v.strip_prefix("int:") {
        Value::Int(t.parse::<i32>().map_err(|e| e.to_string())?.into())
    } else if let Some(t) = v.strip_prefix("double:") {
        Value::Double(t.parse().map_err(|_| format!("`{t}` is not a double"))?)
    } else if let Some(t) = v.strip_prefix("bool:") {
        Value::Int(parse_bool(t)?.into())
    } else if v == "true" || v == "false" {
        Value::Int(i64::from(v == "true"))
    } else if let Ok(i) = v.parse::<i32>() {
        Value::Int(i.into())
    } else if !v.is_empty()
        && v.parse::<f64>().is_ok()
        && v.chars().all(|c| c.is_ascii_digit() || "+-.eE".contains(c))
    {
        Value::Double(v.parse().unwrap_or(0.0))
    } else {
        Value::Str(v.into())
    };
    Ok((k.to_owned(), value))
}

fn one_line(s: &str) -> String {
    s.replace(['\n', '\r'], " ")
}

/// Runs `bt-trace run XML ARGS...`: returns what it prints and its exit status
/// (0, 2 after a create error, 3 after a tick error, 64 for a usage error).
pub fn run(xml: &Path, args: &[String]) -> (String, u8) {
    let sink = Out::default();
    let code = run_into(xml, args, &sink);
    (sink.take(), code)
}

fn run_into(xml: &Path, args: &[String], sink: &Out) -> u8 {
    let out = |l: &str| sink.line(l);
    let opts = match parse_options(args) {
        Ok(o) => o,
        Err(e) => {
            out(&format!("usage error: {e}"));
            return 64;
        }
    };
    let trace = Arc::new(AtomicBool::new(opts.trace));
    let mut factory = Factory::new();
    if let Some(n) = opts.max_nodes {
        factory.set_limits(crate::xml::Limits {
            max_nodes: n,
            ..*factory.limits()
        });
    }
    register_test_nodes(&mut factory);
    if let Err(e) = load_plugins(&mut factory, &opts.plugins) {
        out(&format!("error stage=create msg={}", one_line(&e)));
        return 2;
    }
    let mut tree = match factory
        .load_file(xml)
        .and_then(|()| factory.create_tree(opts.tree.as_deref()))
    {
        Ok(t) => t,
        Err(e) => {
            out(&format!("error stage=create msg={}", one_line(&e.message)));
            return 2;
        }
    };
    let tick = Arc::new(AtomicI64::new(0));
    let quiet_status = Arc::new(AtomicBool::new(false));
    {
        let (tick, quiet, trace) = (tick.clone(), quiet_status.clone(), trace.clone());
        let no_idle = opts.no_idle;
        let sink = sink.clone();
        tree.observe(move |ev| {
            let out = |l: &str| sink.line(l);
            let t = tick.load(Ordering::Relaxed);
            match ev {
                Event::Status {
                    uid,
                    path,
                    prev,
                    status,
                } => {
                    if quiet.load(Ordering::Relaxed) || (no_idle && *status == NodeStatus::Idle) {
                        return;
                    }
                    out(&format!(
                        "tick={t} uid={uid} path={path} prev={prev} status={status}"
                    ));
                }
                Event::Ticked { uid, path, status } if trace.load(Ordering::Relaxed) => {
                    out(&format!(
                        "tick={t} uid={uid} path={path} event=tick returned={status}"
                    ));
                }
                Event::Note { uid, path, text } if trace.load(Ordering::Relaxed) => {
                    out(&format!("tick={t} uid={uid} path={path} event={text}"));
                }
                _ => {}
            }
        });
    }
    let btlog = match &opts.btlog {
        Some(p) => match crate::log::FileLogger2::attach(Path::new(p), &mut tree, &factory) {
            Ok(l) => Some(l),
            Err(e) => {
                out(&format!("error stage=create msg=cannot write {p}: {e}"));
                return 2;
            }
        },
        None => None,
    };
    // Kept alive for the whole run: Groot2 watches it (and may pause it at a breakpoint).
    #[cfg(feature = "groot2")]
    let _groot2 = match opts.groot2 {
        Some(port) => match crate::groot2::Groot2Publisher::attach(&mut tree, &factory, port) {
            Ok(p) => Some(p),
            Err(e) => {
                out(&format!("error stage=create msg={e}"));
                return 2;
            }
        },
        None => None,
    };
    #[cfg(not(feature = "groot2"))]
    if opts.groot2.is_some() {
        out("error stage=create msg=--groot2: bt-trace was built without the groot2 feature");
        return 2;
    }
    for kv in &opts.bb {
        let applied = typed(kv).and_then(|(k, v)| tree.blackboards().set(0, &k, v));
        if let Err(e) = applied {
            out(&format!(
                "error stage=create msg=--bb {kv}: {}",
                one_line(&e)
            ));
            return 2;
        }
    }
    let mode = if opts.once {
        TickMode::Once
    } else {
        TickMode::ExactlyOnce
    };
    let mut last = NodeStatus::Idle;
    let mut failed = false;
    let mut ticks = opts.max_ticks;
    for t in 1..=opts.max_ticks {
        tick.store(t, Ordering::Relaxed);
        for (n, kv) in &opts.set {
            if *n == t
                && let Err(e) = typed(kv).and_then(|(k, v)| tree.blackboards().set(0, &k, v))
            {
                out(&format!(
                    "error stage=tick tick={t} msg=--set {kv}: {}",
                    one_line(&e)
                ));
                failed = true;
            }
        }
        if failed {
            ticks = t;
            break;
        }
        match tree.tick(mode) {
            Ok(s) => {
                last = s;
                out(&format!("tick={t} root={s}"));
                if s != NodeStatus::Running && !opts.keep_going {
                    ticks = t;
                    break;
                }
            }
            Err(e) => {
                out(&format!("error stage=tick tick={t} msg={}", one_line(&e.0)));
                failed = true;
                ticks = t;
                break;
            }
        }
        if let Some(ms) = opts.sleep_ms
            && t < opts.max_ticks
        {
            let end = Instant::now() + Duration::from_millis(ms);
            loop {
                match tree.poll_timers() {
                    Ok(false) => {}
                    Ok(true) => break,
                    Err(e) => {
                        out(&format!("error stage=tick tick={t} msg={}", one_line(&e.0)));
                        failed = true;
                        break;
                    }
                }
                let now = Instant::now();
                if now >= end {
                    break;
                }
                let until = tree.next_timer().map_or(end, |n| n.min(end));
                std::thread::sleep(
                    until
                        .saturating_duration_since(now)
                        .min(Duration::from_millis(50)),
                );
            }
            tree.take_wake_up();
            if failed {
                ticks = t;
                break;
            }
        }
    }
    if opts.halt_at_end {
        tick.store(-1, Ordering::Relaxed);
        // The contract has no line for a failing halt; the status lines show how far it got.
        let _ = tree.halt_tree();
    }
    out(&format!("result ticks={ticks} status={last}"));
    if opts.dump_bb {
        out(&format!("bb {}", tree.blackboards().dump_json()));
    }
    if let Some(l) = &btlog {
        let _ = l.flush();
    }
    tick.store(0, Ordering::Relaxed);
    quiet_status.store(true, Ordering::Relaxed);
    let _ = tree.halt_tree();
    if failed { 3 } else { 0 }
}

/// A generated tree of about `nodes` nodes: Sequences of 10 children, leaves `AlwaysSuccess`.
pub fn generated_tree(nodes: usize) -> String {
    fn build(out: &mut String, budget: &mut usize) {
        if *budget <= 1 {
            out.push_str("<AlwaysSuccess/>");
            *budget = budget.saturating_sub(1);
            return;
        }
        *budget -= 1;
        out.push_str("<Sequence>");
        let share = *budget / 10;
        for i in 0..10 {
            if *budget == 0 {
                break;
            }
            let mut b = if i == 9 {
                *budget
            } else {
                share.max(1).min(*budget)
            };
            *budget -= b;
            build(out, &mut b);
            *budget += b;
        }
        out.push_str("</Sequence>");
    }
    let mut out = String::from("<root BTCPP_format=\"4\"><BehaviorTree ID=\"Gen\">");
    let mut budget = nodes;
    build(&mut out, &mut budget);
    out.push_str("</BehaviorTree></root>");
    out
}

/// Load time (parse + instantiate, median of `reps`) of generated trees of each size:
/// `(nodes, ms)` pairs, to show that loading scales linearly.
pub fn loading_scaling(sizes: &[usize], reps: usize) -> Result<Vec<(usize, f64)>, String> {
    let mut out = Vec::new();
    for &n in sizes {
        let text = generated_tree(n);
        let mut times = Vec::new();
        let mut count = 0;
        for _ in 0..reps.max(1) {
            let mut f = Factory::new();
            let t0 = Instant::now();
            f.load_text(&text).map_err(|e| e.message)?;
            let t = f.create_tree(None).map_err(|e| e.message)?;
            times.push(t0.elapsed().as_secs_f64() * 1e3);
            count = t.node_count();
        }
        times.sort_by(f64::total_cmp);
        out.push((count, times[times.len() / 2]));
    }
    Ok(out)
}

/// Median load-and-instantiate time (ms) of documents with each of `counts` tree
/// definitions (each `<AlwaysSuccess/>`, the main tree a SubTree of the last one), over
/// `reps` runs: `bt-trace bench --scaling`'s `bt-load-defs` lines. Linear means the time per
/// definition stays flat as the count grows.
pub fn definitions_scaling(counts: &[usize], reps: usize) -> Result<Vec<(usize, f64)>, String> {
    let mut out = Vec::new();
    for &n in counts {
        let n = n.max(1);
        let mut text = String::with_capacity(n * 64);
        text.push_str("<root BTCPP_format=\"4\" main_tree_to_execute=\"Main\">\n");
        let _ = writeln!(
            text,
            "<BehaviorTree ID=\"Main\"><SubTree ID=\"T{}\"/></BehaviorTree>",
            n - 1
        );
        for i in 0..n {
            let _ = writeln!(
                text,
                "<BehaviorTree ID=\"T{i}\"><AlwaysSuccess/></BehaviorTree>"
            );
        }
        text.push_str("</root>\n");
        let mut times = Vec::new();
        for _ in 0..reps.max(1) {
            let mut f = Factory::new();
            let t0 = Instant::now();
            f.load_text(&text).map_err(|e| e.message)?;
            let _t = f.create_tree(None).map_err(|e| e.message)?;
            times.push(t0.elapsed().as_secs_f64() * 1e3);
        }
        times.sort_by(f64::total_cmp);
        out.push((n, times[times.len() / 2]));
    }
    Ok(out)
}

/// The TreeNodesModel of the built-in and test nodes (`bt-trace models`).
pub fn models() -> String {
    let mut f = Factory::new();
    register_test_nodes(&mut f);
    f.tree_nodes_model_document()
}

/// [`models`] with the node types of node plugins too (`bt-trace models --plugin FILE`).
pub fn models_with(plugins: &[String]) -> Result<String, String> {
    let mut f = Factory::new();
    register_test_nodes(&mut f);
    load_plugins(&mut f, plugins)?;
    Ok(f.tree_nodes_model_document())
}

/// Loads node plugins onto `f` (`--plugin FILE`, in order).
fn load_plugins(f: &mut Factory, plugins: &[String]) -> Result<(), String> {
    #[cfg(feature = "plugins")]
    for p in plugins {
        f.load_plugin(Path::new(p)).map_err(|e| e.to_string())?;
    }
    #[cfg(not(feature = "plugins"))]
    if let Some(p) = plugins.first() {
        let _ = f;
        return Err(format!(
            "--plugin {p}: bt-core was built without its plugins feature"
        ));
    }
    Ok(())
}

/// Figures of `bt-trace bench`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BenchFigures {
    /// Nodes in the tree.
    pub nodes: usize,
    /// Median of 20 parse + instantiate runs (or `--parse-reps N`), ms.
    pub parse_ms: f64,
    /// How many parses `parse_ms` is the median of.
    pub parse_reps: usize,
    /// Median of 3 runs of 2 s, ticks per second (with `--ticks N`: over those N ticks).
    pub ticks_per_s: f64,
    /// `N` of `--ticks N`, when given.
    pub fixed_ticks: Option<u64>,
}

/// The median of sorted `v` (not empty).
fn median(v: &[f64]) -> f64 {
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        (v[n / 2 - 1] + v[n / 2]) / 2.0
    }
}

/// Runs `bt-trace bench XML [--bb KEY=VALUE]... [--ticks N] [--parse-reps N]` as the
/// reference measured it (`tests/conformance/bench/README.md`; `--parse-reps` as the
/// reference's, 20 by default); `--ticks N` ticks exactly N times instead of
/// the three timed runs, for instruction counts.
pub fn bench(xml: &Path, args: &[String]) -> Result<BenchFigures, String> {
    let mut bb = Vec::new();
    let mut fixed_ticks: Option<u64> = None;
    let mut parse_reps = 20;
    let mut i = 0;
    while i < args.len() {
        if args[i] == "--bb" && i + 1 < args.len() {
            bb.push(args[i + 1].clone());
            i += 2;
        } else if args[i] == "--parse-reps" && i + 1 < args.len() {
            parse_reps = args[i + 1]
                .parse()
                .ok()
                .filter(|n: &usize| (1..=100_000).contains(n))
                .ok_or_else(|| {
                    format!(
                        "--parse-reps needs a count from 1 to 100000, got `{}`",
                        args[i + 1]
                    )
                })?;
            i += 2;
        } else if args[i] == "--ticks" && i + 1 < args.len() {
            let n = args[i + 1]
                .parse()
                .map_err(|_| format!("--ticks needs a count, got `{}`", args[i + 1]))?;
            fixed_ticks = Some(n);
            i += 2;
        } else {
            return Err(format!("unknown option {}", args[i]));
        }
    }
    let text = std::fs::read_to_string(xml).map_err(|e| format!("{}: {e}", xml.display()))?;
    let factory = || {
        let mut f = Factory::new();
        register_test_nodes(&mut f);
        f
    };
    let load = |f: &mut Factory| -> Result<crate::Tree, String> {
        f.load_text_at(&text, xml).map_err(|e| e.message)?;
        f.create_tree(None).map_err(|e| e.message)
    };
    let set_bb = |t: &mut crate::Tree| -> Result<(), String> {
        for kv in &bb {
            let (k, v) = typed(kv)?;
            t.blackboards().set(0, &k, v)?;
        }
        Ok(())
    };
    let mut parse_ms = Vec::new();
    let mut nodes = 0;
    for _ in 0..parse_reps {
        // As the reference: the factory and its registrations are not timed.
        let mut f = factory();
        let t0 = Instant::now();
        let t = load(&mut f)?;
        parse_ms.push(t0.elapsed().as_secs_f64() * 1e3);
        nodes = t.node_count();
    }
    let build = || -> Result<crate::Tree, String> {
        let mut t = load(&mut factory())?;
        set_bb(&mut t)?;
        Ok(t)
    };
    let mut tree = build()?;
    let check = tree.tick(TickMode::ExactlyOnce).map_err(|e| e.0)?;
    if check != NodeStatus::Success {
        return Err(format!("the checking tick returned {check}, not SUCCESS"));
    }
    // A fixed number of ticks instead of timed runs: for instruction counts under
    // `valgrind --tool=callgrind`, which do not depend on how busy the machine is.
    if let Some(n) = fixed_ticks {
        let t0 = Instant::now();
        for _ in 0..n {
            tree.tick(TickMode::ExactlyOnce).map_err(|e| e.0)?;
        }
        parse_ms.sort_by(f64::total_cmp);
        return Ok(BenchFigures {
            nodes,
            parse_ms: median(&parse_ms),
            parse_reps,
            ticks_per_s: n as f64 / t0.elapsed().as_secs_f64(),
            fixed_ticks,
        });
    }
    let mut rates = Vec::new();
    for _ in 0..3 {
        for _ in 0..100 {
            tree.tick(TickMode::ExactlyOnce).map_err(|e| e.0)?;
        }
        let t0 = Instant::now();
        let mut n = 0u64;
        while t0.elapsed() < Duration::from_secs(2) {
            for _ in 0..16 {
                tree.tick(TickMode::ExactlyOnce).map_err(|e| e.0)?;
            }
            n += 16;
        }
        rates.push(n as f64 / t0.elapsed().as_secs_f64());
    }
    parse_ms.sort_by(f64::total_cmp);
    rates.sort_by(f64::total_cmp);
    Ok(BenchFigures {
        nodes,
        parse_ms: median(&parse_ms),
        parse_reps,
        ticks_per_s: rates[1],
        fixed_ticks,
    })
}

// ---------------------------------------------------------------------------------------
// The five test leaf nodes of the conformance README.

/// Registers the five test leaf nodes of the conformance suite.
pub fn register_test_nodes(f: &mut Factory) {
    let nodes = [
        NodeManifest::simple::<BbCondition>(
            "BBCondition",
            NodeKind::Condition,
            vec![PortDecl::input("key", PortType::String, None, "entry name")],
        ),
        NodeManifest::simple::<CheckBool>(
            "CheckBool",
            NodeKind::Condition,
            vec![PortDecl::input(
                "value",
                PortType::Bool,
                None,
                "the bool to check",
            )],
        ),
        NodeManifest::simple::<RunningN>(
            "RunningN",
            NodeKind::Action,
            vec![
                PortDecl::input("n", PortType::Int, Some("1"), "ticks to stay RUNNING"),
                PortDecl::input("result", PortType::Status, Some("SUCCESS"), "final status"),
            ],
        ),
        NodeManifest::simple::<Counter>(
            "Counter",
            NodeKind::Action,
            vec![
                PortDecl::input("key", PortType::String, Some("counter"), "entry name"),
                PortDecl::input(
                    "result",
                    PortType::Status,
                    Some("SUCCESS"),
                    "status to return",
                ),
            ],
        ),
        NodeManifest::simple::<StatusFromBb>(
            "StatusFromBB",
            NodeKind::Action,
            vec![PortDecl::input("key", PortType::String, None, "entry name")],
        ),
    ];
    for n in nodes {
        // Registration fails only for a taken ID; the caller registered its own node first.
        let _ = f.register(n);
    }
}

fn entry_value(ctx: &Ctx<'_>, key: &str) -> Option<Value> {
    let (bbs, bb) = ctx.blackboard();
    bbs.get(bb, key).and_then(|e| e.value.clone())
}

fn key_input(ctx: &Ctx<'_>) -> Result<String, TickError> {
    Ok(ctx.require("key")?.to_text())
}

/// The entry named by the `key` port, read without copying the name when it is a literal.
fn keyed_value(ctx: &Ctx<'_>) -> Result<Option<Value>, TickError> {
    ctx.named_entry("key")
}

fn status_port(ctx: &Ctx<'_>, name: &str) -> Result<NodeStatus, TickError> {
    let v = ctx.require(name)?.to_text();
    NodeStatus::parse(&v).ok_or_else(|| ctx.error(&format!("`{v}` is not a status")))
}

#[derive(Default)]
struct BbCondition;

impl Behavior for BbCondition {
    fn tick(&mut self, ctx: &mut Ctx<'_>) -> Result<NodeStatus, TickError> {
        let truthy = match keyed_value(ctx)? {
            None => false,
            Some(Value::Int(i)) => i != 0,
            Some(Value::Double(d)) => d != 0.0,
            Some(Value::Str(s)) => !matches!(s.as_str(), "" | "0" | "false" | "FALSE" | "False"),
        };
        Ok(if truthy {
            NodeStatus::Success
        } else {
            NodeStatus::Failure
        })
    }
}

#[derive(Default)]
struct CheckBool;

impl Behavior for CheckBool {
    fn tick(&mut self, ctx: &mut Ctx<'_>) -> Result<NodeStatus, TickError> {
        let ok = matches!(ctx.input("value"), Ok(Some(Value::Int(1))));
        Ok(if ok {
            NodeStatus::Success
        } else {
            NodeStatus::Failure
        })
    }
}

#[derive(Default)]
struct RunningN {
    count: i64,
}

impl Behavior for RunningN {
    fn tick(&mut self, ctx: &mut Ctx<'_>) -> Result<NodeStatus, TickError> {
        if ctx.status() == NodeStatus::Idle {
            self.count = 0;
        }
        // As the tracer's node: an input it cannot read (an entry that does not exist, a value
        // that does not convert) leaves its default, n = 1 and SUCCESS. (BehaviorTree.CPP's
        // getInput of a missing entry is an error; the tracer's node ignores it.)
        let n = match ctx.input("n") {
            Ok(Some(Value::Int(i))) => i,
            Ok(Some(v)) => v.as_f64().map_or(1, |d| d as i64),
            Ok(None) | Err(_) => 1,
        };
        if self.count < n {
            self.count += 1;
            return Ok(NodeStatus::Running);
        }
        Ok(status_port(ctx, "result").unwrap_or(NodeStatus::Success))
    }
    fn halt(&mut self, ctx: &mut Ctx<'_>) -> Result<(), TickError> {
        if ctx.status() == NodeStatus::Running {
            self.count = 0;
            ctx.note("onHalted");
        }
        Ok(())
    }
}

#[derive(Default)]
struct Counter;

impl Behavior for Counter {
    fn tick(&mut self, ctx: &mut Ctx<'_>) -> Result<NodeStatus, TickError> {
        let key = key_input(ctx)?;
        let result = status_port(ctx, "result")?;
        if result == NodeStatus::Running {
            return Err(ctx.error("Counter cannot return RUNNING"));
        }
        let v = match entry_value(ctx, &key) {
            None => 0.0,
            Some(Value::Str(s)) if s.is_empty() => 0.0,
            Some(Value::Str(s)) => s
                .trim()
                .parse::<f64>()
                .map_err(|_| ctx.error(&format!("entry [{key}] holds `{s}`, not a number")))?,
            Some(v) => v.as_f64().unwrap_or(0.0),
        };
        ctx.bb_set(&key, Value::Int(i64::from(v as i32) + 1))?;
        Ok(result)
    }
}

#[derive(Default)]
struct StatusFromBb;

impl Behavior for StatusFromBb {
    fn tick(&mut self, ctx: &mut Ctx<'_>) -> Result<NodeStatus, TickError> {
        let key = key_input(ctx)?;
        let text = match entry_value(ctx, &key) {
            None => return Ok(NodeStatus::Failure),
            Some(v) => v.to_text(),
        };
        if text.is_empty() {
            return Ok(NodeStatus::Failure);
        }
        match NodeStatus::parse(&text) {
            Some(s) if s != NodeStatus::Idle => Ok(s),
            _ => Err(ctx.error(&format!("entry [{key}] holds `{text}`, not a status"))),
        }
    }
    fn halt(&mut self, ctx: &mut Ctx<'_>) -> Result<(), TickError> {
        ctx.note("halt");
        Ok(())
    }
}
