"""Table 4: effect of the speed limit v_max (preset tables2-5).

Run alone: ``python experiments/table4_speed.py --out DIR``; ``scp-planner reproduce`` runs it with the others.
"""

from scp_planner.reproduce.runner import script_main
from scp_planner.reproduce.stages import STAGES

run = STAGES["table4_speed"]

if __name__ == "__main__":
    raise SystemExit(script_main("table4_speed", run))
