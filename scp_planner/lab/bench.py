"""Scaling benchmark: SCP (Clarabel, OSQP) vs SLSQP vs IPOPT on the same seeded scenes.

Every (T, obstacles, method) case runs in its own forked child process so that
its peak memory (``ru_maxrss`` of the child minus its resident size at the
start) and a time-out are per case.  Every method's answer goes through the
same independent check (:func:`scp_planner.verify.kkt.certify` with estimated
multipliers, ``active_tol`` = :data:`CHECK_ACTIVE_TOL`): a row *passes* when
the max violation is <= :data:`CHECK_FEAS` and the stationarity is <=
:data:`CHECK_STAT` x max(1, ||grad f||_inf).  Timings are wall times of the
whole call (model build included) measured side by side in one run; nothing
here asserts a timing.

Two wall times per case: ``wall_s`` is *cold* -- the first solve in a fresh
child process, model compile included (the child starts with an empty layout
cache, whatever the parent's warm-up compiled); ``warm_wall_s`` is a second
solve of the same problem in the same child, after the first (for SCP a
layout-cache hit, ``warm_cache_hit``), run only when the cold solve took at
most :data:`WARM_MAX_S` (and well inside the case's time-out).  Peak memory and the check are those of the cold solve.
"""

from __future__ import annotations

import csv
import json
import multiprocessing as mp
import os
import platform
import resource
import time
import traceback
import warnings
from dataclasses import dataclass
from typing import Any

import clarabel
import cvxpy
import numpy as np
import osqp
import scipy

from scp_planner.geometry.guesses import GUESSES
from scp_planner.lab.scenes import make_scene
from scp_planner.model.budget import check_slsqp_memory
from scp_planner.model.scenarios import scenario
from scp_planner.nlp.program import NLP
from scp_planner.reference import ipopt
from scp_planner.reference.ipopt import solve_ipopt
from scp_planner.reference.slsqp import solve_slsqp
from scp_planner.scp.layout import clear_layout_cache
from scp_planner.scp.restarts import RESTART_NOTES, solve_scp
from scp_planner.verify.kkt import certify
from scp_planner.verify.result import jsonable

FULL_STEPS = (6, 25, 100, 400, 1000)
FULL_OBSTACLES = (1, 10, 50)
QUICK_STEPS = (6, 25, 100)
QUICK_OBSTACLES = (1, 10)
METHODS = ("scp-clarabel", "scp-osqp", "slsqp", "ipopt")
CHECK_ACTIVE_TOL = 1e-5
CHECK_FEAS = 1e-8
CHECK_STAT = 1e-6
#: SLSQP's dense least-squares subproblem costs ~ m * n^2 per iteration; above this it is skipped
SLSQP_WORK_FULL = 2.0e9
SLSQP_WORK_QUICK = 1.0e7
#: a slow reference method that needed more than this many seconds (or timed out) at some T is
#: skipped at larger T for the same obstacle count (its time grows at least linearly in T)
GROWTH_SKIP_S = {True: 20.0, False: 25.0}
#: only the slow references are skipped that way; SCP and IPOPT always run (with the time-out)
GROWTH_SKIP_METHODS = ("slsqp", "scp-osqp")
#: --quick keeps to about 10 s: the slow methods only on the small sizes
QUICK_MAX_STEPS = {"scp-osqp": 25, "slsqp": 25}
#: the warm (second) solve runs only when the cold one took at most this many seconds
WARM_MAX_S = 10.0

FIELDS = [
    "steps", "obstacles", "method", "status", "check_pass", "objective", "obj_rel_vs_best", "iterations",
    "wall_s", "warm_wall_s", "warm_cache_hit", "build_s", "solver_s", "overhead_per_iter_ms", "other_s", "peak_rss_mb", "delta_rss_mb",
    "stationarity", "primal", "complementarity", "n_vars", "n_rows", "ratio_slsqp_over", "ratio_ipopt_over", "note",
]


@dataclass
class Case:
    steps: int
    obstacles: int
    method: str
    seed: int = 0
    guess: str = "sine"


def _rss_mb() -> float:
    try:
        with open("/proc/self/statm") as fh:
            return int(fh.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20
    except OSError:  # pragma: no cover - non-Linux
        return float("nan")


def _run_method(case: Case, timeout: float = float("inf")) -> dict:
    pb, _info = make_scene(case.steps, case.obstacles, case.seed)
    nlp = NLP(pb)
    clear_layout_cache()  # cold means cold: nothing compiled by the parent's warm-up is reused
    rss0 = _rss_mb()
    t0 = time.perf_counter()
    res = _run_method_on(pb, case.method, judged=True, guess=case.guess)
    wall = time.perf_counter() - t0
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    warm = warm_hit = None
    if wall <= WARM_MAX_S and 2.5 * wall < timeout:  # a second solve of the same problem in this process
        t1 = time.perf_counter()
        res2 = _run_method_on(pb, case.method, judged=True, guess=case.guess)
        warm = time.perf_counter() - t1
        warm_hit = res2.info.get("model_cache_hit")
    z = pb.pack(res.trajectory)
    rep = certify(nlp, z, active_tol=CHECK_ACTIVE_TOL)
    gscale = max(1.0, float(np.max(np.abs(nlp.gradient(z)))))
    passed = rep.primal_feasibility <= CHECK_FEAS and rep.stationarity <= CHECK_STAT * gscale
    info = res.info
    build = float(info.get("model_build_time_s", 0.0) or 0.0)
    solver_s = float(info.get("solver_time_s", 0.0) or 0.0)
    it = int(res.iterations)
    overhead = np.nan
    rounds = int(info.get("rounds_all_runs", it) or 0)  # the sums above cover every run of a restart chain
    if case.method.startswith("scp") and rounds:
        overhead = 1e3 * (float(info.get("cvxpy_wall_time_s", 0.0)) - solver_s) / rounds
    other = wall - build - solver_s - (0.0 if np.isnan(overhead) else overhead * rounds / 1e3)
    return {
        "steps": case.steps, "obstacles": case.obstacles, "method": case.method, "status": res.status.value,
        "check_pass": bool(passed), "objective": float(res.objective), "iterations": it, "wall_s": wall,
        "warm_wall_s": warm, "warm_cache_hit": warm_hit, "build_s": build, "solver_s": solver_s, "overhead_per_iter_ms": overhead, "other_s": other,
        "peak_rss_mb": peak, "delta_rss_mb": max(peak - rss0, 0.0), "stationarity": rep.stationarity,
        "primal": rep.primal_feasibility, "complementarity": rep.complementarity, "n_vars": nlp.n, "n_rows": nlp.m,
        "note": restart_note(info, rounds),
    }


def restart_note(info: dict, rounds: int) -> str:
    """Say when the returned run is a restart's: ``iter`` is that run's rounds, the times are every run's."""
    ran = [k for k in RESTART_NOTES if k in info]
    if not ran:
        return ""
    total = f", {rounds} rounds in all runs" if "rounds_all_runs" in info else ""
    return f"restarts ran ({', '.join(ran)}): iter is the returned run's{total}"


def _child(case: Case, conn, timeout: float = float("inf")) -> None:
    try:
        conn.send(_run_method(case, timeout))
    except Exception as exc:  # report, never hang the parent
        conn.send({"error": f"{type(exc).__name__}: {exc}", "trace": traceback.format_exc()})
    finally:
        conn.close()


def run_case(case: Case, timeout: float) -> dict:
    """Run one case in a forked child with a time-out; returns one row."""
    ctx = mp.get_context("fork")
    parent, child = ctx.Pipe(duplex=False)
    p = ctx.Process(target=_child, args=(case, child, timeout))
    p.start()
    child.close()
    row: dict[str, Any] | None = None
    if parent.poll(timeout):
        try:
            row = parent.recv()
        except EOFError:
            row = None
    if p.is_alive():
        p.kill()
    p.join()
    base = {"steps": case.steps, "obstacles": case.obstacles, "method": case.method, "check_pass": False}
    if row is None:
        if p.exitcode in (None, -9):
            return {**base, "status": "timeout", "timeout_s": float(timeout), "note": f"no answer within {timeout:.0f} s"}
        return {**base, "status": f"crashed (exit {p.exitcode})", "note": "child died"}
    if "error" in row:
        return {**base, "status": "error", "note": row["error"]}
    return row


def slsqp_work(steps: int, obstacles: int) -> float:
    pb, _ = make_scene(steps, obstacles)
    nlp = NLP(pb)
    return float(nlp.m) * nlp.n**2


def slsqp_refusal(steps: int, obstacles: int, memory_limit: float | None = None) -> str | None:
    """Why SLSQP's row is refused (its dense work arrays would exceed the memory budget), or ``None``."""
    pb, _ = make_scene(steps, obstacles)
    nlp = NLP(pb)
    try:
        check_slsqp_memory(pb, memory_limit, sizes=(nlp.n, int(nlp.A_eq.shape[0]), nlp.m))
    except ValueError as exc:
        return f"refused: {str(exc).removeprefix('memory_limit: ')}"
    return None


def run(steps=FULL_STEPS, obstacles=FULL_OBSTACLES, methods=METHODS, *, quick: bool = False, timeout: float = 900.0,
        slsqp_max_work: float | None = None, seed: int = 0, guess: str = "sine", progress=print,
        memory_limit: float | None = None) -> list[dict]:
    """Run the grid; returns the rows (with ratios filled in).  Every method starts from the same
    named ``guess`` (default the paper's sine; ``'shortest'``: the shortest collision-free path).  An SLSQP
    row whose memory estimate exceeds the budget (``memory_limit`` bytes, default half the available memory)
    is reported with status ``refused`` and the estimate, not run."""
    if guess not in GUESSES:
        raise ValueError(f"guess: unknown name {guess!r} (choose from {', '.join(GUESSES)})")
    limit = slsqp_max_work if slsqp_max_work is not None else (SLSQP_WORK_QUICK if quick else SLSQP_WORK_FULL)
    warm_up(methods)
    rows = []
    slow: dict[tuple[str, int], str] = {}
    for T in sorted(steps):
        for n in obstacles:
            for meth in methods:
                base = {"steps": T, "obstacles": n, "method": meth, "check_pass": False}
                if quick and T > QUICK_MAX_STEPS.get(meth, T):
                    note = f"skipped in --quick above T={QUICK_MAX_STEPS[meth]} (run the full benchmark)"
                    rows.append({**base, "status": "skipped", "note": note})
                    progress(f"T={T:5d} obstacles={n:3d} {meth:13s} {note}")
                    continue
                if (meth, n) in slow:
                    rows.append({**base, "status": "skipped", "note": slow[(meth, n)]})
                    progress(f"T={T:5d} obstacles={n:3d} {meth:13s} {slow[(meth, n)]}")
                    continue
                if meth == "ipopt" and not ipopt.available():
                    rows.append({**base, "status": "skipped", "note": "casadi not installed (pip install .[bench])"})
                    progress(f"T={T:5d} obstacles={n:3d} {meth:13s} skipped (casadi not installed)")
                    continue
                if meth == "slsqp":
                    note = slsqp_refusal(T, n, memory_limit)
                    if note is not None:
                        rows.append({**base, "status": "refused", "note": note})
                        progress(f"T={T:5d} obstacles={n:3d} {meth:13s} {note}")
                        continue
                    w = slsqp_work(T, n)
                    if w > limit:
                        note = (f"skipped: dense SLSQP work m*n^2 = {w:.1e} > {limit:.1e} per iteration "
                                f"(~cubic; would take minutes or more)")
                        rows.append({**base, "status": "skipped", "note": note})
                        progress(f"T={T:5d} obstacles={n:3d} {meth:13s} {note}")
                        continue
                row = run_case(Case(T, n, meth, seed, guess), timeout)
                rows.append(row)
                wall = row.get("wall_s")
                if meth in GROWTH_SKIP_METHODS and (row["status"] == "timeout"
                                                    or (wall is not None and wall > GROWTH_SKIP_S[quick])):
                    took = "timed out" if wall is None else f"took {wall:.0f} s"
                    slow[(meth, n)] = f"skipped: {took} at T={T} (time grows with T; would take minutes or more)"
                progress(_progress_line(row))
    add_ratios(rows)
    return rows


def warm_up(methods) -> None:
    """Import and run every method once on a tiny problem in the parent, so forked
    children measure solves, not first-time imports (CVXPY loads solver modules lazily)."""
    pb = scenario("baseline", "table1", steps=4, v_max=4.0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for meth in methods:
            try:
                _run_method_on(pb, meth)
            except Exception:  # noqa: BLE001 - a failing warm-up only costs time in the child
                pass


def _run_method_on(pb, method: str, judged: bool = False, guess: str = "sine"):
    """Run one method from the named ``guess``.  With ``judged`` the reference methods judge their own status at the
    benchmark's tolerances (SLSQP's default ``kkt_tol`` is 1e-5, looser than the check), so
    that a ``converged`` row always passes the common check; timings are unaffected."""
    ref_tols = {"feas_tol": CHECK_FEAS, "kkt_tol": CHECK_STAT} if judged else {}
    if method == "scp-clarabel":
        return solve_scp(pb, solver="CLARABEL", guess=guess)
    if method == "scp-osqp":
        return solve_scp(pb, solver="OSQP", guess=guess)
    if method == "slsqp":
        return solve_slsqp(pb, guess=guess, **ref_tols)
    if method == "ipopt":
        return solve_ipopt(pb, guess=guess, **ref_tols)
    raise ValueError(f"method: unknown {method!r}")


def _progress_line(r: dict) -> str:
    if "wall_s" not in r:
        return f"T={r['steps']:5d} obstacles={r['obstacles']:3d} {r['method']:13s} {r['status']} {r.get('note', '')}"
    return (f"T={r['steps']:5d} obstacles={r['obstacles']:3d} {r['method']:13s} {r['status']:14s} "
            f"check={'pass' if r['check_pass'] else 'FAIL'} obj={r['objective']:.10g} it={r['iterations']:4d} "
            f"wall={r['wall_s']:.3f}s warm={_fmt(r.get('warm_wall_s'), '.3f')}s solver={r['solver_s']:.3f}s peak={r['peak_rss_mb']:.0f}MB")


def add_ratios(rows: list[dict]) -> None:
    """Fill ``obj_rel_vs_best`` and the time ratios ``other_wall / this_wall``."""
    by_case: dict[tuple, dict[str, dict]] = {}
    for r in rows:
        by_case.setdefault((r["steps"], r["obstacles"]), {})[r["method"]] = r
    for group in by_case.values():
        good = [r["objective"] for r in group.values() if r.get("check_pass")]
        best = min(good) if good else None
        for r in group.values():
            if "wall_s" not in r:
                continue
            r["obj_rel_vs_best"] = (r["objective"] - best) / max(abs(best), 1e-300) if best is not None else np.nan
            for ref, key in (("slsqp", "ratio_slsqp_over"), ("ipopt", "ratio_ipopt_over")):
                o = group.get(ref)
                r[key] = o["wall_s"] / r["wall_s"] if o is not None and "wall_s" in o else np.nan


def machine() -> dict:
    cpu = platform.processor() or ""
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:  # pragma: no cover
        pass
    mem = float("nan")
    try:
        with open("/proc/meminfo") as fh:
            mem = int(fh.readline().split()[1]) / 2**20
    except OSError:  # pragma: no cover
        pass
    versions = {"python": platform.python_version(), "numpy": np.__version__, "scipy": scipy.__version__,
                "cvxpy": cvxpy.__version__, "clarabel": clarabel.__version__, "osqp": osqp.__version__}
    try:
        import casadi as ca  # optional (the bench extra)

        versions["casadi"] = ca.__version__
    except ImportError:  # pragma: no cover
        pass
    return {"cpu": cpu, "cores": os.cpu_count(), "memory_gb": round(mem, 1), "platform": platform.platform(),
            "versions": versions}


def _fmt(v: Any, spec: str = ".3g") -> str:
    if v is None or (isinstance(v, float) and not np.isfinite(v)):
        return ""
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        return format(v, spec)
    return str(v)


def to_markdown(rows: list[dict]) -> str:
    cols = [("T", "steps", "d"), ("obst", "obstacles", "d"), ("method", "method", "s"), ("status", "status", "s"),
            ("KKT check", "check_pass", ""), ("objective", "objective", ".10g"), ("rel. to best", "obj_rel_vs_best", ".1e"),
            ("iter", "iterations", "d"), ("wall s", "wall_s", ".3g"), ("warm wall s", "warm_wall_s", ".3g"),
            ("warm cache hit", "warm_cache_hit", ""), ("build s", "build_s", ".3g"),
            ("solver s", "solver_s", ".3g"), ("overhead ms/iter", "overhead_per_iter_ms", ".3g"),
            ("peak MB", "peak_rss_mb", ".0f"), ("+MB", "delta_rss_mb", ".0f"),
            ("SLSQP/this", "ratio_slsqp_over", ".3g"), ("IPOPT/this", "ratio_ipopt_over", ".3g"),
            ("stationarity", "stationarity", ".1e"), ("note", "note", "s")]
    out = ["| " + " | ".join(c[0] for c in cols) + " |", "|" + "---|" * len(cols)]
    for r in rows:
        cells = []
        for _, key, spec in cols:
            v = r.get(key)
            if isinstance(v, (int, np.integer)) and not isinstance(v, bool):
                cells.append(str(int(v)))
            else:
                cells.append(_fmt(v, spec or ".3g"))
        out.append("| " + " | ".join(cells) + " |")
    return "\n".join(out)


def write(rows: list[dict], out_dir: str, *, config: dict) -> dict[str, str]:
    """Write ``scaling.csv``, ``scaling.md``, ``scaling.json`` and the figure into ``out_dir``."""
    os.makedirs(out_dir, exist_ok=True)
    paths = {k: os.path.join(out_dir, f"scaling.{k}") for k in ("csv", "md", "json", "png", "svg")}
    with open(paths["csv"], "w", newline="", encoding="utf-8") as fh:
        w = csv.DictWriter(fh, fieldnames=FIELDS, extrasaction="ignore")
        w.writeheader()
        for r in rows:
            w.writerow({k: r.get(k, "") for k in FIELDS})
    mach = machine()
    with open(paths["md"], "w", encoding="utf-8") as fh:
        fh.write(f"Machine: {mach['cpu']}, {mach['cores']} cores, {mach['memory_gb']} GB; "
                 f"{', '.join(f'{k} {v}' for k, v in mach['versions'].items())}\n\n")
        fh.write(f"Start: every method from the {config.get('guess', 'sine')!r} guess.\n\n")
        fh.write(to_markdown(rows) + "\n")
    with open(paths["json"], "w", encoding="utf-8") as fh:
        json.dump(jsonable({"config": config, "machine": mach, "rows": rows}), fh, indent=1)
    figure(rows, paths["png"], paths["svg"])
    return paths


def figure(rows: list[dict], png: str, svg: str | None = None) -> None:
    """Log-log wall time vs T, one panel per obstacle count, one line per method."""
    import matplotlib  # heavy: only when a figure is drawn

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.lines import Line2D

    obst = sorted({r["obstacles"] for r in rows})
    fig, axes = plt.subplots(1, len(obst), figsize=(4.2 * len(obst), 3.6), squeeze=False, sharey=True)

    marks = {"scp-clarabel": "o-", "scp-osqp": "s--", "slsqp": "^-", "ipopt": "d-."}
    # one colour per method in every panel (a method missing from a panel must not shift the others)
    colors = {m: f"C{k}" for k, m in enumerate(METHODS)}
    shown = set()
    for ax, n in zip(axes[0], obst):
        for meth in METHODS:
            style, color = marks.get(meth, "o-"), colors[meth]
            pts = sorted((r["steps"], r["wall_s"], r["check_pass"]) for r in rows
                         if r["obstacles"] == n and r["method"] == meth and "wall_s" in r)
            # a time-out has no wall time: an open marker at the time-out, so the case is not silently missing
            outs = sorted((r["steps"], r["timeout_s"]) for r in rows
                          if r["obstacles"] == n and r["method"] == meth and r.get("status") == "timeout" and r.get("timeout_s"))
            if pts:
                T, t, ok = zip(*pts)
                ax.loglog(T, t, style, color=color)
                bad = [(a, b) for a, b, c in pts if not c]
                if bad:
                    ax.loglog(*zip(*bad), "x", color=color, ms=10)
            if outs:
                ax.loglog(*zip(*outs), style[0], mfc="none", color=color, ms=9)
                for T_, t_ in outs:
                    ax.annotate("time-out", (T_, t_), textcoords="offset points", xytext=(4, 4), fontsize=7, color=color)
            if pts or outs:
                shown.add(meth)
        ax.set_title(f"{n} obstacle{'s' if n > 1 else ''}")
        ax.set_xlabel("steps T")
        ax.grid(True, which="both", alpha=0.3)
    axes[0][0].set_ylabel("wall time [s]")
    handles = [Line2D([], [], ls=marks[m][1:], marker=marks[m][0], color=colors[m], label=m) for m in METHODS if m in shown]
    handles += [Line2D([], [], ls="none", marker="x", color="k", ms=8, label="failed KKT check"),
                Line2D([], [], ls="none", marker="o", mfc="none", color="k", ms=8, label="time-out (at the limit)")]
    axes[0][-1].legend(handles=handles, fontsize=7)
    for ax in axes[0]:
        lo, hi = ax.get_ylim()
        ax.set_ylim(lo, hi * 3.0)  # room for the time-out labels
    fig.tight_layout()
    fig.savefig(png, dpi=130)
    if svg:
        fig.savefig(svg)
    plt.close(fig)


def failed_targets(lines: list[str]) -> list[str]:
    """The lines of :func:`targets` whose target does not hold (``[FAILS]``; ``n/a`` is not a failure)."""
    return [ln for ln in lines if ln.startswith("[FAILS]")]


def targets(rows: list[dict]) -> list[str]:
    """The issue's targets, each with the measured numbers and whether it holds."""
    idx = {(r["steps"], r["obstacles"], r["method"]): r for r in rows}

    def get(T, n, m):
        r = idx.get((T, n, m))
        return r if r is not None and "wall_s" in r else None

    out = []

    def line(name, ok, detail):
        out.append(f"[{'holds' if ok else 'FAILS' if ok is False else 'n/a  '}] {name}: {detail}")

    s, q = get(6, 1, "scp-clarabel"), get(6, 1, "slsqp")
    line("T=6 SCP wall <= SLSQP (cold: first solve in a fresh process, compile included)",
         (s["wall_s"] <= q["wall_s"]) if s and q else None,
         f"SCP {s['wall_s'] * 1e3:.1f} ms (build {s['build_s'] * 1e3:.1f} ms) vs SLSQP {q['wall_s'] * 1e3:.1f} ms"
         if s and q else "not measured")
    sw, qw = (s or {}).get("warm_wall_s"), (q or {}).get("warm_wall_s")
    line("T=6 SCP wall <= SLSQP (warm: second solve of the same problem, compiled layout reused)",
         (sw <= qw) if sw is not None and qw is not None else None,
         f"SCP {sw * 1e3:.1f} ms (cache hit: {_fmt(s.get('warm_cache_hit'))}) vs SLSQP {qw * 1e3:.1f} ms"
         if sw is not None and qw is not None else "not measured")
    s, q = get(100, 1, "scp-clarabel"), get(100, 1, "slsqp")
    line("T=100 1 obstacle SCP >= 10x faster than SLSQP", (q["wall_s"] / s["wall_s"] >= 10) if s and q else None,
         f"{q['wall_s'] / s['wall_s']:.1f}x" if s and q else "not measured")
    s, q, ip = get(400, 1, "scp-clarabel"), get(400, 1, "slsqp"), get(400, 1, "ipopt")
    line("T=400 SCP >= 300x faster than SLSQP", (q["wall_s"] / s["wall_s"] >= 300) if s and q else None,
         f"{q['wall_s'] / s['wall_s']:.1f}x" if s and q else "not measured")
    line("T=400 SCP >= 2.5x faster than IPOPT", (ip["wall_s"] / s["wall_s"] >= 2.5) if s and ip else None,
         f"{ip['wall_s'] / s['wall_s']:.2f}x" if s and ip else "not measured")
    its = [(T, r["iterations"], r["status"]) for (T, n, m), r in idx.items() if n == 10 and m == "scp-clarabel" and "wall_s" in r]
    if its:
        line("10 obstacles: SCP <= 15 iterations at every T", all(i <= 15 for _, i, _ in its),
             ", ".join(f"T={T}: {i} ({st})" for T, i, st in sorted(its)))
    for T in (100, 400):
        s, ip = get(T, 10, "scp-clarabel"), get(T, 10, "ipopt")
        if s and ip:
            line(f"T={T} 10 obstacles SCP >= 2x faster than IPOPT", ip["wall_s"] / s["wall_s"] >= 2,
                 f"{ip['wall_s'] / s['wall_s']:.2f}x (SCP {s['wall_s']:.2f} s {s['status']}, IPOPT {ip['wall_s']:.2f} s)")
    for (T, n, m), r in sorted(idx.items()):
        if m == "scp-clarabel" and T >= 100 and "wall_s" in r and r["solver_s"] > 0:
            line(f"T={T} {n} obst: SCP wall <= 1.3x solver time", r["wall_s"] <= 1.3 * r["solver_s"],
                 f"{r['wall_s'] / r['solver_s']:.2f}x (wall {r['wall_s']:.3f} s, solver {r['solver_s']:.3f} s)")
    s = get(400, 10, "scp-clarabel")
    if s:
        line("T=400 10 obstacles: model build <= 1 s", s["build_s"] <= 1.0, f"{s['build_s']:.3f} s")
        line("T=400 10 obstacles: peak memory <= 1 GB", s["peak_rss_mb"] <= 1024, f"{s['peak_rss_mb']:.0f} MB peak RSS")
    s, ip = get(1000, 50, "scp-clarabel"), get(1000, 50, "ipopt")
    if s:
        line("T=1000 50 obstacles solves to the KKT tolerance", s["check_pass"] and s["status"] == "converged",
             f"{s['status']}, stationarity {s['stationarity']:.1e}, violation {s['primal']:.1e}")
        if ip:
            line("T=1000 50 obstacles faster than IPOPT", s["wall_s"] < ip["wall_s"],
                 f"SCP {s['wall_s']:.1f} s vs IPOPT {ip['wall_s']:.1f} s")
            line("T=1000 50 obstacles within 10x IPOPT's memory", s["peak_rss_mb"] <= 10 * ip["peak_rss_mb"],
                 f"SCP {s['peak_rss_mb']:.0f} MB vs IPOPT {ip['peak_rss_mb']:.0f} MB")
    return out
