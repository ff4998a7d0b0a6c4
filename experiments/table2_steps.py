"""Table 2: effect of the number of steps T (preset tables2-5).

Run alone: ``python experiments/table2_steps.py --out DIR``; ``scp-planner reproduce`` runs it with the others.
"""

from scp_planner.reproduce.runner import script_main
from scp_planner.reproduce.stages import STAGES

run = STAGES["table2_steps"]

if __name__ == "__main__":
    raise SystemExit(script_main("table2_steps", run))
