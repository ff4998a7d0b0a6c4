"""Named scenarios of the paper (Section 5.3) and the paper's three formulations.

Presets (the formulations the paper's published code ran; how they were found: docs/design_notes_lab.md):

* ``table1``     -- keep-out checked at waypoints only, no margin (produced Table 1);
* ``paper-text`` -- 4 interpolation points per segment, no margin (what Section 3.4 describes);
* ``tables2-5``  -- 4 interpolation points and a 0.1 m margin (produced Tables 2 and 4 and 5.3).
"""

from __future__ import annotations

from typing import Any

from scp_planner.model.problem import Collision, Obstacle, Problem

SCENARIOS: dict[str, dict[str, Any]] = {
    "baseline": {
        "description": "one circle at (5,5), r=2 (Sections 3 and 5.1)",
        "start": (0.0, 0.0),
        "goal": (10.0, 10.0),
        "obstacles": [((5.0, 5.0), 2.0)],
    },
    "offset": {
        "description": "one circle at (3,7), r=1.5 (Section 5.3, scenario 2)",
        "start": (0.0, 0.0),
        "goal": (10.0, 10.0),
        "obstacles": [((3.0, 7.0), 1.5)],
    },
    "two-obstacles": {
        "description": "circles at (3,6) and (7,4), r=1.5 (Section 5.3, scenario 3)",
        "start": (0.0, 0.0),
        "goal": (10.0, 10.0),
        "obstacles": [((3.0, 6.0), 1.5), ((7.0, 4.0), 1.5)],
    },
    "diagonal": {
        "description": "from (0,10) to (10,0) around (3,3), r=1.5 (Section 5.3, scenario 4)",
        "start": (0.0, 10.0),
        "goal": (10.0, 0.0),
        "obstacles": [((3.0, 3.0), 1.5)],
    },
    "crossing": {
        "description": "circle r=1.5 moving from (8.5,1) by (-1.2,1.2) per step across the straight path (future work, Section 7.2)",
        "start": (0.0, 0.0),
        "goal": (10.0, 10.0),
        # (centre at t=0, radius, velocity per time step): c(t) = centre + velocity * t
        "obstacles": [((8.5, 1.0), 1.5, (-1.2, 1.2))],
    },
}

PRESETS: dict[str, dict[str, Any]] = {
    "table1": {
        "description": "waypoints only, no margin (what produced Table 1)",
        "collision": Collision(mode="waypoints", points_per_segment=0, margin=0.0),
    },
    "paper-text": {
        "description": "4 interpolation points per segment, no margin (Section 3.4 as written)",
        "collision": Collision(mode="sampled", points_per_segment=4, margin=0.0),
    },
    "tables2-5": {
        "description": "4 interpolation points, 0.1 m margin (what produced Tables 2, 4 and Section 5.3)",
        "collision": Collision(mode="sampled", points_per_segment=4, margin=0.1),
    },
}

DEFAULT_PRESET = "tables2-5"


def scenario(
    name: str = "baseline",
    preset: str = DEFAULT_PRESET,
    *,
    steps: int = 6,
    beta: float = 0.1,
    v_max: float = 3.0,
) -> Problem:
    """Build a named scenario under one of the paper's formulations.

    Parameters
    ----------
    name : str
        One of :data:`SCENARIOS`.
    preset : str
        One of :data:`PRESETS` (default ``'tables2-5'``: 4 interpolation points, 0.1 m margin).
    steps, beta, v_max
        Problem parameters (the paper's defaults: T=6, beta=0.1, v_max=3).

    Raises
    ------
    ValueError
        Unknown scenario or preset name, or invalid parameters.
    """
    if not isinstance(name, str) or name not in SCENARIOS:
        raise ValueError(f"scenario: unknown name {name!r} (choose from {', '.join(SCENARIOS)})")
    if not isinstance(preset, str) or preset not in PRESETS:
        raise ValueError(f"preset: unknown name {preset!r} (choose from {', '.join(PRESETS)})")
    s = SCENARIOS[name]
    return Problem(
        start=s["start"],
        goal=s["goal"],
        steps=steps,
        beta=beta,
        v_max=v_max,
        obstacles=tuple(
            Obstacle(center=o[0], radius=o[1], velocity=o[2] if len(o) > 2 else (0.0, 0.0)) for o in s["obstacles"]
        ),
        collision=PRESETS[preset]["collision"],
    )
