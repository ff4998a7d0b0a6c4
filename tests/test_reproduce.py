"""The reproduction: key rows against the paper and stored reference values, honest
statuses on the infeasible rows, and a report that answers the issue's questions."""

from __future__ import annotations

import csv
import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from scp_planner.api import solve
from scp_planner.cli.main import main
from scp_planner.model.problem import Problem
from scp_planner.model.scenarios import scenario
from scp_planner.reproduce import paper, reproduce
from scp_planner.reproduce.analysis import (
    certified_speed_bound,
    equal_cost_family,
    published_style_slsqp,
    speed_lower_bound,
    tangent_arc_length,
)
from scp_planner.reproduce.report import agrees
from scp_planner.reproduce.tables import result_row
from scp_planner.verify.bounds import min_speed_lower_bound

ROOT = Path(__file__).resolve().parents[1]
REF = json.loads((ROOT / "tests" / "data" / "reproduce_reference.json").read_text())
FIGURES = ("fig1_trajectories_beta", "fig2_metrics_beta", "fig3_steps", "fig4_scenarios", "fig5_speed")


# ---------------------------------------------------------------------- fast: the analysis helpers
def test_tangent_arc_length_matches_closed_form():
    L = tangent_arc_length((0, 0), (10, 10), (5, 5), 2.0)
    closed = 2 * math.sqrt(50 - 4) + 2 * (math.pi - 2 * math.acos(2 / math.sqrt(50)))
    assert L == pytest.approx(closed, abs=1e-12)
    assert L == pytest.approx(REF["tangent_arc_r2"], abs=1e-9)
    assert round(L, 4) == 14.7117


def test_tangent_arc_length_general_cases():
    # segment misses the disk: the straight segment
    assert tangent_arc_length((0, 0), (10, 0), (5, 5), 2.0) == pytest.approx(10.0)
    # asymmetric endpoints: arc length agrees with a brute-force polyline around the circle
    a, b, c, r = np.array([0.0, 0.0]), np.array([9.0, 3.0]), np.array([4.0, 1.0]), 1.5
    L = tangent_arc_length(a, b, c, r)
    assert np.linalg.norm(b - a) < L < np.linalg.norm(b - a) + math.pi * r

    # the length is the same when start and goal swap
    assert tangent_arc_length(b, a, c, r) == pytest.approx(L, abs=1e-12)

    with pytest.raises(ValueError, match="start"):
        tangent_arc_length((5, 5.5), (10, 10), (5, 5), 2.0)
    with pytest.raises(ValueError, match="radius"):
        tangent_arc_length((0, 0), (10, 10), (5, 5), 0.0)


def test_speed_lower_bound_closed_forms():
    b1 = speed_lower_bound(scenario("baseline", "table1"))
    assert b1["bound"] == pytest.approx(math.sqrt(54) / 3, abs=1e-9)
    assert b1["bound"] == pytest.approx(REF["speed_lower_bound_table1"], abs=1e-9)
    b2 = speed_lower_bound(scenario("baseline", "tables2-5"))
    assert b2["bound"] == pytest.approx(math.sqrt(50 + 2.1**2) / 3, abs=1e-9)
    # no obstacle on the way: the reach bound |goal - start| / T
    p = Problem(start=(0, 0), goal=(10, 10), steps=4, obstacles=())
    assert speed_lower_bound(p)["bound"] == pytest.approx(REF["straight_line"] / 4)


def test_certified_speed_bound_takes_the_tighter_argument():
    # waypoint checks: the waypoint-reach argument is the tighter one (sqrt(54)/3 = 2.4495 vs 2.4171)
    t1 = scenario("baseline", "table1")
    assert certified_speed_bound(t1)["bound"] == pytest.approx(math.sqrt(54) / 3, abs=1e-9)
    assert min_speed_lower_bound(t1) < certified_speed_bound(t1)["bound"]
    # interpolation points + margin: the shortest collision-free path is tighter (2.4603 > sqrt(54.41)/3 = 2.4588)
    t2 = scenario("baseline", "tables2-5")
    b = certified_speed_bound(t2)
    assert b["bound"] == pytest.approx(min_speed_lower_bound(t2), abs=1e-12)
    assert b["bound"] > math.sqrt(50 + 2.1**2) / 3 + 1e-3
    assert "shortest" in b["reason"]
    # a bound, not a guess: SCP proves v_max = 2.467 feasible (the report's bisection found 2.4666)
    res = solve(t2.with_(v_max=2.467), method="scp")
    assert res.success and res.metrics["max_speed"] >= b["bound"] - 1e-9


def test_published_style_slsqp_is_close_to_the_papers_iteration_counts():
    # the paper's script: finite differences, squared rows, ftol 1e-7 -> within 2 of its printed 7 / 8 / 15,
    # and the same minimum as our analytic-Jacobian SLSQP
    for beta, printed in ((0.01, 7), (0.1, 8), (1.0, 15)):
        pb = scenario("baseline", "table1", beta=beta)
        out = published_style_slsqp(pb)
        assert out["success"]
        assert abs(out["iterations"] - printed) <= 2, (beta, out["iterations"])
        ours = solve(pb, method="slsqp")
        assert out["objective"] == pytest.approx(ours.objective, rel=1e-6)
    with pytest.raises(ValueError, match="collision.mode"):
        published_style_slsqp(scenario("baseline", "tables2-5"))


def test_speed_lower_bound_is_respected_by_a_solution():
    # a converged point at a feasible speed limit uses a max speed >= the bound: the bound is a real bound
    pb = scenario("two-obstacles", "tables2-5", v_max=3.0)
    res = solve(pb, method="scp")
    assert res.success
    assert res.metrics["max_speed"] >= speed_lower_bound(pb)["bound"] - 1e-9


def test_equal_cost_family_table1():
    pb = scenario("baseline", "table1", beta=0.01)
    res = solve(pb, method="slsqp")
    F = equal_cost_family(pb, res.trajectory)
    assert F["objective_spread"] < 1e-10
    assert F["theta_range_deg"][1] > 10  # a genuine continuum
    assert F["path_length"][0] < F["path_length"][1] - 0.05
    assert F["kkt_stationarity_mid"] < 1e-6 and F["kkt_primal_mid"] < 1e-9
    # on the margin formulation the family is not flat (interpolation points break the symmetry)
    pb2 = scenario("baseline", "tables2-5")
    F2 = equal_cost_family(pb2, solve(pb2, method="scp").trajectory)
    assert F2["theta_range_deg"][1] - F2["theta_range_deg"][0] < 1.0


def test_non_converged_row_shows_status_not_numbers():
    res = solve(scenario("baseline", "tables2-5", steps=4), method="slsqp")
    assert not res.success
    row = result_row(res)
    for key in ("path_length", "max_speed", "min_clearance_checked", "kkt_stationarity", "objective"):
        assert row[key] == res.status.value
    cert = result_row(solve(scenario("baseline", "tables2-5", steps=4), method="scp"))
    assert cert["status"] == "infeasible" and cert["path_length"] == "infeasible"


def test_agrees_uses_printed_precision():
    assert agrees(14.6997, "14.700") and not agrees(14.7006, "14.700")
    assert agrees(14.8012, "14.80") and not agrees(14.81, "14.80")
    assert not agrees(None, "1.0")


def test_cli_rejects_unknown_stage(tmp_path, capsys):
    assert main(["reproduce", "--out", str(tmp_path), "--only", "table9", "--no-progress"]) == 2
    assert "--only" in capsys.readouterr().err


def test_cli_single_stage(tmp_path):
    assert main(["reproduce", "--out", str(tmp_path), "--only", "table1_beta", "--no-progress"]) == 0
    assert (tmp_path / "table1_beta.csv").is_file() and (tmp_path / "table1_beta.md").is_file()
    rec = json.loads((tmp_path / "record.json").read_text())
    assert rec["stages"][0]["source"].endswith("experiments/table1_beta.py")
    assert len(rec["results"]) == 6


# ---------------------------------------------------------------------- slow: the whole reproduction
@pytest.fixture(scope="module")
def run(tmp_path_factory):
    out = tmp_path_factory.mktemp("results")
    ctx = reproduce(str(out), progress=False)
    return out, ctx


def _rows(out: Path, name: str) -> list[dict]:
    with open(out / f"{name}.csv", newline="", encoding="utf-8") as fh:
        return list(csv.DictReader(fh))


def _row(rows: list[dict], param: str, value: str, method: str, guess: str | None = None) -> dict:
    hit = [r for r in rows if r[param] == value and r["method"] == method and (guess is None or r["guess"] == guess)]
    assert len(hit) == 1, (param, value, method, guess)
    return hit[0]


@pytest.mark.slow
def test_all_outputs_written(run):
    out, ctx = run
    for name in ("table1_beta", "table2_steps", "table3_scenarios", "table4_speed"):
        assert (out / f"{name}.csv").stat().st_size > 200 and (out / f"{name}.md").stat().st_size > 200
    for name in FIGURES:
        assert (out / f"{name}.png").stat().st_size > 20_000 and (out / f"{name}.svg").stat().st_size > 20_000
    assert (out / "REPORT.md").is_file()
    assert ctx.elapsed < 180  # "a few minutes at most" with margin for a loaded 2-core machine


@pytest.mark.slow
@pytest.mark.parametrize("method", ["scp", "slsqp"])
@pytest.mark.parametrize("beta", ["0.01", "0.1", "1.0"])
def test_table1_within_1e3_of_paper(run, method, beta):
    r = _row(_rows(run[0], "table1_beta"), "beta", beta, method)
    assert r["status"] == "converged"
    p = paper.TABLE1[float(beta)]
    for key in ("path_length", "peak_acceleration", "max_speed"):
        assert abs(float(r[key]) - float(p[key])) <= 1e-3, (key, r[key], p[key])
        assert r[f"paper_{key}"] == p[key]
    assert float(r["kkt_primal_feasibility"]) <= 1e-8


@pytest.mark.slow
@pytest.mark.parametrize("steps", ["6", "8", "10", "12"])
def test_table2_feasible_rows(run, steps):
    for method in ("scp", "slsqp"):
        r = _row(_rows(run[0], "table2_steps"), "steps", steps, method)
        assert r["status"] == "converged"
        p = paper.TABLE2[int(steps)]
        assert abs(float(r["path_length"]) - float(p["path_length"])) <= 1e-3
        assert abs(float(r["peak_acceleration"]) - float(p["peak_acceleration"])) <= 1e-3
        assert abs(float(r["min_clearance_waypoints"]) - float(p["min_clearance"])) <= 1e-3
        assert float(r["min_clearance_checked"]) >= 0.1 - 1e-8  # the margin holds at every checked point


@pytest.mark.slow
def test_t4_is_infeasible_honestly(run):
    rows = _rows(run[0], "table2_steps")
    scp, sl = _row(rows, "steps", "4", "scp"), _row(rows, "steps", "4", "slsqp")
    assert scp["status"] == "infeasible" and "certified" in scp["message"]
    assert sl["status"] != "converged"
    for r in (scp, sl):
        assert r["path_length"] == r["status"] and r["max_speed"] == r["status"]


@pytest.mark.slow
def test_vmax_24_is_not_a_result(run):
    rows = _rows(run[0], "table4_speed")
    for method in ("scp", "slsqp"):
        r = _row(rows, "v_max", "2.4", method)
        assert r["status"] in ("infeasible", "not_converged", "iteration_limit")
        assert r["path_length"] == r["status"]
    # the other rows reproduce the paper's path and max speed
    for v in ("2.5", "2.7", "3.0", "4.0"):
        r = _row(rows, "v_max", v, "scp")
        assert r["status"] == "converged"
        assert abs(float(r["path_length"]) - 14.80) <= 5e-3 and abs(float(r["max_speed"]) - 2.480) <= 1e-3


@pytest.mark.slow
def test_scenario3_best_path_is_the_straight_line(run):
    rows = _rows(run[0], "table3_scenarios")
    best = min(float(r["path_length"]) for r in rows if r["scenario"] == "two-obstacles" and r["status"] == "converged")
    assert abs(best - REF["straight_line"]) <= 1e-3
    sine = _row(rows, "scenario", "two-obstacles", "scp", "sine")
    assert abs(float(sine["path_length"]) - REF["scenario3_sine_path"]) <= REF["scenario3_sine_path_tol"]
    straight = _row(rows, "scenario", "two-obstacles", "scp", "straight")
    assert straight["status"] == "converged" and float(straight["min_clearance_continuous"]) > 0.1


@pytest.mark.slow
def test_min_feasible_vmax_bracket(run):
    A = run[1].analysis["min_v_max"]
    for preset, B in A.items():
        assert B["lower"] <= B["upper"] < 2.5, preset  # the paper's "2.5 is the minimum" is refuted
        assert B["upper"] - B["lower"] < 0.02
    tb = A["tables2-5"]
    # the tighter of the two certificates: the shortest collision-free path, above the waypoint-reach closed form
    assert tb["lower"] == pytest.approx(min_speed_lower_bound(scenario("baseline", "tables2-5")), abs=1e-12)
    assert tb["lower"] > REF["speed_lower_bound_tables2_5"]
    assert abs(tb["upper"] - REF["tables2_5_min_v_max_upper"]) <= REF["tables2_5_min_v_max_upper_tol"]
    # the upper end is backed by a converged SCP solve at that speed limit
    assert any(t["v_max"] == tb["upper"] and t["status"] == "converged" for t in tb["trials"])


@pytest.mark.slow
def test_report_answers_the_questions(run):
    out, ctx = run
    text = (out / "REPORT.md").read_text()
    A = ctx.analysis
    # Table 1 vs Table 2 formulations
    assert "(to the printed digits) by: `table1` " in text and "is reproduced by: `tables2-5`" in text
    # tangent-arc bound and the exact cut
    assert "14.7117" in text and "## Answers in brief" in text
    t1 = _rows(out, "table1_beta")
    cut = -float(_row(t1, "beta", "0.01", "scp")["min_clearance_continuous"])
    assert f"{cut * 100:.1f} cm" in text
    # v_max: bracket numbers as computed
    tb = A["min_v_max"]["tables2-5"]
    assert f"{tb['lower']:.4f}" in text and f"{tb['upper']:.4f}" in text and "**wrong**" in text
    # T = 4 certificate, scenario 3 both numbers, KKT and 36%
    assert "3.5355" in text and "16.1643" in text and "14.1421" in text
    assert "stationarity" in text and "36.0%" in text and "sum of the acceleration norms" in text
    for name in FIGURES:
        assert f"({name}.png)" in text


@pytest.mark.slow
def test_record_json(run):
    out, ctx = run
    rec = json.loads((out / "record.json").read_text())
    assert set(rec) >= {"config", "versions", "stages", "analysis", "results"}
    assert rec["versions"]["cvxpy"] and rec["versions"]["numpy"]
    assert len(rec["results"]) == len(ctx.results) > 50
    assert {s["name"] for s in rec["stages"]} == {"table1_beta", "table2_steps", "table3_scenarios",
                                                  "table4_speed", "figures", "future_work", "report"}
    fw = rec["analysis"]["future_work"]
    assert fw["fig7"]["alone"]["min_pair_distance_checked"] < 1.0 <= fw["fig7"]["joint"]["min_pair_distance_checked"] + 1e-9
    assert all(v["status"] == "converged" and v["stationarity"] <= 1e-8 for v in fw["fig6"].values())
    for item in rec["results"]:
        assert item["result"]["status"] in ("converged", "infeasible", "iteration_limit", "not_converged",
                                            "solver_error")


@pytest.mark.slow
def test_script_runs_alone(tmp_path):
    env = dict(os.environ, PYTHONPATH=str(ROOT), MPLBACKEND="Agg")
    cp = subprocess.run([sys.executable, str(ROOT / "experiments" / "table3_scenarios.py"), "--out", str(tmp_path),
                         "--no-progress"], capture_output=True, text=True, env=env, timeout=120)
    assert cp.returncode == 0, cp.stderr
    assert (tmp_path / "table3_scenarios.csv").is_file() and (tmp_path / "record_table3_scenarios.json").is_file()
