"""Initial guesses."""

from __future__ import annotations

import numpy as np

from .problem import Problem

GUESSES = ("sine", "straight")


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


def initial_guess(problem: Problem, guess: str | np.ndarray | list | None = "sine") -> np.ndarray:
    """Resolve ``guess`` (``'sine'``, ``'straight'`` or a ``(T+1, 2)`` array) to waypoints.

    A user trajectory is validated (shape, finiteness) and its endpoints are set to
    ``start``/``goal``.
    """
    if guess is None or (isinstance(guess, str) and guess == "sine"):
        return sine_guess(problem)
    if isinstance(guess, str):
        if guess == "straight":
            return straight_guess(problem)
        raise ValueError(f"guess: unknown name {guess!r} (choose from {', '.join(GUESSES)} or pass an array)")
    try:
        P = np.array(guess, dtype=float)
    except (TypeError, ValueError, OverflowError):
        raise ValueError("guess: expected a (T+1, 2) array of numbers") from None
    if P.shape != (problem.steps + 1, 2):
        raise ValueError(f"guess: expected shape ({problem.steps + 1}, 2), got {P.shape}")
    if not np.all(np.isfinite(P)):
        raise ValueError("guess: contains NaN or inf")
    P[0], P[-1] = problem.start, problem.goal
    return P
