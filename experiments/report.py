"""REPORT.md: the answers, generated from the numbers computed in this run.

Run alone: ``python experiments/report.py --out DIR``; ``scp-planner reproduce`` runs it with the others.
"""

from scp_planner.reproduce.runner import script_main
from scp_planner.reproduce.stages import STAGES

run = STAGES["report"]

if __name__ == "__main__":
    raise SystemExit(script_main("report", run))
