"""What Python adds, measured in one process: to a solve, and to a behaviour-tree node.

The nominal four-level Panda stack (hard joint velocity limits and the table, a TCP position
goal, an orientation goal, a posture: golden.json's first case). Each figure is the median of
many single solves at the same state: from Python with `out=` (no array made), from Python
returning a new array, and inside Rust (`Solver.time_native`, the same solver). Prints

    python-overhead stack=panda4 native_us=… python_out_us=… python_new_us=… overhead_out_us=… overhead_new_us=…

Then a Sequence of 100 leaves ticked once, as the engine's AlwaysSuccess and as a Python
function returning "SUCCESS"; the function's own cost (called from Python) is subtracted:

    python-node-overhead nodes=100 builtin_tick_us=… python_tick_us=… own_code_us=… overhead_per_node_us=…
"""
import json
import os
import statistics
import sys
import time

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "tests"))
import sot_bt  # noqa: E402
from test_solver import GOLDEN, tasks_of  # noqa: E402


def main():
    repeats = int(sys.argv[1]) if len(sys.argv) > 1 else 20000
    with open(GOLDEN) as f:
        case = json.load(f)["hqp_cases"][0]
    robot = sot_bt.Robot("panda")
    solver = sot_bt.Solver(robot)
    for priority, task, hard in tasks_of(robot, case["spec"]):
        solver.add(task, priority, hard=hard)
    q = np.array(case["q"])
    out = np.zeros(7)
    for _ in range(1000):
        solver.solve(q, out=out)
    rounds = 5  # interleaved, so that a busy moment of the machine hits every figure alike
    native, with_out, new = [], [], []
    clock = time.perf_counter
    for _ in range(rounds):
        native.append(statistics.median(solver.time_native(list(q), repeats)))
        t = []
        for _ in range(repeats):
            t0 = clock()
            solver.solve(q, out=out)
            t.append(clock() - t0)
        with_out.append(statistics.median(t))
        t = []
        for _ in range(repeats):
            t0 = clock()
            solver.solve(q)
            t.append(clock() - t0)
        new.append(statistics.median(t))
    n, o, w = (statistics.median(v) * 1e6 for v in (native, with_out, new))
    print(
        f"python-overhead stack=panda4 native_us={n:.2f} python_out_us={o:.2f} "
        f"python_new_us={w:.2f} overhead_out_us={o - n:.2f} overhead_new_us={w - n:.2f}"
    )


def nodes(repeats):
    from sot_bt import bt

    n = 100

    def ok(ctx):
        return "SUCCESS"

    def tree_of(leaf):
        f = bt.Factory()
        f.register_action("PyOk", ok)
        f.load_text('<root BTCPP_format="4"><BehaviorTree ID="M"><Sequence>'
                    + leaf * n + "</Sequence></BehaviorTree></root>")
        return f.create_tree()

    builtin, python = tree_of("<AlwaysSuccess/>"), tree_of("<PyOk/>")
    clock = time.perf_counter

    def per_tick(tree):
        t = []
        for _ in range(repeats):
            t0 = clock()
            tree.tick_exactly_once()
            t.append(clock() - t0)
        return statistics.median(t)

    def own(ctx=None):
        t = []
        for _ in range(repeats):
            t0 = clock()
            for _ in range(n):
                ok(ctx)
            t.append(clock() - t0)
        return statistics.median(t)

    b, p, o = [], [], []
    for _ in range(5):
        b.append(per_tick(builtin))
        p.append(per_tick(python))
        o.append(own())
    b, p, o = (statistics.median(v) * 1e6 for v in (b, p, o))
    print(
        f"python-node-overhead nodes={n} builtin_tick_us={b:.2f} python_tick_us={p:.2f} "
        f"own_code_us={o:.2f} overhead_per_node_us={(p - b - o) / n:.3f}"
    )


if __name__ == "__main__":
    main()
    nodes(max(200, (int(sys.argv[1]) if len(sys.argv) > 1 else 20000) // 20))
