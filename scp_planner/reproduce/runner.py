"""Running the stages: the whole reproduction, or one script on its own."""

from __future__ import annotations

import argparse
import importlib.util
import os
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from scp_planner.reproduce.context import Context
from scp_planner.reproduce.record import write_record
from scp_planner.reproduce.stages import ORDER, STAGES


def experiments_dir() -> Path | None:
    """``experiments/`` of the source checkout this package was imported from, if any."""
    d = Path(__file__).resolve().parents[2] / "experiments"
    return d if d.is_dir() else None


def _load_script(path: Path) -> Any:
    spec = importlib.util.spec_from_file_location(f"scp_planner_experiments_{path.stem}", path)
    if spec is None or spec.loader is None:  # pragma: no cover - defensive
        raise ValueError(f"experiments: cannot load {path}")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    if not hasattr(mod, "run"):
        raise ValueError(f"experiments: {path} defines no run(ctx, out)")
    return mod


def _config(out: str, stages: Sequence[str], ctx: Context) -> dict:
    return {"out": os.path.abspath(out), "stages": list(stages), "solver_options": ctx.options,
            "methods": ["scp", "slsqp"], "guess": "sine unless labelled"}


def reproduce(out: str, *, stages: Sequence[str] = ORDER, progress: bool = True,
              options: dict | None = None, use_scripts: bool = True) -> Context:
    """Run ``stages`` (default: all) into ``out`` and write ``record.json``.

    With ``use_scripts`` the scripts in ``experiments/`` are run when the package
    sits in a source checkout; otherwise (installed wheel) the same stage
    functions are called directly.
    """
    unknown = [s for s in stages if s not in STAGES]
    if unknown:
        raise ValueError(f"--only: unknown stage {unknown[0]!r} (choose from {', '.join(ORDER)})")
    try:
        os.makedirs(out, exist_ok=True)
    except OSError as exc:
        raise ValueError(f"--out: cannot create {out!r} ({exc.strerror})") from None
    ctx = Context(progress=progress, options=options or {})
    exp = experiments_dir() if use_scripts else None
    try:
        for name in stages:
            t0 = time.perf_counter()
            ctx.expect(0, name)
            script = exp / f"{name}.py" if exp is not None else None
            if script is not None and script.is_file():
                fn: Callable = _load_script(script).run
                source = str(script)
            else:
                fn, source = STAGES[name], f"scp_planner.reproduce.stages.{STAGES[name].__name__}"
            paths = fn(ctx, out)
            ctx.stage(name, source, [os.path.relpath(p, out) for p in paths], time.perf_counter() - t0)
        write_record(ctx, out, _config(out, stages, ctx))
    finally:
        ctx.close()
    return ctx


def script_main(name: str, run: Callable[[Context, str], list[str]], argv: Sequence[str] | None = None) -> int:
    """``main`` of one experiment script: ``python experiments/<name>.py --out DIR``."""
    p = argparse.ArgumentParser(prog=f"experiments/{name}.py", description=STAGES[name].__doc__)
    p.add_argument("--out", default="results", help="output directory (default results/)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    args = p.parse_args(argv)
    os.makedirs(args.out, exist_ok=True)
    ctx = Context(progress=not args.no_progress)
    try:
        t0 = time.perf_counter()
        paths = run(ctx, args.out)
        ctx.stage(name, f"experiments/{name}.py", [os.path.relpath(q, args.out) for q in paths], time.perf_counter() - t0)
        rec = write_record(ctx, args.out, _config(args.out, [name], ctx), filename=f"record_{name}.json")
    finally:
        ctx.close()
    for q in paths + [rec]:
        print(q)
    return 0
