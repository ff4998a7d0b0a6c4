"""Random-scene benchmark of the global search (used by ``experiments/global_benchmark.py``
and, on a small seeded subset, by the test suite).

Per scene: the sine-guess SCP (the paper's method), the global search, and a
multistart SLSQP reference (``starts`` guesses: sine, straight, and random smooth
perturbations of the straight line).  Everything is compared on ``converged``
results only (certified by the package's independent KKT check).
"""

from __future__ import annotations

import json
import math
import time
from typing import Any

import numpy as np

from scp_planner import api
from scp_planner.geometry.guesses import sine_guess, straight_guess
from scp_planner.model.problem import Collision, Obstacle, Problem


def random_scene(rng: np.random.Generator, steps: tuple[int, int] = (8, 30), obstacles: tuple[int, int] = (2, 8)) -> Problem:
    """A random scene: 2-8 static circles along the start-goal corridor, T in 8..30,
    a random collision mode (sampled k=1..4 / waypoints / continuous), margin 0-0.1,
    beta log-uniform in [0.01, 1], v_max 1.3-2.2 times the straight-line step."""
    dist = rng.uniform(8.0, 14.0)
    phi = rng.uniform(0.0, 2 * math.pi)
    start = np.zeros(2)
    goal = dist * np.array([math.cos(phi), math.sin(phi)])
    u = (goal - start) / dist
    nrm = np.array([-u[1], u[0]])
    n = int(rng.integers(obstacles[0], obstacles[1] + 1))
    T = int(rng.integers(steps[0], steps[1] + 1))
    mode = str(rng.choice(["sampled", "sampled", "waypoints", "continuous"]))
    k = int(rng.integers(1, 5)) if mode == "sampled" else 0
    margin = float(rng.choice([0.0, 0.05, 0.1]))
    obs: list[Obstacle] = []
    while len(obs) < n:
        c = start + rng.uniform(0.12, 0.88) * dist * u + rng.normal(0.0, 1.8) * nrm
        r = float(rng.uniform(0.4, 1.6))
        R = r + margin + 0.3
        if np.hypot(*(c - start)) > R and np.hypot(*(c - goal)) > R:
            obs.append(Obstacle(center=(float(c[0]), float(c[1])), radius=r))
    return Problem(start=tuple(start), goal=(float(goal[0]), float(goal[1])), steps=T,
                   beta=float(10 ** rng.uniform(-2, 0)), v_max=float(rng.uniform(1.3, 2.2) * dist / T),
                   obstacles=tuple(obs), collision=Collision(mode=mode, points_per_segment=k, margin=margin))


def multistart_guesses(problem: Problem, starts: int, rng: np.random.Generator) -> list[np.ndarray]:
    """``starts`` initial guesses: sine, straight, then random smooth perturbations."""
    out = [sine_guess(problem), straight_guess(problem)]
    a, b = np.asarray(problem.start), np.asarray(problem.goal)
    dist = float(np.hypot(*(b - a)))
    nrm = np.array([-(b - a)[1], (b - a)[0]]) / max(dist, 1e-12)
    s = np.linspace(0.0, 1.0, problem.steps + 1)
    while len(out) < starts:
        P = straight_guess(problem)
        off = sum(rng.normal(0.0, 0.3 * dist / m) * np.sin(m * np.pi * s) for m in (1, 2, 3))
        P = P + off[:, None] * nrm[None]
        out.append(P)
    return out[:starts]


def run_scene(problem: Problem, *, starts: int = 50, seed: int = 0, global_options: dict | None = None) -> dict[str, Any]:
    """Run the three methods on one scene and return a JSON-ready record."""
    rec: dict[str, Any] = {"problem": problem.to_dict()}
    t = time.perf_counter()
    r_sine = api.solve(problem, method="scp")
    rec["sine_scp"] = {"status": r_sine.status.value, "objective": r_sine.objective, "time_s": time.perf_counter() - t}
    t = time.perf_counter()
    r_glob = api.solve(problem, method="scp", global_search=True, **(global_options or {}))
    rec["global"] = {
        "status": r_glob.status.value, "objective": r_glob.objective, "time_s": time.perf_counter() - t,
        "lower_bound": r_glob.info.get("lower_bound"), "gap": r_glob.info.get("gap"),
        "homotopy_class": r_glob.info.get("homotopy_class"),
        "local_solves": (r_glob.info.get("search") or {}).get("local_solves"),
        "certificate": r_glob.info.get("certificate"),
    }
    rng = np.random.default_rng(seed)
    t = time.perf_counter()
    objs, n_conv = [], 0
    for P in multistart_guesses(problem, starts, rng):
        r = api.solve(problem, method="slsqp", guess=P, maxiter=300)
        if r.status.value == "converged":
            n_conv += 1
            objs.append(r.objective)
    rec["slsqp_multistart"] = {"best": min(objs) if objs else None, "converged": n_conv, "starts": starts,
                               "time_s": time.perf_counter() - t}
    conv = [x for x in (rec["sine_scp"]["objective"] if rec["sine_scp"]["status"] == "converged" else None,
                        rec["global"]["objective"] if rec["global"]["status"] == "converged" else None,
                        rec["slsqp_multistart"]["best"]) if x is not None]
    rec["best_known"] = min(conv) if conv else None
    lb = rec["global"]["lower_bound"]
    rec["lower_bound_ok"] = bool(lb is None or rec["best_known"] is None or lb <= rec["best_known"] * (1 + 1e-12))
    g, ref = rec["global"], rec["slsqp_multistart"]["best"]
    if g["status"] == "converged" and ref is not None:
        rec["global_vs_slsqp"] = (g["objective"] - ref) / abs(ref)
    else:
        rec["global_vs_slsqp"] = None
    if g["status"] == "converged" and rec["sine_scp"]["status"] == "converged":
        rec["global_vs_sine"] = (g["objective"] - rec["sine_scp"]["objective"]) / abs(rec["sine_scp"]["objective"])
    else:
        rec["global_vs_sine"] = None
    return rec


def load_records(paths: list[str]) -> dict[int, dict]:
    """The benchmark's JSON-lines records by scene number (the first record of each scene wins)."""
    out: dict[int, dict] = {}
    for p in paths:
        with open(p, encoding="utf-8") as fh:
            for line in fh:
                if line.strip():
                    rec = json.loads(line)
                    out.setdefault(rec["scene"], rec)
    return out


def summarize(records: list[dict], rel_tol: float = 1e-6) -> dict[str, Any]:
    """Counts and medians over scene records."""
    n = len(records)
    g_conv = [r for r in records if r["global"]["status"] == "converged"]
    cert = [r for r in records if r["global"].get("certificate")]
    vs_ref = [r["global_vs_slsqp"] for r in records if r["global_vs_slsqp"] is not None]
    worse = [r for r in records if r["global_vs_slsqp"] is not None and r["global_vs_slsqp"] > rel_tol]
    ref_only = [r for r in records if r["global"]["status"] != "converged" and r["slsqp_multistart"]["best"] is not None]
    vs_sine = [r["global_vs_sine"] for r in records if r["global_vs_sine"] is not None]
    beats = [v for v in vs_sine if v < -rel_tol]
    gaps = [r["global"]["gap"] for r in g_conv if r["global"]["gap"] is not None]
    sine_fail_global_ok = [r for r in g_conv if r["sine_scp"]["status"] != "converged"]
    return {
        "scenes": n,
        "global_converged": len(g_conv),
        "global_certified_infeasible": len(cert),
        "global_worse_than_slsqp_multistart": len(worse),
        "slsqp_converged_but_global_not": len(ref_only),
        "global_vs_slsqp_rel_median": float(np.median(vs_ref)) if vs_ref else None,
        "global_vs_slsqp_rel_min": float(np.min(vs_ref)) if vs_ref else None,
        "global_beats_sine_scp": len(beats),
        "compared_with_sine": len(vs_sine),
        "improvement_over_sine_median_when_better": float(-np.median(beats)) if beats else None,
        "improvement_over_sine_max": float(-np.min(beats)) if beats else None,
        "sine_not_converged_global_converged": len(sine_fail_global_ok),
        "lower_bound_violations": sum(1 for r in records if not r["lower_bound_ok"]),
        "gap_median": float(np.median(gaps)) if gaps else None,
        "gap_p90": float(np.quantile(gaps, 0.9)) if gaps else None,
        "global_time_median_s": float(np.median([r["global"]["time_s"] for r in records])) if n else None,
        "global_time_max_s": float(np.max([r["global"]["time_s"] for r in records])) if n else None,
        "sine_time_median_s": float(np.median([r["sine_scp"]["time_s"] for r in records])) if n else None,
        "slsqp_multistart_time_median_s": float(np.median([r["slsqp_multistart"]["time_s"] for r in records])) if n else None,
    }


__all__ = ["random_scene", "multistart_guesses", "run_scene", "summarize"]
