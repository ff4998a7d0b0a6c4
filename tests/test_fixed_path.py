"""T = 1: both waypoints are fixed, so the only candidate path is the segment from start to goal.

Found by an adversarial sweep: SCP raised ``UFuncTypeError`` (the curvature band of zero free
waypoints was an integer array) on every T=1 scene whose segment crosses a disk.  Now every solver
proves infeasibility from the fixed segment, or solves the problem when the segment is clear.
"""

from fractions import Fraction

import numpy as np
import pytest

from scp_planner import Collision, Obstacle, Problem, solve
from scp_planner.model.team import MultiProblem, Robot
from scp_planner.nlp.program import NLP
from scp_planner.scp.curvature import keepout_curvature
from scp_planner.teams import solve_multi
from scp_planner.verify.audit import audit, certificate_holds
from scp_planner.verify.bounds import fixed_path_certificate


def _segment_depth(a, b, c, r):
    """Independent: how deep the segment a-b enters the disk (c, r), from its closest point (> 0: inside)."""
    a, b, c = (np.asarray(v, dtype=float) for v in (a, b, c))
    d = b - a
    t = np.clip(np.dot(c - a, d) / np.dot(d, d), 0.0, 1.0)
    return r - float(np.linalg.norm(a + t * d - c))


@pytest.mark.parametrize("mode", ["waypoints", "sampled", "continuous"])
@pytest.mark.parametrize("method,opts", [("scp", {}), ("slsqp", {}), ("scp", {"solver": "OSQP"}),
                                         ("scp", {"global_search": True})])
def test_crossing_segment_is_certified_infeasible(mode, method, opts):
    obs = Obstacle((3.0, 0.5), 1.0)
    collision = Collision(mode) if mode != "waypoints" else Collision("waypoints")
    # in waypoints mode only the endpoints are checked: put the disk on the start instead of the middle
    if mode == "waypoints":
        pb = Problem(start=(0, 0), goal=(6, 0), steps=1, v_max=8, obstacles=[Obstacle((3.0, 0.5), 1.0)],
                     collision=collision)
        assert fixed_path_certificate(pb) is None  # the endpoints are clear: waypoints mode sees no violation
        res = solve(pb, method=method, **opts)
        assert res.status.value == "converged"
        return
    pb = Problem(start=(0, 0), goal=(6, 0), steps=1, v_max=8, obstacles=[obs], collision=collision)
    assert _segment_depth((0, 0), (6, 0), obs.center, obs.radius) == pytest.approx(0.5)
    res = solve(pb, method=method, **opts)
    assert res.status.value == "infeasible"
    assert res.info["certificate"]["kind"] == "fixed path"
    assert "certified" in res.message
    # the certified violation is a real one: at most the segment's true depth, and positive
    v = res.info["certificate"]["max_violation"]
    assert 0 < v <= 0.5 + 1e-12


def test_clear_segment_converges_to_itself():
    pb = Problem(start=(0, 0), goal=(6, 0), steps=1, v_max=8, obstacles=[Obstacle((3.0, 3.5), 1.0)])
    assert fixed_path_certificate(pb) is None
    for method in ("scp", "slsqp"):
        res = solve(pb, method=method)
        assert res.status.value == "converged"
        assert np.allclose(res.trajectory, [[0, 0], [6, 0]], atol=1e-12)
        assert res.objective == pytest.approx(36.0, rel=1e-12)  # the one step's squared length


def test_curvature_has_nothing_to_curve_at_one_step():
    pb = Problem(start=(0, 0), goal=(6, 0), steps=1, v_max=8, obstacles=[Obstacle((3.0, 0.5), 1.0)],
                 collision=Collision("sampled", 4))
    nlp = NLP(pb)
    z = pb.pack(np.array([[0.0, 0.0], [6.0, 0.0]]))
    assert keepout_curvature(nlp, z, np.ones(nlp.checks.size)) is None


def test_multi_robot_fixed_segments():
    obs = (Obstacle((3.0, 0.5), 1.0),)
    crossing = MultiProblem(robots=(Robot((0, 0), (6, 0)), Robot((0, 5), (6, 5))), steps=1, v_max=8, obstacles=obs)
    for method in ("scp", "slsqp"):
        res = solve_multi(crossing, method=method)
        assert res.status.value == "infeasible"
        assert res.info["certificate"]["kind"] == "fixed path"
        assert res.info["certificate"]["row_kind"] == "keep-out"
    clear = MultiProblem(robots=(Robot((0, 0), (6, 0)), Robot((0, 5), (6, 5))), steps=1, v_max=8,
                         obstacles=(Obstacle((3.0, 2.5), 1.0),))
    for method in ("scp", "slsqp"):
        assert solve_multi(clear, method=method).status.value == "converged"
    # separation: robot 1 crosses robot 0's segment; at the sampled time 0.4 they are 0.6 m apart (< 1 m)
    swap = MultiProblem(robots=(Robot((0, 0), (6, 0)), Robot((0, 3), (6, -3))), steps=1, v_max=10, obstacles=())
    res = solve_multi(swap, method="scp")
    assert res.status.value == "infeasible" and res.info["certificate"]["row_kind"] == "separation"


def test_audit_confirms_fixed_path_certificates():
    pb = Problem(start=(0, 0), goal=(6, 0), steps=1, v_max=8, obstacles=[Obstacle((3.0, 0.5), 1.0)],
                 collision=Collision("sampled", 4))
    for method, opts in (("scp", {}), ("slsqp", {}), ("scp", {"global_search": True})):
        res = solve(pb, method=method, **opts)
        assert certificate_holds(res) is True
        assert audit(res)["false_certificate"] is False


def test_huge_disk_tangent_to_the_fixed_segment_is_not_certified():
    """Found in review: a disk of radius 7.6e6 (a wall) whose circle passes within rounding of the segment's
    midpoint.  In exact arithmetic the midpoint is outside (clearance^2 - R^2 = +1.6e-3), but R - ||p - c|| is
    rounded at ~1e-16 R: the allowance must scale with the disk, not only with the waypoints."""
    s, g = (-0.5985152948972288, 1.7719508472953165), (-1.712881496691931, 0.2071936522211253)
    c, R = (6228181.879106915, -4435496.53964609), 7646169.122295078
    px, py = (Fraction(s[0]) + Fraction(g[0])) / 2, (Fraction(s[1]) + Fraction(g[1])) / 2
    assert (px - Fraction(c[0])) ** 2 + (py - Fraction(c[1])) ** 2 > Fraction(R) ** 2  # clear, exactly
    pb = Problem(start=s, goal=g, steps=1, v_max=10.0, obstacles=[Obstacle(c, R)],
                 collision=Collision("sampled", 1))
    assert fixed_path_certificate(pb) is None
    for method in ("scp", "slsqp"):
        res = solve(pb, method=method)
        assert res.status.value != "infeasible" and "certificate" not in res.info


def test_multi_robot_speed_rows_use_the_straight_line_slack():
    """A one-robot MultiProblem must agree with the single-robot problem on a speed limit that the straight line
    meets up to its relative slack (the fixed-path check covers keep-out and separation rows only)."""
    v = 10.0 * (1 - 8e-13)
    single = solve(Problem(start=(-5, 0), goal=(5, 0), steps=1, v_max=v), method="scp")
    multi = solve_multi(MultiProblem(robots=(Robot((-5, 0), (5, 0)),), steps=1, v_max=v, obstacles=()), method="scp")
    assert single.status.value == multi.status.value == "converged"
