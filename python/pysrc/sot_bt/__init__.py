"""sot_bt: a strict-priority Stack-of-Tasks (hierarchical QP) velocity controller.

The solver of sot-bt's ``sot-core``, in Python, with numpy in and out. Each priority level
is solved as a QP under every higher level's result, frozen: a lower level never degrades a
higher one (strict priority, not weights).

>>> import numpy as np, sot_bt
>>> robot = sot_bt.Robot("panda")
>>> solver = sot_bt.Solver(robot)
>>> limits = solver.add(sot_bt.task(robot, "JointVelocityLimits"), priority=1, hard=True)
>>> goal = solver.add(sot_bt.task(robot, "Position", frame="tcp", target=[0.5, 0.0, 0.3], gain=5.0), priority=2)
>>> q = np.array([0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785])
>>> rest = solver.add(sot_bt.task(robot, "Posture", q_ref=q, gain=1.0), priority=3)
>>> qdot = solver.solve(q)
>>> qdot.shape
(7,)
>>> bool(np.all(np.abs(qdot) <= robot.limits["qd_max"] + 1e-9))
True
>>> [round(level["residual_norm"], 6) for level in solver.levels()][0]
0.0

Errors name the task and level:

>>> bad = sot_bt.Solver(robot)
>>> _ = bad.add(sot_bt.linear([[1, 0, 0, 0, 0, 0, 0]], [1.0], [-1.0], name="crossed"), 2, hard=True)
>>> try:
...     bad.solve(q)
... except sot_bt.SotError as e:
...     print(e.task, e.level)
crossed 2
"""

from ._native import (  # noqa: F401
    Robot,
    Session,
    Solver,
    SotError,
    TaskError,
    TaskHandle as Task,
    experiment,
    linear,
    load_plugin,
    task,
    task_types,
)

__all__ = [
    "Robot",
    "Session",
    "Solver",
    "SotError",
    "Task",
    "TaskError",
    "experiment",
    "linear",
    "load_plugin",
    "task",
    "task_types",
]
