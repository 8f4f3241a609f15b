"""Per-grain memory that must follow a grain from one MPI rank to another.

LIGGGHTS migrates atoms between the ranks' subdomains; memory kept in Python per atom
id (the held eddy of the turbulent dispersion, the hop tracker of the statistics) stays
on the rank that wrote it. ``hand_over`` passes the rows of the grains that left a rank
since the last call to the rank that now holds them: one ``allgather`` of the leavers'
rows (a few grains per interval cross a subdomain face), no gathering of all grains.
Who left and who arrived is read off two boolean tables indexed by id, in time linear in the
largest id held: with ``np.setdiff1d``, which sorts both id sets, a call took 5.6-6.7 ms for
13 000 ids, against 0.07 ms now (measured 2026-12-21); ``bedload bench``'s 2-rank point holds
about 9 800 mobile grains per rank and hands over twice an interval (eddies, hop memory).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np


def hand_over(comm, previous_ids: np.ndarray, ids: np.ndarray, tables: Sequence[np.ndarray]) -> int:
    """Copy the rows of grains that arrived on this rank from the rank they left (collective).

    Parameters
    ----------
    comm : mpi4py communicator
    previous_ids, ids : ndarray of int
        Ids this rank held at the last call and holds now.
    tables : sequence of ndarray
        Arrays indexed by atom id, long enough for every id in ``previous_ids`` and
        ``ids``; modified in place (the rows of arrived ids).

    Returns the number of rows adopted here. Ids that left and arrived nowhere (deleted
    grains) are dropped; ids that arrived from nowhere (created grains) are left as they are.
    """
    previous_ids = np.asarray(previous_ids, dtype=np.int64)
    ids = np.asarray(ids, dtype=np.int64)
    left, arrived = _left_and_arrived(previous_ids, ids)
    outgoing = [left] + [t[left] for t in tables] if left.size else None
    parts = comm.allgather(outgoing)
    adopted = 0
    if not arrived.size:
        return 0
    for part in parts:
        if part is None:
            continue
        _, here, there = np.intersect1d(arrived, part[0], assume_unique=True, return_indices=True)
        if not here.size:
            continue
        rows = arrived[here]
        for table, column in zip(tables, part[1:]):
            table[rows] = column[there]
        adopted += here.size
    return adopted


def _left_and_arrived(previous_ids: np.ndarray, ids: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The ids of ``previous_ids`` not in ``ids`` (left) and of ``ids`` not in
    ``previous_ids`` (arrived), each in the order given; both id sets unique and >= 0."""
    top = max(int(previous_ids.max()) if previous_ids.size else -1, int(ids.max()) if ids.size else -1) + 1
    held_now = np.zeros(top, dtype=bool)
    held_now[ids] = True
    held_before = np.zeros(top, dtype=bool)
    held_before[previous_ids] = True
    return previous_ids[~held_now[previous_ids]], ids[~held_before[ids]]
