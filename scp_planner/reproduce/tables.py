"""The paper's four tables, recomputed with SCP and SLSQP side by side.

Each table is a list of rows (one per case and method) written as CSV (every
column, full precision) and Markdown (the columns a reader compares).  Rows
whose result is not ``converged`` carry the status word in every metric cell:
their last iterate is not a solution, so no number is shown as if it were one
(the iterate itself is kept in the JSON record).
"""

from __future__ import annotations

import csv
import os
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from scp_planner.model.problem import Problem
from scp_planner.model.scenarios import scenario
from scp_planner.reproduce import paper
from scp_planner.reproduce.context import Context
from scp_planner.verify.result import Result, Status

METHODS = ("scp", "slsqp")
METRIC_COLUMNS = (
    "path_length", "peak_acceleration", "sum_acceleration", "max_speed",
    "min_clearance_waypoints", "min_clearance_checked", "min_clearance_continuous",
)
KKT_COLUMNS = ("stationarity", "primal_feasibility", "dual_feasibility", "complementarity")


@dataclass
class Case:
    """One problem of a table: the parameter value, the guess and the problem."""

    value: Any
    problem: Problem
    guess: str = "sine"
    paper: dict[str, str] = field(default_factory=dict)


@dataclass
class TableSpec:
    """What a table varies and which columns its Markdown shows."""

    name: str
    title: str
    param: str
    preset: str
    cases: Callable[[], list[Case]]
    md_columns: tuple[str, ...]
    show_guess: bool = False


@dataclass
class Table:
    """A computed table: rows (dicts) plus the results behind them."""

    spec: TableSpec
    rows: list[dict]
    results: list[tuple[Case, str, Result]]

    def result(self, value: Any, method: str, guess: str = "sine") -> Result:
        """The result of one case and method."""
        for case, m, res in self.results:
            if case.value == value and m == method and case.guess == guess:
                return res
        raise KeyError(f"{self.spec.name}: no result for {self.spec.param}={value!r}, {method}, guess={guess}")

    def write(self, out: str) -> list[str]:
        """Write ``<name>.csv`` and ``<name>.md`` into ``out``; returns the paths."""
        os.makedirs(out, exist_ok=True)
        stem = os.path.join(out, self.spec.name)
        cols = self.columns()
        with open(stem + ".csv", "w", newline="", encoding="utf-8") as fh:
            w = csv.DictWriter(fh, fieldnames=cols, extrasaction="ignore")
            w.writeheader()
            for r in self.rows:
                w.writerow({c: _csv_cell(r.get(c)) for c in cols})
        with open(stem + ".md", "w", encoding="utf-8") as fh:
            fh.write(f"# {self.spec.title}\n\n")
            fh.write(f"Preset `{self.spec.preset}`. Cells of rows that did not converge hold their status.\n\n")
            fh.write(self.markdown())
        return [stem + ".csv", stem + ".md"]

    def columns(self) -> list[str]:
        seen: dict[str, None] = {}
        for r in self.rows:
            for c in r:
                seen.setdefault(c, None)
        return list(seen)

    def markdown(self, columns: tuple[str, ...] | None = None) -> str:
        """The table as GitHub Markdown (``columns`` default: the spec's)."""
        cols = list(columns or self.spec.md_columns)
        lines = ["| " + " | ".join(cols) + " |", "|" + "|".join("---" for _ in cols) + "|"]
        for r in self.rows:
            lines.append("| " + " | ".join(_md_cell(c, r.get(c)) for c in cols) + " |")
        return "\n".join(lines) + "\n"


def result_row(res: Result) -> dict[str, Any]:
    """Metric and KKT cells of one result (status word when not converged)."""
    ok = res.status == Status.CONVERGED
    st = res.status.value
    row: dict[str, Any] = {"status": st}
    for name in METRIC_COLUMNS:
        row[name] = res.metrics.get(name) if ok else st
    row["objective"] = res.objective if ok else st
    for name in KKT_COLUMNS:
        row[f"kkt_{name}"] = getattr(res.kkt, name) if (ok and res.kkt is not None) else st
    certified = "certificate" in res.info
    # how far the returned point is from feasible: evidence for the status, not a result
    row["max_violation"] = None if certified else (res.kkt_estimate.primal_feasibility if res.kkt_estimate else None)
    row["iterations"] = res.iterations
    row["solve_time_s"] = res.solve_time
    row["message"] = res.message
    return row


def build(ctx: Context, spec: TableSpec) -> Table:
    """Solve every case of ``spec`` with both methods and assemble the rows."""
    cases = spec.cases()
    ctx.expect(len(cases) * len(METHODS), spec.name)
    rows, results = [], []
    for case in cases:
        for method in METHODS:
            res = ctx.solve(case.problem, method, case.guess, table=spec.name, param=spec.param, value=case.value)
            row: dict[str, Any] = {"method": method, spec.param: case.value}
            if spec.show_guess:
                row["guess"] = case.guess
            row.update(result_row(res))
            for k, v in case.paper.items():
                row[f"paper_{k}"] = v
            rows.append(row)
            results.append((case, method, res))
    return Table(spec, rows, results)


# ---------------------------------------------------------------------- the four tables
def _t1_cases() -> list[Case]:
    return [Case(b, scenario("baseline", "table1", beta=b), paper=paper.TABLE1[b]) for b in paper.TABLE1]


def _t2_cases() -> list[Case]:
    return [Case(T, scenario("baseline", "tables2-5", steps=T), paper=paper.TABLE2[T]) for T in paper.TABLE2]


def _t3_cases() -> list[Case]:
    return [Case(name, scenario(name, "tables2-5"), guess=g, paper=paper.TABLE3[name])
            for name in paper.TABLE3 for g in ("sine", "straight")]  # the paper's four, not every named scenario


def _t4_cases() -> list[Case]:
    return [Case(v, scenario("baseline", "tables2-5", v_max=v), paper=paper.TABLE4[v]) for v in paper.TABLE4]


_COMMON_TAIL = ("kkt_stationarity", "iterations", "solve_time_s")
TABLE1 = TableSpec(
    "table1_beta", "Table 1 -- effect of beta (T=6, v_max=3)", "beta", "table1", _t1_cases,
    ("method", "beta", "status", "path_length", "paper_path_length", "peak_acceleration", "paper_peak_acceleration",
     "max_speed", "paper_max_speed", "min_clearance_continuous", "kkt_stationarity", "paper_kkt_residual",
     "iterations", "paper_iterations", "solve_time_s"),
)
TABLE2 = TableSpec(
    "table2_steps", "Table 2 -- effect of the number of steps T (beta=0.1, v_max=3)", "steps", "tables2-5", _t2_cases,
    ("method", "steps", "status", "path_length", "paper_path_length", "peak_acceleration", "paper_peak_acceleration",
     "max_speed", "paper_max_speed", "min_clearance_waypoints", "paper_min_clearance", "min_clearance_checked",
     "min_clearance_continuous", "max_violation") + _COMMON_TAIL,
)
TABLE3 = TableSpec(
    "table3_scenarios", "Section 5.3 -- four scenarios (T=6, beta=0.1, v_max=3), paper's sine guess and straight guess",
    "scenario", "tables2-5", _t3_cases,
    ("method", "scenario", "guess", "status", "path_length", "paper_path_length", "peak_acceleration", "max_speed",
     "min_clearance_checked", "min_clearance_continuous", "objective") + _COMMON_TAIL,
    show_guess=True,
)
TABLE4 = TableSpec(
    "table4_speed", "Table 4 -- effect of the speed limit v_max (T=6, beta=0.1)", "v_max", "tables2-5", _t4_cases,
    ("method", "v_max", "status", "path_length", "paper_path_length", "max_speed", "paper_max_speed",
     "min_clearance_waypoints", "min_clearance_checked", "paper_min_clearance", "max_violation") + _COMMON_TAIL,
)
SPECS = {s.name: s for s in (TABLE1, TABLE2, TABLE3, TABLE4)}


def table(ctx: Context, name: str) -> Table:
    """Build (or reuse from ``ctx.analysis``) the table called ``name``."""
    tables = ctx.analysis.setdefault("_tables", {})
    if name not in tables:
        tables[name] = build(ctx, SPECS[name])
    return tables[name]


# ---------------------------------------------------------------------- formatting
def _csv_cell(v: Any) -> Any:
    if v is None:
        return ""
    if isinstance(v, float):
        return repr(v)
    return v


def _md_cell(col: str, v: Any) -> str:
    if v is None:
        return ""
    if isinstance(v, str):
        return v
    if isinstance(v, bool):
        return str(v)
    if isinstance(v, int):
        return str(v)
    if col in ("beta", "v_max", "steps"):
        return f"{v:g}"
    if col.startswith("kkt_") or col == "max_violation":
        return f"{v:.1e}"
    if col == "solve_time_s":
        return f"{v:.3f}"
    if col == "objective":
        return f"{v:.6f}"
    return f"{v:.4f}"
