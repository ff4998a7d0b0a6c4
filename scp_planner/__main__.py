import sys

from scp_planner.cli.main import main

sys.exit(main())
