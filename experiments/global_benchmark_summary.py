"""Merge streamed benchmark records (``*.jsonl``, deduplicated by scene) and print the summary.

    PYTHONPATH=. python experiments/global_benchmark_summary.py results/global_benchmark_nostarts*.jsonl \
        --reference results/global_benchmark_50starts.jsonl --out results/global_benchmark_summary
"""

from __future__ import annotations

import argparse
import json
import sys

from scp_planner.lab.global_bench import load_records as load
from scp_planner.lab.global_bench import summarize


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=" ".join(__doc__.split("\n\n")[0].split()))
    ap.add_argument("records", nargs="+")
    ap.add_argument("--reference", nargs="*", default=[], help="records that carry a multistart SLSQP reference")
    ap.add_argument("--out", default=None)
    a = ap.parse_args(argv)
    main_recs = load(a.records)
    ref_recs = load(a.reference) if a.reference else {}
    out = {"all_scenes": summarize(list(main_recs.values())), "scenes": sorted(main_recs)}
    if ref_recs:
        out["with_reference"] = summarize(list(ref_recs.values()))
        out["reference_scenes"] = sorted(ref_recs)
        out["reference_starts"] = sorted({r["slsqp_multistart"]["starts"] for r in ref_recs.values()})
        worse = [s for s, r in ref_recs.items() if r["global_vs_slsqp"] is not None and r["global_vs_slsqp"] > 1e-6]
        out["reference_scenes_where_global_is_worse"] = worse
    txt = json.dumps(out, indent=1)
    print(txt)
    if a.out:
        with open(a.out + ".json", "w", encoding="utf-8") as fh:
            fh.write(txt)
        with open(a.out + ".md", "w", encoding="utf-8") as fh:
            for key in ("all_scenes", "with_reference"):
                if key in out:
                    fh.write(f"\n### {key}\n\n| quantity | value |\n|---|---|\n")
                    for k, v in out[key].items():
                        fh.write(f"| {k} | {v} |\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
