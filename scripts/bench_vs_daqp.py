#!/usr/bin/env python3
"""Times DAQP on exactly the QPs sot-core's cascade solved, and prints the ratio.

Input: the JSON lines of `sotbt bench --stacks ... --dump-qps FILE` (one QP per line, as the
cascade gave it to its backend, with the native answer `x`), and the `hqp-stack` lines that
run printed (the native medians, timed in the same run as the dump). For each state of each
stack, DAQP solves every QP of that cycle; its solver-only time (DAQP's own `setup_time`, the
factorisations, plus `solve_time`, the active set: what it spends in C, without Python's
call) summed over the cycle is the floor a cascade on DAQP could reach. Prints

    daqp-ratio stack=… native_us=… daqp_us=… ratio=… native_qp_us=… qp_ratio=… daqp_call_us=…
               max_dx=… daqp_failures=…

with medians over the states: `ratio` is the native whole cycle (kinematics, task rows and
the cascade) against DAQP's QP solves alone; `qp_ratio` compares QP solves with QP solves; `daqp_call_us` times the same solves
around the Python call (binding and conversion included), for figures taken that way;
`max_dx` is the largest difference between DAQP's answer and the native one (a sanity check
that both solved the same problems); `daqp_failures` counts the QPs DAQP did not solve (its
exit flag below 1: it calls some near-degenerate vertices of the Panda's levels infeasible,
whatever its settings, where the native answer meets every row to 1e-15). Their time counts.

DAQP is a benchmark baseline only, never a dependency of the library.
"""
import json
import statistics
import sys
import time
from collections import defaultdict

import daqp
import numpy as np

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


def main():
    if len(sys.argv) != 3:
        sys.exit("usage: bench_vs_daqp.py QPS.jsonl NATIVE_LINES.txt")
    native = {}
    for line in open(sys.argv[2]):
        if line.startswith("hqp-stack "):
            f = dict(kv.split("=", 1) for kv in line.split()[1:])
            native[f["stack"]] = f
    per_cycle = defaultdict(float)
    per_call = defaultdict(float)
    max_dx = defaultdict(float)
    failures = defaultdict(int)
    qps = defaultdict(int)
    order = []
    repeats = 5  # DAQP's time per QP: the median of a few solves, like the native medians
    for line in open(sys.argv[1]):
        rec = json.loads(line)
        key = (rec["stack"], rec["state"])
        if rec["stack"] not in order:
            order.append(rec["stack"])
        h, g, c, lo, up, sense = qp_arrays(rec)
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
    for stack in order:
        d = statistics.median(v for (s, _), v in per_cycle.items() if s == stack)
        call = statistics.median(v for (s, _), v in per_call.items() if s == stack)
        nat = native.get(stack)
        if nat is None:
            sys.exit(f"no native line for {stack}")
        nu, nq = float(nat["native_us"]), float(nat["native_qp_us"])
        print(
            f"daqp-ratio stack={stack} native_us={nu:.2f} daqp_us={d:.2f} ratio={nu / d:.2f} "
            f"native_qp_us={nq:.2f} qp_ratio={nq / d:.2f} daqp_call_us={call:.2f} "
            f"max_dx={max_dx[stack]:.1e} "
            f"daqp_failures={failures[stack]}/{qps[stack]}"
        )


if __name__ == "__main__":
    main()
