"""Certified lower bound L^2/T and the infeasibility certificates (issue 5)."""

import json
import math

import numpy as np
import pytest

from scp_planner import api
from scp_planner.cli.main import main
from scp_planner.geometry.tangent import (
    Disk,
    bound_disks,
    build_tangent_graph,
    detour_length,
    shortest_length,
    shortest_path,
)
from scp_planner.lab.global_bench import random_scene
from scp_planner.model.problem import Collision, Obstacle, Problem
from scp_planner.model.scenarios import scenario
from scp_planner.verify.bounds import (
    infeasibility_certificate,
    length_certificate,
    lower_bound,
    min_speed_lower_bound,
)


def _around_one_circle(d_start: float, d_goal: float, angle: float, r: float) -> float:
    """Exact shortest path around one circle: two tangents and the arc between them."""
    arc = angle - math.acos(r / d_start) - math.acos(r / d_goal)
    return math.sqrt(d_start**2 - r**2) + math.sqrt(d_goal**2 - r**2) + r * max(arc, 0.0)


def test_length_matches_closed_form_for_one_circle():
    pb = scenario("baseline").with_(collision=Collision("continuous", 0, 0.0))
    d = math.hypot(5, 5)
    assert shortest_length(pb) == pytest.approx(_around_one_circle(d, d, math.pi, 2.0 - 2e-9), abs=1e-7)


def test_shrunk_radius_of_sampled_and_waypoint_modes():
    pb = scenario("baseline", "tables2-5")  # k = 4, margin 0.1, v_max 3
    (disk,) = bound_disks(pb)
    assert disk.radius == pytest.approx(math.sqrt(2.1**2 - (3.0 / 10) ** 2), abs=1e-7)
    (disk,) = bound_disks(scenario("baseline", "table1"))  # waypoints only: k = 0
    assert disk.radius == pytest.approx(math.sqrt(2.0**2 - 1.5**2), abs=1e-7)


@pytest.mark.slow
def test_shortest_path_is_collision_free_and_tight_for_fine_continuous_solutions():
    # the exact continuous path is approached from above by converged polylines as T grows
    pb = scenario("baseline").with_(collision=Collision("continuous", 0, 0.1), steps=24, v_max=1.0, beta=0.01)
    disks = bound_disks(pb)
    L, pieces = shortest_path(build_tangent_graph(pb.start, pb.goal, disks))
    pts = np.concatenate([p.points(0.001) for p in pieces])
    for dk in disks:
        assert np.min(np.hypot(*(pts - np.array(dk.center)).T)) >= dk.radius - 1e-7
    res = api.solve(pb, global_search=True)
    assert res.status.value == "converged"
    assert L < res.metrics["path_length"] <= L * (1 + 1e-3)


@pytest.mark.slow
def test_lower_bound_never_exceeds_a_converged_objective_on_random_scenes():
    rng = np.random.default_rng(12345)
    checked = 0
    for _ in range(10):
        pb = random_scene(rng, steps=(8, 10), obstacles=(2, 4))
        lb = lower_bound(pb)
        res = api.solve(pb, method="scp")
        if res.status.value != "converged":
            continue
        checked += 1
        assert lb["lower_bound"] <= res.objective * (1 + 1e-12)
        assert lb["length"] <= res.metrics["path_length"] * (1 + 1e-12)
    assert checked >= 6


def test_moving_obstacles_are_left_out_of_the_bound():
    pb = Problem(start=(0, 0), goal=(10, 0), steps=10, v_max=3.0,
                 obstacles=(Obstacle((5, 0.5), 1.0, velocity=(0.0, 0.1)), Obstacle((5, -3), 1.0)))
    assert [d.index for d in bound_disks(pb)] == [1]


def test_baseline_at_speed_2_4_is_certified_infeasible_without_solving():
    pb = scenario("baseline", "tables2-5", v_max=2.4)
    cert = infeasibility_certificate(pb)
    assert cert["kind"] == "shortest-path reach"
    assert cert["reach"] == pytest.approx(14.4) and cert["distance"] > 14.4
    assert cert["v_max_needed"] == pytest.approx(min_speed_lower_bound(pb))
    for kw in ({}, {"global_search": True}):
        res = api.solve(pb, **kw)
        assert res.status.value == "infeasible"
        assert res.info["certificate"]["kind"] == "shortest-path reach"
        assert res.iterations == 0
        if kw:
            assert res.info["lower_bound"] == math.inf and res.info["gap"] is None
        json.dumps(res.to_dict())
    assert infeasibility_certificate(scenario("baseline", "tables2-5", v_max=2.5)) is None


def test_straight_line_certificate_still_first():
    cert = infeasibility_certificate(scenario("baseline", "tables2-5", v_max=2.0))
    assert cert["kind"] == "straight-line reach"


def test_cli_exit_code_1_with_certificate(capsys):
    assert main(["solve", "--scenario", "baseline", "--v-max", "2.4", "--global"]) == 1
    out = capsys.readouterr().out
    assert "infeasible" in out and "certificate" in out
    assert main(["solve", "--scenario", "baseline", "--v-max", "2.4"]) == 1


def test_detour_length_is_an_upper_bound_on_the_shortest_path_over_random_disk_soups():
    rng = np.random.default_rng(11)
    used = 0
    for _ in range(150):
        n = int(rng.integers(1, 12))
        disks = [Disk(k, tuple(rng.uniform(1, 9, 2)), float(rng.uniform(0.2, 1.8))) for k in range(n)]
        if any(math.hypot(d.center[0] - p[0], d.center[1] - p[1]) <= d.radius for d in disks for p in ((0, 0), (10, 10))):
            continue
        W = detour_length((0, 0), (10, 10), disks)
        L, pieces = shortest_path(build_tangent_graph((0, 0), (10, 10), disks, label_centers=np.zeros((0, 2))))
        if W is None:
            continue
        used += 1
        # an explicit clear path is never shorter than the exact shortest one, and at least the straight line
        assert W >= L * (1 - 1e-9)
        assert W >= math.hypot(10, 10) * (1 - 1e-12)
        if L == pytest.approx(math.hypot(10, 10), rel=1e-12):
            assert W == pytest.approx(L, rel=1e-12)  # nothing crossed: the line itself
    assert used >= 40  # the construction applies often enough to matter


def test_detour_shortcut_gives_the_same_certificate_decision_as_the_graph():
    rng = np.random.default_rng(3)
    for _ in range(60):
        pb = random_scene(rng, obstacles=(1, 10))
        for v in (0.8, 1.0, 1.3):
            q = pb.with_(v_max=v * math.hypot(pb.goal[0] - pb.start[0], pb.goal[1] - pb.start[1]) / pb.steps * 1.2)
            L = shortest_length(q)
            cert = length_certificate(q)
            assert (cert is not None) == (q.steps * q.v_max < L * (1 - 1e-12))


def _wall_scene(T, disks, mode="waypoints", k=0):
    return Problem.from_dict({"start": [-5, 0], "goal": [5, 0], "steps": T, "beta": 0.1, "v_max": 1.0,
                              "obstacles": [{"center": list(c), "radius": r} for c, r in disks],
                              "collision": {"mode": mode, "points_per_segment": k, "margin": 0.0}})


SPEED_BOUND_SCENES = {
    # L(v) smooth in v (one disk; the chord shrink): a few shortest paths
    "baseline sampled k=4": (lambda: scenario("baseline", "tables2-5", steps=6), 12),
    "baseline sampled k=1": (lambda: scenario("baseline", "tables2-5").with_(steps=12, collision=Collision("sampled", 1, 0.1)), 12),
    "baseline waypoints": (lambda: scenario("baseline", "tables2-5").with_(steps=5, collision=Collision("waypoints", 0, 0.1)), 12),
    "baseline sampled T=40": (lambda: scenario("baseline", "tables2-5").with_(steps=40, collision=Collision("sampled", 2, 0.1)), 12),
    # L(v) jumps where two disks part as v grows (found by the review): bisection, one shortest path a halving
    "two-disk gap": (lambda: _wall_scene(11, [((0, 1.5), 1.1), ((0, -0.5), 1.1)]), 50),
    "wall of 12 disks": (lambda: _wall_scene(16, [((0.0, 0.8 + j), 0.6) for j in range(-6, 6)]), 50),
}


@pytest.mark.parametrize("name", list(SPEED_BOUND_SCENES))
def test_speed_bound_bracketing_equals_bisection_in_few_shortest_paths(name, monkeypatch):
    # f(v) = L(v)/T is nonincreasing, so lo -> f(lo) -> f(f(lo)) brackets v* from both sides: the answer equals
    # a plain bisection's, in a handful of shortest-path computations where L is smooth (the certificate
    # message's v_max_needed was a 34-step bisection: 54 s on a wall of 212 disks at T = 800, found by the
    # third sweep) and no more than the bisection where L jumps
    from scp_planner.verify import bounds as B

    build, max_calls = SPEED_BOUND_SCENES[name]
    pb = build()
    T = pb.steps
    dist = float(np.hypot(*(np.subtract(pb.goal, pb.start))))
    lo, hi = dist / T, 50.0
    for _ in range(80):  # reference: bisection on T v >= L(v)
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if T * mid >= B.shortest_length(pb, mid) else (mid, hi)
    ref = lo
    assert ref > dist / T * (1 + 1e-6)  # the disks matter
    calls = []
    real = B.shortest_length
    monkeypatch.setattr(B, "shortest_length", lambda p, v=None: calls.append(v) or real(p, v))
    got = B.min_speed_lower_bound(pb)
    assert got == pytest.approx(ref, rel=1e-9)
    assert T * got * (1 - 1e-9) < real(pb, got * (1 - 1e-9))  # a valid bound: infeasible just below it
    assert len(calls) <= max_calls
    # the certificate's version (from (v_max, L / T), at most 40 shortest paths) gives the same bound
    for frac in (0.9, 1 - 1e-4):
        slow = pb.with_(v_max=frac * ref)
        calls.clear()
        cert = B.length_certificate(slow)
        assert cert is not None and len(calls) <= max_calls + 3
        assert cert["v_max_needed"] <= ref * (1 + 1e-9) and cert["v_max_needed"] == pytest.approx(ref, rel=1e-8)
        msg = B.certificate_message(cert)
        assert "needs v_max >= " in msg and f"{slow.v_max:.6g}" not in msg.split("needs")[1]
