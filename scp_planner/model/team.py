"""Several cooperating robots planned together (paper Section 7.2, future work).

A :class:`MultiProblem` is ``R`` single-robot problems that share the time grid
(``steps``), the cost weights, the obstacles and the collision model, coupled by
pairwise separation: every pair of robots stays at least ``separation`` apart at
every checked time (waypoints; plus the interpolation points in ``sampled``
mode; the closest approach of the two segments under their relative motion in
``continuous`` mode).

JSON schema (unknown keys are an error)::

    {"robots": [{"start": [x, y], "goal": [x, y], "v_max": v}, ...],   # v_max optional
     "separation": d, "steps": T, "beta": b, "v_max": v,
     "obstacles": [...], "collision": {...}}                            # as for one robot

The stacked decision vector is ``z = [z_0, z_1, ..., z_{R-1}]`` with each
robot's block ``z_r = [x_0..x_T, y_0..y_T]`` exactly as in :mod:`scp_planner.model.problem`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from scp_planner.model.problem import (
    Collision,
    JsonModel,
    Obstacle,
    Problem,
    key_text,
    number_field,
    point_field,
    scene_from_dict,
    scene_to_dict,
)

MAX_ROBOTS = 64
_MULTI_KEYS = {"robots", "separation", "steps", "beta", "v_max", "obstacles", "collision"}
_ROBOT_KEYS = {"start", "goal", "v_max"}


@dataclass(frozen=True)
class Robot:
    """One robot's endpoints and (optionally) its own speed limit.

    Parameters
    ----------
    start, goal : (x, y)
        The robot's first and last waypoint, metres.
    v_max : float, optional
        Its own speed limit, metres per step (> 0); ``None``: the team's ``v_max``.
    """

    start: tuple[float, float]
    goal: tuple[float, float]
    v_max: float | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "start", point_field(self.start, "start"))
        object.__setattr__(self, "goal", point_field(self.goal, "goal"))
        if self.v_max is not None:
            object.__setattr__(self, "v_max", number_field(self.v_max, "v_max", above=0))

    def to_dict(self) -> dict:
        d: dict[str, Any] = {"start": list(self.start), "goal": list(self.goal)}
        if self.v_max is not None:
            d["v_max"] = self.v_max
        return d


@dataclass(frozen=True)
class MultiProblem(JsonModel):
    """Several robots, one time grid, pairwise separation ``>= separation`` (metres).

    Parameters
    ----------
    robots : sequence of Robot
        Each robot's endpoints (metres) and optional own speed limit (metres per step); at most 64.
    separation : float
        Least distance between any two robots at every checked time, metres (> 0).
    steps, beta, v_max, obstacles, collision
        As for one robot's :class:`~scp_planner.model.problem.Problem`: ``T`` steps, the dimensionless
        smoothness weight, the speed limit in metres per step, circles in metres, the checked points
        and margin (metres).

    Raises
    ------
    ValueError
        On any invalid field; the message starts with the field name
        (``robots[1].start: ...``, ``separation: ...``).
    """

    robots: tuple[Robot, ...]
    separation: float = 1.0
    steps: int = 6
    beta: float = 0.1
    v_max: float = 3.0
    obstacles: tuple[Obstacle, ...] = ()
    collision: Collision = field(default_factory=Collision)

    def __post_init__(self) -> None:
        robots = self.robots
        if isinstance(robots, (str, bytes)) or not isinstance(robots, (list, tuple)):
            raise ValueError(f"robots: expected a list of robots, got {type(robots).__name__}")
        if len(robots) < 1:
            raise ValueError("robots: need at least one robot")
        if len(robots) > MAX_ROBOTS:
            raise ValueError(f"robots: at most {MAX_ROBOTS} robots, got {len(robots)}")
        rs = []
        for i, r in enumerate(robots):
            if isinstance(r, dict):
                r = _robot_from_dict(r, f"robots[{i}]")
            if not isinstance(r, Robot):
                raise ValueError(f"robots[{i}]: expected a robot, got {r!r}")
            rs.append(r)
        object.__setattr__(self, "robots", tuple(rs))
        object.__setattr__(self, "separation", number_field(self.separation, "separation", above=0))
        object.__setattr__(self, "v_max", number_field(self.v_max, "v_max", above=0))
        # shared fields are validated by building every robot's own problem
        probs = []
        for i in range(len(rs)):
            try:
                probs.append(self._robot_problem(i))
            except ValueError as exc:
                msg = str(exc)
                if msg.startswith(("start", "goal")):
                    msg = f"robots[{i}].{msg}"
                raise ValueError(msg) from None
        object.__setattr__(self, "obstacles", probs[0].obstacles)
        object.__setattr__(self, "collision", probs[0].collision)
        object.__setattr__(self, "steps", probs[0].steps)
        object.__setattr__(self, "beta", probs[0].beta)
        object.__setattr__(self, "_problems", tuple(probs))
        # fixed endpoints carry no separation rows, so they must be separated already
        for name in ("start", "goal"):
            for a in range(len(rs)):
                for b in range(a + 1, len(rs)):
                    pa, pb = getattr(rs[a], name), getattr(rs[b], name)
                    dist = math.hypot(pa[0] - pb[0], pa[1] - pb[1])
                    if dist < self.separation:
                        raise ValueError(
                            f"robots[{b}].{name}: {list(pb)} is {dist:.6g} m from robots[{a}].{name} {list(pa)}, "
                            f"closer than separation = {self.separation:.6g}"
                        )

    def _robot_problem(self, i: int) -> Problem:
        r = self.robots[i]
        return Problem(
            start=r.start, goal=r.goal, steps=self.steps, beta=self.beta,
            v_max=self.v_max if r.v_max is None else r.v_max,
            obstacles=self.obstacles, collision=self.collision,
        )

    # ------------------------------------------------------------------ helpers
    @property
    def n_robots(self) -> int:
        return len(self.robots)

    @property
    def n_vars(self) -> int:
        return 2 * (self.steps + 1) * self.n_robots

    def robot_problems(self) -> tuple[Problem, ...]:
        """Each robot's single-robot :class:`Problem` (obstacles, collision model, limits)."""
        return self._problems  # type: ignore[attr-defined]

    def with_(self, **changes: Any) -> MultiProblem:
        """Copy with fields replaced (validated again)."""
        d = {k: getattr(self, k) for k in ("robots", "separation", "steps", "beta", "v_max", "obstacles", "collision")}
        unknown = sorted(str(k) for k in changes if k not in d)
        if unknown:
            raise ValueError(f"{unknown[0]}: unknown field (allowed: {', '.join(sorted(d))})")
        d.update(changes)
        return MultiProblem(**d)

    def pack(self, trajectories: Any) -> np.ndarray:
        """``(R, T+1, 2)`` waypoints -> stacked ``z``."""
        P = np.asarray(trajectories, dtype=float)
        shape = (self.n_robots, self.n_waypoints, 2)
        if P.shape != shape:
            raise ValueError(f"trajectories: expected shape {shape}, got {P.shape}")
        return np.concatenate([np.concatenate([p[:, 0], p[:, 1]]) for p in P])

    def unpack(self, z: np.ndarray) -> np.ndarray:
        """Stacked ``z`` -> ``(R, T+1, 2)`` waypoints."""
        z = np.asarray(z, dtype=float)
        N = self.n_waypoints
        Z = z.reshape(self.n_robots, 2, N)
        return np.transpose(Z, (0, 2, 1)).copy()

    # ------------------------------------------------------------------ JSON
    def to_dict(self) -> dict:
        return {"robots": [r.to_dict() for r in self.robots], "separation": self.separation, **scene_to_dict(self)}

    @classmethod
    def from_dict(cls, d: Any) -> MultiProblem:
        """Build from the JSON schema; unknown keys raise ``ValueError``."""
        if not isinstance(d, dict):
            raise ValueError(f"problem: expected a JSON object, got {type(d).__name__}")
        unknown = set(d) - _MULTI_KEYS
        if unknown:
            key = key_text(sorted(unknown, key=repr)[0])  # one printable line, whatever the key holds
            hint = " (a multi-robot problem gives robots[i].start instead)" if key in ("start", "goal") else ""
            raise ValueError(f"{key}: unknown key{hint} (allowed: {', '.join(sorted(_MULTI_KEYS))})")
        for key in ("robots", "steps", "separation"):
            if key not in d:
                raise ValueError(f"{key}: missing required key")
        robots = d["robots"]
        if not isinstance(robots, list):
            raise ValueError(f"robots: expected a list, got {type(robots).__name__}")
        obstacles = d.get("obstacles", [])
        if not isinstance(obstacles, list):  # before the robots' own errors, as the schema reads
            raise ValueError(f"obstacles: expected a list, got {type(obstacles).__name__}")
        parsed = tuple(_robot_from_dict(r, f"robots[{i}]") for i, r in enumerate(robots))
        return cls(robots=parsed, separation=d["separation"], **scene_from_dict(d))


def _robot_from_dict(r: Any, name: str) -> Robot:
    if not isinstance(r, dict):
        raise ValueError(f"{name}: expected an object with start and goal, got {type(r).__name__}")
    unknown = set(r) - _ROBOT_KEYS
    if unknown:
        raise ValueError(f"{name}.{key_text(sorted(unknown, key=repr)[0])}: unknown key (allowed: {', '.join(sorted(_ROBOT_KEYS))})")
    for key in ("start", "goal"):
        if key not in r:
            raise ValueError(f"{name}.{key}: missing required key")
    try:
        return Robot(start=r["start"], goal=r["goal"], v_max=r.get("v_max"))
    except ValueError as exc:
        raise ValueError(f"{name}.{exc}") from None


def is_multi_dict(d: Any) -> bool:
    """True when a parsed problem JSON describes several robots (has a ``robots`` key)."""
    return isinstance(d, dict) and "robots" in d


# ---------------------------------------------------------------------- scenarios
MULTI_SCENARIOS: dict[str, dict[str, Any]] = {
    "swap": {
        "description": "two robots exchange corners (0,0) <-> (10,10) around the circle at (5,5), r=2",
        "robots": [((0.0, 0.0), (10.0, 10.0)), ((10.0, 10.0), (0.0, 0.0))],
    },
    "swap3": {
        "description": "swap plus a third robot crossing from (0,10) to (10,0)",
        "robots": [((0.0, 0.0), (10.0, 10.0)), ((10.0, 10.0), (0.0, 0.0)), ((0.0, 10.0), (10.0, 0.0))],
    },
}


def multi_scenario(
    name: str = "swap",
    *,
    steps: int = 8,
    beta: float = 0.1,
    v_max: float = 3.0,
    separation: float = 1.0,
    collision: Collision | None = None,
) -> MultiProblem:
    """A named multi-robot scenario (:data:`MULTI_SCENARIOS`) around the paper's baseline circle.

    Defaults: 8 steps, 4 interpolation points per segment, 0.1 m obstacle margin,
    separation 1 m (two robots of radius 0.5 m).
    """
    if name not in MULTI_SCENARIOS:
        raise ValueError(f"scenario: unknown multi-robot name {name!r} (choose from {', '.join(MULTI_SCENARIOS)})")
    s = MULTI_SCENARIOS[name]
    return MultiProblem(
        robots=tuple(Robot(a, b) for a, b in s["robots"]),
        separation=separation, steps=steps, beta=beta, v_max=v_max,
        obstacles=(Obstacle((5.0, 5.0), 2.0),),
        collision=collision if collision is not None else Collision(mode="sampled", points_per_segment=4, margin=0.1),
    )
