"""T = 1: both waypoints are fixed, so the only candidate path is the segment from start to goal.

Found by an adversarial sweep: SCP raised ``UFuncTypeError`` (the curvature band of zero free
waypoints was an integer array) on every T=1 scene whose segment crosses a disk.  Now every solver
proves infeasibility from the fixed segment, or solves the problem when the segment is clear.
"""

import numpy as np
import pytest

from scp_planner import Collision, Obstacle, Problem, solve
from scp_planner.bounds import fixed_path_certificate
from scp_planner.curvature import keepout_curvature
from scp_planner.multi import MultiProblem, Robot
from scp_planner.multi_solve import solve_multi
from scp_planner.nlp import NLP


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
