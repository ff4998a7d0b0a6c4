"""The reproduction's stages, each ``run(ctx, out) -> list of written paths``.

The thin scripts in ``experiments/`` call these; ``scp-planner reproduce`` runs
the scripts in :data:`ORDER` in one process so each solve happens once.
"""

from __future__ import annotations

import os
from collections.abc import Callable

from scp_planner.reproduce import figures
from scp_planner.reproduce.context import Context
from scp_planner.reproduce.findings import ensure_analysis
from scp_planner.reproduce.future_work import future_work_figures
from scp_planner.reproduce.report import render
from scp_planner.reproduce.tables import table

ORDER = ("table1_beta", "table2_steps", "table3_scenarios", "table4_speed", "figures", "future_work", "report")


def _table_stage(name: str) -> Callable[[Context, str], list[str]]:
    def run(ctx: Context, out: str) -> list[str]:
        return table(ctx, name).write(out)

    run.__name__ = f"run_{name}"
    run.__doc__ = f"Solve and write ``{name}.csv`` and ``{name}.md``."
    return run


run_table1_beta = _table_stage("table1_beta")
run_table2_steps = _table_stage("table2_steps")
run_table3_scenarios = _table_stage("table3_scenarios")
run_table4_speed = _table_stage("table4_speed")


def run_figures(ctx: Context, out: str) -> list[str]:
    """Draw the five figures (PNG + SVG)."""
    ensure_analysis(ctx)
    t = {n: table(ctx, n) for n in ("table1_beta", "table2_steps", "table3_scenarios", "table4_speed")}
    paths: list[str] = []
    paths += figures.fig1_trajectories_beta(ctx, t["table1_beta"], out)
    paths += figures.fig2_metrics_beta(ctx, t["table1_beta"], out)
    paths += figures.fig3_steps(ctx, t["table2_steps"], out)
    paths += figures.fig4_scenarios(ctx, t["table3_scenarios"], out)
    paths += figures.fig5_speed(ctx, t["table4_speed"], out)
    return paths


def run_future_work(ctx: Context, out: str) -> list[str]:
    """The paper's Section 7.2: a moving obstacle (fig6) and three robots planned together (fig7)."""
    done = future_work_figures(out, animations=True)
    ctx.analysis["future_work"] = {k: v for k, v in done.items() if k != "files"}
    return list(done["files"])


def run_report(ctx: Context, out: str) -> list[str]:
    """Write ``REPORT.md`` from the numbers computed in this run."""
    ensure_analysis(ctx)
    os.makedirs(out, exist_ok=True)
    path = os.path.join(out, "REPORT.md")
    with open(path, "w", encoding="utf-8") as fh:
        fh.write(render(ctx))
    return [path]


STAGES: dict[str, Callable[[Context, str], list[str]]] = {
    "table1_beta": run_table1_beta,
    "table2_steps": run_table2_steps,
    "table3_scenarios": run_table3_scenarios,
    "table4_speed": run_table4_speed,
    "figures": run_figures,
    "future_work": run_future_work,
    "report": run_report,
}
