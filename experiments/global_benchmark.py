"""Global search vs sine-guess SCP vs 50-start multistart SLSQP on seeded random scenes.

    PYTHONPATH=. python experiments/global_benchmark.py --scenes 200 --seed 0 --jobs 2 --out results/global_benchmark

Streams one record per scene to ``<out>.jsonl`` as scenes finish, then writes ``<out>.json`` (config, package versions, per-scene records, summary) and
``<out>.md`` (the summary table).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from concurrent.futures import ProcessPoolExecutor

import numpy as np

from scp_planner.lab.global_bench import random_scene, run_scene, summarize


def _one(args: tuple[int, int, int]) -> dict:
    i, seed, starts = args
    rng = np.random.default_rng([seed, i])
    pb = random_scene(rng)
    rec = run_scene(pb, starts=starts, seed=seed * 100_003 + i)
    rec["scene"] = i
    return rec


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=" ".join(__doc__.split("\n\n")[0].split()))
    ap.add_argument("--scenes", type=int, default=200)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--first", type=int, default=0, help="index of the first scene (to split a run)")
    ap.add_argument("--starts", type=int, default=50)
    ap.add_argument("--jobs", type=int, default=1)
    ap.add_argument("--out", default="results/global_benchmark")
    a = ap.parse_args(argv)
    os.makedirs(os.path.dirname(a.out) or ".", exist_ok=True)
    t0 = time.time()
    tasks = [(i, a.seed, a.starts) for i in range(a.first, a.first + a.scenes)]
    records = []
    from concurrent.futures import as_completed

    with ProcessPoolExecutor(max_workers=a.jobs) as ex, open(a.out + ".jsonl", "w", encoding="utf-8") as jl:
        futs = [ex.submit(_one, t) for t in tasks]
        for f in as_completed(futs):
            rec = f.result()
            records.append(rec)
            jl.write(json.dumps(rec, default=float) + "\n")
            jl.flush()
            print(f"scene {rec['scene']:>4}: global {rec['global']['status']:<15} {rec['global']['objective']:.6g}  "
                  f"sine {rec['sine_scp']['status']:<15} {rec['sine_scp']['objective']:.6g}  "
                  f"slsqp-best {rec['slsqp_multistart']['best']}  gap {rec['global']['gap']}", flush=True)
    summ = summarize(records)
    import cvxpy
    import scipy

    out = {"config": vars(a), "versions": {"python": platform.python_version(), "numpy": np.__version__,
                                           "scipy": scipy.__version__, "cvxpy": cvxpy.__version__},
           "wall_time_s": time.time() - t0, "summary": summ, "records": records}
    with open(a.out + ".json", "w", encoding="utf-8") as fh:
        json.dump(out, fh, indent=1, default=float)
    with open(a.out + ".md", "w", encoding="utf-8") as fh:
        fh.write("| quantity | value |\n|---|---|\n")
        for k, v in summ.items():
            fh.write(f"| {k} | {v} |\n")
    print(json.dumps(summ, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
