"""The run's numbers beyond the four tables, computed once into ``ctx.analysis``.

REPORT.md and the figures read them; :func:`ensure_analysis` is the only writer.
"""

from __future__ import annotations

import math
from typing import Any

from scp_planner.model.scenarios import PRESETS, SCENARIOS, scenario
from scp_planner.reproduce import analysis, paper
from scp_planner.reproduce.context import Context
from scp_planner.reproduce.tables import SPECS, table
from scp_planner.verify.result import Status


def ensure_analysis(ctx: Context) -> dict[str, Any]:
    """Compute (once) every number the report and figures need beyond the tables."""
    A = ctx.analysis
    if A.get("_done"):
        return A
    for name in SPECS:
        table(ctx, name)
    t1 = table(ctx, "table1_beta")
    A["tangent_arc"] = tangent_arc()
    A["formulations"] = analysis.formulations(ctx)
    A["equal_cost_family"] = {}
    for case, m, res in t1.results:
        if m == "scp" and res.status == Status.CONVERGED:
            A["equal_cost_family"][str(case.value)] = analysis.equal_cost_family(case.problem, res.trajectory)
    A["min_v_max"] = {p: analysis.min_feasible_v_max(ctx, p) for p in PRESETS}
    # the published script's SLSQP setup (finite differences, squared rows): section 4 shows Table 1's
    # iteration counts come from that setup, not from the problem
    A["published_slsqp"] = {str(case.value): analysis.published_style_slsqp(case.problem)
                            for case, m, _ in t1.results if m == "scp"}
    A["accel_drop"] = accel_drops(ctx)
    A["paper_claims"] = paper.CLAIMS
    A["_done"] = True
    return A


def tangent_arc() -> dict[str, float]:
    """The shortest collision-free path of the baseline, for the nominal and the inflated radius."""
    base = SCENARIOS["baseline"]
    (c, r), = base["obstacles"]
    margin = PRESETS["tables2-5"]["collision"].margin
    return {
        "radius": r, "length": analysis.tangent_arc_length(base["start"], base["goal"], c, r),
        "radius_with_margin": r + margin,
        "length_with_margin": analysis.tangent_arc_length(base["start"], base["goal"], c, r + margin),
        "straight": math.dist(base["start"], base["goal"]),
    }


def accel_drops(ctx: Context) -> dict[str, dict]:
    """The 36% claim (beta 0.01 vs 1.0, T=6) under both presets that matter, with both methods."""
    drops = {}
    ctx.expect(8, "acceleration drop")
    for preset in ("table1", "tables2-5"):
        for method in ("scp", "slsqp"):
            lo = ctx.solve(scenario("baseline", preset, beta=0.01), method, table="accel_drop", value=0.01)
            hi = ctx.solve(scenario("baseline", preset, beta=1.0), method, table="accel_drop", value=1.0)
            ok = lo.status == Status.CONVERGED and hi.status == Status.CONVERGED
            drops[f"{preset}/{method}"] = {
                "converged": ok,
                "peak": [lo.metrics["peak_acceleration"], hi.metrics["peak_acceleration"]],
                "sum": [lo.metrics["sum_acceleration"], hi.metrics["sum_acceleration"]],
                "path": [lo.metrics["path_length"], hi.metrics["path_length"]],
                "peak_drop_percent": analysis.percent_drop(lo.metrics["peak_acceleration"], hi.metrics["peak_acceleration"]),
                "sum_drop_percent": analysis.percent_drop(lo.metrics["sum_acceleration"], hi.metrics["sum_acceleration"]),
                "path_increase_percent": -analysis.percent_drop(lo.metrics["path_length"], hi.metrics["path_length"]),
            }
    return drops
