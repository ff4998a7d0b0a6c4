"""The waypoint-reach infeasibility certificate (bounds.waypoint_certificate) and its independent audit."""

import json

import numpy as np
import pytest

from scp_planner import Problem, solve
from scp_planner.lab.soak import random_problem
from scp_planner.search.global_search import global_solve
from scp_planner.verify.audit import certificate_holds, waypoint_region_empty
from scp_planner.verify.bounds import solver_certificate, waypoint_certificate


def _crossing(radius: float, mode: str = "sampled") -> Problem:
    # an obstacle moving up across the straight line reaches (5, 0) at t = 5; with v_max = 1.1 waypoint 5 must lie in
    # the lens |x| <= 5.5, |x - (10, 0)| <= 5.5 (half-height sqrt(5.5^2 - 5^2) = 2.29): radius 2.4 covers it
    return Problem.from_json(json.dumps({
        "start": [0, 0], "goal": [10, 0], "steps": 10, "v_max": 1.1, "beta": 0.1,
        "obstacles": [{"center": [5, -10], "radius": radius, "velocity": [0, 2]}],
        "collision": {"mode": mode, "points_per_segment": 3 if mode == "sampled" else 0},
    }))


@pytest.mark.parametrize("method", ["scp", "slsqp"])
def test_a_moving_obstacle_covering_a_waypoints_reach_is_certified(method):
    pb = _crossing(2.4)
    assert solver_certificate(pb) is None  # the shortest-path certificate leaves moving obstacles out
    res = solve(pb, method=method)
    cert = res.info["certificate"]
    assert res.status.value == "infeasible" and not res.success
    assert cert["kind"] == "waypoint reach" and cert["step"] == 5
    assert cert["start_reach"] == pytest.approx(5.5) and cert["goal_reach"] == pytest.approx(5.5)
    assert [d["obstacle"] for d in cert["disks"]] == [0] and cert["disks"][0]["center"] == pytest.approx([5, 0])
    assert res.message.startswith("infeasible (certified): waypoint 5")
    assert res.info["local_ending"]["status"] in ("infeasible", "not_converged", "iteration_limit")
    assert certificate_holds(res) is True  # the audit's own quadtree agrees


def test_the_global_search_returns_the_waypoint_certificate_without_class_solves():
    res = global_solve(_crossing(2.4))
    assert res.status.value == "infeasible" and res.info["certificate"]["kind"] == "waypoint reach"
    assert res.info["classes"] == [] and res.message.startswith("infeasible (certified, waypoint reach)")


def test_no_certificate_when_a_trajectory_exists():
    pb = _crossing(1.0)
    res = solve(pb)
    assert res.success and "certificate" not in res.info
    assert waypoint_certificate(pb) is None
    assert not any(waypoint_region_empty(pb, k) for k in range(1, pb.steps))


def _tangent(offset: float) -> Problem:
    # T v_max = |goal - start|: waypoint k can only be (k, 0); a disk of radius 1 moving along the line y = 1 - offset
    # is right above waypoint 5 at t = 5: offset 0 touches it (feasible), offset 0.01 covers it -- and the certificate's
    # tolerance (1e-8 x the scene, which widens the one-point lens to a half-height ~1e-3) too
    return Problem.from_json(json.dumps({
        "start": [0, 0], "goal": [10, 0], "steps": 10, "v_max": 1.0, "beta": 0.0,
        "obstacles": [{"center": [-5, 1 - offset], "radius": 1.0, "velocity": [2, 0]}],
        "collision": {"mode": "waypoints"},
    }))


def test_a_touching_disk_leaves_the_single_point_feasible_and_a_covering_one_is_certified():
    assert waypoint_certificate(_tangent(0.0)) is None  # distance exactly R: feasible, within rounding
    assert waypoint_certificate(_tangent(1e-6)) is None  # covered, but not beyond the tolerance: no claim
    cert = waypoint_certificate(_tangent(0.01))
    assert cert is not None and cert["step"] == 5
    assert waypoint_region_empty(_tangent(0.01), 5) and waypoint_region_empty(_tangent(1e-4), 5)
    assert not waypoint_region_empty(_tangent(-1e-6), 5) and not waypoint_region_empty(_tangent(0.0), 5)


def test_the_audit_rejects_a_forged_waypoint_certificate():
    res = solve(_crossing(1.0))
    assert res.success
    for k in (1, 5, 9):
        res.info["certificate"] = {"kind": "waypoint reach", "step": k}
        assert certificate_holds(res) is False
    res.info["certificate"] = {"kind": "waypoint reach", "step": 0}  # not an interior waypoint
    assert certificate_holds(res) is False


def test_random_scenes_certificate_is_sound_and_confirmed():
    # the soak's generator (moving obstacles in about half the scenes): whenever the certificate fires the audit
    # confirms it and no method converged; and it fires on some uncertified infeasible ending of these seeds
    fired = upgraded = 0
    for i in range(120):
        pb, _ = random_problem(np.random.default_rng(7000 + i))
        cert = waypoint_certificate(pb)
        if cert is None:
            continue
        fired += 1
        assert waypoint_region_empty(pb, cert["step"])
        res = solve(pb, random_starts=False)
        assert res.status.value == "infeasible" and "certificate" in res.info
        upgraded += res.info["certificate"]["kind"] == "waypoint reach"
    assert fired >= 20 and upgraded >= 1  # 42 and 1 (the others are straight-line or shortest-path certified)


def _swallowing(gap: float) -> Problem:
    # at t = 1 a disk of radius 6.5 + gap centred at (-5, 0) swallows waypoint 1's whole reach disk (radius 1.5 about the
    # start), by `gap` at its far point (1.5, 0); it races off upwards (20 per step), so that is its only effect
    return Problem.from_json(json.dumps({
        "start": [0, 0], "goal": [10, 0], "steps": 10, "v_max": 1.5, "beta": 0.1,
        "obstacles": [{"center": [-5, -20], "radius": 6.5 + gap, "velocity": [0, 20]}],
        "collision": {"mode": "waypoints", "points_per_segment": 0},
    }))


def _witness(pb: Problem) -> np.ndarray:
    # waypoint 1 at the reach disk's far point, then straight on to the goal
    return np.concatenate([[[0.0, 0.0]], np.stack([np.linspace(1.5, 10.0, 10), np.zeros(10)], axis=1)])


def test_a_covering_within_the_solvers_tolerance_is_no_certificate():
    # covered by 1e-11 only: the witness misses that row by 1e-11 (<< feas_tol = 1e-9), SLSQP converges -- before the
    # certificate relaxed its rows by its tolerance, the disk pair's near-tangency (one inside the other, no intersection
    # point) left no candidate and it certified this problem infeasible (SCP and the global search said so, SLSQP
    # converged)
    from scp_planner.verify.audit import violations

    pb = _swallowing(1e-11)
    v = violations(pb, _witness(pb))
    assert v["speed"] <= 0 and 0 < v["keepout"] <= 1e-10
    assert waypoint_certificate(pb) is None
    assert waypoint_region_empty(pb, 1)  # (exactly, the region is empty: by 1e-11)
    assert not global_solve(pb).status.value == "infeasible"
    cert = waypoint_certificate(_swallowing(1e-4))  # beyond the tolerance (~2.5e-7 here): certified
    assert cert is not None and cert["step"] == 1 and waypoint_region_empty(_swallowing(1e-4), 1)


def test_reach_disks_missing_each_other_by_rounding_are_no_certificate():
    # T v_max = |goal - start| (1 - 1e-13): the straight-line certificate keeps a 1e-12 margin and the solvers converge
    # (steps 1e-13 too long); the waypoint certificate used to claim waypoint 1 "inside a keep-out disk (obstacles )"
    # -- no disk at all, the reach disks missing each other by 1e-12 -- whenever some obstacle existed anywhere
    pb = Problem.from_json(json.dumps({
        "start": [0, 0], "goal": [10, 0], "steps": 10, "v_max": 1.0 - 1e-13, "beta": 0.1,
        "obstacles": [{"center": [5, 100], "radius": 1.0}], "collision": {"mode": "waypoints", "points_per_segment": 0},
    }))
    assert solver_certificate(pb) is None
    assert waypoint_certificate(pb) is None
    res = solve(pb, method="slsqp")
    assert res.success and "certificate" not in res.info


def test_a_certificate_without_disks_does_not_name_a_keep_out_disk():
    # T v_max < |goal - start| (the straight-line certificate's case, which the solvers check first): the waypoint
    # certificate alone used to say "every such point is inside a keep-out disk (obstacles )"
    from scp_planner.verify.bounds import certificate_message

    pb = Problem.from_json(json.dumps({
        "start": [0, 0], "goal": [10, 0], "steps": 2, "v_max": 1.0,
        "obstacles": [{"center": [5, 100], "radius": 1.0}], "collision": {"mode": "waypoints", "points_per_segment": 0},
    }))
    cert = waypoint_certificate(pb)
    assert cert is not None and cert["disks"] == []
    msg = certificate_message(cert)
    assert "keep-out" not in msg and msg.endswith("no point is within both")
