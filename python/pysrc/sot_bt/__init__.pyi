from os import PathLike
from typing import Any, Optional, Sequence, TypedDict, Union

import numpy as np
import numpy.typing as npt

ArrayLike = Union[npt.NDArray[np.float64], Sequence[float]]

class SotError(RuntimeError):
    """A solve that failed; ``task`` and ``level`` name where, when known."""

    task: Optional[str]
    level: Optional[int]

class TaskError(ValueError):
    """A task that cannot be made from its parameters."""

class Limits(TypedDict):
    q_min: npt.NDArray[np.float64]
    q_max: npt.NDArray[np.float64]
    qd_max: npt.NDArray[np.float64]

class Robot:
    """A robot model: ``"panda"``, ``"planar:N"``, ``"urdf:PATH;BASE;TIP"`` or a plugin's type."""

    def __init__(self, spec: str) -> None: ...
    @property
    def dof(self) -> int: ...
    @property
    def frames(self) -> list[str]: ...
    @property
    def limits(self) -> Limits: ...
    def kinematics(self, q: ArrayLike, frame: str, jacobian: bool = False) -> Any:
        """The 4×4 pose of ``frame``, or ``(pose, J)`` with its 6×dof Jacobian."""

class Task:
    """A task made for a robot; :meth:`Solver.add` takes it over."""

    @property
    def name(self) -> str: ...
    @property
    def dim(self) -> int: ...

def task(robot: Robot, type_name: str, gain: Optional[float] = None, **params: Any) -> Task:
    """A task of any registered type (``task_types()`` lists them with their parameters)."""

def linear(a: Any, lb: ArrayLike, ub: ArrayLike, name: str = "linear") -> Task:
    """Constant rows ``lb ≤ A·qdot ≤ ub``; ±inf makes a row one-sided."""

class ParamInfo(TypedDict):
    name: str
    type: str
    default: Optional[str]
    description: str

class TaskTypeInfo(TypedDict):
    name: str
    kind: str
    default_priority: int
    default_gain: float
    params: list[ParamInfo]

def task_types() -> list[TaskTypeInfo]: ...
def load_plugin(path: Union[str, PathLike[str]]) -> list[str]: ...

class LevelInfo(TypedDict):
    priority: int
    residual_norm: float
    slacks: npt.NDArray[np.float64]
    qdot: npt.NDArray[np.float64]
    qp_solved: bool

class Solver:
    """The strict-priority solver for one robot."""

    def __init__(
        self,
        robot: Robot,
        eps: float = 1e-6,
        freeze_tol: float = 1e-9,
        freeze_rule: str = "reference",
    ) -> None: ...
    def add(self, task: Task, priority: int, hard: bool = False) -> int: ...
    def remove(self, id: int) -> None: ...
    def set_priority(self, id: int, priority: int) -> None: ...
    def set_target(self, id: int, target: ArrayLike) -> None: ...
    def error_norm(self, id: int) -> Optional[float]: ...
    def solve(
        self,
        q: ArrayLike,
        time: float = 0.0,
        out: Optional[npt.NDArray[np.float64]] = None,
    ) -> npt.NDArray[np.float64]: ...
    def levels(self) -> list[LevelInfo]: ...
    def tasks(self) -> list[tuple[int, int, str]]: ...
    def __len__(self) -> int: ...

class Session:
    """A tree driving the Stack-of-Tasks on a simulated Panda (the framework example by
    default; ``physics=True`` for the physics world)."""

    def __init__(
        self,
        xml: Optional[str] = None,
        physics: bool = False,
        seed: int = 1,
        q0: Optional[Sequence[float]] = None,
    ) -> None: ...
    def run(
        self,
        max_time: float = 60.0,
        dt: float = 1e-3,
        bt_every: int = 10,
        sample_every: int = 10,
        mcap: Optional[Union[str, PathLike[str]]] = None,
    ) -> dict[str, Any]: ...
    def tick(self, t: float) -> str: ...
    def control_cycle(self, t: float, dt: float) -> None: ...
    @property
    def q(self) -> list[float]: ...
    def get(self, key: str) -> Optional[str]: ...

def experiment(
    protocol: str = "robustness", trials: int = 10, seed: int = 1, jobs: int = 1
) -> list[dict[str, Any]]:
    """The paper's experiment on the physics world: one dict per trial (trials.csv's columns)."""
