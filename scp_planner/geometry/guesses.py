"""Initial guesses."""

from __future__ import annotations

import numpy as np

from scp_planner.geometry.homotopy import guess_from_class, shortest_class
from scp_planner.model.problem import MAX_MAGNITUDE, Problem
from scp_planner.model.team import MultiProblem

GUESSES = ("sine", "straight", "shortest")


def sine_guess(problem: Problem, amplitude: float = 3.0) -> np.ndarray:
    """The paper's guess: ``start + s (goal - start)`` plus ``A sin(pi s)`` on x and
    ``-A sin(pi s)`` on y, ``s = t / T``.  Returns ``(T+1, 2)``."""
    s = np.linspace(0.0, 1.0, problem.steps + 1)
    a, b = np.asarray(problem.start), np.asarray(problem.goal)
    P = a + s[:, None] * (b - a)
    bump = amplitude * np.sin(np.pi * s)
    P[:, 0] += bump
    P[:, 1] -= bump
    P[0], P[-1] = a, b
    return P


def straight_guess(problem: Problem) -> np.ndarray:
    """Evenly spaced points on the straight line from start to goal."""
    s = np.linspace(0.0, 1.0, problem.steps + 1)
    a, b = np.asarray(problem.start), np.asarray(problem.goal)
    return a + s[:, None] * (b - a)


def shortest_path_guess(problem: Problem) -> np.ndarray | None:
    """Waypoints along the shortest collision-free continuous path around the static keep-out disks
    (:func:`scp_planner.geometry.homotopy.shortest_class`), resampled at equal arc length and pushed outside
    the disks (:func:`scp_planner.geometry.homotopy.guess_from_class`).  ``None`` without static obstacles or
    when no path exists.  Returns ``(T+1, 2)``."""
    cls = shortest_class(problem)
    return None if cls is None else guess_from_class(problem, cls, unwedge=True)


def reject_complex(guess) -> None:
    """``ValueError`` for a complex array (``np.array(..., dtype=float)`` would drop the imaginary parts
    with only a warning); ragged or non-array input is left to the caller's own shape check."""
    try:
        complex_ = np.iscomplexobj(guess)
    except (TypeError, ValueError, OverflowError):
        return
    if complex_:
        raise ValueError("guess: expected real numbers, got a complex array")


def guess_values(guess, shape: tuple[int, ...], what: str) -> np.ndarray:
    """A user guess as a float array of ``shape`` (``what`` describes it in the message), or ``ValueError``:
    complex, not numbers, wrong shape, NaN / inf, or an entry of magnitude above
    :data:`~scp_planner.model.problem.MAX_MAGNITUDE` (the problem's own limit: squares of it must not overflow)."""
    reject_complex(guess)
    if np.ma.isMaskedArray(guess) and np.ma.getmaskarray(guess).any():
        raise ValueError("guess: masked entries (give every coordinate)")
    try:
        kind = np.asarray(guess).dtype.kind
    except (TypeError, ValueError, OverflowError):
        kind = "O"
    if kind in "bUS":  # np.array(..., dtype=float) would read True as 1 and "1.5" as 1.5
        raise ValueError(f"guess: expected numbers, got an array of {'booleans' if kind == 'b' else 'strings'}")
    if not isinstance(guess, np.ndarray):  # a list mixing bools and numbers becomes numbers
        try:
            flat = np.asarray(guess, dtype=object).ravel()
        except (TypeError, ValueError):
            flat = np.zeros(0, dtype=object)
        if any(isinstance(x, (bool, np.bool_)) for x in flat):
            raise ValueError("guess: expected numbers, got booleans among them")
    try:
        P = np.array(guess, dtype=float)
    except (TypeError, ValueError, OverflowError):
        raise ValueError(f"guess: expected {what} of numbers") from None
    if P.shape != shape:
        raise ValueError(f"guess: expected shape {shape}, got {P.shape}")
    if not np.all(np.isfinite(P)):
        raise ValueError("guess: contains NaN or inf")
    if P.size and float(np.max(np.abs(P))) > MAX_MAGNITUDE:
        raise ValueError(f"guess: magnitude must be <= {MAX_MAGNITUDE:.0e}, got {float(np.max(np.abs(P))):.6g}")
    return P


def check_guess(problem: Problem, guess: str | np.ndarray | list | None) -> None:
    """Validate ``guess`` as :func:`initial_guess` would, without building a named guess (the
    shortest path costs a tangent-graph search: validation must not run it twice)."""
    if guess is None or isinstance(guess, str):
        if guess is not None and guess not in GUESSES:
            raise ValueError(f"guess: unknown name {guess!r} (choose from {', '.join(GUESSES)} or pass an array)")
        return
    initial_guess(problem, guess)


def initial_guess(problem: Problem, guess: str | np.ndarray | list | None = "sine") -> np.ndarray:
    """Resolve ``guess`` (``'sine'``, ``'straight'``, ``'shortest'`` or a ``(T+1, 2)`` array) to waypoints.

    ``'shortest'`` is :func:`shortest_path_guess`: on scenes with several obstacles it usually starts
    in a better local minimum's basin than the paper's sine.  Without static obstacles it is the straight
    line; when no collision-free path exists at all it is the sine (the solvers then report the
    problem's infeasibility).

    A user trajectory is validated (shape, finiteness) and its endpoints are set to
    ``start``/``goal``.
    """
    if guess is None or (isinstance(guess, str) and guess == "sine"):
        return sine_guess(problem)
    if isinstance(guess, str):
        if guess == "straight":
            return straight_guess(problem)
        if guess == "shortest":
            P = shortest_path_guess(problem)
            if P is not None:
                return P
            return straight_guess(problem) if not any(not o.moving for o in problem.obstacles) else sine_guess(problem)
        raise ValueError(f"guess: unknown name {guess!r} (choose from {', '.join(GUESSES)} or pass an array)")
    P = guess_values(guess, (problem.steps + 1, 2), "a (T+1, 2) array")
    P[0], P[-1] = problem.start, problem.goal
    return P


#: the named team guesses (``'independent'``, each robot solved alone, needs the SCP stack: scp/team_loop.py)
TEAM_GUESSES = ("sine", "straight", "independent")


def team_guess(problem: MultiProblem, guess="sine") -> np.ndarray:
    """Initial trajectories ``(R, T+1, 2)`` of a team: ``'sine'`` (the paper's guess, amplitude alternating in
    sign, robot 0: +3 m, robot 1: -3 m, ..., so robots that swap ends do not start on one curve),
    ``'straight'``, or an array (endpoints are reset)."""
    probs = problem.robot_problems()
    if isinstance(guess, str):
        if guess == "sine":
            return np.array([sine_guess(p, 3.0 * (-1) ** r) for r, p in enumerate(probs)])
        if guess == "straight":
            return np.array([straight_guess(p) for p in probs])
        raise ValueError(f"guess: unknown name {guess!r} (choose from {', '.join(TEAM_GUESSES)} or pass an array)")
    P = guess_values(guess, (problem.n_robots, problem.n_waypoints, 2), "an (R, T+1, 2) array")
    for r, p in enumerate(probs):
        P[r, 0], P[r, -1] = p.start, p.goal
    return P
