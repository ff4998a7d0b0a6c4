"""Continuous collision mode: exact segment clearance for SCP and SLSQP (issue 5)."""

import pytest

from scp_planner import api
from scp_planner.problem import Collision
from scp_planner.scenarios import PRESETS, SCENARIOS, scenario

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
