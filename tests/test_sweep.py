"""Sweeps: grid order, honest rows, failures kept per case, same rows on processes and on Dask."""

from __future__ import annotations

import math
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pandas as pd
import pytest

from scp_planner import scenario, solve
from scp_planner.cli.main import main
from scp_planner.cli.sweep import parse_grid
from scp_planner.lab.sweep import TIMING_COLUMNS, comparable, grid_cases, sweep

GRID = {"beta": [0.01, 0.1, 1.0], "steps": [6, 8]}
# Table 2 of the paper (tables2-5 preset, beta = 0.1): path length in metres, printed to 3 decimals
PAPER_PATH = {6: 14.801, 8: 14.794}


def test_grid_cases_is_the_cartesian_product_in_key_order():
    cases = grid_cases(GRID)
    assert [(c["beta"], c["steps"]) for c in cases] == [
        (0.01, 6), (0.01, 8), (0.1, 6), (0.1, 8), (1.0, 6), (1.0, 8)]


@pytest.mark.parametrize("bad, field", [({"betta": [1]}, "betta"), ({"beta": []}, "beta"), ({}, "grid")])
def test_bad_grid_raises_naming_the_field(bad, field):
    with pytest.raises(ValueError, match=field):
        sweep(bad, workers=1, progress=False)


def test_bad_option_and_executor_fail_before_solving():
    with pytest.raises(ValueError, match="no_such_option"):
        sweep(GRID, workers=1, progress=False, no_such_option=3)
    with pytest.raises(ValueError, match="executor"):
        sweep(GRID, executor="dask", progress=False)
    with pytest.raises(ValueError, match="workers"):
        sweep(GRID, workers=0, progress=False)


def test_sweep_runs_the_global_search_and_validates_its_options():
    """``global_search=True`` reaches every case as in :func:`scp_planner.solve` (the sixth sweep found it
    refused): on two-obstacles the local SCP stops at J = 44.24, the search finds the 33.33 minimum."""
    rows = sweep([scenario("two-obstacles"), scenario("baseline")], workers=1, progress=False,
                 global_search=True, max_classes=6)
    for (_, row), name in zip(rows.iterrows(), ("two-obstacles", "baseline")):
        ref = solve(scenario(name), global_search=True, max_classes=6)
        assert row.status == "converged" and abs(row.objective - ref.objective) <= 1e-9 * ref.objective
    local = solve(scenario("two-obstacles"))
    assert rows.objective[0] < local.objective - 10.0
    for bad, field in ((dict(guess="sine"), "guess"), (dict(max_classes=-1), "max_classes"),
                       (dict(bogus=1), "bogus"), (dict(max_iterations=0), "max_iterations")):
        with pytest.raises(ValueError, match=field):
            sweep(GRID, workers=1, progress=False, global_search=True, **bad)
    with pytest.raises(ValueError, match="global_search"):
        sweep(GRID, workers=1, progress=False, global_search="yes")
    with pytest.raises(ValueError, match="max_classes"):  # a search option without the search
        sweep(GRID, workers=1, progress=False, max_classes=3)


@pytest.fixture(scope="module")
def serial() -> pd.DataFrame:
    return sweep(GRID, base="baseline", preset="tables2-5", workers=1, progress=False)


def test_rows_match_independent_solves_and_the_paper(serial):
    assert list(serial["case"]) == list(range(6))
    assert serial["success"].all() and (serial["error"] == "").all()
    for _, row in serial.iterrows():
        # SLSQP as an independent reference; its own certificate can stop near 1e-5 (beta=1, T=8), so
        # only its objective is used -- the row's point is certified by its own KKT columns below
        ref = solve(scenario("baseline", "tables2-5", beta=row.beta, steps=int(row.steps)), method="slsqp")
        assert ref.kkt_estimate.primal_feasibility <= 1e-8
        assert abs(row.objective - ref.objective) <= 1e-8 * abs(ref.objective)
        assert row.kkt_stationarity <= 1e-8 and row.kkt_primal_feasibility <= 1e-9
        assert row.max_speed <= 3.0 + 1e-9 and row.min_clearance_checked >= 0.1 - 1e-9
        assert row.p_beta == row.beta and row.p_steps == row.steps
    t2 = serial[serial.beta == 0.1]
    for _, row in t2.iterrows():
        assert abs(row.path_length - PAPER_PATH[int(row.steps)]) < 1e-3


def test_a_bad_grid_value_is_bad_input_before_anything_is_solved(monkeypatch):
    # found by an adversarial sweep: beta = -1 or steps = 0 ran the grid and gave an 'error' row (exit 1)
    import scp_planner.api as api

    calls = []
    monkeypatch.setattr(api, "solve", lambda *a, **k: calls.append(1))
    with pytest.raises(ValueError, match=r"^steps: must be >= 1, got 0 \(sweep case 1"):
        sweep([{"steps": 6}, {"steps": 0}], workers=1, progress=False)
    with pytest.raises(ValueError, match="^max_iterations: must be an integer"):
        sweep([{"steps": 6}], workers=1, progress=False, max_iterations=0)
    # an option valid for one case's problem only (an array guess fits one T): checked on every distinct T
    with pytest.raises(ValueError, match=r"^guess: expected shape \(8, 2\).*\(sweep case 1"):
        sweep([{"steps": 6}, {"steps": 7}], workers=1, progress=False, guess=np.zeros((7, 2)))
    assert not calls


def test_a_failing_case_is_recorded_and_the_others_kept(monkeypatch):
    import scp_planner.api as api

    real = api.solve

    def flaky(pb, **kw):
        if pb.beta == 0.5:
            raise RuntimeError("solver crashed")
        return real(pb, **kw)

    monkeypatch.setattr(api, "solve", flaky)
    df = sweep([{"steps": 6}, {"beta": 0.5}, {"v_max": 1.0}, {"beta": 1.0}], workers=1, progress=False)
    assert list(df["case"]) == [0, 1, 2, 3]
    bad = df.iloc[1]
    assert bad.status == "error" and not bad.success and "RuntimeError: solver crashed" in bad.error
    assert df.iloc[2].status == "infeasible" and not df.iloc[2].success  # 6 * 1.0 < 14.14: certified
    assert df.iloc[0].success and df.iloc[3].success


def test_explicit_problems_and_any_executor(serial):
    problems = [scenario("baseline", "tables2-5", beta=b, steps=s) for b in GRID["beta"] for s in GRID["steps"]]
    with ThreadPoolExecutor(max_workers=2) as ex:
        df = sweep(problems, executor=ex, progress=False)
    a = comparable(df).drop(columns=["beta", "steps"], errors="ignore")
    b = comparable(serial).drop(columns=["beta", "steps"])
    pd.testing.assert_frame_equal(a, b)


@pytest.mark.slow
def test_same_rows_on_local_processes_and_on_a_dask_cluster(serial):
    from dask.distributed import Client, LocalCluster

    local = sweep(GRID, base="baseline", preset="tables2-5", workers=2, progress=False)
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=False, dashboard_address=None) as cluster, \
            Client(cluster) as client:
        on_dask = sweep(GRID, base="baseline", preset="tables2-5", executor=client.get_executor(), progress=False)
    assert len(local) == len(on_dask) == 6
    pd.testing.assert_frame_equal(comparable(local), comparable(on_dask))
    pd.testing.assert_frame_equal(comparable(local), comparable(serial))
    for col in TIMING_COLUMNS:
        assert (on_dask[col] > 0).all()


def test_parse_grid():
    assert parse_grid(["beta=0.01,0.1,1", "steps=6,8"]) == {"beta": [0.01, 0.1, 1.0], "steps": [6, 8]}
    for bad, msg in ((["beta=x"], "beta: expected float"), (["steps=6.5"], "steps: expected int"),
                     (["nope=1"], "nope: unknown"), (["beta"], "KEY=V1"), (["beta=1", "beta=2"], "twice")):
        with pytest.raises(ValueError, match=msg):
            parse_grid(bad)


def test_cli_sweep_bad_input_exits_2(capsys):
    assert main(["sweep", "--grid", "beta=abc"]) == 2
    assert "error: --grid: beta" in capsys.readouterr().err
    assert main(["sweep", "--grid", "beta=1", "--workers", "2", "--dask", "local"]) == 2


def test_cli_sweep_workers_writes_csv(tmp_path, capsys):
    out = tmp_path / "s.csv"
    rc = main(["sweep", "--scenario", "baseline", "--preset", "tables2-5", "--grid", "v_max=1.0,3",
               "--workers", "1", "--no-progress", "--out", str(out)])
    assert rc == 1  # one case is (certified) infeasible: not every case converged
    df = pd.read_csv(out, keep_default_na=False)
    assert list(df.status) == ["infeasible", "converged"]
    assert df.objective[0] == ""  # no result: the guess's objective is not written (issue 26)
    assert math.isclose(float(df.objective[1]), 36.65021932, rel_tol=1e-8)


@pytest.mark.slow
def test_cli_sweep_identical_on_local_processes_and_dask_local(tmp_path, capsys):
    base = ["sweep", "--scenario", "baseline", "--preset", "tables2-5", "--grid", "beta=0.01,0.1,1",
            "--grid", "steps=6,8", "--no-progress"]
    a, b = tmp_path / "local.csv", tmp_path / "dask.csv"
    assert main([*base, "--workers", "2", "--out", str(a)]) == 0
    assert main([*base, "--dask", "local", "--out", str(b)]) == 0
    da, db = (pd.read_csv(p, keep_default_na=False) for p in (a, b))
    assert len(da) == 6
    pd.testing.assert_frame_equal(comparable(da), comparable(db))
