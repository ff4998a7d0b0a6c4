"""Moving obstacles: initial guesses for the time-dependent homotopy classes.

With a static obstacle the local optima differ by the *side* the path passes on.
A moving obstacle adds *timing*: the robot can cross the obstacle's track before
it arrives or after it has passed, which on the same geometric path means being
ahead of or behind the uniform schedule.  :func:`timing_guesses` returns guesses
that seed both timings (and both sides), for multistart or a global search.
"""

from __future__ import annotations

import numpy as np

from scp_planner.geometry.guesses import sine_guess, straight_guess
from scp_planner.model.problem import Problem


def timing_guesses(problem: Problem, shift: float | None = None) -> dict[str, np.ndarray]:
    """Named ``(T+1, 2)`` guesses: ``ahead`` / ``behind`` (straight path, schedule shifted
    along the path by ``+-shift * sin(pi s)``), and ``left`` / ``right`` (the paper's sine
    bump on either side).

    Parameters
    ----------
    problem : Problem
    shift : float, optional
        Largest displacement along the path in metres (default a quarter of the
        start-goal distance, at most ``2.5``).
    """
    a, b = np.asarray(problem.start), np.asarray(problem.goal)
    dist = float(np.linalg.norm(b - a))
    u = (b - a) / dist if dist > 0 else np.array([1.0, 0.0])
    if shift is None:
        shift = min(2.5, 0.25 * dist)
    s = np.linspace(0.0, 1.0, problem.steps + 1)
    bump = (shift * np.sin(np.pi * s))[:, None] * u
    base = straight_guess(problem)
    return {
        "ahead": base + bump,
        "behind": base - bump,
        "left": sine_guess(problem, -3.0),
        "right": sine_guess(problem, 3.0),
    }
