"""One convention across every ``scp-planner`` sub-command (issue 26): descriptions, help, flag names, no
abbreviations, suggestions, the flag named in errors, and the output of ``problem``, ``bench``, ``sweep --out``
and the ``--global`` class table."""

from __future__ import annotations

import argparse
import json
import re
from types import SimpleNamespace

import pandas as pd
import pytest

from scp_planner.cli import main as cli
from scp_planner.cli.args import Commands, Parser
from scp_planner.cli.min_speed import CLASS_LEGEND, print_class_table


def _commands(parser: argparse.ArgumentParser) -> Commands:
    return next(a for a in parser._actions if isinstance(a, Commands))


def _sub_parsers() -> dict[str, argparse.ArgumentParser]:
    return dict(_commands(cli.build_parser()).choices)


def _visible(p: argparse.ArgumentParser) -> list[argparse.Action]:
    return [a for a in p._actions if a.option_strings and a.help != argparse.SUPPRESS]


def _err(capsys) -> str:
    err = capsys.readouterr().err
    assert err.count("\n") == 1, err
    return err.strip()


# ----------------------------------------------------------------------------- every parser
def test_every_sub_command_has_a_description_and_refuses_abbreviations():
    root = cli.build_parser()
    assert isinstance(root, Parser) and root.allow_abbrev is False
    subs = _sub_parsers()
    assert {"solve", "problem", "scenarios", "compare", "bench", "min-speed", "solve-multi", "reproduce", "soak",
            "sweep"} <= set(subs)
    for name, p in subs.items():
        assert isinstance(p, Parser), name
        assert p.allow_abbrev is False, name
        assert p.description and p.description.strip(), f"{name}: no description"


def test_every_visible_sub_command_is_listed_with_its_one_line_help():
    commands = _commands(cli.build_parser())
    listed = {a.dest: a.help for a in commands._choices_actions}
    assert set(listed) == set(commands.choices) - commands.hidden
    assert commands.hidden == {"solve-multi"}  # the old name works but is not advertised
    for name, help_text in listed.items():
        assert help_text and help_text.strip(), name
        assert commands.choices[name].description  # shown by `scp-planner NAME --help`


def test_every_option_has_help_and_help_names_only_existing_flags():
    for name, p in _sub_parsers().items():
        flags = {o for a in p._actions for o in a.option_strings}
        texts = [p.description or ""]
        for a in _visible(p):
            assert a.help and a.help.strip(), f"{name} {a.option_strings}: no help"
            texts.append(a.help)
        for flag in re.findall(r"(?<![\w-])--[a-z][a-z-]*[a-z]", " ".join(texts)):
            assert flag in flags, f"{name}: its help mentions {flag}, which it does not have"


def test_one_flag_name_per_concept_across_sub_commands():
    # every destination is spelled by one visible flag in every sub-command that has it
    spelled: dict[str, set[str]] = {}
    for p in _sub_parsers().values():
        for a in _visible(p):
            spelled.setdefault(a.dest, set()).update(o for o in a.option_strings if o.startswith("--"))
    several = {dest: names for dest, names in spelled.items() if len(names) > 1}
    assert not several, several
    assert spelled["animate"] == {"--animate"} and spelled["quiet"] == {"--quiet"}
    retired = {"--gif", "--no-progress"}  # old spellings: accepted, never shown
    assert not retired & {o for names in spelled.values() for o in names}
    # the old spellings are hidden aliases of the same destination
    for name, p in _sub_parsers().items():
        for a in p._actions:
            if a.help == argparse.SUPPRESS and a.option_strings:
                assert a.dest in spelled, f"{name} {a.option_strings}: a hidden flag with no visible spelling"


@pytest.mark.parametrize("argv,dest,value", [
    (["solve-multi", "--gif", "x.gif"], "animate", "x.gif"),
    (["solve-multi", "--animate", "x.gif"], "animate", "x.gif"),
    (["sweep", "--no-progress"], "quiet", True),
    (["reproduce", "--no-progress"], "quiet", True),
    (["soak", "--no-progress"], "quiet", True),
    (["soak", "--quiet"], "quiet", True),
])
def test_old_spellings_still_work(argv, dest, value):
    assert getattr(cli.build_parser().parse_args(argv), dest) == value


def test_sub_command_help_shows_its_description(capsys):
    for name in ("solve", "sweep", "bench", "solve-multi"):
        with pytest.raises(SystemExit) as e:
            cli.main([name, "--help"])
        assert e.value.code == 0
        out = " ".join(capsys.readouterr().out.split())
        assert " ".join(_sub_parsers()[name].description.split()) in out
    with pytest.raises(SystemExit):
        cli.main(["bench", "--help"])
    assert "Exit code" in capsys.readouterr().out


# ----------------------------------------------------------------------------- --version
def test_version_prints_the_package_version(capsys):
    from importlib import metadata

    with pytest.raises(SystemExit) as e:
        cli.main(["--version"])
    assert e.value.code == 0
    assert capsys.readouterr().out.strip() == f"scp-planner {metadata.version('scp_planner')}"


def test_version_falls_back_to_the_module_attribute(monkeypatch):
    from importlib import metadata

    import scp_planner

    def missing(name):
        raise metadata.PackageNotFoundError(name)

    monkeypatch.setattr(metadata, "version", missing)
    monkeypatch.setattr(scp_planner, "__version__", "9.9.9-test", raising=False)
    assert cli.package_version() == "9.9.9-test"


# ----------------------------------------------------------------------------- mistakes
@pytest.mark.parametrize("argv,expect", [
    (["solve", "--vmax", "1"], "error: --vmax: unrecognized argument (did you mean --v-max?)"),
    (["solve-multi", "--seperation", "1"], "error: --seperation: unrecognized argument (did you mean --separation?)"),
    (["sweep", "--grid", "beta=1", "--worker", "1"], "error: --worker: unrecognized argument (did you mean --workers?)"),
    (["solv"], "error: command: invalid choice 'solv' (did you mean solve?)"),
    (["min-sped"], "error: command: invalid choice 'min-sped' (did you mean min-speed?)"),
    (["solve", "--method", "slsq"], "error: --method: invalid choice 'slsq' (did you mean slsqp?)"),
])
def test_did_you_mean(argv, expect, capsys):
    assert cli.main(argv) == 2
    assert _err(capsys).startswith(expect)


def test_no_suggestion_for_a_far_off_flag_and_hidden_names_are_not_offered(capsys):
    assert cli.main(["solve", "--zzzzzz"]) == 2
    assert "did you mean" not in _err(capsys)
    assert cli.main(["nope"]) == 2
    err = _err(capsys)
    assert "solve-multi" not in err and "choose from solve, problem" in err


@pytest.mark.parametrize("argv,flag", [
    (["solve", "--glob"], "--glob"),
    (["solve", "--max-it", "3"], "--max-it"),
    (["sweep", "--grid", "beta=1", "--wor", "1"], "--wor"),
    (["bench", "--qu"], "--qu"),
])
def test_abbreviations_are_refused_before_any_work(argv, flag, monkeypatch, capsys):
    from scp_planner import api
    from scp_planner.lab import bench
    from scp_planner.lab import sweep as lab_sweep

    def boom(*a, **k):
        raise AssertionError("an abbreviated flag was accepted")

    for mod, name in ((api, "solve"), (bench, "run"), (lab_sweep, "sweep")):
        monkeypatch.setattr(mod, name, boom)
    assert cli.main(argv) == 2
    assert _err(capsys).startswith(f"error: {flag}: unrecognized argument")


@pytest.mark.parametrize("argv", [
    ["solve", "--steps", "2.5"], ["solve", "--steps", "0"], ["solve", "--steps", "100001"],
    ["problem", "--steps", "0"], ["compare", "--steps", "-1"], ["min-speed", "--steps", "0"],
    ["solve", "--scenario", "swap", "--steps", "0"], ["solve-multi", "--steps", "0"],
])
def test_a_bad_steps_flag_is_named_as_the_flag_whoever_catches_it(argv, capsys):
    assert cli.main(argv) == 2
    assert _err(capsys).startswith("error: --steps: ")


def test_a_bad_steps_field_in_a_file_is_named_as_the_field(tmp_path, capsys):
    f = tmp_path / "p.json"
    f.write_text(json.dumps({"start": [0, 0], "goal": [10, 10], "steps": 0}))
    assert cli.main(["solve", str(f)]) == 2
    assert _err(capsys).startswith("error: steps: ")
    assert cli.main(["solve", str(f), "--steps", "0"]) == 2  # the file's field is checked first, and named as such
    assert _err(capsys).startswith("error: steps: ")
    f.write_text(json.dumps({"start": [0, 0], "goal": [10, 10], "steps": 6}))
    assert cli.main(["solve", str(f), "--steps", "0"]) == 2
    assert _err(capsys).startswith("error: --steps: ")


@pytest.mark.parametrize("argv,flag", [
    (["solve", "--max-iterations", "0"], "--max-iterations"),
    (["solve", "--method", "slsqp", "--max-iterations", "0"], "--max-iterations"),  # the library's maxiter
    (["solve", "--beta", "-1"], "--beta"),
    (["solve", "--v-max", "0"], "--v-max"),
    (["solve", "--solver", "NOPE"], "--solver"),
    (["solve-multi", "--separation", "-1"], "--separation"),
])
def test_library_field_names_are_spelled_as_flags(argv, flag, capsys):
    assert cli.main(argv) == 2
    assert _err(capsys).startswith(f"error: {flag}: ")


# ----------------------------------------------------------------------------- outputs
def test_problem_prints_compact_json(capsys):
    from scp_planner.model.scenarios import scenario

    assert cli.main(["problem", "--scenario", "two-obstacles"]) == 0
    out = capsys.readouterr().out
    assert json.loads(out) == json.loads(scenario("two-obstacles").to_json())
    lines = out.strip().splitlines()
    assert '  "start": [0.0, 0.0],' in lines  # a point on one line, not one number per line
    assert all(len(ln) <= 100 for ln in lines)
    assert len(lines) == 2 + len(json.loads(out))  # braces + one line per field


def test_scenarios_lists_the_team_scenarios(capsys):
    from scp_planner.model.team import MULTI_SCENARIOS

    assert cli.main(["scenarios"]) == 0
    names = {ln.split()[0] for ln in capsys.readouterr().out.splitlines() if ln.startswith("  ")}
    assert set(MULTI_SCENARIOS) <= names and {"baseline", "tables2-5"} <= names


@pytest.mark.parametrize("lines,code", [
    (["[holds] a: 1", "[n/a  ] b: not measured"], 0),
    (["[holds] a: 1", "[FAILS] b: 0.5x"], 1),
])
def test_bench_exit_code_follows_the_targets(lines, code, monkeypatch, tmp_path, capsys):
    from scp_planner.lab import bench

    rows = [{"steps": 6, "obstacles": 1, "method": "scp-clarabel", "status": "converged", "check_pass": True}]
    monkeypatch.setattr(bench, "run", lambda *a, **k: rows)
    monkeypatch.setattr(bench, "write", lambda *a, **k: {"csv": str(tmp_path / "scaling.csv")})
    monkeypatch.setattr(bench, "to_markdown", lambda r: "| table |")
    monkeypatch.setattr(bench, "targets", lambda r: lines)
    assert cli.main(["bench", "--quick", "--out", str(tmp_path)]) == code
    cap = capsys.readouterr()
    assert all(ln in cap.out for ln in lines)
    assert ("target(s) fail" in cap.err) == bool(code)


def test_bench_failed_targets_reads_the_real_target_lines():
    from scp_planner.lab import bench

    def row(method, wall):
        return {"steps": 6, "obstacles": 1, "method": method, "wall_s": wall, "build_s": 0.0, "status": "converged"}

    slow = bench.targets([row("scp-clarabel", 2.0), row("slsqp", 1.0)])
    fast = bench.targets([row("scp-clarabel", 1.0), row("slsqp", 2.0)])
    assert len(bench.failed_targets(slow)) == 1 and "T=6 SCP wall <= SLSQP" in bench.failed_targets(slow)[0]
    assert bench.failed_targets(fast) == []  # holds, and the rest are n/a (not failures)


def test_a_converged_case_failing_its_check_still_exits_1(monkeypatch, tmp_path, capsys):
    from scp_planner.lab import bench

    rows = [{"steps": 6, "obstacles": 1, "method": "slsqp", "status": "converged", "check_pass": False}]
    monkeypatch.setattr(bench, "run", lambda *a, **k: rows)
    monkeypatch.setattr(bench, "write", lambda *a, **k: {})
    monkeypatch.setattr(bench, "to_markdown", lambda r: "")
    monkeypatch.setattr(bench, "targets", lambda r: ["[holds] a: 1"])
    assert cli.main(["bench", "--quick", "--out", str(tmp_path)]) == 1
    assert "1 converged case(s) fail the KKT check" in capsys.readouterr().err


def _fake_sweep(*a, out=None, **k):
    df = _fake_rows()
    if out is not None:  # the sweep function writes its rows as they finish
        df.to_csv(out, index=False)
    return df


def _fake_rows():
    return pd.DataFrame({"case": [0, 1], "beta": [0.1, 1.0], "status": ["converged", "infeasible"],
                         "success": [True, False], "objective": [36.65, float("nan")], "path_length": [14.8, 14.1],
                         "peak_acceleration": [1.1, 0.0], "max_speed": [2.5, 3.0], "min_clearance_checked": [0.1, 0.1],
                         "kkt_stationarity": [1e-12, 1.0], "iterations": [3, 0], "solve_time_s": [0.1, 0.0],
                         "error": ["", ""]})


def test_sweep_with_out_prints_a_summary_not_the_table(monkeypatch, tmp_path, capsys):
    from scp_planner.lab import sweep as lab_sweep

    monkeypatch.setattr(lab_sweep, "sweep", _fake_sweep)
    out = tmp_path / "s.csv"
    assert cli.main(["sweep", "--grid", "beta=0.1,1", "--workers", "1", "--quiet", "--out", str(out)]) == 1
    printed = capsys.readouterr().out.splitlines()
    assert printed == ["2 cases: 1 converged, 1 infeasible", "best objective 36.65 (case 0)",
                       f"wrote 2 rows to {out}"]
    assert len(pd.read_csv(out)) == 2
    assert cli.main(["sweep", "--grid", "beta=0.1,1", "--workers", "1", "--quiet"]) == 1  # no --out: the table
    table = capsys.readouterr().out.splitlines()
    assert table[0].split()[:3] == ["case", "beta", "status"] and len(table) == 3


def test_global_class_table_columns_line_up_with_a_legend(capsys):
    def row(source, guess, label, status, note, length=None):
        return {"source": source, "guess_label": guess, "class_length": length, "class_lower_bound": length,
                "label": label, "status": status, "objective": 14.5364 if label else None,
                "path_length": 14.5364 if label else None, "time_s": 0.5, "note": note}

    rows = [row("tangent-graph #1", "L,L,L,-1,R", "LLLLLLLLLLRR", "converged", "", 14.5364),
            row("straight", "R", None, "iteration_limit", "stalled"),
            row("sine", "LLLLLLLLLLRR", "L,L,L,-1,R", "converged", "")]
    res = SimpleNamespace(info={"classes": rows, "homotopy_class": "LLLLLLLLLLRR", "lower_bound": 36.2, "gap": 0.01})
    print_class_table(SimpleNamespace(global_search=True), res)
    lines = capsys.readouterr().out.splitlines()
    table = lines[:2 + len(rows)]
    bars = {tuple(m.start() for m in re.finditer(r"[|+]", ln)) for ln in table}
    assert len(bars) == 1 and len(next(iter(bars))) == 9  # 10 columns, the separators at the same place on every line
    assert "14.5364LLLL" not in "\n".join(lines) and "| L,L,L,-1,R" in table[2]
    assert lines[2 + len(rows)] == CLASS_LEGEND
    assert "L = passes left" in CLASS_LEGEND and "R = right" in CLASS_LEGEND and "-1" in CLASS_LEGEND
    assert lines[-1].startswith("class LLLLLLLLLLRR  lower bound 36.200000")


# ----------------------------------------------------------------------------- solve covers solve-multi
def test_solve_takes_the_team_options_of_solve_multi(monkeypatch, capsys):
    from scp_planner import teams

    seen = []

    def fake(mp, method, **opts):
        seen.append((mp.separation, method))
        raise ValueError("stop: captured")

    monkeypatch.setattr(teams, "solve_multi", fake)
    for argv in (["solve", "--scenario", "swap", "--separation", "0.5", "--method", "independent"],
                 ["solve-multi", "--scenario", "swap", "--separation", "0.5", "--method", "independent"]):
        assert cli.main(argv) == 2
        assert _err(capsys) == "error: stop: captured"
    assert seen == [(0.5, "independent"), (0.5, "independent")]


@pytest.mark.parametrize("argv,flag", [(["solve", "--method", "independent"], "--method"),
                                       (["solve", "--separation", "2"], "--separation")])
def test_team_only_options_are_refused_for_one_robot(argv, flag, monkeypatch, capsys):
    from scp_planner import api

    monkeypatch.setattr(api, "solve", lambda *a, **k: (_ for _ in ()).throw(AssertionError("solved")))
    assert cli.main(argv) == 2
    assert _err(capsys).startswith(f"error: {flag}: ")
