"""``coupling.kernels.handover.hand_over`` between two ranks, run in two threads whose
communicator gathers through a barrier (the function is pure numpy around one ``allgather``;
the coupled MPI runs of ``tests/test_mpi_coupled.py`` use it on real ranks).

Rank 0 held grains 5, 3, 9, 1 and rank 1 grains 2, 7, 4. Now rank 0 holds 9, 7, 1, 11 and
rank 1 holds 2, 5, 4: grain 5 went from rank 0 to rank 1, grain 7 from rank 1 to rank 0,
grain 3 was deleted and grain 11 created on rank 0. Each rank's table holds 1000 (rank + 1) +
id: after the hand-over, rank 0 must hold rank 1's row of grain 7 (2007) and rank 1 rank 0's
row of grain 5 (1005); every other row stays as it was."""

from __future__ import annotations

import threading

import numpy as np

from coupling.kernels.handover import hand_over


class _ThreadComm:
    """``allgather`` among ``size`` threads (each with its own rank)."""

    def __init__(self, size: int):
        self.size = size
        self.slots = [None] * size
        self.barrier = threading.Barrier(size)

    def for_rank(self, rank: int):
        outer = self

        class Comm:
            def allgather(self, value):
                outer.slots[rank] = value
                outer.barrier.wait()
                gathered = list(outer.slots)
                outer.barrier.wait()
                return gathered

        return Comm()


def test_rows_follow_the_grains_that_changed_rank():
    before = [np.array([5, 3, 9, 1]), np.array([2, 7, 4])]
    now = [np.array([9, 7, 1, 11]), np.array([2, 5, 4])]
    tables = [np.arange(12, dtype=float) + 1000.0 * (rank + 1) for rank in (0, 1)]
    second = [t.copy() * 2.0 for t in tables]  # a second table moves alike
    comm = _ThreadComm(2)
    adopted = [None, None]

    def run(rank):
        adopted[rank] = hand_over(comm.for_rank(rank), before[rank], now[rank], [tables[rank], second[rank]])

    threads = [threading.Thread(target=run, args=(rank,)) for rank in (0, 1)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=10)
    assert adopted == [1, 1]
    expected_0 = np.arange(12, dtype=float) + 1000.0
    expected_0[7] = 2007.0
    expected_1 = np.arange(12, dtype=float) + 2000.0
    expected_1[5] = 1005.0
    np.testing.assert_array_equal(tables[0], expected_0)
    np.testing.assert_array_equal(tables[1], expected_1)
    np.testing.assert_array_equal(second[0], 2.0 * expected_0)
    np.testing.assert_array_equal(second[1], 2.0 * expected_1)


def test_no_grain_held_before_or_now():
    comm = _ThreadComm(1).for_rank(0)
    table = np.arange(4, dtype=float)
    assert hand_over(comm, np.zeros(0, dtype=np.int64), np.array([1, 3]), [table]) == 0
    assert hand_over(comm, np.array([1, 3]), np.zeros(0, dtype=np.int64), [table]) == 0
    np.testing.assert_array_equal(table, np.arange(4, dtype=float))
