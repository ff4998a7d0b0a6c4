"""Random planning scenes (shared by the property tests and the soak's CI subset)."""

from __future__ import annotations

import math

from hypothesis import strategies as st

from scp_planner.model.problem import Problem

MODES = ("waypoints", "sampled", "continuous")


@st.composite
def scenes(draw, max_obstacles: int = 8, max_steps: int = 40) -> Problem:
    """A valid :class:`Problem`: 0..8 obstacles (some moving), T in [2, 40], every collision
    mode, beta from 0 to large, v_max from certainly infeasible to loose.

    Obstacles that would contain the start or the goal (at t=0 / t=T, inflated by the
    margin) are dropped, so every drawn scene is valid input.
    """
    coord = st.floats(-10.0, 10.0, allow_nan=False, allow_infinity=False)
    start = (draw(coord), draw(coord))
    goal = (draw(coord), draw(coord))
    T = draw(st.integers(2, max_steps))
    beta = draw(st.sampled_from([0.1, 0.0, 1.0, 0.01, 10.0, 1e-3, 1e3]))
    mode = draw(st.sampled_from(("sampled", "continuous", "waypoints")))
    k = draw(st.integers(1, 6)) if mode == "sampled" else 0
    margin = draw(st.sampled_from([0.0, 0.05, 0.1, 0.3]))
    dist = math.hypot(goal[0] - start[0], goal[1] - start[1])
    # v_max as a multiple of the straight-line speed dist / T: < 1 is certainly infeasible
    factor = draw(st.sampled_from([1.5, 2.0, 3.0, 1.1, 10.0, 1.01, 0.999, 0.9, 0.5]))  # simplest first
    v_max = max(factor * dist / T, 1e-3)
    obstacles = []
    for _ in range(draw(st.integers(0, max_obstacles))):
        c = (draw(coord), draw(coord))
        r = draw(st.floats(0.1, 3.0))
        moving = draw(st.booleans()) and draw(st.booleans())  # about a quarter move
        vel = (draw(st.floats(-0.5, 0.5)), draw(st.floats(-0.5, 0.5))) if moving else (0.0, 0.0)
        ok = True
        for p, t in ((start, 0.0), (goal, float(T))):
            cx, cy = c[0] + vel[0] * t, c[1] + vel[1] * t
            if math.hypot(p[0] - cx, p[1] - cy) < r + margin + 1e-6:
                ok = False
        if ok:
            obstacles.append({"center": list(c), "radius": r, "velocity": list(vel)})
    return Problem.from_dict({
        "start": list(start), "goal": list(goal), "steps": T, "beta": beta, "v_max": v_max,
        "obstacles": obstacles, "collision": {"mode": mode, "points_per_segment": k, "margin": margin},
    })
