"""Issue 26: the names scipy and cvxpy users reach for work, and a result without a solution reports no numbers."""

from __future__ import annotations

import inspect
import json
import math

import numpy as np
import pytest

import scp_planner
from scp_planner import NLP, MultiProblem, Robot, scenario, solve
from scp_planner.api import OPTION_NAMES
from scp_planner.lab.sweep import sweep
from scp_planner.methods import method_options
from scp_planner.verify.result import Status


@pytest.fixture(scope="module")
def slsqp_result():
    return solve(scenario("baseline"), method="slsqp")


@pytest.fixture(scope="module")
def infeasible():
    return solve(scenario("baseline", steps=4))  # T * v_max = 12 < 14.14: certified before any iteration


def test_scipy_names_on_a_result(slsqp_result):
    r = slsqp_result
    assert r.x.shape == (2 * (r.problem.steps + 1),)
    np.testing.assert_array_equal(r.problem.unpack(r.x), r.trajectory)  # the flat vector scipy would give
    assert r.fun == r.objective == NLP(r.problem).objective(r.x)
    assert r.nit == r.iterations > 0
    assert r.success is True and r.message.startswith("SLSQP")
    assert r.status is Status.CONVERGED
    assert r.solve_time_s == r.solve_time == r.to_dict()["solve_time_s"]


def test_scipy_names_on_a_team_result():
    mp = MultiProblem(robots=(Robot((0, 0), (10, 0)), Robot((10, 0), (0, 0))), separation=1.0, steps=8)
    r = solve(mp, method="SLSQP", max_iterations=3)
    assert r.method == "slsqp" and r.nit == r.iterations <= 3
    np.testing.assert_array_equal(mp.unpack(r.x), r.trajectories)


@pytest.mark.parametrize("method", ["SLSQP", "Slsqp", "SCP"])
def test_method_names_in_any_case(method):
    r = solve(scenario("baseline"), method=method, max_iterations=2)
    assert r.method == method.lower()


def test_method_name_case_in_a_team_and_a_sweep():
    mp = MultiProblem(robots=(Robot((0, 0), (10, 0)),), steps=6)
    assert solve(mp, method="Independent").method == "independent-scp"
    df = sweep({"beta": [0.1], "method": ["SLSQP"]}, workers=1, progress=False, method="SCP")
    assert list(df.method) == ["slsqp"] and df.success.all()


@pytest.mark.parametrize("method", ["sqp", "", "scp2"])
def test_unknown_method_names_the_field(method):
    with pytest.raises(ValueError, match="^method: unknown"):
        solve(scenario("baseline"), method=method)


def test_max_iterations_is_slsqps_cap_too_and_maxiter_its_alias():
    pb = scenario("baseline")
    a = solve(pb, method="slsqp", max_iterations=2)
    b = solve(pb, method="slsqp", maxiter=2)
    c = solve(pb, method="slsqp", max_iterations=2, maxiter=2)  # the same value twice is one cap
    assert a.status == b.status == c.status == Status.ITERATION_LIMIT
    assert a.iterations == b.iterations == c.iterations == 2 == a.info["maxiter"]
    assert a.objective == b.objective == c.objective


def test_two_different_iteration_caps_name_both():
    with pytest.raises(ValueError) as e:
        solve(scenario("baseline"), method="slsqp", max_iterations=3, maxiter=4)
    msg = str(e.value)
    assert msg.startswith("maxiter, max_iterations:") and "3" in msg and "4" in msg


@pytest.mark.parametrize("bad", [0, True, 1.5])
def test_a_bad_max_iterations_for_slsqp_names_it(bad):
    with pytest.raises(ValueError, match="^max_iterations: "):
        solve(scenario("baseline"), method="slsqp", max_iterations=bad)


def test_the_signature_of_solve_names_every_option():
    from scp_planner.search.global_search import global_solve

    sig = inspect.signature(solve)
    named = {n for n, p in sig.parameters.items() if p.kind is p.KEYWORD_ONLY}
    search = {n for n, p in inspect.signature(global_solve).parameters.items() if p.kind is p.KEYWORD_ONLY}
    every = method_options("scp") | method_options("slsqp") | search | {"global_search"}
    assert named == OPTION_NAMES == every
    doc = inspect.getdoc(solve)
    assert all(f"``{n}" in doc for n in every), sorted(n for n in every if f"``{n}" not in doc)


def test_an_option_left_out_takes_the_methods_default():
    pb = scenario("baseline")
    assert solve(pb, method="slsqp").tolerances == {"feasibility": 1e-8, "kkt": 1e-5}
    assert solve(pb).tolerances == {"feasibility": 1e-9, "kkt": 1e-8}
    with pytest.raises(ValueError, match="^ftol: unknown option for method 'scp'"):
        solve(pb, ftol=1e-9)
    with pytest.raises(ValueError, match="^bogus: unknown option"):
        solve(pb, bogus=1)


def test_help_shows_units():
    for cls, words in ((scp_planner.Problem, ("metres per step", "metres", "steps")),
                       (scp_planner.Obstacle, ("metres per step", "metres")),
                       (scp_planner.Robot, ("metres per step", "metres")),
                       (scp_planner.MultiProblem, ("metres per step", "metres"))):
        doc = inspect.getdoc(cls)
        assert all(w in doc for w in words), (cls.__name__, words)


def test_no_iterate_reports_no_numbers(infeasible):
    r = infeasible
    assert r.status == Status.INFEASIBLE and not r.has_iterate
    assert np.isfinite(r.objective)  # the attribute keeps the guess's number (benchmarks compare it)
    d = json.loads(r.to_json())
    assert d["objective"] is None and d["kkt"] is None and d["kkt_estimate"] is None
    assert d["metrics"] and all(v is None for v in d["metrics"].values())
    assert len(d["trajectory"]) == 5  # the returned point is still there
    text = r.summary()
    assert "no solution (infeasible)" in text and f"{r.objective:.6g}" not in text and "path" not in text
    assert "objective=nan" in repr(r)


def test_an_iteration_limit_keeps_its_numbers():
    r = solve(scenario("baseline"), max_iterations=1)
    assert r.status == Status.ITERATION_LIMIT and r.has_iterate
    d = r.to_dict()
    assert d["objective"] == r.objective and d["metrics"]["path_length"] == r.metrics["path_length"]
    assert "the last iterate" in r.summary() and f"{r.objective:.10g}" in r.summary()


def test_a_team_without_an_iterate_blanks_every_robots_metrics():
    mp = MultiProblem(robots=(Robot((0, 0), (10, 0)), Robot((0, 5), (10, 5))), steps=2, v_max=3.0)
    r = solve(mp)  # 2 steps of 3 m cannot cover 10 m: certified infeasible
    assert r.status == Status.INFEASIBLE
    d = r.to_dict()
    assert d["objective"] is None and d["metrics"]["separation"] == 1.0
    assert all(v is None for m in d["metrics"]["robots"] for v in m.values())
    assert d["metrics"]["path_length_total"] is None and "no solution" in r.summary()


def test_sweep_rows_without_an_iterate_are_nan():
    df = sweep({"steps": [4, 6]}, workers=1, progress=False)
    bad, good = df.iloc[0], df.iloc[1]
    assert bad.status == "infeasible" and good.success
    for col in ("objective", "path_length", "max_speed", "min_clearance_checked", "kkt_stationarity"):
        assert math.isnan(bad[col]) and math.isfinite(good[col]), col


def test_each_multiplier_list_is_written_once(slsqp_result):
    r = slsqp_result
    assert r.kkt is r.kkt_estimate  # SLSQP: the estimate is its certificate
    d = r.to_dict()
    assert "mu" in d["kkt"] and "mu" not in d["kkt_estimate"] and d["kkt_estimate"]["multipliers"] == "as kkt"
    assert d["kkt_estimate"]["stationarity"] == d["kkt"]["stationarity"]  # residual readers still work
    text = r.to_json()
    assert text.count('"mu"') == 1 and text.count('"lam"') == 1


def test_different_multipliers_are_both_written():
    r = solve(scenario("baseline", steps=40))  # SCP's own multipliers certify it, the estimate differs
    d = r.to_dict()
    assert r.kkt.multiplier_source == "given" and r.kkt is not r.kkt_estimate and not np.array_equal(r.kkt.mu, r.kkt_estimate.mu)
    assert len(d["kkt"]["mu"]) == len(d["kkt_estimate"]["mu"]) == len(r.kkt.mu)
