"""``scp-planner min-speed``: the smallest feasible speed limit, bracketed; and the class
table printed after ``solve --global``."""

from __future__ import annotations

import argparse
import json
from typing import Any

from scp_planner.cli.args import (
    add_problem_arguments,
    check_out_file,
    int_arg,
    max_classes_flag,
    problem_from_args,
    write_json,
)
from scp_planner.cli.hooks import add_solve_hook


def cmd_min_speed(args: argparse.Namespace) -> int:
    from scp_planner.search.min_speed import min_speed

    pb = problem_from_args(args)
    check_out_file("--out", args.out)
    out = min_speed(pb, max_classes=max_classes_flag(args.max_classes))
    from scp_planner.verify.result import jsonable

    out = jsonable(out)  # strict JSON: no collision-free path at all gives lower_bound inf -> null
    summary = {"v_max_min": out["v_max_min"], "lower_bound": out["lower_bound"],
               "homotopy_class": out.get("homotopy_class")}
    print(json.dumps(summary, allow_nan=False))
    if args.out is not None:
        write_json(args.out, out)
    return 0 if out["v_max_min"] is not None else 1


def print_class_table(args: argparse.Namespace, res: Any) -> None:
    """After-solve hook: after ``solve --global``, one line per class tried."""
    rows = res.info.get("classes") if isinstance(res.info, dict) else None
    if not getattr(args, "global_search", False) or rows is None:
        return
    if "certificate" in res.info:
        print("certificate: " + json.dumps(res.info["certificate"]))
        return

    def f(v: Any, spec: str) -> str:
        return "-" if v is None else format(v, spec)

    head = ("source", "guess", "L_c", "LB_c", "label", "status", "objective", "path", "time s", "note")
    body = [(str(r["source"]), str(r["guess_label"] or "-"), f(r["class_length"], ".4f"), f(r["class_lower_bound"], ".4f"),
             str(r["label"] or "-"), str(r["status"]), f(r["objective"], ".6f"), f(r["path_length"], ".4f"),
             f"{r['time_s']:.2f}", str(r["note"] or "")) for r in rows]
    for line in aligned_table(head, body, right=(2, 3, 6, 7, 8)):
        print(line)
    print(CLASS_LEGEND)
    gap = res.info.get("gap")
    print(f"class {res.info.get('homotopy_class')}  lower bound {res.info['lower_bound']:.6f}  gap {f(gap, '.3%')}")


#: printed under the class table: what the class labels of the ``guess`` and ``label`` columns mean
CLASS_LEGEND = ("labels: one side per obstacle, in order: L = passes left of it, R = right of it; with commas, an "
                "integer = winds around it (0 = L, 1 = R, -1 or 2 = an extra loop); guess/label = class of the start/result")


def aligned_table(head: tuple[str, ...], body: list[tuple[str, ...]], right: tuple[int, ...] = ()) -> list[str]:
    """The lines of a table whose columns are as wide as their widest cell, separated by `` | `` (numbers in
    the ``right`` columns right-aligned), with a rule under the header; the last column is not padded."""
    widths = [max(len(row[i]) for row in (head, *body)) for i in range(len(head))]

    def line(cells: tuple[str, ...]) -> str:
        out = [c.rjust(w) if i in right else c.ljust(w) for i, (c, w) in enumerate(zip(cells, widths))]
        return " | ".join(out).rstrip()

    return [line(head), "-+-".join("-" * w for w in widths), *(line(r) for r in body)]


def register(subparsers: Any) -> None:
    """Add ``min-speed`` and the class table of ``solve --global``."""
    p = subparsers.add_parser("min-speed", help="bracket the smallest feasible speed limit: a witness's speed (local search, an upper "
                                "bound) and a certified lower bound (prints JSON {\"v_max_min\": ..., \"lower_bound\": ...})")
    add_problem_arguments(p)
    p.add_argument("--max-classes", dest="max_classes", type=int_arg("--max-classes"), default=None,
                   help="homotopy classes tried (0-1000; default min(16, 2 + 2 x obstacles))")
    p.add_argument("--out", default=None, help="write the full record (witness trajectory, classes) here")
    p.set_defaults(func=cmd_min_speed)
    add_solve_hook(print_class_table)
