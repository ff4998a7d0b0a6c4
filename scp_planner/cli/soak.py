"""``scp-planner soak``: seeded random scenes, every result audited independently.

Exit code 0 when there are no exceptions, no false successes and no false
certificates; 1 otherwise; 2 on bad arguments.
"""

from __future__ import annotations

import argparse
from typing import Any

from scp_planner.cli.args import check_out_file, int_arg


def register(subparsers: Any) -> None:
    p = subparsers.add_parser("soak", help="solve N seeded random scenes (SCP and SLSQP) and audit every result")
    p.add_argument("--n", type=int_arg("--n"), default=1000, help="number of scenes (default 1000)")
    p.add_argument("--seed", type=int_arg("--seed"), default=0, help="base seed (default 0)")
    p.add_argument("--workers", type=int_arg("--workers"), default=1, help="processes (default 1)")
    p.add_argument("--methods", default="scp,slsqp", help="comma-separated methods (default scp,slsqp)")
    p.add_argument("--slsqp-every", dest="slsqp_every", type=int_arg("--slsqp-every"), default=1,
                   help="run SLSQP only on every K-th scene (it is the slow dense reference; default 1)")
    p.add_argument("--out", default=None, help="write one CSV row per (scene, method) here")
    p.add_argument("--quiet", action="store_true", help="no progress lines on stderr")
    p.add_argument("--no-progress", dest="quiet", action="store_true", help=argparse.SUPPRESS)  # as sweep's old spelling
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from scp_planner.lab.soak import soak

    check_out_file("--out", args.out)
    methods = [m.strip() for m in str(args.methods).split(",")]
    if "" in methods:
        raise ValueError(f"--methods: empty method name in {args.methods!r}")
    try:
        summary = soak(args.n, args.seed, workers=args.workers, methods=methods, out=args.out,
                       progress=not args.quiet, slsqp_every=args.slsqp_every)
    except ValueError as exc:
        msg = str(exc)
        field = msg.split(":", 1)[0]
        # the library names its argument (slsqp_every); the message names the flag (--slsqp-every)
        raise ValueError(msg if field.startswith("--") else f"--{field.replace('_', '-')}:{msg.split(':', 1)[1]}"
                         if ":" in msg else f"--{msg}") from None
    print(summary.table())
    for r in summary.failures()[:20]:
        print(f"FAILURE scene {r['index']} (seed {r['seed']}) {r['method']}: {r['status']} {r.get('message', '')}")
    return 0 if summary.ok else 1
