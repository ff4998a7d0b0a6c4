"""Table 1: effect of beta (preset table1), SCP and SLSQP, with the paper's values.

Run alone: ``python experiments/table1_beta.py --out DIR``; ``scp-planner reproduce`` runs it with the others.
"""

from scp_planner.reproduce.runner import script_main
from scp_planner.reproduce.stages import STAGES

run = STAGES["table1_beta"]

if __name__ == "__main__":
    raise SystemExit(script_main("table1_beta", run))
