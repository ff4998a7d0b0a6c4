"""The core install stays lean (heavy peers and notebook tooling are extras), the notebooks extra opens
the notebooks, and the package ships its type marker."""

from __future__ import annotations

import re
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))


def _names(reqs: list[str]) -> set[str]:
    return {re.split(r"[\s<>=!~;\[]", r, maxsplit=1)[0].lower() for r in reqs}


def test_heavy_peers_and_notebook_tools_are_extras_only():
    core = _names(PROJECT["project"]["dependencies"])
    extras = {k: _names(v) for k, v in PROJECT["project"]["optional-dependencies"].items()}
    assert not core & {"casadi", "dask", "distributed", "jupyterlab", "notebook", "ipykernel", "nbclient",
                       "nbformat", "pytest", "hypothesis", "ruff"}
    assert "casadi" in extras["bench"] and "dask" in extras["dask"]
    assert {"jupyterlab", "ipykernel", "nbclient", "nbformat"} <= extras["notebooks"]  # `jupyter lab` opens them


def test_make_installs_every_extra_the_tests_need():
    make = (ROOT / "Makefile").read_text(encoding="utf-8")
    line = next(ln for ln in make.splitlines() if "pip install" in ln and "-e" in ln)
    wanted = set(re.search(r"\.\[([^\]]*)\]", line).group(1).split(","))
    assert wanted == set(PROJECT["project"]["optional-dependencies"])


def test_py_typed_is_shipped():
    assert (ROOT / "scp_planner" / "py.typed").is_file()
    assert "py.typed" in PROJECT["tool"]["setuptools"]["package-data"]["scp_planner"]
