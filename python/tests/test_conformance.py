"""Python nodes behave like the engine's own on BehaviorTree.CPP's recorded behaviour.

The conformance cases (bt-core/tests/conformance/cases, recorded from BehaviorTree.CPP
4.10.0) run on five test leaves (BBCondition, CheckBool, RunningN, Counter, StatusFromBB)
that the reference tracer defines. Here they are written in Python, registered through
sot_bt.bt, and each case is traced by a Python loop that prints what `bt-trace run` prints:
every status change, the root's status per tick, the result. The lines must equal the
recording. Cases that need what Python nodes do not see are left out, each with its reason:
`--trace` (the engine's tick and halt events), error cases (compared on their prefix
only), `--sleep-ms`, `--plugin`, `--btlog`, `--groot2`; `--dump-bb`'s blackboard line is not
compared (its JSON is the engine's own printer).
"""

import os
from pathlib import Path

import pytest

from sot_bt import bt

CASES = Path(__file__).resolve().parents[2] / "bt-core" / "tests" / "conformance" / "cases"
UNSUPPORTED = {"--trace", "--sleep-ms", "--plugin", "--btlog", "--groot2"}
STATUSES = {"SUCCESS", "FAILURE", "RUNNING", "SKIPPED"}


def truthy(v):
    if v is None:
        return False
    if isinstance(v, str):
        return v not in ("", "0", "false", "FALSE", "False")
    return v != 0


class RunningN:
    """RUNNING `n` times, then `result` (the tracer's defaults when a port does not read)."""

    def __init__(self):
        self.count = 0

    @staticmethod
    def provided_ports():
        return [bt.input_port("n", "int", "1"), bt.input_port("result", "status", "SUCCESS")]

    def tick(self, ctx):
        if ctx.status == "IDLE":
            self.count = 0
        try:
            n = ctx.get_input("n")
            n = 1 if n is None else int(float(n))
        except (bt.BtError, ValueError):
            n = 1
        if self.count < n:
            self.count += 1
            return "RUNNING"
        try:
            r = ctx.get_input("result")
        except bt.BtError:
            r = None
        return r if r in STATUSES else "SUCCESS"

    def on_halted(self):
        self.count = 0


def counter(ctx):
    key = str(ctx.get_input("key"))
    result = ctx.get_input("result")
    if result not in STATUSES or result == "RUNNING":
        raise ValueError(f"Counter cannot return {result}")
    v = ctx.get_entry(key)
    if v is None or v == "":
        v = 0.0
    v = float(v)
    ctx.set_entry(key, int(v) + 1)
    return result


def status_from_bb(ctx):
    v = ctx.get_entry(str(ctx.get_input("key")))
    if v is None or v == "":
        return "FAILURE"
    v = str(v)
    if v not in STATUSES:
        raise ValueError(f"entry holds `{v}`, not a status")
    return v


def register(f):
    f.register_condition("BBCondition", lambda ctx: truthy(ctx.get_entry(str(ctx.get_input("key")))),
                         ports=[bt.input_port("key", "string")])
    f.register_condition("CheckBool", lambda ctx: ctx.get_input("value") is True,
                         ports=[bt.input_port("value", "bool")])
    f.register_action("RunningN", RunningN)
    f.register_action("Counter", counter,
                      ports=[bt.input_port("key", "string", "counter"), bt.input_port("result", "status", "SUCCESS")])
    f.register_action("StatusFromBB", status_from_bb, ports=[bt.input_port("key", "string")])


def typed(kv):
    """`KEY=VALUE` as bt-trace reads it."""
    k, v = kv.split("=", 1)
    for prefix, conv in (("str:", str), ("int:", int), ("double:", float), ("bool:", lambda t: t == "true")):
        if v.startswith(prefix):
            return k, conv(v[len(prefix):])
    if v in ("true", "false"):
        return k, v == "true"
    try:
        return k, int(v)
    except ValueError:
        pass
    if v and all(c.isdigit() or c in "+-.eE" for c in v):
        try:
            return k, float(v)
        except ValueError:
            pass
    return k, v


def trace(case):
    args = (case / "args").read_text().splitlines() if (case / "args").exists() else []
    opts = {"max": 100, "tree": None, "once": False, "bb": [], "set": [], "keep": False,
            "no_idle": False, "halt": False}
    it = iter(args)
    for a in it:
        if a == "--max-ticks":
            opts["max"] = int(next(it))
        elif a == "--tree":
            opts["tree"] = next(it)
        elif a == "--mode":
            opts["once"] = next(it) == "once"
        elif a == "--bb":
            opts["bb"].append(next(it))
        elif a == "--set":
            n, kv = next(it).split(":", 1)
            opts["set"].append((int(n), kv))
        elif a == "--keep-going":
            opts["keep"] = True
        elif a == "--no-idle":
            opts["no_idle"] = True
        elif a == "--halt-at-end":
            opts["halt"] = True
    f = bt.Factory()
    register(f)
    f.load_file(case / "tree.xml")
    tree = f.create_tree(opts["tree"])
    tree.watch()
    for kv in opts["bb"]:
        tree.set(*typed(kv))
    out = []

    def flush(t):
        for uid, path, prev, status in tree.transitions():
            if not (opts["no_idle"] and status == "IDLE"):
                out.append(f"tick={t} uid={uid} path={path} prev={prev} status={status}")

    last, ticks = "IDLE", opts["max"]
    for t in range(1, opts["max"] + 1):
        for n, kv in opts["set"]:
            if n == t:
                tree.set(*typed(kv))
        s = tree.tick_once() if opts["once"] else tree.tick_exactly_once()
        flush(t)
        last = s
        out.append(f"tick={t} root={s}")
        if s != "RUNNING" and not opts["keep"]:
            ticks = t
            break
    if opts["halt"]:
        tree.halt()
        flush(-1)
    out.append(f"result ticks={ticks} status={last}")
    return out


def eligible():
    cases = []
    for case in sorted(CASES.iterdir()):
        args = (case / "args").read_text().splitlines() if (case / "args").exists() else []
        if (case / "compare-error-prefix-only").exists() or UNSUPPORTED & set(args):
            continue
        cases.append(case)
    return cases


def test_enough_cases_are_compared():
    assert CASES.is_dir(), f"{CASES}: the conformance cases are part of the repository"
    n = len(eligible())
    assert n >= 30, f"only {n} cases qualify"


@pytest.mark.parametrize("case", eligible(), ids=lambda c: c.name)
def test_python_leaves_trace_as_behaviortree_cpp_did(case):
    expected = [l for l in (case / "expected").read_text().splitlines()
                if not l.startswith("bb ") and not l.startswith("exit=")]
    assert trace(case) == expected
