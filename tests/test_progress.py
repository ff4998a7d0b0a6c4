"""Progress: a tqdm bar on a terminal, plain lines (no carriage returns) in a log, one helper for the package."""

from __future__ import annotations

import ast
import io
import pathlib

import pytest

import scp_planner
from scp_planner.progress import Progress, progress


class Clock:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


class Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_a_log_gets_a_plain_line_every_step_of_percent():
    log = io.StringIO()
    with progress(20, "sweep", unit="case", stream=log, every_percent=25, every_seconds=1e9, clock=Clock()) as p:
        for _ in range(20):
            p.update(1)
    text = log.getvalue()
    assert "\r" not in text
    assert text.splitlines() == [f"sweep: {n}/20 cases ({pct}%), 0.0 s" for n, pct in
                                 ((5, 25), (10, 50), (15, 75), (20, 100))]


def test_a_log_gets_a_line_every_few_seconds_when_the_total_is_unknown():
    log, clock = io.StringIO(), Clock()
    p = progress(None, "reproduce", unit="solve", stream=log, every_seconds=5, clock=clock)
    for _ in range(4):
        clock.t += 2.0
        p.update(1)
    p.set_postfix_str("table 2")
    p.close()
    assert log.getvalue().splitlines() == ["reproduce: 3 solves, 6.0 s", "reproduce: 4 solves, 8.0 s [table 2]"]


def test_a_grown_total_counts_percent_steps_from_there():
    log = io.StringIO()
    p = progress(0, "r", stream=log, every_percent=50, every_seconds=1e9, clock=Clock())
    p.total += 2
    p.update(1)  # 50 %
    p.total += 2  # now 25 %
    p.update(1)  # 50 % again: a line
    p.total = p.n
    p.close()
    assert [ln.split(",")[0] for ln in log.getvalue().splitlines()] == ["r: 1/2 item (50%)", "r: 2/4 items (50%)",
                                                                        "r: 2/2 items (100%)"]


def test_a_terminal_gets_the_tqdm_bar_and_quiet_gets_nothing():
    tty = Terminal()
    for _ in progress(range(3), "sweep", stream=tty):
        pass
    assert "\r" in tty.getvalue() and "3/3" in tty.getvalue()
    quiet, quiet_tty = io.StringIO(), Terminal()
    assert list(progress(range(3), stream=quiet, quiet=True)) == [0, 1, 2]
    assert list(progress(range(3), stream=quiet_tty, quiet=True)) == [0, 1, 2]
    assert quiet.getvalue() == quiet_tty.getvalue() == ""


def test_bad_arguments():
    with pytest.raises(ValueError, match="progress"):
        progress(True)
    with pytest.raises(TypeError, match="iterable"):
        iter(Progress(None, 3)).__next__()


def test_a_sweep_and_a_reproduction_in_a_log_write_no_carriage_returns(capsys):
    from scp_planner.lab.sweep import sweep
    from scp_planner.reproduce.context import Context

    sweep([{"steps": 6}, {"steps": 6, "beta": 0.5}], workers=1, progress=True)
    ctx = Context(progress=True)
    ctx.expect(2, "table 2")
    ctx.solve(scp_planner.scenario("baseline", steps=6), "scp")
    ctx.solve(scp_planner.scenario("baseline", steps=6), "scp")  # a cache hit counts too
    ctx.close()
    err = capsys.readouterr().err
    assert "\r" not in err
    assert "sweep: 2/2 cases (100%)" in err and "reproduce: 2/2 solves (100%)" in err


def test_no_module_but_the_helper_uses_tqdm():
    root = pathlib.Path(scp_planner.__file__).parent
    users = []
    for path in root.rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            names = ([a.name for a in node.names] if isinstance(node, ast.Import)
                     else [node.module or ""] if isinstance(node, ast.ImportFrom) else [])
            if any(n.split(".")[0] == "tqdm" for n in names):
                users.append(path.relative_to(root).as_posix())
            if path == root / "progress.py" and any(n.split(".")[0] == "scp_planner" for n in names):
                users.append("progress.py imports the package")
    assert sorted(set(users)) == ["progress.py"]
