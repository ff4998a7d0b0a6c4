"""Section 5.3: the four scenarios (preset tables2-5), sine and straight guesses.

Run alone: ``python experiments/table3_scenarios.py --out DIR``; ``scp-planner reproduce`` runs it with the others.
"""

from scp_planner.reproduce.runner import script_main
from scp_planner.reproduce.stages import STAGES

run = STAGES["table3_scenarios"]

if __name__ == "__main__":
    raise SystemExit(script_main("table3_scenarios", run))
