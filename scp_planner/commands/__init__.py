"""Extra CLI sub-commands.  Each module here may define ``register(subparsers, cli)``
where ``cli`` is :mod:`scp_planner.cli` (for its shared argument helpers)."""
