"""Every notebook runs top to bottom in a fresh kernel (its own assert cells check the numbers),
and is committed without stale outputs."""

from __future__ import annotations

import os
from pathlib import Path

import nbformat
import pytest
from nbclient import NotebookClient

NOTEBOOKS = Path(__file__).resolve().parents[1] / "notebooks"
FAST = {"01_quickstart.ipynb", "05_global_search_and_bounds.ipynb"}  # the others take ~5-10 s each on 2 cores
ALL = sorted(p.name for p in NOTEBOOKS.glob("*.ipynb"))


def test_there_are_the_notebooks():
    assert {"01_quickstart.ipynb", "02_scp_vs_slsqp.ipynb", "03_tradeoffs.ipynb",
            "05_global_search_and_bounds.ipynb"} <= set(ALL)


@pytest.mark.parametrize("name", ALL)
def test_committed_without_outputs(name):
    nb = nbformat.read(NOTEBOOKS / name, as_version=4)
    nbformat.validate(nb)
    for cell in nb.cells:
        if cell.cell_type == "code":
            assert cell.outputs == [] and cell.execution_count is None, f"{name}: stale outputs"


@pytest.mark.notebook
@pytest.mark.parametrize(
    "name", [n if n in FAST else pytest.param(n, marks=pytest.mark.slow) for n in ALL])
def test_notebook_executes(name, tmp_path):
    nb = nbformat.read(NOTEBOOKS / name, as_version=4)
    env_path = os.environ.get("PYTHONPATH", "")
    root = str(NOTEBOOKS.parent)
    os.environ["PYTHONPATH"] = root + (os.pathsep + env_path if env_path else "")  # this checkout's package
    os.environ.setdefault("MPLBACKEND", "Agg")
    try:
        NotebookClient(nb, timeout=180, kernel_name="python3",
                       resources={"metadata": {"path": str(tmp_path)}}).execute()
    finally:
        os.environ["PYTHONPATH"] = env_path
        if not env_path:
            del os.environ["PYTHONPATH"]
    errors = [o for c in nb.cells if c.cell_type == "code" for o in c.outputs if o.output_type == "error"]
    assert not errors
    assert all(c.execution_count is not None for c in nb.cells if c.cell_type == "code")
