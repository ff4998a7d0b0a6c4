"""Issue 26: a memory estimate refuses a solve that would not fit before anything is allocated, and long SCP
runs report their rounds on stderr (plain lines when piped) while library calls stay silent."""

from __future__ import annotations

import functools
import io
import os
import subprocess
import sys
from pathlib import Path

import pytest

from scp_planner import api, progress
from scp_planner.cli import main as cli
from scp_planner.lab import bench
from scp_planner.model import budget
from scp_planner.model.scenarios import scenario

ROOT = Path(__file__).resolve().parents[1]


def _boom(*a, **k):
    raise AssertionError("a solve started although the memory check should have refused it")


def _boom_like(fn):
    """``_boom`` with ``fn``'s signature (the front door reads the options a method takes from it)."""
    return functools.wraps(fn)(_boom)


# ----------------------------------------------------------------------------- the estimate and the budget
def test_slsqp_estimate_covers_scipys_own_work_buffer():
    # numpy refused to allocate 52.2 GiB (scipy's SLSQP buffer) for the baseline scene at T = 10000
    n, meq, mineq = budget.slsqp_sizes(scenario("baseline").with_(steps=10000))
    assert budget.slsqp_bytes(n, meq, mineq) > 52.2 * 2**30
    # and it grows like (rows + variables) x variables: four times the steps, about sixteen times the bytes
    small = budget.slsqp_bytes(*budget.slsqp_sizes(scenario("baseline").with_(steps=1000)))
    big = budget.slsqp_bytes(*budget.slsqp_sizes(scenario("baseline").with_(steps=4000)))
    assert 12 < big / small < 17


def test_default_budget_is_a_fraction_of_the_available_memory():
    avail = budget.available_memory()
    assert avail is not None and avail > 0
    limit, source = budget.memory_budget()
    assert 0 < limit < avail and "available" in source
    assert budget.memory_budget(1e6) == (1e6, "memory_limit")


@pytest.mark.parametrize("bad", [-1, 0, float("nan"), float("inf"), "8G", True])
def test_memory_limit_must_be_a_positive_number(bad):
    with pytest.raises(ValueError, match=r"^memory_limit: must be a positive number of bytes"):
        budget.check_memory_limit(bad)


def test_scp_estimate_is_linear():
    a = budget.scp_entries(2 * 1001, 1000, 5000)
    b = budget.scp_entries(2 * 4001, 4000, 20000)
    assert 3.9 < b / a < 4.1


# ----------------------------------------------------------------------------- refusals, before any solve
def test_slsqp_refused_before_solving(monkeypatch):
    from scp_planner.reference import slsqp

    monkeypatch.setattr(slsqp, "solve_slsqp", _boom_like(slsqp.solve_slsqp))
    monkeypatch.setattr(slsqp, "slsqp_from", _boom)
    pb = scenario("baseline").with_(steps=50)
    with pytest.raises(ValueError, match=r"^memory_limit: SLSQP on 102 variables .* would need about [\d.]+ MB, more "
                                         r"than the memory budget 1\.0 MB \(memory_limit\); pass memory_limit=<bytes>"):
        api.solve(pb, method="slsqp", memory_limit=1e6)


def test_slsqp_itself_refuses_for_callers_past_the_front_door(monkeypatch):
    # the restarts, the bench's children and the team path call solve_slsqp directly
    from scp_planner.reference import slsqp

    monkeypatch.setattr(slsqp, "minimize", _boom)
    with pytest.raises(ValueError, match=r"^memory_limit: SLSQP"):
        slsqp.solve_slsqp(scenario("baseline").with_(steps=50), memory_limit=1e6)


def test_slsqp_runs_under_a_sufficient_limit():
    res = api.solve(scenario("baseline", "table1").with_(steps=8), method="slsqp", memory_limit=1e12)
    assert res.iterations > 0


def test_scp_refused_before_solving(monkeypatch):
    monkeypatch.setattr("scp_planner.scp.loop.run_scp", _boom)
    with pytest.raises(ValueError, match=r"^memory_limit: the SCP subproblem with \d+ constraint-matrix entries would"):
        api.solve(scenario("baseline").with_(steps=50), method="scp", memory_limit=1e6)


def test_global_search_refuses_before_enumerating(monkeypatch):
    monkeypatch.setattr("scp_planner.search.global_search._candidates", _boom)
    with pytest.raises(ValueError, match=r"^memory_limit: SLSQP"):
        api.solve(scenario("baseline").with_(steps=50), method="slsqp", global_search=True, memory_limit=1e6)


def test_refine_point_skips_slsqp_that_does_not_fit(monkeypatch):
    from scp_planner.search import global_search

    monkeypatch.setattr(global_search, "slsqp_fits", lambda *a, **k: False)
    monkeypatch.setattr(global_search, "local_solve", _boom)
    res = object()
    assert global_search.refine_point(scenario("baseline").with_(steps=50), res) is res


def test_slsqp_fits_reads_the_limit():
    pb = scenario("baseline").with_(steps=50)
    assert budget.slsqp_fits(pb, 1e12) and not budget.slsqp_fits(pb, 1e6)


def test_bench_reports_a_refused_slsqp_row(monkeypatch):
    monkeypatch.setattr(bench, "run_case", _boom)
    monkeypatch.setattr(bench, "warm_up", lambda methods: None)
    lines: list[str] = []
    rows = bench.run(steps=(6,), obstacles=(1,), methods=("slsqp",), memory_limit=1e6, progress=lines.append)
    assert [r["status"] for r in rows] == ["refused"]
    assert "would need about" in rows[0]["note"] and "refused" in lines[0]


def test_cli_refusal_is_one_line_exit_2(capsys):
    code = cli.main(["solve", "--steps", "50", "--method", "slsqp", "--memory-limit", "1M"])
    err = capsys.readouterr().err
    assert code == 2
    assert err.count("\n") == 1
    assert err.startswith("error: --memory-limit: SLSQP on 102 variables")
    assert "pass --memory-limit BYTES" in err and "--method scp" in err


@pytest.mark.parametrize("bad", ["0", "-3G", "lots"])
def test_cli_memory_limit_flag_is_checked(bad, capsys):
    assert cli.main(["solve", "--memory-limit", bad]) == 2
    assert capsys.readouterr().err.startswith("error: --memory-limit:")


# ----------------------------------------------------------------------------- progress
def test_library_solve_is_silent(capfd):
    api.solve(scenario("baseline", "table1").with_(steps=10))
    out = capfd.readouterr()
    assert "round" not in out.err and out.out == ""


def test_reporter_plain_lines_without_carriage_returns():
    stream = io.StringIO()  # not a terminal: plain lines
    with progress.reporting(stream, delay=0.0, every=0.0):
        res = api.solve(scenario("baseline", "table1").with_(steps=10))
    text = stream.getvalue()
    lines = text.splitlines()
    assert "\r" not in text
    assert len(lines) >= res.iterations >= 1
    assert lines[0].startswith("scp-planner: round 1: merit ")
    assert all(", violation " in ln and ", elapsed " in ln for ln in lines)


def test_reporter_waits_before_its_first_line():
    stream = io.StringIO()
    with progress.reporting(stream, delay=3600.0):
        api.solve(scenario("baseline", "table1").with_(steps=10))
    assert stream.getvalue() == ""


def test_cli_progress_piped_is_plain_lines():
    env = {**os.environ, "PYTHONPATH": str(ROOT), "MPLBACKEND": "Agg"}
    proc = subprocess.run([sys.executable, "-m", "scp_planner", "solve", "--steps", "20", "--progress"],
                          capture_output=True, text=True, env=env, cwd=ROOT, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert "\r" not in proc.stderr
    rounds = [ln for ln in proc.stderr.splitlines() if ln.startswith("scp-planner: round ")]
    assert rounds and rounds[0].startswith("scp-planner: round 1: merit ")
    assert "round" not in proc.stdout


def test_cli_quiet_prints_no_progress(capsys):
    assert cli.main(["solve", "--steps", "20", "--quiet"]) == 0
    assert "round" not in capsys.readouterr().err


def test_cli_estimate_line_for_a_large_problem():
    stream = io.StringIO()
    cli.announce_estimate(scenario("baseline").with_(steps=20000), "scp", stream)
    assert "rough estimate" in stream.getvalue()
    small = io.StringIO()
    cli.announce_estimate(scenario("baseline").with_(steps=20), "scp", small)
    assert small.getvalue() == ""


def test_reporter_bar_on_a_terminal():
    stream = io.StringIO()
    with progress.reporting(stream, delay=0.0, bar=True):  # bar=True: as on a terminal
        api.solve(scenario("baseline", "table1").with_(steps=10))
    text = stream.getvalue()
    assert "\r" in text and "round" in text and ": merit " in text  # tqdm redraws in place
    assert "scp-planner: round" not in text


def test_cli_memory_limit_refused_for_a_team(capsys):
    assert cli.main(["solve", "--scenario", "swap3", "--memory-limit", "1G"]) == 2
    assert capsys.readouterr().err.startswith("error: --memory-limit: not available for a multi-robot problem")


def test_a_long_slsqp_run_reports_its_iterations_too():
    # review of issue 26: SLSQP showed the time estimate but no progress; its iterations are reported like SCP's rounds
    stream = io.StringIO()
    with progress.reporting(stream, delay=0.0, every=0.0, bar=False):
        res = api.solve(scenario("baseline", "table1").with_(steps=10), method="slsqp")
    lines = [ln for ln in stream.getvalue().splitlines() if ln.startswith("scp-planner: iteration ")]
    assert len(lines) >= res.iterations - 1 and "objective" in lines[0] and "violation" in lines[0]
    assert "\r" not in stream.getvalue()
