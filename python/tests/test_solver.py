"""sot_bt's solver from Python: the reference's golden cases, strict priority on random
stacks (hypothesis), errors that name task and level, and no leak over many solves."""

import gc
import json
import os
import threading
import tracemalloc

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import sot_bt

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
GOLDEN = os.path.join(ROOT, "tests", "data", "reference", "sot", "golden.json")
NEUTRAL = [0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785]


def tasks_of(robot, spec):
    """The golden data's task JSON (the `sotbt solve` format) as sot_bt tasks."""
    ee = spec.get("ee", "tcp")
    for k, level in enumerate(spec["levels"]):
        for t in level["tasks"]:
            kind, hard = t["type"], t.get("hard", False)
            if kind == "joint_velocity_limits":
                task = sot_bt.task(robot, "JointVelocityLimits", scale=t["scale"])
            elif kind == "plane_z_min":
                task = sot_bt.task(robot, "Plane", frame=ee, normal=[0, 0, 1],
                                   offset=t["z_min"], gain=t["gain"])
            elif kind == "ee_position":
                task = sot_bt.task(robot, "Position", frame=ee, target=t["target"],
                                   gain=t["gain"])
            elif kind == "ee_orientation":
                task = sot_bt.task(robot, "Orientation", frame=ee,
                                   target=t["target_quat_wxyz"], gain=t["gain"])
            elif kind == "posture":
                task = sot_bt.task(robot, "Posture", q_ref=t["q_ref"], gain=t["gain"])
            else:
                raise AssertionError(f"golden task type {kind}")
            yield k + 1, task, hard


def test_every_golden_case_matches_the_reference():
    with open(GOLDEN) as f:
        cases = json.load(f)["hqp_cases"]
    assert len(cases) == 60
    robot = sot_bt.Robot("panda")
    for i, case in enumerate(cases):
        solver = sot_bt.Solver(robot, eps=case["spec"].get("eps", 1e-6))
        for priority, task, hard in tasks_of(robot, case["spec"]):
            solver.add(task, priority, hard=hard)
        qdot = solver.solve(np.array(case["q"]))
        got = [lv["residual_norm"] for lv in solver.levels()]
        want = case["residual_norms"]
        assert len(got) == len(want), i
        for g, w in zip(got, want):
            assert abs(g - w) <= case["suggested_residual_tol"], (i, got, want)
        dq = np.max(np.abs(qdot - np.array(case["qdot"])))
        assert dq <= case["suggested_qdot_tol"], (i, dq)


rows = st.lists(
    st.tuples(
        st.lists(st.floats(-1, 1), min_size=7, max_size=7),
        st.integers(0, 3),
        st.floats(-1, 1),
        st.floats(1e-3, 0.5),
    ),
    min_size=1,
    max_size=4,
)


def linear_of(rs):
    a, lb, ub = [], [], []
    for row, kind, lo, width in rs:
        a.append(row)
        lb.append([lo, -np.inf, lo, lo][kind])
        ub.append([lo, lo, np.inf, lo + width][kind])
    return sot_bt.linear(np.array(a), lb, ub)


def residual(rs, x):
    s = 0.0
    for row, kind, lo, width in rs:
        v = float(np.dot(row, x))
        l = [lo, -np.inf, lo, lo][kind]
        u = [lo, lo, np.inf, lo + width][kind]
        s += (v - min(max(v, l), u)) ** 2
    return s ** 0.5


@settings(max_examples=150, deadline=None)
@given(st.lists(rows, min_size=1, max_size=4), st.lists(st.floats(-0.3, 0.3), min_size=7, max_size=7))
def test_no_level_degrades_a_higher_one(levels, dq):
    """Strict priority: after the levels below are solved, a level's rows are met no worse
    than when that level was solved (to 1e-8)."""
    robot = sot_bt.Robot("panda")
    solver = sot_bt.Solver(robot)
    solver.add(sot_bt.task(robot, "JointVelocityLimits", scale=0.5), 1, hard=True)
    for k, rs in enumerate(levels):
        solver.add(linear_of(rs), k + 2)
    q = np.array(NEUTRAL) + np.array(dq)
    qdot = solver.solve(q)
    reports = solver.levels()
    assert len(reports) == len(levels) + 1
    for k, rs in enumerate(levels):
        achieved = reports[k + 1]["residual_norm"]
        assert abs(residual(rs, reports[k + 1]["qdot"]) - achieved) < 1e-9
        assert residual(rs, qdot) <= achieved + 1e-8
    limits = robot.limits["qd_max"] * 0.5
    assert np.all(np.abs(qdot) <= limits * (1 + 1e-9) + 1e-9)


def test_errors_name_the_task_and_level():
    robot = sot_bt.Robot("planar:3")
    solver = sot_bt.Solver(robot)
    solver.add(sot_bt.linear([[1.0, 0.0, 0.0]], [1.0], [-1.0], name="crossed"), 2, hard=True)
    with pytest.raises(sot_bt.SotError) as e:
        solver.solve([0.0, 0.0, 0.0])
    assert e.value.task == "crossed" and e.value.level == 2
    assert "crossed" in str(e.value) and "level 2" in str(e.value)
    # The same row soft is met in the middle.
    soft = sot_bt.Solver(robot)
    soft.add(sot_bt.linear([[1.0, 0.0, 0.0]], [1.0], [-1.0]), 1)
    assert abs(soft.solve([0.0, 0.0, 0.0])[0]) < 1e-9


def test_bad_input_is_an_exception_not_a_crash():
    robot = sot_bt.Robot("panda")
    with pytest.raises(ValueError):
        sot_bt.Robot("nonsense")
    with pytest.raises(ValueError, match="unknown robot type"):
        sot_bt.Robot("hexapod:6")
    with pytest.raises(KeyError, match="unknown task type"):
        sot_bt.task(robot, "Teleport")
    with pytest.raises(TypeError, match="no parameter `targt`"):
        sot_bt.task(robot, "Position", targt=[0, 0, 0])
    with pytest.raises(sot_bt.TaskError, match="target"):
        sot_bt.task(robot, "Position")
    with pytest.raises(sot_bt.TaskError):
        sot_bt.task(robot, "Position", frame="nowhere", target=[0.5, 0, 0.3])
    with pytest.raises(ValueError, match="expected 3 numbers"):
        sot_bt.task(robot, "Position", target=[0.5, 0])
    with pytest.raises(sot_bt.TaskError):
        sot_bt.linear([[1.0, 0.0]], [np.nan], [1.0])
    solver = sot_bt.Solver(robot)
    t = sot_bt.task(robot, "Posture", q_ref=NEUTRAL)
    solver.add(t, 1)
    with pytest.raises(RuntimeError, match="already on a solver"):
        solver.add(t, 2)
    with pytest.raises(ValueError, match="7 joints"):
        solver.solve([0.0, 0.0])
    with pytest.raises(KeyError):
        solver.remove(999)
    with pytest.raises(ValueError):
        sot_bt.Solver(robot, eps=0.0)


def test_out_writes_in_place_and_targets_move():
    robot = sot_bt.Robot("panda")
    solver = sot_bt.Solver(robot)
    goal = solver.add(sot_bt.task(robot, "Position", target=[0.5, 0.0, 0.3], gain=5.0), 1)
    out = np.zeros(7)
    q = np.array(NEUTRAL)
    got = solver.solve(q, out=out)
    assert got is out and np.any(out != 0.0)
    first = solver.error_norm(goal)
    solver.set_target(goal, [0.5, 0.2, 0.3])
    solver.solve(q, out=out)
    assert solver.error_norm(goal) > first
    with pytest.raises(TypeError):
        solver.set_target(goal, [1.0, 0.0, 0.0, 0.0])
    # A strided q (every other entry of a longer array) is read through a copy.
    wide = np.zeros(14)
    wide[::2] = q
    assert np.allclose(solver.solve(wide[::2]), solver.solve(q))


def test_solvers_run_in_threads_with_the_gil_released():
    robot = sot_bt.Robot("planar:30")
    results = {}

    def work(i):
        s = sot_bt.Solver(robot)
        s.add(sot_bt.task(robot, "JointVelocityLimits"), 1, hard=True)
        s.add(sot_bt.task(robot, "Position", frame="tip", target=[1.5, 1.5, 0.0], gain=5.0), 2)
        s.add(sot_bt.task(robot, "Posture", q_ref=[0.1] * 30), 3)
        q = np.full(30, 0.1)
        for _ in range(200):
            x = s.solve(q)
        results[i] = x

    threads = [threading.Thread(target=work, args=(i,)) for i in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert len(results) == 4
    for i in range(1, 4):
        assert np.array_equal(results[0], results[i])


def test_no_leak_over_many_solves():
    robot = sot_bt.Robot("panda")
    solver = sot_bt.Solver(robot)
    solver.add(sot_bt.task(robot, "JointVelocityLimits"), 1, hard=True)
    solver.add(sot_bt.task(robot, "Position", target=[0.5, 0.0, 0.3], gain=5.0), 2)
    solver.add(sot_bt.task(robot, "Posture", q_ref=NEUTRAL), 3)
    q = np.array(NEUTRAL)
    out = np.zeros(7)
    for _ in range(1000):
        solver.solve(q, out=out)
        solver.levels()
    gc.collect()
    tracemalloc.start()
    before = tracemalloc.take_snapshot()
    for _ in range(100_000):
        solver.solve(q, out=out)
    for _ in range(2_000):
        solver.levels()
        solver.solve(q)
    gc.collect()
    after = tracemalloc.take_snapshot()
    tracemalloc.stop()
    grown = sum(s.size_diff for s in after.compare_to(before, "filename"))
    assert grown < 64 * 1024, f"{grown} bytes more after 100k solves"
