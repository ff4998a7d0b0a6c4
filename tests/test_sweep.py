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


# ------------------------------------------------------------------ rows on disk, resume, retries
import json  # noqa: E402
import os  # noqa: E402
import signal  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import textwrap  # noqa: E402
import time  # noqa: E402

import scp_planner.lab.sweep as sweep_mod  # noqa: E402
from scp_planner.lab.sweep import GRID_KEYS, ROW_COLUMNS  # noqa: E402
from scp_planner.lab.sweep_record import sidecar_path  # noqa: E402

# T = 6: v_max = 1 is certified infeasible at once, the others converge in a few rounds
KILL_GRID = {"beta": [0.01, 0.1, 0.5, 1.0], "v_max": [1.0, 3.0]}


def _kill_sweep(out, **kw):
    return sweep(KILL_GRID, base="baseline", preset="tables2-5", workers=1, progress=False, out=str(out), **kw)


def _data_rows(path):
    with open(path) as f:
        return [line for line in f.read().split("\n")[1:] if line]


def _counting_solve(monkeypatch):
    import scp_planner.api as api

    real, calls = api.solve, []

    def counted(pb, **kw):
        calls.append((pb.beta, pb.v_max))
        return real(pb, **kw)

    monkeypatch.setattr(api, "solve", counted)
    return calls


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory):
    out = tmp_path_factory.mktemp("ref") / "ref.csv"
    df = _kill_sweep(out)
    return df, pd.read_csv(out, keep_default_na=False)


def test_a_killed_sweep_resumes_without_losing_or_recomputing_rows(tmp_path, uninterrupted, monkeypatch):
    """A sweep killed (SIGKILL) after four rows keeps those four on disk; ``resume=True`` solves only the
    other four, and the final table is the uninterrupted sweep's."""
    ref_df, ref_file = uninterrupted
    out = tmp_path / "s.csv"
    child = textwrap.dedent(f"""
        import time
        import scp_planner.api as api
        from scp_planner.lab.sweep import sweep
        real = api.solve
        def stall(pb, **kw):  # case 4 never finishes: the kill comes while it is in flight
            if pb.beta == 0.5 and pb.v_max == 1.0:
                time.sleep(120)
            return real(pb, **kw)
        api.solve = stall
        sweep({KILL_GRID!r}, base="baseline", preset="tables2-5", workers=1, progress=False, out={str(out)!r})
    """)
    here = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(sweep_mod.__file__))))  # the checkout
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(p for p in (here, os.environ.get("PYTHONPATH")) if p)}
    proc = subprocess.Popen([sys.executable, "-c", child], env=env, stderr=subprocess.PIPE)
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and proc.poll() is None:
            if out.exists() and len(_data_rows(out)) >= 4:
                break
            time.sleep(0.05)
        assert proc.poll() is None, proc.stderr.read().decode()
        time.sleep(0.3)  # a fifth row would come now if case 4 were not stalled
        proc.send_signal(signal.SIGKILL)
        proc.wait(10)
    finally:
        if proc.poll() is None:
            proc.kill()
        proc.stderr.close()
    killed = _data_rows(out)
    assert len(killed) == 4  # everything finished before the kill is on disk, nothing else
    before = pd.read_csv(out, keep_default_na=False)
    assert list(before.case) == [0, 1, 2, 3]
    with open(out, "a") as f:  # a row cut short by the kill (no newline): dropped, its case solved again
        f.write("4,0.5,1.0,scp,0.5")

    calls = _counting_solve(monkeypatch)
    df = _kill_sweep(out, resume=True)
    assert sorted(calls) == sorted((b, v) for b in KILL_GRID["beta"][2:] for v in KILL_GRID["v_max"])
    pd.testing.assert_frame_equal(comparable(df), comparable(ref_df))
    final = pd.read_csv(out, keep_default_na=False)
    pd.testing.assert_frame_equal(comparable(final), comparable(ref_file))
    # the first four rows are the killed run's own (their wall times too): not recomputed
    pd.testing.assert_frame_equal(final.iloc[:4][before.columns], before)
    assert list(df.status) == list(ref_df.status) and "infeasible" in set(df.status)


@pytest.mark.parametrize("suffix", [".csv", ".jsonl"])
def test_rows_read_back_are_the_rows_written(tmp_path, suffix, monkeypatch):
    """Converged, infeasible and error rows survive the file (CSV or JSON lines) as the same frame."""
    import scp_planner.api as api

    real = api.solve

    def flaky(pb, **kw):
        if pb.beta == 0.5:
            raise RuntimeError("solver crashed\r\nline two, \"quoted\"")  # line breaks inside a cell
        return real(pb, **kw)

    monkeypatch.setattr(api, "solve", flaky)
    cases = [{"steps": 6}, {"beta": 0.5, "steps": 6}, {"v_max": 1.0, "steps": 6}, {"beta": 1, "steps": 6}]
    out = tmp_path / f"s{suffix}"
    full = sweep(cases, workers=1, progress=False, out=str(out))
    with open(out, newline="") as f:
        text = f.read()
    with open(out, "w", newline="") as f:  # as if killed before the last row (a one-line row: case 3's)
        f.write(text[:text.rstrip("\n").rfind("\n") + 1])
    calls = _counting_solve(monkeypatch)
    again = sweep(cases, workers=1, progress=False, out=str(out), resume=True)
    assert len(calls) == 1
    pd.testing.assert_frame_equal(comparable(again), comparable(full))
    assert list(again.status) == ["converged", "error", "infeasible", "converged"]
    assert again.error[1].startswith("RuntimeError: solver crashed")
    if suffix == ".jsonl":
        rows = [json.loads(line) for line in open(out)]
        assert [r["case"] for r in rows] == [0, 1, 2, 3]  # rewritten in case order at the end


def test_resume_refuses_a_record_of_another_sweep(tmp_path, monkeypatch):
    out = tmp_path / "s.csv"
    sweep({"beta": [0.1], "steps": [6]}, workers=1, progress=False, out=str(out))
    calls = _counting_solve(monkeypatch)
    for grid, opts, what in (({"beta": [0.2], "steps": [6]}, {}, r"cases\[0\]\.params\.beta: file 0\.1, now 0\.2"),
                             ({"beta": [0.1], "steps": [6, 8]}, {}, "cases: file has 1, now 2"),
                             ({"beta": [0.1], "steps": [6]}, {"max_iterations": 7}, "options.max_iterations"),
                             ({"beta": [0.1], "steps": [6]}, {"method": "slsqp"}, "method: file 'scp', now 'slsqp'")):
        with pytest.raises(ValueError, match=rf"^resume: .*different sweep -- .*{what}"):
            sweep(grid, workers=1, progress=False, out=str(out), resume=True, **opts)
    os.remove(sidecar_path(str(out)))
    with pytest.raises(ValueError, match="^resume: .*no sweep record"):
        sweep({"beta": [0.1], "steps": [6]}, workers=1, progress=False, out=str(out), resume=True)
    with pytest.raises(ValueError, match="^resume: needs out"):
        sweep({"beta": [0.1], "steps": [6]}, workers=1, progress=False, resume=True)
    for bad, field in ((dict(resume="yes", out=str(out)), "resume"), (dict(retries=-1), "retries"),
                       (dict(out=str(tmp_path)), "out")):
        with pytest.raises(ValueError, match=f"^{field}: "):
            sweep({"beta": [0.1], "steps": [6]}, workers=1, progress=False, **bad)
    assert not calls
    assert main(["sweep", "--grid", "beta=0.1", "--resume"]) == 2


def test_cli_resume_keeps_the_finished_rows(tmp_path, capsys, monkeypatch):
    out = tmp_path / "s.csv"
    cmd = ["sweep", "--scenario", "baseline", "--preset", "tables2-5", "--grid", "v_max=1.0,3", "--steps", "6",
           "--workers", "1", "--no-progress", "--out", str(out)]
    assert main(cmd) == 1
    first = pd.read_csv(out, keep_default_na=False)
    calls = _counting_solve(monkeypatch)
    assert main([*cmd, "--resume"]) == 1  # nothing missing: nothing solved, the same file
    assert not calls
    pd.testing.assert_frame_equal(pd.read_csv(out, keep_default_na=False), first)
    capsys.readouterr()
    assert main([*cmd[:-2], "--max-iterations", "5", "--out", str(out), "--resume"]) == 2
    assert "error: --resume: " in capsys.readouterr().err


def test_row_columns_cover_every_row(monkeypatch):
    """The file's header (:data:`ROW_COLUMNS`) names every column a row has, in the row's order."""
    import scp_planner.api as api

    head = ["case", *GRID_KEYS]
    case = sweep_mod.build_cases([{"steps": 6}])[0]
    solved_row = sweep_mod.run_case(case)
    monkeypatch.setattr(api, "solve", lambda *a, **k: 1 / 0)
    error_row = sweep_mod.run_case(case)
    failed_row = sweep_mod._failed_row(case, RuntimeError("lost"))
    assert solved_row["status"] == "converged" and error_row["status"] == "error"
    for cols in (list(solved_row), list(error_row), list(failed_row)):
        rest = [c for c in cols if c not in head]
        assert rest == [c for c in ROW_COLUMNS if c in rest]


def _flaky_task(marker_dir, fail_always=(), fail_once=()):
    """A stand-in for ``run_case`` whose worker 'dies' (raises) for some cases; attempts logged as files."""
    real = sweep_mod.run_case

    def task(case):
        i = case["index"]
        n = len([p for p in os.listdir(marker_dir) if p.startswith(f"{i}-")])
        open(os.path.join(marker_dir, f"{i}-{n}"), "w").close()
        if i in fail_always or (i in fail_once and n == 0):
            raise OSError(f"worker lost (case {i}, attempt {n + 1})")
        return real(case)

    return task


def test_a_failed_worker_is_retried_and_a_hopeless_case_gets_an_error_row(tmp_path, monkeypatch):
    marks = tmp_path / "marks"
    marks.mkdir()
    monkeypatch.setattr(sweep_mod, "run_case", _flaky_task(str(marks), fail_always={2}, fail_once={1}))
    out = tmp_path / "s.csv"
    with ThreadPoolExecutor(max_workers=2) as ex:
        df = sweep([{"steps": 6}, {"steps": 6, "beta": 0.5}, {"steps": 6, "beta": 1.0}], executor=ex,
                   progress=False, out=str(out), retries=2)
    attempts = {i: len([p for p in os.listdir(marks) if p.startswith(f"{i}-")]) for i in range(3)}
    assert attempts == {0: 1, 1: 2, 2: 3}
    assert list(df.status[:2]) == ["converged", "converged"]
    assert df.status[2] == "error" and "worker lost (case 2, attempt 3)" in df.message[2]
    assert "all 3 attempts" in df.message[2]
    assert list(pd.read_csv(out, keep_default_na=False).status) == ["converged", "converged", "error"]


def test_a_dask_task_that_fails_once_is_retried(tmp_path, monkeypatch):
    import dask.distributed as distributed  # the dask extra: make installs it, so a missing one fails here
    marks = tmp_path / "marks"
    marks.mkdir()
    monkeypatch.setattr(sweep_mod, "run_case", _flaky_task(str(marks), fail_once={1}))
    out = tmp_path / "s.jsonl"
    with distributed.LocalCluster(n_workers=1, threads_per_worker=2, processes=False,
                                  dashboard_address=None) as cluster, distributed.Client(cluster) as client:
        df = sweep([{"steps": 6}, {"steps": 6, "beta": 0.5}], executor=client.get_executor(), progress=False,
                   out=str(out))
    assert len(os.listdir(marks)) == 3  # case 1 ran twice
    assert list(df.status) == ["converged", "converged"]
    rows = [json.loads(line) for line in open(out)]
    assert [r["status"] for r in rows] == ["converged", "converged"]


_REAL_RUN_CASE = sweep_mod.run_case


def _crash_once(case):
    """Module-level (a process pool pickles it by name): the worker process dies on case 1's first attempt."""
    marks = os.environ["SCP_SWEEP_TEST_MARKS"]
    i, n = case["index"], len([p for p in os.listdir(marks) if p.startswith(f"{case['index']}-")])
    open(os.path.join(marks, f"{i}-{n}"), "w").close()
    if i == 1 and n == 0:
        os._exit(1)
    return _REAL_RUN_CASE(case)


def test_a_crashed_local_pool_is_replaced_and_its_cases_retried(tmp_path, monkeypatch):
    marks = tmp_path / "marks"
    marks.mkdir()
    monkeypatch.setenv("SCP_SWEEP_TEST_MARKS", str(marks))
    monkeypatch.setattr(sweep_mod, "run_case", _crash_once)
    df = sweep([{"steps": 6}, {"steps": 6, "beta": 0.5}, {"steps": 6, "beta": 1.0}], workers=2, progress=False)
    assert list(df.status) == ["converged"] * 3
    assert "1-1" in os.listdir(marks)  # case 1 ran again after its process died


def test_a_file_that_cannot_be_written_is_a_value_error_and_the_rows_stay(tmp_path):
    out = tmp_path / "s.jsonl"
    (tmp_path / "s.jsonl.tmp").mkdir()  # the final rewrite's temporary name is taken
    with pytest.raises(ValueError, match="^out: cannot write"):
        sweep([{"steps": 6}], workers=1, progress=False, out=str(out))
    rows = [json.loads(line) for line in open(out)]
    assert [r["status"] for r in rows] == ["converged"]
