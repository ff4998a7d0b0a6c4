"""Cross-check: global-search records of one run against the multistart SLSQP best of another
run on the same seeded scenes (same scene index and seed = same problem).

    PYTHONPATH=. python experiments/global_benchmark_cross.py --global-records A.jsonl ... --reference R.jsonl ...
"""

from __future__ import annotations

import argparse
import json
import sys

from global_benchmark_summary import load  # noqa: E402  (same folder)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=" ".join(__doc__.split("\n\n")[0].split()))
    ap.add_argument("--global-records", nargs="+", required=True)
    ap.add_argument("--reference", nargs="+", required=True)
    a = ap.parse_args(argv)
    g, ref = load(a.global_records), load(a.reference)
    rows = []
    for s in sorted(set(g) & set(ref)):
        assert g[s]["problem"] == ref[s]["problem"], f"scene {s}: different problems"
        best = ref[s]["slsqp_multistart"]["best"]
        gl = g[s]["global"]
        if best is None or gl["status"] != "converged":
            rows.append({"scene": s, "global": gl["status"], "slsqp_best": best, "rel": None})
            continue
        lb_ok = gl["lower_bound"] <= min(best, gl["objective"]) * (1 + 1e-12)
        rows.append({"scene": s, "rel": (gl["objective"] - best) / abs(best), "lower_bound_ok": lb_ok,
                     "starts": ref[s]["slsqp_multistart"]["starts"]})
    rel = [r["rel"] for r in rows if r["rel"] is not None]
    out = {"common_scenes": len(rows), "compared": len(rel),
           "global_worse_by_more_than_1e-6": sum(1 for x in rel if x > 1e-6),
           "global_better_by_more_than_1e-6": sum(1 for x in rel if x < -1e-6),
           "worst_rel": max(rel) if rel else None, "best_rel": min(rel) if rel else None,
           "lower_bound_violations": sum(1 for r in rows if r.get("lower_bound_ok") is False),
           "not_compared": [r for r in rows if r["rel"] is None]}
    print(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
