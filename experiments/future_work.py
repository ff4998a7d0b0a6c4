"""Section 7.2 of the paper, done: a moving obstacle (fig6) and several robots planned together (fig7).

Run alone: ``python experiments/future_work.py --out DIR``; ``scp-planner reproduce`` runs it with the others.
"""

from scp_planner.reproduce.runner import script_main
from scp_planner.reproduce.stages import STAGES

run = STAGES["future_work"]

if __name__ == "__main__":
    raise SystemExit(script_main("future_work", run))
