"""Checkpoints of a run, and reading them back to resume it.

A checkpoint lives in the run directory::

    checkpoint/
        state.pkl                 the Python state (pickle; see below) -- the commit point
        dem-NNNNNNNNNN.restart    LIGGGHTS restart file (write_restart) at DEM step N

``state.pkl`` holds: the format version; the case (JSON) and the run command; the
coupled time and interval count; the name of its restart file; the bed facts measured
when the bed was built; the force and torque of every atom at the last DEM step; per MPI
rank, the coupler's state (flow fields, source averages, eddy-dispersion draws and
generator, bed generator, concentration, sources, setup flag) and the particle
statistics; the run driver's state (phase, spin-up controller, per-record series,
schedules of the current phase, snapshot index, wall time so far); and the number of
rows of ``run.h5`` written up to the checkpoint.

Atomicity: the restart file is written under a new name, then ``state.pkl`` is written to
a temporary name, fsynced and renamed over the previous one (``os.replace``); only then
are the older restart files removed. A process killed at any moment leaves either the
previous checkpoint or the new one, complete. ``run.h5`` is flushed and fsynced before the
commit, so it holds at least the rows the checkpoint counts; on resume the rows after
them are cut away.

Exactness. LIGGGHTS' restart file restores positions, velocities, angular velocities,
the drag hook and the tangential contact history bit for bit, and keeps the atom order.
What it cannot restore is the engine's setup: a fresh instance must run ``run 0 pre yes``,
which rebuilds the neighbour lists and recomputes the forces -- the velocity-dependent
contact damping then at the full-step velocities instead of the half-step ones the last
step used. So (``GranularBed.resetup``) the force and torque of the last step are saved
in the checkpoint and written back after the setup, and the running process does the
same setup at every point where a checkpoint may be taken: at each scheduled checkpoint
and every ``SYNC_EVERY`` seconds of simulated time, where a pending SIGTERM or SIGINT is
honoured. A serial run resumed from any checkpoint then continues bit for bit as the
run that wrote it.
"""

from __future__ import annotations

import logging
import os
import pickle
from pathlib import Path

log = logging.getLogger(__name__)

CHECKPOINT_DIR = "checkpoint"
STATE_FILE = "state.pkl"
FORMAT_VERSION = 1


class NoCheckpoint(FileNotFoundError):
    """The run directory holds no complete checkpoint."""


def checkpoint_dir(run_dir: Path) -> Path:
    return Path(run_dir) / CHECKPOINT_DIR


def _fsync_path(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def write_checkpoint(run_dir: Path, dem, state_of_rank0, comm=None) -> Path:
    """Write a checkpoint of the run in ``run_dir`` (collective on ``comm``).

    Parameters
    ----------
    run_dir : Path
    dem : GranularBed
        Writes the LIGGGHTS restart file (all ranks take part).
    state_of_rank0 : callable
        Called on rank 0 with the restart file's name; returns the Python state to pickle.

    Returns the path of the committed ``state.pkl`` (on every rank).
    """
    rank = 0 if comm is None else comm.Get_rank()
    directory = checkpoint_dir(run_dir)
    if rank == 0:
        directory.mkdir(parents=True, exist_ok=True)
    if comm is not None:
        comm.Barrier()
    restart_name = f"dem-{dem.lmp.timestep:010d}.restart"
    dem.write_restart(directory / restart_name)
    if rank == 0:
        _fsync_path(directory / restart_name)
        state = state_of_rank0(restart_name)
        state["format_version"] = FORMAT_VERSION
        state["restart_file"] = restart_name
        tmp = directory / (STATE_FILE + ".tmp")
        with open(tmp, "wb") as fh:
            pickle.dump(state, fh, protocol=pickle.HIGHEST_PROTOCOL)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, directory / STATE_FILE)
        _fsync_path(directory)
        for stale in directory.glob("dem-*.restart"):
            if stale.name != restart_name:
                stale.unlink(missing_ok=True)
    if comm is not None:
        comm.Barrier()
    return directory / STATE_FILE


def read_checkpoint(run_dir: Path) -> dict:
    """The state of the last complete checkpoint of ``run_dir``; raises ``NoCheckpoint``."""
    directory = checkpoint_dir(run_dir)
    path = directory / STATE_FILE
    if not path.is_file():
        raise NoCheckpoint(f"{str(run_dir)!r} holds no checkpoint ({CHECKPOINT_DIR}/{STATE_FILE})")
    with open(path, "rb") as fh:
        state = pickle.load(fh)
    if state.get("format_version") != FORMAT_VERSION:
        raise NoCheckpoint(f"checkpoint {str(path)!r} has format {state.get('format_version')}, "
                           f"this version reads {FORMAT_VERSION}")
    if not (directory / state["restart_file"]).is_file():
        raise NoCheckpoint(f"checkpoint {str(path)!r} names {state['restart_file']}, which is missing")
    state["restart_path"] = directory / state["restart_file"]
    return state
