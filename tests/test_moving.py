"""Moving obstacles (paper Section 7.2): c(t) = centre + velocity * t, end to end.

Every solution is checked here *independently* of ``nlp.py`` and ``metrics.py``:
positions are recomputed from the returned waypoints and compared with the
obstacle centre at every checked time (waypoints, interpolation points, and
in continuous mode the closed-form closest approach of each segment to the
moving centre over the segment's time interval).
"""

from __future__ import annotations

import numpy as np
import pytest

from scp_planner import Collision, Obstacle, Problem, scenario, solve
from scp_planner.geometry.guesses import sine_guess, straight_guess
from scp_planner.geometry.moving import timing_guesses

FEAS = 1e-7  # independent feasibility tolerance (m)
KKT = 1e-8


# ---------------------------------------------------------------- independent checks
def _checked_times(T: int, col: Collision) -> np.ndarray:
    times = [np.arange(T + 1, dtype=float)]
    if col.mode == "sampled":
        k = col.points_per_segment
        times.append(np.array([t + j / (k + 1) for t in range(T) for j in range(1, k + 1)]))
    return np.concatenate(times)


def _position(P: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Robot position at (fractional) times t by linear interpolation of the waypoints."""
    return np.stack([np.interp(t, np.arange(len(P)), P[:, 0]), np.interp(t, np.arange(len(P)), P[:, 1])], axis=1)


def _segment_min_distance(P: np.ndarray, c0: np.ndarray, vel: np.ndarray) -> np.ndarray:
    """Closest approach on each segment [t, t+1] between robot and centre c0 + vel*t."""
    out = []
    for t in range(len(P) - 1):
        w = P[t] - (c0 + vel * t)  # relative position at the start of the segment
        e = (P[t + 1] - P[t]) - vel  # relative velocity over the segment
        cands = [0.0, 1.0]
        if e @ e > 0:
            cands.append(min(1.0, max(0.0, -(w @ e) / (e @ e))))
        out.append(min(np.linalg.norm(w + s * e) for s in cands))
    return np.array(out)


def assert_independently_feasible(pb: Problem, P: np.ndarray, tol: float = FEAS) -> float:
    """Endpoints, speed and keep-out at every checked time; returns the min clearance margin."""
    P = np.asarray(P, dtype=float)
    assert np.allclose(P[0], pb.start, atol=tol, rtol=0) and np.allclose(P[-1], pb.goal, atol=tol, rtol=0)
    steps = np.linalg.norm(np.diff(P, axis=0), axis=1)
    assert steps.max() <= pb.v_max + tol, f"speed {steps.max()} > {pb.v_max}"
    worst = np.inf
    for o in pb.obstacles:
        R = o.radius + pb.collision.margin
        c0, vel = np.array(o.center), np.array(o.velocity)
        t = _checked_times(pb.steps, pb.collision)
        d = np.linalg.norm(_position(P, t) - (c0 + t[:, None] * vel), axis=1)
        worst = min(worst, float(d.min() - R))
        if pb.collision.mode == "continuous":
            worst = min(worst, float(_segment_min_distance(P, c0, vel).min() - R))
    assert worst >= -tol, f"keep-out violated by {-worst:.3e} m"
    return worst


def _guesses(pb: Problem) -> dict[str, object]:
    """Multistart set: the paper's sine, straight, mirrored sine, a wide sine, and the
    pass-ahead / pass-behind guesses (time-dependent homotopy classes)."""
    t = timing_guesses(pb)
    return {
        "sine": "sine",
        "straight": "straight",
        "mirrored-sine": sine_guess(pb, -3.0),
        "wide-sine": sine_guess(pb, 5.0),
        "ahead": t["ahead"],
        "behind": t["behind"],
    }


def test_timing_guesses_shift_the_schedule_not_the_path():
    pb = scenario("crossing")
    t = timing_guesses(pb)
    base = straight_guess(pb)
    u = np.subtract(pb.goal, pb.start) / np.linalg.norm(np.subtract(pb.goal, pb.start))
    for key, sign in (("ahead", 1), ("behind", -1)):
        d = t[key] - base
        assert np.allclose(d[:, 0] * u[1] - d[:, 1] * u[0], 0, atol=1e-12)  # along the path only
        assert sign * (d @ u)[pb.steps // 2] == pytest.approx(2.5)
        assert np.allclose(t[key][[0, -1]], [pb.start, pb.goal])


SCENES = {
    "crossing-sampled": lambda: scenario("crossing", "tables2-5"),
    "crossing-waypoints": lambda: scenario("crossing", "table1"),
    "crossing-continuous": lambda: scenario("crossing").with_(collision=Collision(mode="continuous", margin=0.1)),
    # a second, unrelated scene: two movers, one crossing the path, one drifting into it
    "two-movers-sampled": lambda: Problem(
        start=(0, 0), goal=(10, 10), steps=8, beta=0.1, v_max=2.5,
        obstacles=(Obstacle((10.0, 2.0), 1.5, (-1.5, 1.0)), Obstacle((1.0, 8.0), 1.0, (0.4, -0.3))),
        collision=Collision(mode="sampled", points_per_segment=4, margin=0.1),
    ),
}


def test_crossing_scenario_is_a_moving_obstacle_on_the_straight_path():
    pb = scenario("crossing")
    (o,) = pb.obstacles
    assert o.moving
    # the straight-line plan collides with the mover: the scene is not trivially solved
    P = straight_guess(pb)
    t = _checked_times(pb.steps, pb.collision)
    d = np.linalg.norm(_position(P, t) - o.center_at(t), axis=1)
    assert d.min() < o.radius
    # but a static obstacle at the initial centre would not block the straight path
    assert np.linalg.norm(P - np.array(o.center), axis=1).min() > o.radius


@pytest.mark.parametrize("name", sorted(SCENES))
def test_moving_scene_multistart_scp_never_worse_than_slsqp(name):
    pb = SCENES[name]()
    best = {"scp": np.inf, "slsqp": np.inf}
    for gname, g in _guesses(pb).items():
        r = solve(pb, method="scp", guess=g)
        assert r.status.value == "converged", f"{name}/{gname}: {r.message}"
        assert r.kkt.stationarity <= KKT and r.kkt.complementarity <= KKT and r.kkt.dual_feasibility <= KKT
        assert_independently_feasible(pb, r.trajectory)
        best["scp"] = min(best["scp"], r.objective)
        s = solve(pb, method="slsqp", guess=g)
        if s.success:
            assert_independently_feasible(pb, s.trajectory, tol=1e-6)
            best["slsqp"] = min(best["slsqp"], s.objective)
    assert np.isfinite(best["slsqp"])
    assert best["scp"] <= best["slsqp"] + 1e-7 * (1 + abs(best["slsqp"])), best


def test_crossing_has_two_time_dependent_local_optima():
    """Passing behind vs. in front of the mover are distinct KKT points; SCP finds both
    from the matching guesses and SLSQP agrees on each to 1e-6 relative."""
    pb = scenario("crossing")
    g = _guesses(pb)
    vals = {}
    for key in ("ahead", "behind"):
        a = solve(pb, method="scp", guess=g[key])
        b = solve(pb, method="slsqp", guess=g[key])
        assert a.success and b.success
        assert abs(a.objective - b.objective) <= 1e-6 * a.objective
        vals[key] = a.objective
    assert abs(vals["ahead"] - vals["behind"]) > 0.5  # two different classes, not one point twice


def test_moving_obstacle_changes_the_answer():
    """The same scene with the obstacle frozen at t=0 is solved differently: the motion is used."""
    pb = scenario("crossing")
    frozen = pb.with_(obstacles=(Obstacle(pb.obstacles[0].center, pb.obstacles[0].radius),))
    r_m = solve(pb, method="scp", guess="straight")
    r_f = solve(frozen, method="scp", guess="straight")
    assert r_m.success and r_f.success
    # frozen: the straight line is feasible, hence optimal (cost of T equal steps)
    dist2 = 200.0
    assert r_f.objective == pytest.approx(dist2 / pb.steps, rel=1e-9)
    assert r_m.objective > r_f.objective + 0.5
    # the frozen-obstacle answer is infeasible for the moving obstacle
    with pytest.raises(AssertionError):
        assert_independently_feasible(pb, r_f.trajectory)


@pytest.mark.parametrize("mode", ["sampled", "continuous"])
def test_global_search_never_worse_than_multistart_slsqp_on_a_moving_obstacle(mode):
    """Issue 6: --global against an SLSQP multistart over the timing classes and the usual guesses."""
    p = scenario("crossing")
    if mode == "continuous":
        p = p.with_(collision=Collision("continuous", 0, p.collision.margin))
    g = solve(p, global_search=True)
    assert g.status.value == "converged"
    starts = list(timing_guesses(p).values()) + ["sine", "straight"]
    ref = [r.objective for r in (solve(p, method="slsqp", guess=s) for s in starts) if r.success]
    assert ref, "the SLSQP multistart found no certified point"
    assert g.objective <= min(ref) * (1 + 1e-9)
    # both timing classes (in front of / behind the mover) are in the class table
    assert {"L", "R"} <= {c.get("label") for c in g.info["classes"]}
