"""Seeded random scenes for the scaling benchmark, feasible by construction.

A scene is built around a *witness path*: the two-leg polyline
``start -> corner -> goal`` (the corner is drawn at random to one side of the
straight line).  Obstacles are placed at random but rejected when their
inflated disk comes within ``corridor`` of the polyline, of the start or of
the goal, or overlaps another obstacle.  For any ``T >= 2`` a feasible point
exists: put ``k`` waypoints on the first leg and ``T - k`` on the second with
the corner itself a waypoint, so every segment (and every sampled point) lies
on the polyline; ``v_max`` is chosen so that both legs respect the speed
limit with room to spare.  :func:`witness` returns that point and
:func:`make_scene` checks it against the NLP's rows before returning (the
scene is a certified-feasible problem, not a hope).
"""

from __future__ import annotations

import numpy as np

from scp_planner.model.problem import Collision, Obstacle, Problem
from scp_planner.nlp.program import NLP

START = (0.0, 0.0)
GOAL = (10.0, 10.0)
#: radius range per obstacle count (smaller obstacles when there are many)
RADII = {1: (2.0, 2.0), 10: (0.45, 0.9), 50: (0.2, 0.45)}


def _seg_dist(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> float:
    ab = b - a
    s = float(np.clip(np.dot(p - a, ab) / np.dot(ab, ab), 0.0, 1.0))
    return float(np.linalg.norm(p - (a + s * ab)))


def witness(problem: Problem, corner: np.ndarray) -> np.ndarray:
    """The feasible waypoints on ``start -> corner -> goal`` (shape ``(T+1, 2)``)."""
    a, c, b = np.asarray(problem.start), np.asarray(corner), np.asarray(problem.goal)
    L1, L2 = np.linalg.norm(c - a), np.linalg.norm(b - c)
    T = problem.steps
    k = int(np.clip(round(T * L1 / (L1 + L2)), 1, T - 1))
    leg1 = a + np.linspace(0, 1, k + 1)[:, None] * (c - a)
    leg2 = c + np.linspace(0, 1, T - k + 1)[1:, None] * (b - c)
    return np.vstack([leg1, leg2])


def make_scene(steps: int, n_obstacles: int, seed: int = 0, *, points_per_segment: int = 4,
               corridor: float = 0.25, beta: float = 0.1) -> tuple[Problem, dict]:
    """A feasible random scene with ``n_obstacles`` circles and ``steps`` steps.

    ``n_obstacles == 1`` is the paper's baseline circle ((5,5), r=2).  Returns the
    problem and a dict with the witness corner, the witness path length and
    the witness's max constraint violation (<= 0 by construction, checked).
    """
    if steps < 2:
        raise ValueError(f"steps: the benchmark needs steps >= 2, got {steps}")
    rng = np.random.default_rng(seed + 1000 * n_obstacles)
    a, b = np.asarray(START), np.asarray(GOAL)
    if n_obstacles == 1:
        corner = np.array([2.5, 7.5])
        obs = [Obstacle(center=(5.0, 5.0), radius=2.0)]
    else:
        u = rng.uniform(0.25, 0.55)
        side = rng.choice([-1.0, 1.0])
        corner = 0.5 * (a + b) + side * u * np.array([-(b - a)[1], (b - a)[0]]) * 0.5
        lo, hi = RADII.get(n_obstacles, (0.2, 0.6))
        obs = []
        tries = 0
        while len(obs) < n_obstacles:
            tries += 1
            if tries > 200000:
                raise RuntimeError("could not place obstacles")  # pragma: no cover
            c = rng.uniform(0.5, 9.5, size=2)
            r = float(rng.uniform(lo, hi))
            if min(_seg_dist(c, a, corner), _seg_dist(c, corner, b)) < r + corridor:
                continue
            if np.linalg.norm(c - a) < r + 0.5 or np.linalg.norm(c - b) < r + 0.5:
                continue
            if any(np.linalg.norm(c - np.asarray(o.center)) < r + o.radius + 0.1 for o in obs):
                continue
            obs.append(Obstacle(center=(float(c[0]), float(c[1])), radius=r))
    L = float(np.linalg.norm(corner - a) + np.linalg.norm(b - corner))
    T = steps
    # reach T * v_max = 1.3 x the witness length (speed limit rarely active, never blocking)
    v = 1.3 * L / T
    col = Collision(mode="sampled", points_per_segment=points_per_segment, margin=0.0)
    while True:
        pb = Problem(start=START, goal=GOAL, steps=T, beta=beta, v_max=v, obstacles=tuple(obs), collision=col)
        W = witness(pb, corner)
        g = NLP(pb).ineq(pb.pack(W))
        if float(np.max(g)) <= 0.0:
            break
        v *= 1.1  # a very coarse T: the legs' uneven spacing needs a little more speed
    return pb, {"corner": corner.tolist(), "witness_length": L, "witness_max_g": float(np.max(g)), "seed": seed}
