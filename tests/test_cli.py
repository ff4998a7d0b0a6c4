"""CLI: exit codes, one-line errors naming the field, result JSON schema."""

import json
import subprocess
import sys

import pytest

from scp_planner.cli.main import main

RESULT_KEYS = {"method", "status", "objective", "trajectory", "metrics", "kkt", "iterations", "solve_time_s", "history"}


def run(argv, capsys):
    code = main(argv)
    out = capsys.readouterr()
    return code, out.out, out.err


@pytest.mark.parametrize("beta, path", [(0.01, 14.697), (0.1, 14.700), (1.0, 14.734)])
def test_solve_table1_slsqp(beta, path, tmp_path, capsys):
    out = tmp_path / "r.json"
    code, stdout, _ = run(["solve", "--scenario", "baseline", "--preset", "table1", "--method", "slsqp",
                           "--beta", str(beta), "--out", str(out)], capsys)
    assert code == 0
    r = json.loads(out.read_text())
    assert RESULT_KEYS <= set(r)
    assert r["status"] == "converged"
    assert abs(r["metrics"]["path_length"] - path) < 1e-3
    assert len(r["trajectory"]) == 7 and len(r["trajectory"][0]) == 2
    assert "converged" in stdout


def test_solve_scp_verbose_prints_history_table(capsys):
    code, stdout, _ = run(["solve", "--scenario", "baseline", "--verbose"], capsys)
    assert code == 0
    assert "ratio" in stdout and "radius" in stdout


@pytest.mark.parametrize("flag, expect", [([], True), (["--first-order"], False)])
def test_first_order_flag_switches_the_curvature_term(flag, expect, tmp_path, capsys):
    out = tmp_path / "r.json"
    code, _, _ = run(["solve", "--scenario", "two-obstacles", "--preset", "tables2-5", "--out", str(out), *flag], capsys)
    assert code == 0
    r = json.loads(out.read_text())
    assert r["info"]["second_order"] is expect
    from scp_planner import scenario, solve

    ref = solve(scenario("two-obstacles", "tables2-5"), method="slsqp").objective
    assert abs(r["objective"] - ref) <= 1e-7 * ref  # the SLSQP reference's local minimum either way
    assert run(["solve", "--scenario", "baseline", "--method", "slsqp", "--first-order"], capsys)[0] == 2


def test_iteration_limit_exit_1(capsys):
    code, stdout, _ = run(["solve", "--scenario", "baseline", "--max-iterations", "1"], capsys)
    assert code == 1 and "iteration_limit" in stdout
    assert "not a solution: the numbers below are of the last iterate" in stdout


def test_a_certified_infeasible_summary_prints_no_numbers_of_the_initial_guess(capsys):
    # found by the UX review: the summary printed the sine guess's objective and speeds unlabelled (issue 26:
    # then labelled, still printed; now none)
    code, stdout, _ = run(["solve", "--scenario", "baseline", "--v-max", "2.4"], capsys)
    assert code == 1 and "infeasible (certified)" in stdout
    assert "no solution (infeasible): no objective or metrics" in stdout
    assert "objective" not in stdout.split("no objective or metrics")[1] and " path " not in stdout
    code, stdout, _ = run(["solve", "--scenario", "baseline"], capsys)
    assert code == 0 and "not a solution" not in stdout


def test_infeasible_exit_1(capsys):
    code, stdout, _ = run(["solve", "--scenario", "baseline", "--steps", "4"], capsys)
    assert code == 1 and "infeasible" in stdout


@pytest.mark.parametrize(
    "doc, field",
    [
        ({"start": [0, 0], "goal": [10, 10], "steps": 0}, "steps"),
        ({"start": [0, 0], "goal": [10, 10], "steps": 6.5}, "steps"),
        ({"start": [0, 0], "goal": [10, 10], "steps": 6, "v_max": -1}, "v_max"),
        ({"start": [0, 0], "goal": [10, 10], "steps": 6, "beta": -1}, "beta"),
        ({"start": [5, 5], "goal": [10, 10], "steps": 6, "obstacles": [{"center": [5, 5], "radius": 1}]}, "start"),
        ({"start": [0, 0], "goal": [10, 10], "steps": 6, "obstacles": [{"center": [5, 5], "radius": -1}]}, "obstacles[0].radius"),
        ({"start": [0, 0], "goal": [10, 10], "steps": 6, "wind": 3}, "wind"),
    ],
)
def test_bad_problem_files_exit_2_with_field(doc, field, tmp_path, capsys):
    f = tmp_path / "p.json"
    f.write_text(json.dumps(doc))
    code, _, err = run(["solve", str(f)], capsys)
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"error: {field}")


def test_nan_and_malformed_json(tmp_path, capsys):
    f = tmp_path / "p.json"
    f.write_text('{"start": [NaN, 0], "goal": [10, 10], "steps": 6}')
    code, _, err = run(["solve", str(f)], capsys)
    assert code == 2 and err.startswith("error: start[0]")
    f.write_text('{"start": [0, 0], ')
    code, _, err = run(["solve", str(f)], capsys)
    assert code == 2 and "malformed JSON" in err


@pytest.mark.parametrize("argv, needle", [
    (["solve", "--scenario", "nowhere"], "scenario"),
    (["solve", "--preset", "nope"], "preset"),
    (["solve", "--solver", "NOPE"], "solver"),
    (["solve", "--method", "ipopt"], "method"),
    (["solve", "--steps", "x"], "--steps"),
    (["solve", "missing.json"], "cannot read"),
    ([], "sub-command"),
])
def test_bad_flags_exit_2(argv, needle, capsys):
    code, _, err = run(argv, capsys)
    assert code == 2
    assert err.count("\n") == 1 and err.startswith("error:") and needle in err


def test_problem_and_scenarios_commands(capsys):
    code, stdout, _ = run(["problem", "--scenario", "two-obstacles", "--preset", "paper-text"], capsys)
    assert code == 0
    d = json.loads(stdout)
    assert len(d["obstacles"]) == 2 and d["collision"]["mode"] == "sampled" and d["collision"]["margin"] == 0.0
    code, stdout, _ = run(["scenarios"], capsys)
    assert code == 0 and "tables2-5" in stdout and "diagonal" in stdout


def test_compare_side_by_side(capsys):
    code, stdout, _ = run(["compare", "--scenario", "baseline", "--preset", "tables2-5"], capsys)
    assert code == 0
    line = next(ln for ln in stdout.splitlines() if ln.startswith("objective"))
    scp, slsqp = (float(v) for v in line.split()[1:3])
    assert abs(scp - 36.6502193241) < 1e-8 and abs(slsqp - 36.6502193241) < 1e-6


def test_console_script_and_module_entry_point():
    proc = subprocess.run([sys.executable, "-m", "scp_planner", "solve", "--scenario", "baseline", "--beta", "-1"],
                          capture_output=True, text=True)
    assert proc.returncode == 2
    assert proc.stderr.strip() == "error: --beta: must be >= 0, got -1.0"  # named by its flag (issue 26)
    assert "Traceback" not in proc.stderr
