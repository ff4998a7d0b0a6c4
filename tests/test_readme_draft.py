"""The README draft's Python examples run as written (a newcomer copies them)."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

DRAFT = Path(__file__).resolve().parents[1] / "docs" / "README_draft.md"
BLOCKS = re.findall(r"```python\n(.*?)```", DRAFT.read_text(encoding="utf-8"), flags=re.S)


def test_draft_has_python_examples_and_its_figures():
    assert len(BLOCKS) >= 3
    for fig in re.findall(r"\]\((figures/[^)]+)\)", DRAFT.read_text(encoding="utf-8")):
        assert (DRAFT.parent / fig).is_file(), fig


@pytest.mark.parametrize("i", [i for i, b in enumerate(BLOCKS) if "tcp://" not in b])
def test_python_example_runs(i, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    code = BLOCKS[i]  # as written: the sweep block uses the default local process pool
    exec(compile(code, f"README_draft block {i}", "exec"), {"__name__": "__readme__"})
    out = capsys.readouterr().out
    if "save(" in code:
        assert (tmp_path / "baseline.png").stat().st_size > 0 and "converged" in out
    if "sweep(" in code:
        assert out.count("converged") == 6
