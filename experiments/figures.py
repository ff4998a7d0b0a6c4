"""The paper's five figures (PNG + SVG), SCP and SLSQP both drawn.

Run alone: ``python experiments/figures.py --out DIR``; ``scp-planner reproduce`` runs it with the others.
"""

from scp_planner.reproduce.runner import script_main
from scp_planner.reproduce.stages import STAGES

run = STAGES["figures"]

if __name__ == "__main__":
    raise SystemExit(script_main("figures", run))
