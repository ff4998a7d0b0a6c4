"""min-speed: smallest feasible speed limit (issue 5)."""

import json

import pytest

from scp_planner import api
from scp_planner.cli import main
from scp_planner.minspeed import min_speed
from scp_planner.problem import Collision
from scp_planner.scenarios import scenario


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
