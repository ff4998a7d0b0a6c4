"""The README and the docs pages it links run as written (a newcomer copies them): their Python examples
execute, their local links exist, and the README stays a two-minute read with the usage near the top."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
#: pages whose ```python blocks are executed (the README's own, and the sweep examples moved out of it)
RUN_PAGES = ("README.md", "docs/sweeps.md")
#: the pages the README sends a reader to for what used to be in it; their links are checked
LINKED_PAGES = RUN_PAGES + ("docs/paper_findings.md", "docs/benchmarks.md", "docs/schema.md",
                            "docs/features.md", "docs/cli.md")


def _text(page: str) -> str:
    return (ROOT / page).read_text(encoding="utf-8")


def _blocks(page: str, lang: str = "python") -> list[str]:
    return re.findall(rf"```{lang}\n(.*?)```", _text(page), flags=re.S)


BLOCKS = [(page, i, code) for page in RUN_PAGES for i, code in enumerate(_blocks(page))]
README_EXAMPLE = next(code for page, _, code in BLOCKS if page == "README.md" and "solve(" in code)


def test_readme_is_short_with_usage_first():
    lines = README.read_text(encoding="utf-8").splitlines()
    assert len(lines) <= 120, len(lines)
    assert lines.index("```python") < 40  # the Python usage, before any background
    text = "\n".join(lines)
    for cmd in ("pip install -e .", "make run", "make test"):  # the quick start of the project's guide
        assert cmd in text, cmd


@pytest.mark.parametrize("page", LINKED_PAGES)
def test_local_links_exist(page):
    assert page == "README.md" or f"]({'../' * page.count('/')}README.md)" in _text(page)  # a way back
    for link in re.findall(r"\]\(([^)#]+)\)", _text(page)):
        if link.startswith("http"):
            continue
        target = ((ROOT / page).parent / link).resolve()
        if target.is_relative_to(ROOT / "results"):  # results/ is written by `make run`
            continue
        assert target.exists(), f"{page}: {link}"


def test_every_moved_python_block_is_still_run():
    assert sum(page == "README.md" for page, _, _ in BLOCKS) >= 1
    assert sum(page == "docs/sweeps.md" for page, _, _ in BLOCKS) >= 2


def _run(code: str, name: str, tmp_path: Path, monkeypatch, capsys) -> str:
    monkeypatch.chdir(tmp_path)
    exec(compile(code, name, "exec"), {"__name__": "__readme__"})
    return capsys.readouterr().out


@pytest.mark.parametrize("page,i", [(p, i) for p, i, b in BLOCKS if "tcp://" not in b])
def test_python_example_runs(page, i, tmp_path, monkeypatch, capsys):
    code = _blocks(page)[i]  # as written: the sweep block uses the default local process pool
    out = _run(code, f"{page} block {i}", tmp_path, monkeypatch, capsys)
    if "save(" in code:
        assert (tmp_path / "results" / "baseline.png").stat().st_size > 0 and "converged" in out
    if "sweep(" in code:
        assert out.count("converged") == 6


def test_readme_example_runs_with_slsqp(tmp_path, monkeypatch, capsys):
    """The example's comment offers method="slsqp": followed, its asserts still pass (SLSQP's own tolerances)."""
    assert '# or method="slsqp"' in README_EXAMPLE and README_EXAMPLE.count('method="scp"') == 1
    code = README_EXAMPLE.replace('method="scp"', 'method="slsqp"')
    out = _run(code, "README example, slsqp", tmp_path, monkeypatch, capsys)
    assert "method slsqp: converged" in out


def test_schema_problem_is_what_the_cli_prints():
    from scp_planner.cli.args import problem_from_args
    from scp_planner.cli.main import build_parser
    from scp_planner.model.problem import Problem

    shown = json.loads(_blocks("docs/schema.md", "json")[0])
    printed = problem_from_args(build_parser().parse_args(["problem", "--scenario", "baseline"]))
    assert Problem.from_dict(shown).to_dict() == printed.to_dict()
