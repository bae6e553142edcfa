"""A reference cascade on DAQP: the hierarchy of tests/data/reference/sot (golden.json's
conventions), each level one QP, solved by DAQP (PyPI, MIT; a reference for scripts only,
never a dependency of the library).

Level p minimises ½‖w‖² + ½ε‖qdot‖² over (qdot, w) with its equality rows' slacks
eliminated (½‖A_E·qdot − b_E‖² in the cost), its soft inequality rows relaxed by w, its hard
rows as constraints, and every row of the levels above frozen: an equality at the value its
level achieved, a soft inequality widened to contain the previous answer plus freeze_tol, a
hard inequality at its own bounds widened by freeze_tol·‖a‖ (FreezeRule::Reference,
sot-core's default).
"""
import time

import numpy as np
import daqp

EPS = 1e-6
FREEZE_TOL = 1e-9
BIG = 1e30


class Failed(Exception):
    """DAQP did not solve a level (its exit flag below 1)."""


def cascade(levels, n, timing=None, repeats=1, call_timing=None, **daqp_settings):
    """levels: list of lists of rows (a, lb, ub, hard), a a numpy vector. Returns qdot, the
    residual norm per level, and per level the largest amount by which DAQP's answer missed
    a frozen or hard row (its own primal tolerance shows there). With `timing` (a list), adds
    to it the seconds DAQP spent in C on each level (its setup_time, the factorisations, plus
    its solve_time, the active set; Python's call and building the levels' matrices left
    out): the median of `repeats` solves of the level, one after the other, as a benchmark
    times a solver on warm caches. With `call_timing` too, adds the same solves' time around
    the Python call (`daqp.solve`, its argument checks and copies included: how a Python
    caller sees DAQP)."""
    frozen = []
    x = np.zeros(n)
    residuals, misses = [], []
    for p, rows in enumerate(levels):
        eqs = [(a, l) for a, l, u, h in rows if l == u and not h]
        ineq = [(a, l, u) for a, l, u, h in rows if l != u and not h]
        hard = [(a, l, u) for a, l, u, h in rows if h]
        m = len(ineq)
        nv = n + m
        H = np.zeros((nv, nv))
        f = np.zeros(nv)
        H[:n, :n] = EPS * np.eye(n)
        H[n:, n:] = np.eye(m)
        for a, b in eqs:
            H[:n, :n] += np.outer(a, a)
            f[:n] -= a * b
        cons = []
        for a, l, u in frozen + hard:
            cons.append((np.concatenate([a, np.zeros(m)]), l, u))
        for i, (a, l, u) in enumerate(ineq):
            c = np.concatenate([a, np.zeros(m)])
            c[n + i] = -1.0
            cons.append((c, l, u))
        if cons:
            C = np.array([c for c, _, _ in cons])
            lo = np.array([max(l, -BIG) for _, l, _ in cons])
            up = np.array([min(u, BIG) for _, _, u in cons])
            sense = np.where(lo == up, 5, 0).astype(np.int32)
            spent, calls = [], []
            for _ in range(repeats if timing is not None else 1):
                t0 = time.perf_counter()
                xs, _, flag, info = daqp.solve(H, f, C, up, lo, sense, **daqp_settings)
                calls.append(time.perf_counter() - t0)
                spent.append(info["setup_time"] + info["solve_time"])
            if timing is not None:
                timing.append(float(np.median(spent)))
            if call_timing is not None:
                call_timing.append(float(np.median(calls)))
            if flag < 1:
                raise Failed(f"level {p + 1}: DAQP exit flag {flag}")
            xs = np.array(xs)
        else:
            xs = np.linalg.solve(H, -f)
        x = xs[:n]
        checked = frozen + hard
        misses.append(max([max(l - a @ x, a @ x - u, 0.0) for a, l, u in checked], default=0.0))
        r2 = 0.0
        for a, l, u, h in rows:
            v = a @ x
            w = v - min(max(v, l), u)
            r2 += w * w
            if l == u:
                # An equality, hard or soft, stays one at the value its level achieved.
                frozen.append((a, v, v))
            elif h:
                t = FREEZE_TOL * np.linalg.norm(a)
                frozen.append((a, min(l - t, v), max(u + t, v)))
            else:
                frozen.append((a, min(l + w, v) - FREEZE_TOL, max(u + w, v) + FREEZE_TOL))
        residuals.append(float(np.sqrt(r2)))
    return x, residuals, misses
