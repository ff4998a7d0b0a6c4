"""``scp-planner bench [--quick]``: the scaling benchmark (see :mod:`scp_planner.lab.bench`)."""

from __future__ import annotations

import argparse
import sys
import time
from typing import Any

from scp_planner.cli.args import check_out_dir, float_arg, int_arg
from scp_planner.geometry.guesses import GUESSES


def _int_list_min(lo: int):
    def parse(s: str) -> tuple[int, ...]:
        try:
            vals = tuple(int(v) for v in s.split(",") if v.strip())
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected comma-separated integers, got {s!r}") from None
        if not vals or min(vals) < lo:
            raise argparse.ArgumentTypeError(f"expected integers >= {lo}, got {s!r}")
        return vals

    return parse


_int_list = _int_list_min(2)  # steps: the benchmark scenes need T >= 2


def cmd_bench(args: argparse.Namespace) -> int:
    from scp_planner.lab import bench

    steps = args.steps or (bench.QUICK_STEPS if args.quick else bench.FULL_STEPS)
    obst = args.obstacles or (bench.QUICK_OBSTACLES if args.quick else bench.FULL_OBSTACLES)
    methods = tuple(args.methods.split(",")) if args.methods else bench.METHODS
    bad = [m for m in methods if m not in bench.METHODS]
    if bad:
        raise ValueError(f"--methods: unknown {bad[0]!r} (choose from {', '.join(bench.METHODS)})")
    for n in obst:
        if n < 1:
            raise ValueError("--obstacles: counts must be >= 1")
    if args.timeout is not None and not 0 < args.timeout <= 1e6:
        raise ValueError(f"--timeout: must be in (0, 1e6] seconds, got {args.timeout:g}")
    if args.seed < 0:
        raise ValueError(f"--seed: must be >= 0, got {args.seed}")
    timeout = args.timeout if args.timeout is not None else (60.0 if args.quick else 300.0)
    check_out_dir("--out", args.out)  # before the benchmark, not after it
    t0 = time.perf_counter()
    rows = bench.run(steps, obst, methods, quick=args.quick, timeout=timeout, seed=args.seed, guess=args.guess)
    config = {"steps": list(steps), "obstacles": list(obst), "methods": list(methods), "quick": args.quick,
              "seed": args.seed, "guess": args.guess, "timeout_s": timeout, "check": {"active_tol": bench.CHECK_ACTIVE_TOL,
              "feas": bench.CHECK_FEAS, "stationarity_rel": bench.CHECK_STAT}}
    paths = bench.write(rows, args.out, config=config)
    print()
    print(bench.to_markdown(rows))
    print()
    lines = bench.targets(rows)
    for line in lines:
        print(line)
    print(f"\nwrote {', '.join(paths.values())} in {time.perf_counter() - t0:.1f} s")
    bad_rows = [r for r in rows if r.get("status") == "converged" and not r.get("check_pass")]
    failed = bench.failed_targets(lines)
    if bad_rows or failed:
        print(f"exit 1: {len(failed)} target(s) fail, {len(bad_rows)} converged case(s) fail the KKT check",
              file=sys.stderr)
    return 1 if bad_rows or failed else 0


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "bench", help="scaling benchmark: SCP vs SLSQP vs IPOPT, writes results/scaling.*",
        description="Scaling benchmark: SCP vs SLSQP vs IPOPT, writes results/scaling.*. Exit code: 0 when every "
                    "target holds and every converged case passes the KKT check, 1 when a target FAILS or a "
                    "converged case fails its check, 2 on bad input.")
    p.add_argument("--quick", action="store_true", help="small grid: T <= 100, 1 and 10 obstacles (about 10 s)")
    p.add_argument("--steps", type=_int_list, default=None, help="comma-separated T values")
    p.add_argument("--obstacles", type=_int_list_min(1), default=None, help="comma-separated obstacle counts")
    p.add_argument("--methods", default=None, help="comma-separated subset of scp-clarabel,scp-osqp,slsqp,ipopt")
    p.add_argument("--timeout", type=float_arg("--timeout"), default=None,
                   help="seconds per case, > 0 (default 60 quick, 300 full)")
    p.add_argument("--seed", type=int_arg("--seed"), default=0, help="seed of the random obstacle scenes (default 0)")
    p.add_argument("--guess", choices=GUESSES, default="sine",
                   help="the start of every method (default: the paper's sine; shortest: the shortest collision-free path)")
    p.add_argument("--out", default="results", help="output directory (default results)")
    p.set_defaults(func=cmd_bench)
