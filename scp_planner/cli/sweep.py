"""``scp-planner sweep``: a parameter grid on local processes or a Dask cluster.

Example::

    scp-planner sweep --scenario baseline --preset tables2-5 \\
        --grid beta=0.01,0.1,1 --grid steps=6,8 --dask local --out sweep.csv

With ``--out`` each row is written as it finishes; after a kill, the same command with
``--resume`` solves only the cases missing from the file.

Exit code 0 when every case converged, 1 when any did not (its row says why),
2 on bad input.
"""

from __future__ import annotations

import argparse
import contextlib
from collections.abc import Iterator
from typing import Any

from scp_planner.cli.args import (
    add_problem_arguments,
    add_solver_arguments,
    check_out_file,
    int_arg,
    problem_from_args,
    solver_options_from_args,
)
from scp_planner.lab.sweep import GRID_KEYS


def parse_grid(items: list[str] | None) -> dict[str, list[Any]]:
    """``['beta=0.01,0.1', 'steps=6,8']`` -> ``{'beta': [0.01, 0.1], 'steps': [6, 8]}``."""
    if not items:
        raise ValueError(f"--grid: give at least one KEY=V1,V2,... (keys: {', '.join(GRID_KEYS)})")
    grid: dict[str, list[Any]] = {}
    for item in items:
        key, sep, vals = item.partition("=")
        key = key.strip().replace("-", "_")
        if not sep or not vals.strip():
            raise ValueError(f"--grid: expected KEY=V1,V2,..., got {item!r}")
        if key not in GRID_KEYS:
            raise ValueError(f"--grid: {key}: unknown parameter (allowed: {', '.join(GRID_KEYS)})")
        if key in grid:
            raise ValueError(f"--grid: {key}: given twice")
        kind = GRID_KEYS[key]
        out: list[Any] = []
        for raw in vals.split(","):
            raw = raw.strip()
            try:
                out.append(kind(raw) if kind is not int else int(raw))
            except ValueError:
                raise ValueError(f"--grid: {key}: expected {kind.__name__} values, got {raw!r}") from None
        grid[key] = out
    return grid


@contextlib.contextmanager
def dask_executor(address: str, n_workers: int = 2) -> Iterator[Any]:
    """An executor on a Dask cluster: ``'local'`` starts (and afterwards closes) a
    :class:`distributed.LocalCluster` with ``n_workers`` single-threaded workers;
    anything else is a scheduler address."""
    try:
        from dask.distributed import Client, LocalCluster
    except ImportError:  # pragma: no cover - depends on the install
        raise ValueError("--dask: needs dask[distributed] (pip install 'scp_planner[dask]')") from None
    if address == "local":
        with LocalCluster(n_workers=n_workers, threads_per_worker=1, dashboard_address=None) as cluster, \
                Client(cluster) as client:
            yield client.get_executor()
    else:
        try:
            client = Client(address, timeout="10s")
        except (OSError, TimeoutError, ValueError) as exc:
            raise ValueError(f"--dask: cannot connect to {address!r} ({exc})") from None
        with client:
            yield client.get_executor()


def cmd_sweep(args: argparse.Namespace) -> int:
    from scp_planner.lab.sweep import sweep

    grid = parse_grid(args.grid)
    if args.workers is not None and args.dask:
        raise ValueError("--workers: give either --workers or --dask, not both")
    if args.workers is not None and not 1 <= args.workers <= 256:
        raise ValueError(f"--workers: must be in [1, 256], got {args.workers}")
    preset = None
    if "scenario" in grid or "preset" in grid:  # the base is a named scenario, varied per case
        if getattr(args, "problem", None):
            raise ValueError("--grid: scenario/preset axes need --scenario, not a problem file")
        for key in ("beta", "steps", "v_max"):
            if getattr(args, key, None) is not None and key not in grid:
                grid[key] = [getattr(args, key)]
        base: Any = args.scenario or "baseline"
        preset = args.preset
        options = solver_options_from_args(args, args.method, None)
    else:
        base = problem_from_args(args)
        options = solver_options_from_args(args, args.method, base)
    check_out_file("--out", args.out)
    if args.resume and args.out is None:
        raise ValueError("--resume: needs --out (the file of the sweep to resume)")
    with contextlib.ExitStack() as stack, _flag_names():
        executor = stack.enter_context(dask_executor(args.dask)) if args.dask else None
        df = sweep(grid, method=args.method, executor=executor, workers=args.workers,
                   progress=not args.quiet, base=base, preset=preset, out=args.out,
                   resume=args.resume, **options)
    cols = [c for c in ("case", *grid, "status", "objective", "path_length", "peak_acceleration", "max_speed",
                        "min_clearance_checked", "kkt_stationarity", "iterations", "solve_time_s", "error")
            if c in df.columns]
    if args.out is None:
        with _pandas_display():
            print(df[cols].to_string(index=False))
    else:  # the rows are in the file (written as they finished): a short summary and where they are
        for line in summary_lines(df):
            print(line)
        print(f"wrote {len(df)} rows to {args.out}")
    return 0 if bool(df["success"].all()) else 1


def summary_lines(df: Any) -> list[str]:
    """What ``sweep --out`` prints instead of the table: the cases per status and the best converged case."""
    counts = df["status"].value_counts(sort=False)
    lines = [f"{len(df)} cases: " + ", ".join(f"{n} {status}" for status, n in counts.items())]
    ok = df[df["success"].astype(bool)] if "objective" in df.columns else df.iloc[:0]
    if len(ok):
        best = ok.loc[ok["objective"].idxmin()]
        lines.append(f"best objective {best['objective']:.10g} (case {best['case']})")
    return lines


@contextlib.contextmanager
def _flag_names() -> Iterator[None]:
    """The sweep function's ``out`` / ``resume`` errors under the command's flag names."""
    try:
        yield
    except ValueError as exc:
        msg = str(exc)
        for name in ("out", "resume"):
            if msg.startswith(f"{name}: "):
                raise ValueError(f"--{msg}") from None
        raise


@contextlib.contextmanager
def _pandas_display() -> Iterator[None]:
    import pandas as pd

    with pd.option_context("display.width", 200, "display.max_columns", 50, "display.float_format", "{:.6g}".format):
        yield


def register(subparsers: Any) -> None:
    """Add ``sweep`` to the ``scp-planner`` parser."""
    p = subparsers.add_parser("sweep", help="solve a parameter grid (local processes or a Dask cluster) into a CSV")
    add_problem_arguments(p)
    p.add_argument("--grid", action="append", metavar="KEY=V1,V2,...",
                   help=f"a grid axis (repeat for more axes; keys: {', '.join(GRID_KEYS)})")
    p.add_argument("--method", type=str.lower, choices=("scp", "slsqp"), default="scp",
                   help="local method of every case (default scp; any case)")
    add_solver_arguments(p)
    p.add_argument("--workers", type=int_arg("--workers"), default=None,
                   help="local worker processes (default: one per core; 1 = in this process)")
    p.add_argument("--dask", default=None, metavar="ADDRESS",
                   help="run on a Dask cluster: a scheduler address (tcp://host:8786) or 'local' (a 2-worker LocalCluster)")
    p.add_argument("--out", default=None,
                   help="write the rows here as they finish (CSV; JSON lines for a .jsonl name)")
    p.add_argument("--resume", action="store_true",
                   help="keep the rows already in --out and solve only the missing cases "
                        "(refused if --out was written by a different sweep)")
    p.add_argument("--quiet", action="store_true", help="no progress bar on stderr")
    p.add_argument("--no-progress", dest="quiet", action="store_true", help=argparse.SUPPRESS)  # the old spelling
    p.set_defaults(func=cmd_sweep)
