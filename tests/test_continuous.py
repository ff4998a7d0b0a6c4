"""Continuous collision mode: exact segment clearance for SCP and SLSQP (issue 5)."""

import pytest

from scp_planner import api
from scp_planner.model.problem import Collision
from scp_planner.model.scenarios import PRESETS, SCENARIOS, scenario

MARGINS = sorted({p["collision"].margin for p in PRESETS.values()})  # the presets' margins: 0 and 0.1


@pytest.mark.parametrize("name", list(SCENARIOS))
@pytest.mark.parametrize("margin", MARGINS)
def test_scp_and_slsqp_in_continuous_mode(name, margin):
    pb = scenario(name).with_(collision=Collision("continuous", 0, margin))
    r = api.solve(pb, method="scp")
    assert r.status.value == "converged"
    assert r.kkt.max_residual <= 1e-8
    # exact polyline clearance against the nominal radius, margin included
    assert r.metrics["min_clearance_continuous"] >= margin - 1e-9
    s = api.solve(pb, method="slsqp")  # the same NLP rows: exact segment distance
    assert s.status.value == "converged"
    assert s.metrics["min_clearance_continuous"] >= margin - 1e-8
    assert s.objective == pytest.approx(r.objective, rel=1e-6)


def test_global_search_finishes_the_slow_continuous_tail():
    # SCP alone creeps along the circle here (linearized closest point, no curvature); the
    # global search refines such classes and certifies the point
    pb = scenario("two-obstacles").with_(collision=Collision("continuous", 0, 0.1), steps=12)
    r = api.solve(pb, global_search=True)
    assert r.status.value == "converged"
    assert r.kkt.max_residual <= 1e-8
    assert r.metrics["min_clearance_continuous"] >= 0.1 - 1e-9
    ref = api.solve(pb, method="slsqp")
    assert r.objective <= ref.objective * (1 + 1e-9)


# ---------------------------------------------------------------- a fixed endpoint on an inflated circle
# start (0,0) on the circle of a disk centred at (2,0) (r = 2, or r = 1.5 + margin 0.5), goal (10,10) on the circle
# of one centred at (10,8): the straight first (last) step points into the disk.  Before the tangent rows SCP
# ended at its iteration limit on every such scene (the distance row has a zero gradient in the free waypoint
# there: measured J = 17.49628 with the path 6.7e-6 inside; SLSQP 17.50059) -- see nlp's module docstring
ON_CIRCLE = {
    "start": ([{"center": (2.0, 0.0), "radius": 2.0}], 0.0),
    "goal": ([{"center": (10.0, 8.0), "radius": 2.0}], 0.0),
    "diagonal": ([{"center": (2**0.5, 2**0.5), "radius": 2.0}], 0.0),  # on the circle up to rounding
    "moving": ([{"center": (2.0, 0.0), "radius": 1.5, "velocity": (0.2, 0.1)}], 0.5),
    "both ends": ([{"center": (2.0, 0.0), "radius": 2.0}, {"center": (10.0, 8.0), "radius": 2.0},
                   {"center": (5.0, 5.0), "radius": 1.5}], 0.0),
}


def _on_circle_problem(name, steps=12, v_max=3.0):
    from scp_planner.model.problem import Obstacle, Problem

    obs, margin = ON_CIRCLE[name]
    return Problem(start=(0.0, 0.0), goal=(10.0, 10.0), steps=steps, v_max=v_max, beta=0.1,
                   obstacles=[Obstacle(**o) for o in obs], collision=Collision("continuous", margin=margin))


def test_tangent_row_is_the_exact_segment_condition():
    """The tangent row is <= 0 exactly when the first (last) segment keeps out of the disk (own closest-approach
    arithmetic), its gradient is its finite difference and its Hessian is zero; rows elsewhere are untouched."""
    import numpy as np

    from scp_planner.nlp.program import NLP

    rng = np.random.default_rng(0)
    for name in ("start", "goal", "moving", "both ends"):
        pb = _on_circle_problem(name, steps=6, v_max=50.0)
        nlp = NLP(pb)
        tan = np.flatnonzero(nlp.checks.tangent)
        expect = {"start": 1, "goal": 1, "moving": 1, "both ends": 2}[name]
        assert tan.size == expect
        z0 = pb.pack(np.linspace(pb.start, pb.goal, pb.steps + 1))
        both = {True: 0, False: 0}
        for _ in range(200):
            z = z0 + np.concatenate([[0], rng.normal(0, 2.0, pb.steps - 1), [0, 0], rng.normal(0, 2.0, pb.steps - 1), [0]])
            g = nlp.ineq(z)[nlp.T:]
            # the exact criterion on the tangent rows' segments (the other rows are distance rows, as before)
            for k in tan:
                s, o = int(nlp.checks.seg[k]), int(nlp.checks.obs[k])
                one = pb.to_dict()
                one["obstacles"] = [one["obstacles"][o]]
                P = pb.unpack(z)
                seg_ok = _segment_clear(one, P, s)
                assert (g[k] <= 1e-12) == seg_ok or abs(g[k]) <= 1e-9, (name, g[k], seg_ok)
                both[seg_ok] += 1
        assert min(both.values()) >= 20, both  # both sides of the condition were drawn
        # linear: a finite difference of the row is its gradient, and the Lagrangian Hessian gets nothing from it
        z = z0 + 0.3
        z[[0, nlp.N, nlp.T, nlp.N + nlp.T]] = nlp.b_eq
        J = nlp.ineq_jac(z).toarray()[nlp.T + tan]
        for j in range(nlp.n):
            e = np.zeros(nlp.n)
            e[j] = 1e-3
            fd = (nlp.ineq(z + e)[nlp.T + tan] - nlp.ineq(z - e)[nlp.T + tan]) / 2e-3
            assert np.allclose(fd, J[:, j], atol=1e-9)
        mu = np.zeros(nlp.m)
        mu[nlp.T + tan] = 1.0
        H = nlp.lagrangian_hessian(z, mu) - nlp.H_f
        assert abs(H).max() <= 1e-9


def _segment_clear(pd, P, s):
    """Whether segment ``s`` of ``P`` keeps out of the (only) disk of ``pd``, by dense sampling plus the exact
    closest approach (tests/independent.py's arithmetic on that one segment)."""
    import numpy as np

    ob = pd["obstacles"][0]
    R = float(ob["radius"]) + float(pd["collision"]["margin"])
    v = np.asarray(ob.get("velocity", (0.0, 0.0)), dtype=float)
    c0 = np.asarray(ob["center"], dtype=float) + s * v
    a = P[s] - c0
    b = (P[s + 1] - P[s]) - v
    bb = float(b @ b)
    t = float(np.clip(-(a @ b) / bb, 0.0, 1.0)) if bb > 0 else 0.0
    return float(np.linalg.norm(a + t * b)) >= R * (1 - 1e-14)


@pytest.mark.parametrize("name", list(ON_CIRCLE))
def test_scp_certifies_a_fixed_endpoint_on_an_inflated_circle(name):
    from independent import assert_feasible_independently

    pb = _on_circle_problem(name, steps=20 if name == "both ends" else 12, v_max=2.0 if name == "both ends" else 3.0)
    r = api.solve(pb, method="scp")
    assert r.status.value == "converged", r.message
    assert r.kkt.max_residual <= 1e-8
    assert_feasible_independently(r)
    s = api.solve(pb, method="slsqp")
    assert s.status.value == "converged", s.message
    assert r.objective == pytest.approx(s.objective, rel=1e-7)
