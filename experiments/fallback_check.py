"""How often the default SCP start fails on random feasible scenes, and how often the fallback fixes it.

Runs ``solve_scp`` with ``fallback=False`` and with the default ``fallback=True`` on 120 seeded scenes of
:func:`scp_planner.lab.global_bench.random_scene` (the global-search benchmark's generator) and 40 scenes of
:func:`scp_planner.lab.scenes.make_scene` (T = 6, 25; 10 and 50 obstacles; seeds 0-9), then prints the
status counts and the median extra time of a fallback.  Usage::

    python experiments/fallback_check.py [--out results/fallback_check.json]
"""

from __future__ import annotations

import argparse
import json
import time
from collections import Counter

import numpy as np

from scp_planner.lab.global_bench import random_scene
from scp_planner.lab.scenes import make_scene
from scp_planner.scp.restarts import solve_scp
from scp_planner.verify.audit import audit


def scenes() -> list:
    out = [random_scene(np.random.default_rng([0, i])) for i in range(120)]
    out += [make_scene(T, n, seed=s)[0] for T in (6, 25) for n in (10, 50) for s in range(10)]
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=" ".join(__doc__.split("\n\n")[0].split()))
    ap.add_argument("--out", default=None, help="write the counts as JSON here")
    args = ap.parse_args(argv)
    alone, with_fb, extra, false_success = Counter(), Counter(), [], 0
    for pb in scenes():
        a = solve_scp(pb, fallback=False)
        alone[a.status.value] += 1
        b = solve_scp(pb)
        with_fb[b.status.value] += 1
        false_success += bool(audit(b)["false_success"])
        if "fallback" in b.info:
            extra.append(b.info["fallback"]["time_s"])
    summary = {"scenes": sum(alone.values()), "without_fallback": dict(alone), "with_fallback": dict(with_fb),
               "fallbacks_run": len(extra), "fallback_time_median_s": float(np.median(extra)) if extra else 0.0,
               "false_successes": false_success}
    print(json.dumps(summary, indent=1))
    if args.out:
        with open(args.out, "w") as fh:
            json.dump(summary, fh, indent=1)
    return 0 if false_success == 0 else 1


if __name__ == "__main__":
    t0 = time.perf_counter()
    rc = main()
    print(f"{time.perf_counter() - t0:.1f} s")
    raise SystemExit(rc)
