"""``scp-planner reproduce --out DIR``: every table, figure and REPORT.md of the paper."""

from __future__ import annotations

import argparse
import os
from typing import Any


def register(subparsers: Any) -> None:
    """Add the ``reproduce`` sub-command."""
    from scp_planner.reproduce.stages import ORDER

    p = subparsers.add_parser(
        "reproduce", help="reproduce the paper's tables, figures and REPORT.md into a directory",
        description="Run experiments/ (tables 1-4, figures 1-7, REPORT.md) with SCP and SLSQP; writes "
                    "CSV/Markdown tables, PNG/SVG figures, REPORT.md and record.json.",
    )
    p.add_argument("--out", default="results", help="output directory (default results/)")
    p.add_argument("--only", default=None,
                   help=f"comma-separated subset of stages ({', '.join(ORDER)}); default all")
    p.add_argument("--solver", default=None, help="CVXPY solver for SCP subproblems (default CLARABEL)")
    p.add_argument("--quiet", action="store_true", help="no progress bar on stderr")
    p.add_argument("--no-progress", dest="quiet", action="store_true", help=argparse.SUPPRESS)  # the old spelling
    p.set_defaults(func=cmd_reproduce)


def cmd_reproduce(args: argparse.Namespace) -> int:
    """Run the reproduction; exit 0 when every stage wrote its outputs."""
    from scp_planner.reproduce.runner import reproduce
    from scp_planner.reproduce.stages import ORDER

    if args.only is None:
        stages = ORDER
    else:
        stages = tuple(s.strip() for s in args.only.split(","))
        if not any(stages):
            raise ValueError("--only: no stage given (leave the flag out to run every stage)")
        if "" in stages:
            raise ValueError(f"--only: empty stage name in {args.only!r}")
        dup = sorted({s for s in stages if stages.count(s) > 1})
        if dup:
            raise ValueError(f"--only: stage {dup[0]!r} given twice")
    options = {"scp": {"solver": args.solver}} if args.solver else {}
    ctx = reproduce(args.out, stages=stages, progress=not args.quiet, options=options)
    for st in ctx.stages:
        print(f"{st['name']:<18} {st['seconds']:7.2f} s  " + ", ".join(os.path.join(args.out, o) for o in st["outputs"]))
    hits = ctx.requests - len(ctx.results)
    cached = f" (+{hits} answered from the run's cache)" if hits > 0 else ""
    print(f"record.json: {len(ctx.results)} solves{cached}, {ctx.elapsed:.1f} s -> {os.path.join(args.out, 'record.json')}")
    return 0
