"""Problem definition: one exact statement of the planning problem.

Every solver, the KKT certificate and every experiment read the same
:class:`Problem`.  The decision vector is ``z = [x_0..x_T, y_0..y_T]``.

JSON schema (unknown keys are an error)::

    {"start": [x, y], "goal": [x, y], "steps": T, "beta": b, "v_max": v,
     "obstacles": [{"center": [x, y], "radius": r, "velocity": [vx, vy]}],
     "collision": {"mode": "waypoints"|"sampled"|"continuous",
                   "points_per_segment": k, "margin": m}}
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

MAX_STEPS = 100_000
#: largest number of keep-out constraint rows (steps x obstacles x checked points): a clear limit, not an OOM
MAX_KEEPOUT_ROWS = 2_000_000
COLLISION_MODES = ("waypoints", "sampled", "continuous")

_PROBLEM_KEYS = {"start", "goal", "steps", "beta", "v_max", "obstacles", "collision"}
_OBSTACLE_KEYS = {"center", "radius", "velocity"}
_COLLISION_KEYS = {"mode", "points_per_segment", "margin"}


#: largest magnitude of any number in a problem (coordinates, radii, margin, velocities, v_max, beta): squares
#: and beta-weighted squared differences of such numbers, summed over 10^5 steps, stay far from overflow
#: (what overflowed without it: docs/design_notes_lab.md)
MAX_MAGNITUDE = 1e100


def number_field(value: Any, name: str, *, allow_inf: bool = False, above: float | None = None,
                 at_least: float | None = None) -> float:
    """Return ``value`` as a finite float of magnitude <= :data:`MAX_MAGNITUDE` (and ``> above``, ``>= at_least``
    when given) or raise ``ValueError`` naming ``name``."""
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ValueError(f"{name}: expected a number, got {type(value).__name__} {_short(value)}")
    try:
        v = float(value)
    except OverflowError:
        raise ValueError(f"{name}: must be finite, got an integer with {len(str(abs(int(value))))} digits") from None
    if math.isnan(v) or (math.isinf(v) and not allow_inf):
        raise ValueError(f"{name}: must be finite, got {v}")
    if math.isfinite(v) and abs(v) > MAX_MAGNITUDE:
        raise ValueError(f"{name}: magnitude must be <= {MAX_MAGNITUDE:.0e} (squares of it must not overflow), got {v:.6g}")
    if above is not None and not v > above:
        raise ValueError(f"{name}: must be > {above:g}, got {v}")
    if at_least is not None and v < at_least:
        raise ValueError(f"{name}: must be >= {at_least:g}, got {v}")
    return v


def point_field(value: Any, name: str) -> tuple[float, float]:
    if isinstance(value, np.ndarray):
        value = value.tolist()
    if not isinstance(value, (list, tuple)) or len(value) != 2:
        raise ValueError(f"{name}: expected a pair [x, y], got {_short(value)}")
    return (number_field(value[0], f"{name}[0]"), number_field(value[1], f"{name}[1]"))


def _integer(value: Any, name: str) -> int:
    if isinstance(value, bool):
        raise ValueError(f"{name}: expected an integer, got {_short(value)}")
    if isinstance(value, (float, np.floating)) and math.isfinite(value) and float(value).is_integer():
        value = int(value)
    if not isinstance(value, (int, np.integer)):
        raise ValueError(f"{name}: expected an integer, got {_short(value)}")
    return int(value)


def _short(value: Any, limit: int = 60) -> str:
    """``repr`` of ``value`` cut to ``limit`` characters (error messages stay one short line)."""
    if isinstance(value, int) and not isinstance(value, bool) and abs(value) >= 10**limit:
        return f"an integer with {len(str(abs(value)))} digits"
    return _cut(repr(value), limit)


def _cut(text: str, limit: int = 120) -> str:
    """``text`` on one line, cut to ``limit`` characters."""
    text = " ".join(str(text).split())
    return text if len(text) <= limit else text[: limit - 3] + "..."


def key_text(k: Any) -> str:
    """A key as it appears in an error message (plain when it is a simple name)."""
    if isinstance(k, str) and k and len(k) <= 40 and all(ch.isalnum() or ch in "_-." for ch in k):
        return k
    return _short(k, 40)


def _first_unknown(keys: Any, allowed: set[str]) -> str | None:
    unknown = [k for k in keys if k not in allowed]
    return key_text(sorted(unknown, key=repr)[0]) if unknown else None


@dataclass(frozen=True)
class Obstacle:
    """A circular keep-out region.

    Parameters
    ----------
    center : (x, y)
        Centre at time 0 (step 0), metres.
    radius : float
        Nominal radius (> 0), metres.  The collision margin is added on top of it.
    velocity : (vx, vy)
        Centre displacement per time step, metres per step: ``c(t) = center + velocity * t`` (``t`` in steps).
    """

    center: tuple[float, float]
    radius: float
    velocity: tuple[float, float] = (0.0, 0.0)

    def __post_init__(self) -> None:
        object.__setattr__(self, "center", point_field(self.center, "center"))
        object.__setattr__(self, "velocity", point_field(self.velocity, "velocity"))
        object.__setattr__(self, "radius", number_field(self.radius, "radius", above=0))

    @property
    def moving(self) -> bool:
        return self.velocity != (0.0, 0.0)

    def center_at(self, t: np.ndarray | float) -> np.ndarray:
        """Centre at (possibly fractional) time ``t``; shape ``(*t.shape, 2)``."""
        t = np.asarray(t, dtype=float)
        return np.asarray(self.center) + t[..., None] * np.asarray(self.velocity)

    def to_dict(self) -> dict:
        d: dict[str, Any] = {"center": list(self.center), "radius": self.radius}
        if self.moving:
            d["velocity"] = list(self.velocity)
        return d


def _rows_per_segment(col: Collision) -> int:
    """Keep-out rows per step and obstacle: one closest approach (continuous), the waypoint (waypoints), the
    waypoint and the interior points (sampled; ``points_per_segment`` is ignored in waypoints mode)."""
    return {"continuous": 1, "waypoints": 1}.get(col.mode, col.points_per_segment + 1)


@dataclass(frozen=True)
class Collision:
    """How the keep-out constraints are checked.

    ``mode='waypoints'`` checks waypoints only; ``'sampled'`` adds
    ``points_per_segment`` evenly spaced interior points per segment (a count);
    ``'continuous'`` enforces the exact distance from every segment (with the
    obstacle's relative motion over the segment) to every centre.
    ``margin`` (metres, >= 0) is added to every radius.
    """

    mode: str = "sampled"
    points_per_segment: int = 4
    margin: float = 0.0

    def __post_init__(self) -> None:
        if not isinstance(self.mode, str) or self.mode not in COLLISION_MODES:
            raise ValueError(
                f"collision.mode: must be one of {', '.join(COLLISION_MODES)}, got {_short(self.mode)}"
            )
        k = _integer(self.points_per_segment, "collision.points_per_segment")
        if self.mode == "sampled" and k < 1:
            raise ValueError(f"collision.points_per_segment: must be >= 1 in sampled mode, got {k}")
        if k < 0 or k > 1000:
            raise ValueError(f"collision.points_per_segment: must be in [0, 1000], got {k}")
        object.__setattr__(self, "points_per_segment", k)
        object.__setattr__(self, "margin", number_field(self.margin, "collision.margin", at_least=0))

    def to_dict(self) -> dict:
        return {"mode": self.mode, "points_per_segment": self.points_per_segment, "margin": self.margin}


class JsonModel:
    """What one robot's problem and a team share: the waypoint count and the JSON round trip (``to_dict`` /
    ``from_dict`` are each class's own)."""

    steps: int

    @property
    def n_waypoints(self) -> int:
        return self.steps + 1

    def to_json(self, **kw: Any) -> str:
        return json.dumps(self.to_dict(), **kw)

    @classmethod
    def from_json(cls, text: str):
        """Parse JSON text; malformed JSON raises ``ValueError``."""
        return cls.from_dict(parse_json_text(text))

    @classmethod
    def load(cls, path: str | os.PathLike):
        """Read a problem JSON file; unreadable or invalid files raise ``ValueError``."""
        return cls.from_json(read_json_file(path))


@dataclass(frozen=True)
class Problem(JsonModel):
    """The trajectory optimization problem.

    minimise ``sum_t ||x_{t+1}-x_t||^2 + beta * sum_t ||x_{t+1}-2x_t+x_{t-1}||^2``
    subject to ``x_0 = start``, ``x_T = goal``, ``||x_{t+1}-x_t|| <= v_max`` and
    ``||p - c(t)|| >= radius + margin`` at every checked point ``p``.

    Time is discrete: one unit is one step, so a speed is a distance per step.

    Parameters
    ----------
    start, goal : (x, y)
        The first and last waypoint, metres.
    steps : int
        ``T``, the number of steps (the trajectory has ``T + 1`` waypoints), >= 1.
    beta : float
        Weight of the smoothness term (dimensionless, >= 0; both terms are squared metres).
    v_max : float
        Speed limit, metres per step (> 0): no step is longer than ``v_max``.
    obstacles : sequence of Obstacle
        Circles to keep out of (metres; possibly moving, in metres per step).
    collision : Collision
        Which points are checked against the obstacles, and the safety margin (metres).

    Raises
    ------
    ValueError
        On any invalid field; the message starts with the field name.
    """

    start: tuple[float, float]
    goal: tuple[float, float]
    steps: int = 6
    beta: float = 0.1
    v_max: float = 3.0
    obstacles: tuple[Obstacle, ...] = ()
    collision: Collision = field(default_factory=Collision)

    def __post_init__(self) -> None:
        object.__setattr__(self, "start", point_field(self.start, "start"))
        object.__setattr__(self, "goal", point_field(self.goal, "goal"))
        T = _integer(self.steps, "steps")
        if T < 1:
            raise ValueError(f"steps: must be >= 1, got {T}")
        if T > MAX_STEPS:
            raise ValueError(f"steps: must be <= {MAX_STEPS}, got {_short(T)}")
        object.__setattr__(self, "steps", T)
        object.__setattr__(self, "beta", number_field(self.beta, "beta", at_least=0))
        object.__setattr__(self, "v_max", number_field(self.v_max, "v_max", above=0))
        if not isinstance(self.obstacles, (list, tuple)):
            raise ValueError(f"obstacles: expected a list of obstacles, got {type(self.obstacles).__name__}")
        obs = []
        for i, o in enumerate(self.obstacles):
            if isinstance(o, dict):
                o = obstacle_from_dict(o, f"obstacles[{i}]")
            if not isinstance(o, Obstacle):
                raise ValueError(f"obstacles[{i}]: expected an obstacle, got {_short(o)}")
            obs.append(o)
        object.__setattr__(self, "obstacles", tuple(obs))
        col = self.collision
        if isinstance(col, dict):
            col = collision_from_dict(col)
        if not isinstance(col, Collision):
            raise ValueError(f"collision: expected a collision model, got {_short(col)}")
        object.__setattr__(self, "collision", col)
        per_segment = _rows_per_segment(col)
        rows = T * len(obs) * per_segment
        if rows > MAX_KEEPOUT_ROWS:
            raise ValueError(
                f"steps: {T} steps x {len(obs)} obstacles x {per_segment} checked points per segment gives "
                f"{rows} keep-out rows (limit {MAX_KEEPOUT_ROWS})"
            )
        for name, p, t in (("start", self.start, 0.0), ("goal", self.goal, float(T))):
            for i, o in enumerate(self.obstacles):
                c = o.center_at(t)
                d = math.hypot(p[0] - c[0], p[1] - c[1])
                R = o.radius + col.margin
                if d < R:
                    # enough digits that the two printed numbers differ (a point on the circle up to rounding)
                    digits = next((k for k in range(6, 18) if f"{d:.{k}g}" != f"{R:.{k}g}"), 17)
                    raise ValueError(
                        f"{name}: {list(p)} lies inside obstacles[{i}] (distance {d:.{digits}g} to the centre "
                        f"at t={t:g} < radius + margin = {R:.{digits}g})"
                    )

    # ------------------------------------------------------------------ helpers
    @property
    def keepout_rows_bound(self) -> int:
        """``T x obstacles x`` checked points per segment: the keep-out rows, up to the ``T - 1`` interior
        waypoints that stand for ``T`` in waypoints and sampled mode (what the size limits are judged on)."""
        return self.steps * len(self.obstacles) * _rows_per_segment(self.collision)

    @property
    def n_vars(self) -> int:
        return 2 * (self.steps + 1)

    def with_(self, **changes: Any) -> Problem:
        """Copy with fields replaced (validated again)."""
        unknown = _first_unknown(changes, _PROBLEM_KEYS)
        if unknown:
            raise ValueError(f"{unknown}: unknown field (allowed: {', '.join(sorted(_PROBLEM_KEYS))})")
        return replace(self, **changes)

    def pack(self, P: np.ndarray) -> np.ndarray:
        """(T+1, 2) waypoints -> z = [x_0..x_T, y_0..y_T]."""
        P = np.asarray(P, dtype=float)
        if P.shape != (self.n_waypoints, 2):
            raise ValueError(f"trajectory: expected shape ({self.n_waypoints}, 2), got {P.shape}")
        return np.concatenate([P[:, 0], P[:, 1]])

    def unpack(self, z: np.ndarray) -> np.ndarray:
        """z -> (T+1, 2) waypoints."""
        z = np.asarray(z, dtype=float)
        n = self.n_waypoints
        return np.stack([z[:n], z[n:]], axis=1)

    # ------------------------------------------------------------------ JSON
    def to_dict(self) -> dict:
        return {"start": list(self.start), "goal": list(self.goal), **scene_to_dict(self)}

    @classmethod
    def from_dict(cls, d: Any) -> Problem:
        """Build a problem from the JSON schema; unknown keys raise ``ValueError``."""
        if not isinstance(d, dict):
            raise ValueError(f"problem: expected a JSON object, got {type(d).__name__}")
        unknown = _first_unknown(d, _PROBLEM_KEYS)
        if unknown:
            raise ValueError(f"{unknown}: unknown key (allowed: {', '.join(sorted(_PROBLEM_KEYS))})")
        for key in ("start", "goal", "steps"):
            if key not in d:
                raise ValueError(f"{key}: missing required key")
        return cls(start=d["start"], goal=d["goal"], **scene_from_dict(d))


class DuplicateKeyError(ValueError):
    """A JSON object gives one key twice (the message starts with the key)."""


def reject_duplicate_keys(pairs: list[tuple[str, Any]]) -> dict:
    """``object_pairs_hook`` for :func:`json.loads`: a key given twice in one object is a ``ValueError`` naming
    it (Python keeps the last silently, so ``"steps": 6, ..., "steps": 60`` would solve T = 60 unnoticed)."""
    out: dict = {}
    for k, v in pairs:
        if k in out:
            raise ValueError(f"{key_text(k)}: duplicate key in a JSON object (given more than once)")
        out[k] = v
    return out


class _DuplicateKey(Exception):
    """A duplicate key, carried out of :func:`json.loads` without its ``JSONDecodeError`` wrapping."""


def _strict_pairs(pairs: list[tuple[str, Any]]) -> dict:
    try:
        return reject_duplicate_keys(pairs)
    except ValueError as exc:
        raise _DuplicateKey(str(exc)) from None


def loads_strict(text: str) -> Any:
    """``json.loads`` that refuses duplicate keys (``ValueError`` naming the key); other errors as ``json.loads``."""
    try:
        return json.loads(text, object_pairs_hook=_strict_pairs)
    except _DuplicateKey as exc:
        raise DuplicateKeyError(str(exc)) from None



def parse_json_text(text: str | bytes) -> Any:
    """JSON text (or UTF-8 bytes) to Python objects; anything malformed -- not text, not UTF-8, empty,
    nested too deeply, an integer literal over Python's digit limit -- raises a ``problem:`` ``ValueError``
    (shared by :class:`Problem` and the multi-robot problem)."""
    if isinstance(text, (bytes, bytearray)):
        try:
            text = bytes(text).decode("utf-8-sig")  # a leading byte order mark is dropped (RFC 8259 allows it)
        except UnicodeDecodeError:
            raise ValueError("problem: JSON text is not UTF-8") from None
    if not isinstance(text, str):
        raise ValueError(f"problem: expected JSON text, got {type(text).__name__}")
    text = text.removeprefix("\ufeff")  # a byte order mark (editors on Windows write one)
    if not text.strip():
        raise ValueError("problem: empty JSON text")
    try:
        return loads_strict(text)
    except RecursionError:
        raise ValueError("problem: malformed JSON (nested too deeply)") from None
    except DuplicateKeyError:
        raise
    except ValueError as exc:  # JSONDecodeError, and too many digits in an integer literal
        raise ValueError(f"problem: malformed JSON ({_cut(str(exc), 120)})") from None


def read_json_file(path: str | os.PathLike) -> str:
    """A problem file's text; a bad path, an unreadable file or one that is not UTF-8 raises ``ValueError``."""
    if not isinstance(path, (str, os.PathLike)) or not str(path):
        raise ValueError(f"problem: expected a file path, got {_short(path)}")
    try:
        with open(path, encoding="utf-8-sig") as fh:  # utf-8-sig: a leading byte order mark is dropped
            return fh.read()
    except OSError as exc:
        raise ValueError(f"problem: cannot read {_short(str(path))} ({exc.strerror or exc})") from None
    except UnicodeDecodeError:
        raise ValueError(f"problem: {_short(str(path))} is not UTF-8 text") from None


def obstacle_from_dict(o: Any, name: str) -> Obstacle:
    if not isinstance(o, dict):
        raise ValueError(f"{name}: expected an object, got {type(o).__name__}")
    unknown = _first_unknown(o, _OBSTACLE_KEYS)
    if unknown:
        raise ValueError(f"{name}.{unknown}: unknown key (allowed: {', '.join(sorted(_OBSTACLE_KEYS))})")
    for key in ("center", "radius"):
        if key not in o:
            raise ValueError(f"{name}.{key}: missing required key")
    try:
        return Obstacle(center=o["center"], radius=o["radius"], velocity=o.get("velocity", (0.0, 0.0)))
    except ValueError as exc:
        raise ValueError(f"{name}.{exc}") from None


def collision_from_dict(c: Any) -> Collision:
    if isinstance(c, Collision):
        return c
    if not isinstance(c, dict):
        raise ValueError(f"collision: expected an object, got {type(c).__name__}")
    unknown = _first_unknown(c, _COLLISION_KEYS)
    if unknown:
        raise ValueError(f"collision.{unknown}: unknown key (allowed: {', '.join(sorted(_COLLISION_KEYS))})")
    mode = c.get("mode", "sampled")
    if not isinstance(mode, str):
        raise ValueError(f"collision.mode: expected a string, got {_short(mode)}")
    return Collision(mode=mode, points_per_segment=c.get("points_per_segment", 4), margin=c.get("margin", 0.0))


def scene_to_dict(p: Any) -> dict:
    """The JSON of what one robot and a team share: time grid, cost weight, speed limit, obstacles, collision."""
    return {"steps": p.steps, "beta": p.beta, "v_max": p.v_max, "obstacles": [o.to_dict() for o in p.obstacles],
            "collision": p.collision.to_dict()}


def scene_from_dict(d: dict) -> dict:
    """The shared fields of a problem's JSON, parsed (``obstacles`` and ``collision`` checked field by field)."""
    obstacles = d.get("obstacles", [])
    if not isinstance(obstacles, list):
        raise ValueError(f"obstacles: expected a list, got {type(obstacles).__name__}")
    return {"steps": d["steps"], "beta": d.get("beta", 0.1), "v_max": d.get("v_max", 3.0),
            "obstacles": tuple(obstacle_from_dict(o, f"obstacles[{i}]") for i, o in enumerate(obstacles)),
            "collision": collision_from_dict(d.get("collision", {}))}
