"""scp_planner.reference.blas: SLSQP's one-BLAS-thread block is reentrant, thread-safe and fork-safe."""

from __future__ import annotations

import contextlib
import multiprocessing as mp
import threading

from threadpoolctl import threadpool_info, threadpool_limits

from scp_planner.reference import blas


def _threads() -> list[int]:
    # numpy's and scipy's OpenBLAS (other BLAS builds in the process may be single-threaded whatever the limit)
    return sorted({i["num_threads"] for i in threadpool_info() if "scipy_openblas" in i["filepath"]})


@contextlib.contextmanager
def _block_held_by_another_thread():
    """Another thread inside ``one_blas_thread`` for the duration of the ``with``."""
    entered, release = threading.Event(), threading.Event()

    def holder():
        with blas.one_blas_thread():
            entered.set()
            release.wait(10)

    t = threading.Thread(target=holder)
    t.start()
    entered.wait(10)
    try:
        yield
    finally:
        release.set()
        t.join()


def test_nested_blocks_restore_only_at_the_outermost_exit():
    with threadpool_limits(limits=2, user_api="blas"):
        with blas.one_blas_thread():
            assert _threads() == [1]
            with blas.one_blas_thread():
                assert _threads() == [1]
            assert _threads() == [1] and blas._STATE["depth"] == 1
        assert _threads() == [2] and blas._STATE["depth"] == 0


def test_a_block_in_another_thread_keeps_the_limit_until_the_last_one_leaves():
    # (no outer threadpool_limits here: with one set by the main thread, OpenBLAS ignored another thread's limit
    # in our measurements; the process default is the number of cores, 2 on CI)
    base = _threads()
    with _block_held_by_another_thread():
        assert _threads() == [1]
        with blas.one_blas_thread():
            pass
        assert _threads() == [1]  # the other thread's block is still open
    assert _threads() == base and blas._STATE["depth"] == 0


def _child(q):
    parent_limit = _threads()
    with blas.one_blas_thread():
        inside = _threads()
    q.put((parent_limit, blas._STATE["depth"], inside, _threads()))


def test_a_child_forked_inside_a_block_starts_outside_it():
    """A process-pool worker forked while another thread of the parent is inside a block: its own block must
    start at depth 0 and, leaving, lift the one-thread limit it inherited (before the fork handler the child
    stayed at depth 1 and one thread for good)."""
    base = _threads()
    with _block_held_by_another_thread():
        ctx = mp.get_context("fork")
        q = ctx.Queue()
        p = ctx.Process(target=_child, args=(q,))
        p.start()
        got = q.get(timeout=30)
        p.join(30)
    assert got == (base, 0, [1], base)  # the handler lifted the inherited limit at the fork already
    assert _threads() == base
