"""The SLSQP reference reproduces the paper's Table 1 and the tables2-5 baseline."""

import numpy as np
import pytest

from scp_planner import scenario, solve

# paper Table 1: beta -> (path, peak accel, max speed)
TABLE1 = {0.01: (14.697, 1.316, 2.451), 0.10: (14.700, 1.194, 2.460), 1.00: (14.734, 0.842, 2.503)}


@pytest.mark.parametrize("beta", sorted(TABLE1))
def test_table1_within_1e3(beta):
    res = solve(scenario("baseline", "table1", beta=beta), method="slsqp")
    assert res.status.value == "converged"
    path, acc, vmax = TABLE1[beta]
    m = res.metrics
    assert m["path_length"] == pytest.approx(path, abs=1e-3)
    assert m["peak_acceleration"] == pytest.approx(acc, abs=1e-3)
    assert m["max_speed"] == pytest.approx(vmax, abs=1e-3)
    # measured, not the paper's 1e-9: the estimate is honest about what SLSQP reached
    assert res.kkt_estimate.stationarity < 1e-5
    assert res.kkt.primal_feasibility <= 1e-8


def test_tables2_5_baseline_objective():
    res = solve(scenario("baseline", "tables2-5", beta=0.1), method="slsqp")
    assert res.status.value == "converged"
    assert res.metrics["path_length"] == pytest.approx(14.8012, abs=1e-4)
    assert res.objective == pytest.approx(36.6502, abs=1e-4)
    assert res.metrics["min_clearance_checked"] == pytest.approx(0.1, abs=1e-8)  # the margin is active


def test_slsqp_never_reports_an_infeasible_point_as_converged():
    # v_max = 2.4 is below the smallest feasible speed limit (~2.467) of this preset
    res = solve(scenario("baseline", "tables2-5", v_max=2.4), method="slsqp")
    assert res.status.value != "converged"
    assert res.kkt.primal_feasibility > 1e-3


def test_slsqp_iteration_limit_is_reported():
    res = solve(scenario("baseline", "tables2-5"), method="slsqp", maxiter=2)
    assert res.status.value == "iteration_limit"
    assert res.iterations == 2


def test_guess_options():
    p = scenario("two-obstacles", "tables2-5")
    sine = solve(p, method="slsqp")
    line = solve(p, method="slsqp", guess="straight")
    user = solve(p, method="slsqp", guess=np.linspace(p.start, p.goal, p.steps + 1))
    assert line.metrics["path_length"] == pytest.approx(np.hypot(10, 10), abs=1e-6)
    assert user.objective == pytest.approx(line.objective, rel=1e-9)
    assert sine.objective > line.objective + 5  # the paper's guess lands in a worse local minimum
