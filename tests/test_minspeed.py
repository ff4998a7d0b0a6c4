"""min-speed: smallest feasible speed limit (issue 5)."""

import json

import pytest

from scp_planner import api
from scp_planner.cli.main import main
from scp_planner.model.problem import Collision, Problem
from scp_planner.model.scenarios import scenario
from scp_planner.search.min_speed import min_speed


def _bisect_scp(pb, lo: float, hi: float, tol: float = 4e-4) -> float:
    """Smallest v_max at which SCP returns a certified KKT point (converged = feasible).
    SCP runs from every homotopy-class guess (global search): from the sine guess alone
    it also fails at some feasible speeds near the threshold, which breaks bisection."""
    opts = {"global_search": True, "max_classes": 2, "extra_guesses": False}
    assert api.solve(pb.with_(v_max=hi), **opts).status.value == "converged"
    while hi - lo > tol:
        mid = 0.5 * (lo + hi)
        if api.solve(pb.with_(v_max=mid), **opts).status.value == "converged":
            hi = mid
        else:
            lo = mid
    return hi


def test_baseline_tables2_5_min_speed_and_bound():
    out = min_speed(scenario("baseline", "tables2-5"))
    assert out["v_max_min"] == pytest.approx(2.467, abs=1e-3)
    assert out["lower_bound"] <= out["v_max_min"]
    assert out["max_keepout_violation"] <= 1e-9


def test_continuous_r2_min_speed_and_its_lower_bound():
    pb = scenario("baseline", "paper-text").with_(collision=Collision("continuous", 0, 0.0))
    out = min_speed(pb)
    # L/T = 2.4519 is the certified bound (the "about 2.452"); a 6-segment polyline needs a bit more
    assert out["lower_bound"] == pytest.approx(2.4519, abs=1e-4)
    assert out["lower_bound"] <= out["v_max_min"] <= out["lower_bound"] + 0.01


@pytest.mark.slow
@pytest.mark.parametrize("collision", [Collision("sampled", 4, 0.1), Collision("continuous", 0, 0.0)])
def test_min_speed_agrees_with_scp_bisection(collision):
    pb = scenario("baseline").with_(collision=collision)
    out = min_speed(pb)
    # bracket: the certified lower bound (infeasible) and a speed checked to converge
    v_bis = _bisect_scp(pb, out["lower_bound"], out["v_max_min"] + 0.01)
    assert abs(v_bis - out["v_max_min"]) <= 1e-3


def test_cli_min_speed(capsys):
    assert main(["min-speed", "--scenario", "baseline", "--preset", "tables2-5"]) == 0
    d = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert d["v_max_min"] == pytest.approx(2.467, abs=1e-3)
    assert main(["min-speed", "--scenario", "nowhere"]) == 2


def test_min_speed_finds_a_witness_among_moving_disks_only():
    # found by the third adversarial sweep: T = 2, continuous mode, two moving disks. Moving disks are not in
    # the homotopy-class starts, and SLSQP from the straight line and the sine reached no feasible point, so
    # min-speed answered null although a grid point at speed 8.6974 is feasible (independent check). Now an
    # SCP solve at a non-binding speed limit supplies a start: a witness no faster than that grid point.
    import numpy as np
    from independent import max_violation

    from scp_planner.model.problem import Problem

    d = {"start": [0.0, 0.0], "goal": [10.0, 0.0], "steps": 2, "beta": 0.1, "v_max": 6.359040231653425,
         "obstacles": [{"center": [2.548362387748857, -0.8617516005472523], "radius": 2.069063316515865,
                        "velocity": [-0.4891375713288528, -0.18441031277575212]},
                       {"center": [2.5321957795370693, 0.14456832977764808], "radius": 1.7681937372939385,
                        "velocity": [-0.8745633334115657, 0.44327080796473534]}],
         "collision": {"mode": "continuous", "points_per_segment": 0, "margin": 0.1}}
    out = min_speed(Problem.from_dict(d))
    v = out["v_max_min"]
    assert v is not None and out["lower_bound"] <= v <= 8.6974 * (1 + 1e-9)
    P = np.asarray(out["trajectory"])
    assert max_violation(dict(d, v_max=v * (1 + 1e-12)), P) <= 1e-9


def test_moving_obstacles_raise_the_certified_lower_bound_by_the_waypoint_reach():
    # the shortest-path bound leaves moving disks out (here it is the straight line's 1.0); a disk moving up across
    # the line covers waypoint 5's reach at every v_max up to ~1.109, so no such v_max is feasible
    from scp_planner.verify.bounds import waypoint_certificate

    pb = Problem.from_json('{"start": [0, 0], "goal": [10, 0], "steps": 10, "v_max": 1.1, "beta": 0.1, "obstacles": '
                           '[{"center": [5, -10], "radius": 2.4, "velocity": [0, 2]}], '
                           '"collision": {"mode": "sampled", "points_per_segment": 3}}')
    out = min_speed(pb)
    lb, vmin = out["lower_bound"], out["v_max_min"]
    assert out["lower_bound_kind"] == "waypoint reach"
    assert 1.1 < lb < vmin  # above the straight line's 1.0 and the scene's own 1.1 (certified infeasible)
    assert waypoint_certificate(pb.with_(v_max=lb)) is not None  # the bound itself is proved infeasible
    assert waypoint_certificate(pb.with_(v_max=lb * (1 + 1e-6))) is None  # and bisected to 1e-6
    assert waypoint_certificate(pb.with_(v_max=vmin)) is None  # the witness's speed is not contradicted
