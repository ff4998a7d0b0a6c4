"""Re-run only the global search on the seeded benchmark scenes and compare it with the
recorded 50-start multistart SLSQP reference and sine-guess SCP (no SLSQP re-run).

    PYTHONPATH=. python experiments/global_recheck.py --out results/global_recheck [--baseline OLD.jsonl]

Streams one record per scene to ``<out>.jsonl`` and prints a summary: scenes where global is
worse than the reference (rel. tol 1e-6), how often and by how much it beats the sine guess,
gap median, time per scene (median / max) and, with ``--baseline``, scenes that got worse than
a previous run of this script.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

import numpy as np

from scp_planner.api import solve
from scp_planner.lab.global_bench import load_records, random_scene

DATA = os.path.join(os.path.dirname(os.path.abspath(__file__)), "data", "global_benchmark")
REFERENCE = ["multistart_slsqp_50_starts.jsonl", "global_and_multistart_slsqp_50_starts_scenes_118-199.jsonl"]
SINE = "global_vs_sine_200_scenes.jsonl"


def _load(name: str) -> dict[int, dict]:
    return load_records([os.path.join(DATA, name)])


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=" ".join(__doc__.split("\n\n")[0].split()))
    ap.add_argument("--first", type=int, default=0)
    ap.add_argument("--scenes", type=int, default=200)
    ap.add_argument("--out", default="results/global_recheck")
    ap.add_argument("--baseline", default=None, help="a previous <out>.jsonl of this script")
    a = ap.parse_args(argv)
    ref: dict[int, dict] = {}
    for name in REFERENCE:
        for s, r in _load(name).items():
            if r["slsqp_multistart"]["starts"] >= 50:
                ref.setdefault(s, r)
    sine = _load(SINE)
    os.makedirs(os.path.dirname(a.out) or ".", exist_ok=True)
    recs = []
    with open(a.out + ".jsonl", "w", encoding="utf-8") as jl:
        for i in range(a.first, a.first + a.scenes):
            pb = random_scene(np.random.default_rng([0, i]))
            assert ref[i]["problem"] == pb.to_dict(), f"scene {i}: recorded problem differs"
            t = time.perf_counter()
            r = solve(pb, method="scp", global_search=True)
            dt = time.perf_counter() - t
            best = ref[i]["slsqp_multistart"]["best"]
            sn = sine[i]["sine_scp"]
            rec = {"scene": i, "status": r.status.value, "objective": r.objective, "time_s": dt,
                   "gap": r.info.get("gap"), "homotopy_class": r.info.get("homotopy_class"),
                   "local_solves": (r.info.get("search") or {}).get("local_solves"), "slsqp_best": best,
                   "sine_status": sn["status"], "sine_objective": sn["objective"],
                   "rel_vs_slsqp": (r.objective - best) / abs(best) if best is not None and r.status.value == "converged" else None}
            recs.append(rec)
            jl.write(json.dumps(rec) + "\n")
            jl.flush()
            print(f"scene {i:>3}: {rec['status']:<10} {r.objective:.6g} ref {best} rel {rec['rel_vs_slsqp']} "
                  f"{dt:.2f}s solves {rec['local_solves']}", flush=True)
    conv = [r for r in recs if r["status"] == "converged"]
    worse = [r["scene"] for r in recs if r["slsqp_best"] is not None
             and (r["status"] != "converged" or r["rel_vs_slsqp"] > 1e-6)]
    vs_sine = [(r["objective"] - r["sine_objective"]) / abs(r["sine_objective"]) for r in conv
               if r["sine_status"] == "converged"]
    beats = [v for v in vs_sine if v < -1e-6]
    times = [r["time_s"] for r in recs]
    summ = {"scenes": len(recs), "converged": len(conv), "worse_than_slsqp_50": worse,
            "compared_with_sine": len(vs_sine), "beats_sine": len(beats),
            "improvement_over_sine_median_when_better": float(-np.median(beats)) if beats else None,
            "improvement_over_sine_max": float(-np.min(beats)) if beats else None,
            "sine_not_converged_global_converged": sum(1 for r in conv if r["sine_status"] != "converged"),
            "gap_median": float(np.median([r["gap"] for r in conv if r["gap"] is not None])) if conv else None,
            "time_median_s": float(np.median(times)), "time_max_s": float(np.max(times)),
            "local_solves_median": float(np.median([r["local_solves"] or 0 for r in recs])),
            "local_solves_max": int(max(r["local_solves"] or 0 for r in recs))}
    if a.baseline:
        base = {}
        with open(a.baseline, encoding="utf-8") as fh:
            for line in fh:
                if line.strip():
                    b = json.loads(line)
                    base[b["scene"]] = b
        common = [r for r in recs if r["scene"] in base]
        summ["worse_than_baseline"] = [
            r["scene"] for r in common
            if (base[r["scene"]]["status"] == "converged" and r["status"] != "converged")
            or (r["status"] == "converged" and base[r["scene"]]["status"] == "converged"
                and r["objective"] > base[r["scene"]]["objective"] * (1 + 1e-6))]
        summ["better_than_baseline"] = [
            r["scene"] for r in common if r["status"] == "converged" and base[r["scene"]]["status"] == "converged"
            and r["objective"] < base[r["scene"]]["objective"] * (1 - 1e-6)]
        bt = [base[r["scene"]]["time_s"] for r in common]
        summ["baseline_time_median_s"] = float(np.median(bt)) if bt else None
        summ["baseline_time_max_s"] = float(np.max(bt)) if bt else None
    print(json.dumps(summ, indent=1))
    with open(a.out + ".summary.json", "w", encoding="utf-8") as fh:
        json.dump(summ, fh, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
