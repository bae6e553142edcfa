#!/usr/bin/env python3
"""Times DAQP on the levels sot-core's cascade solved, and on its QPs, and prints the ratios.

Input: the JSON lines of `sotbt bench --stacks ... --dump-qps FILE` (one QP per line, as the
cascade gave it to its backend, with the native answer `x`) and of `--dump-levels FILE` (each
stack's levels at each state, as the solver reads them, with the native qdot), and the
command that times the native cycle on the same stacks and states (`sotbt bench --stacks
...`, which prints one `hqp-stack` line per stack). Native and DAQP are timed in alternate
rounds so that a slow spell of this shared machine falls on both. DAQP's time is its
solver-only time, what it spends in C without Python's call: its own `setup_time` (the
factorisations) plus `solve_time` (the active set), the median of a few solves. Per stack:

- `daqp_us`: the reference cascade (scripts/hqp_reference.py: one DAQP QP per level over
  (qdot, w), equality slacks eliminated, the levels above frozen) on the same levels, summed
  over the cycle. `ratio` = native whole cycle (kinematics, task rows and the cascade) over
  it; `max_dx` the largest difference of its qdot from the native one; `daqp_failures` the
  states where DAQP failed a level (the levels it solved count).
- `own_qps_daqp_us`: DAQP on exactly the QPs the native cascade solved, whose reductions
  (the zero shortcut, screening, eliminated slacks) are already made: the floor a cascade of
  ours on DAQP could reach, stricter than the levels. `own_qps_ratio` = native cycle over
  it, `qp_ratio` native QP solves over it; `own_qps_call_us` the same solves timed around
  the Python call; `own_qps_failures` the QPs DAQP did not solve (it calls some
  near-degenerate vertices of the Panda's levels infeasible, whatever its settings, where
  the native answer meets every row to 1e-15). Their time counts.

- `rows_us`: the native bench's time for the stack's task updates alone (kinematics and
  rows, no cascade: `sotbt bench --stacks`), and `rows_ratio` = it over `daqp_us`: the
  ratio that a cascade whose QPs cost nothing would reach, a floor for `ratio`.
- `daqp_call_us`: the reference cascade's DAQP solves timed around the Python call
  (`daqp.solve`, as a Python caller sees it), and `call_ratio` = native cycle over it.

Medians are over the states, then over the rounds; `*_range` the rounds' spread.

DAQP is a benchmark baseline only, never a dependency of the library.
"""
import json
import os
import shlex
import statistics
import subprocess
import sys
import time
from collections import defaultdict

import daqp
import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from hqp_reference import Failed, cascade  # noqa: E402

BIG = 1e30  # DAQP's stand-in for an infinite bound


def qp_arrays(rec):
    n = rec["n"]
    h = np.array(rec["h"], dtype=float).reshape(n, n)
    g = np.array(rec["g"], dtype=float)
    m = len(rec["l"])
    c = np.array(rec["c"], dtype=float).reshape(m, n) if m else np.zeros((0, n))
    lo = np.array([-BIG if v is None else v for v in rec["l"]], dtype=float)
    up = np.array([BIG if v is None else v for v in rec["u"]], dtype=float)
    sense = np.where(lo == up, 5, 0).astype(np.int32)
    return h, g, c, lo, up, sense


def native_round(cmd):
    """One run of the native bench: its hqp-stack lines, by stack."""
    out = subprocess.run(shlex.split(cmd), check=True, capture_output=True, text=True).stdout
    native = {}
    for line in out.splitlines():
        if line.startswith("hqp-stack "):
            f = dict(kv.split("=", 1) for kv in line.split()[1:])
            native[f["stack"]] = f
    return native


def daqp_round(recs):
    """One pass of DAQP over every QP: per stack, the median over states of the cycle's C
    time and call time, the largest difference from the native answer, and the failures."""
    per_cycle = defaultdict(float)
    per_call = defaultdict(float)
    max_dx = defaultdict(float)
    failures = defaultdict(int)
    qps = defaultdict(int)
    repeats = 5  # DAQP's time per QP: the median of a few solves, like the native medians
    for rec, (h, g, c, lo, up, sense) in recs:
        key = (rec["stack"], rec["state"])
        times, calls = [], []
        for _ in range(repeats):
            t0 = time.perf_counter()
            if c.shape[0]:
                x, _, flag, info = daqp.solve(h, g, c, up, lo, sense)
            else:
                x, _, flag, info = daqp.solve(h, g, np.zeros((1, rec["n"])), np.array([BIG]), np.array([-BIG]))
            calls.append(time.perf_counter() - t0)
            times.append(info["setup_time"] + info["solve_time"])
        # A failed solve still took its time; it is counted, and its answer not compared.
        per_cycle[key] += statistics.median(times) * 1e6
        per_call[key] += statistics.median(calls) * 1e6
        qps[rec["stack"]] += 1
        if flag < 1:
            failures[rec["stack"]] += 1
            continue
        ref = np.array([0.0 if v is None else v for v in rec["x"]])
        max_dx[rec["stack"]] = max(max_dx[rec["stack"]], float(np.max(np.abs(np.array(x) - ref))))
    stacks = {s for s, _ in per_cycle}
    return {
        s: {
            "us": statistics.median(v for (t, _), v in per_cycle.items() if t == s),
            "call": statistics.median(v for (t, _), v in per_call.items() if t == s),
            "max_dx": max_dx[s],
            "failures": failures[s],
            "qps": qps[s],
        }
        for s in stacks
    }


def levels_of(rec):
    """The reference cascade's input from one `--dump-levels` line: per level, its rows
    (a, lb, ub, hard) with ±∞ (null) restored."""
    out = []
    for level in rec["levels"]:
        rows = []
        for r in level["rows"]:
            lb = -np.inf if r["lb"][0] is None else r["lb"][0]
            ub = np.inf if r["ub"][0] is None else r["ub"][0]
            rows.append((np.array(r["a"], dtype=float), lb, ub, r["hard"]))
        out.append(rows)
    return out


def cascade_round(levels):
    """One pass of the reference cascade (scripts/hqp_reference.py: one DAQP QP per level,
    the levels as the solver reads them) over every state: per stack, the median over states
    of DAQP's C time for the cascade, the largest difference of its qdot from the native one,
    and the states where DAQP failed a level (the time of the levels it did solve counts)."""
    per_state = defaultdict(float)
    per_call = defaultdict(float)
    max_dx = defaultdict(float)
    failures = defaultdict(int)
    for rec, lv in levels:
        key = (rec["stack"], rec["state"])
        t, calls, x, failed = [], [], None, False
        try:
            # Each level's QP solved a few times in a row, its median kept: the same warm
            # caches as the native medians and DAQP on the native QPs below.
            x, _, _ = cascade(lv, rec["n"], timing=t, repeats=5, call_timing=calls)
        except Failed:
            failed = True
        per_state[key] = sum(t) * 1e6
        per_call[key] = sum(calls) * 1e6
        if failed:
            failures[rec["stack"]] += 1
            continue
        ref = np.array([0.0 if v is None else v for v in rec["qdot"]])
        max_dx[rec["stack"]] = max(max_dx[rec["stack"]], float(np.max(np.abs(x - ref))))
    stacks = {s for s, _ in per_state}
    return {
        s: {
            "us": statistics.median(v for (t, _), v in per_state.items() if t == s),
            "call": statistics.median(v for (t, _), v in per_call.items() if t == s),
            "max_dx": max_dx[s],
            "failures": failures[s],
            "states": sum(1 for t, _ in per_state if t == s),
        }
        for s in stacks
    }


def main():
    if len(sys.argv) != 5:
        sys.exit("usage: bench_vs_daqp.py QPS.jsonl LEVELS.jsonl 'NATIVE BENCH COMMAND' ROUNDS")
    rounds = int(sys.argv[4])
    recs, order = [], []
    for line in open(sys.argv[1]):
        rec = json.loads(line)
        if rec["stack"] not in order:
            order.append(rec["stack"])
        recs.append((rec, qp_arrays(rec)))
    levels = []
    for line in open(sys.argv[2]):
        rec = json.loads(line)
        levels.append((rec, levels_of(rec)))
    natives, daqps, cascades = [], [], []
    for _ in range(max(rounds, 1)):
        natives.append(native_round(sys.argv[3]))
        daqps.append(daqp_round(recs))
        cascades.append(cascade_round(levels))
    for stack in order:
        if any(stack not in n for n in natives):
            sys.exit(f"no native line for {stack}")
        nu = [float(n[stack]["native_us"]) for n in natives]
        nq = [float(n[stack]["native_qp_us"]) for n in natives]
        nr = [float(n[stack]["rows_us"]) for n in natives]
        cu = [c[stack]["us"] for c in cascades]
        cc = [c[stack]["call"] for c in cascades]
        du = [d[stack]["us"] for d in daqps]
        ratios = [a / b for a, b in zip(nu, cu)]
        own_ratios = [a / b for a, b in zip(nu, du)]
        qp_ratios = [a / b for a, b in zip(nq, du)]
        rows_ratios = [a / b for a, b in zip(nr, cu)]
        call_ratios = [a / b for a, b in zip(nu, cc)]
        last, lastc = daqps[-1][stack], cascades[-1][stack]
        print(
            f"daqp-ratio stack={stack} native_us={statistics.median(nu):.2f} "
            f"daqp_us={statistics.median(cu):.2f} ratio={statistics.median(ratios):.2f} "
            f"ratio_range={min(ratios):.2f}-{max(ratios):.2f} "
            f"max_dx={lastc['max_dx']:.1e} daqp_failures={lastc['failures']}/{lastc['states']} "
            f"own_qps_daqp_us={statistics.median(du):.2f} "
            f"own_qps_ratio={statistics.median(own_ratios):.2f} "
            f"own_qps_ratio_range={min(own_ratios):.2f}-{max(own_ratios):.2f} "
            f"native_qp_us={statistics.median(nq):.2f} qp_ratio={statistics.median(qp_ratios):.2f} "
            f"own_qps_call_us={statistics.median(d[stack]['call'] for d in daqps):.2f} "
            f"own_qps_max_dx={last['max_dx']:.1e} "
            f"own_qps_failures={last['failures']}/{last['qps']} "
            f"rows_us={statistics.median(nr):.2f} rows_ratio={statistics.median(rows_ratios):.2f} "
            f"daqp_call_us={statistics.median(cc):.2f} "
            f"call_ratio={statistics.median(call_ratios):.2f} rounds={len(ratios)}"
        )


if __name__ == "__main__":
    main()
