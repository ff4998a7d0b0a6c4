"""Scaling benchmark script: same as ``scp-planner bench [--quick] [--out DIR]``.

BLAS is pinned to one thread (before numpy loads): the solves run one at a time, and
on a small shared machine a multi-threaded BLAS spinning against other work distorts
small dense factorizations by orders of magnitude.
"""

import os
import sys

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

from scp_planner.cli.main import main  # noqa: E402

if __name__ == "__main__":
    sys.exit(main(["bench", *sys.argv[1:]]))
