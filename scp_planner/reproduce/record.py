"""The run record (``record.json``) and the package versions it and REPORT.md cite."""

from __future__ import annotations

import json
import os
import platform
from importlib import metadata

from scp_planner.reproduce.context import Context
from scp_planner.verify.result import jsonable


def versions() -> dict[str, str]:
    """Versions of Python, the platform and the numerical packages used."""
    v = {"python": platform.python_version(), "platform": platform.platform()}
    for pkg in ("scp_planner", "numpy", "scipy", "cvxpy", "clarabel", "osqp", "matplotlib", "tqdm"):
        try:
            v[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            v[pkg] = "not installed"
    return v


def record(ctx: Context, config: dict) -> dict:
    """The JSON record: config, versions, stages, analysis and every result's ``to_dict()``."""
    analysis_out = {k: v for k, v in ctx.analysis.items() if not k.startswith("_")}
    return jsonable({
        "config": config,
        "versions": versions(),
        "stages": ctx.stages,
        "wall_time_s": ctx.elapsed,
        "n_solves": len(ctx.results),
        "analysis": analysis_out,
        "results": [{"label": ctx.labels[k], "result": r.to_dict()} for k, r in ctx.results.items()],
    })


def write_record(ctx: Context, out: str, config: dict, filename: str = "record.json") -> str:
    """Write :func:`record` as ``out/filename``; returns the path."""
    os.makedirs(out, exist_ok=True)
    path = os.path.join(out, filename)
    with open(path, "w", encoding="utf-8") as fh:
        json.dump(record(ctx, config), fh, indent=1)
    return path
