"""The run directory and its HDF5 file (layout documented in the README).

``run.h5``::

    /                     attrs: case (JSON of the full configuration), case_name, model,
                          bedload_version, liggghts_version, created, command, seed
    /grid                 y_centres, y_faces, x_centres, dy              (datasets)
    /bed                  attrs: n_bed, crest_level, packing, coverage, y_origin, fluid_bottom
    /profiles             x-averaged fluid profiles over time, one row per record:
        time (n), phase (n; 0 spin-up, 1 measured), U, V, k, eps, nu_t,
        reynolds_stress, C, F_x, S_k (n, ny), U_mean, u_star_bed, q_s, n_mobile (n)
    /snapshots/fluid      time (m), U, V, k, eps (m, ny, nx)
    /snapshots/particles/NNNNNN   ids, x, y, z, u, v, w (grains; y above the bed level),
                          attrs: time
    /statistics           measured-phase statistics (written at the end and at
                          every checkpoint): y, u_p, existence_pdf, concentration,
                          angle_bins, impact_pdf, rebound_pdf; attrs: H_mean, H_max,
                          q_s, q_s_std, grain_contacts, n_impacts, n_hops, samples
    /spinup               time, n_grains, q_s of each control window

Appends go to chunked, resizable datasets; the file is flushed every ``flush_every``
wall-clock seconds, at every checkpoint and at the end, so a killed run keeps everything
up to its last flush. The file is written in the oldest HDF5 format that holds it (the
default ``libver``): the newer superblock of ``libver="latest"`` records "open for
writing" in the file, and a file left so by a killed process cannot be opened again
without ``h5clear``. On resume (``coupling.driver.checkpoint``) the rows written after the
checkpoint are cut away (``truncate``, ``delete_particle_snapshots``).
"""

from __future__ import annotations

import json
import os
import time as wallclock
from pathlib import Path

import h5py
import numpy as np


def write_json_atomic(path: Path, data: dict) -> None:
    """Write JSON to a temporary name in the same directory, fsync, then rename."""
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "w", encoding="utf-8") as fh:
        json.dump(data, fh, indent=2, sort_keys=True, default=_json_default)
        fh.write("\n")
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)


def _json_default(value):
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    raise TypeError(f"not JSON serialisable: {type(value).__name__}")


class RunFile:
    """Appending writer of ``run.h5`` (rank 0 only).

    Parameters
    ----------
    path : Path
        File to create (or to open for appending, when ``resume``).
    flush_every : float
        Wall-clock seconds between flushes.
    """

    def __init__(self, path: Path, flush_every: float = 10.0, resume: bool = False):
        self.path = Path(path)
        self.h5 = h5py.File(self.path, "a" if resume else "w")
        self.flush_every = flush_every
        self._last_flush = wallclock.monotonic()

    # -- writing -------------------------------------------------------------------
    def write_header(self, attrs: dict, grid, bed: dict) -> None:
        for key, value in attrs.items():
            self.h5.attrs[key] = value
        g = self.h5.require_group("grid")
        for name in ("y_centres", "y_faces", "x_centres", "dy"):
            if name in g:
                del g[name]
            g[name] = getattr(grid, name)
        b = self.h5.require_group("bed")
        for key, value in bed.items():
            b.attrs[key] = value
        self.h5.flush()

    def append(self, group: str, row: dict) -> None:
        """Append one record (name -> scalar or array) to resizable datasets of ``group``."""
        g = self.h5.require_group(group)
        for name, value in row.items():
            value = np.asarray(value, dtype=float)
            if name not in g:
                g.create_dataset(name, shape=(0,) + value.shape, maxshape=(None,) + value.shape,
                                 chunks=(64,) + value.shape if value.size < 4096 else (1,) + value.shape,
                                 dtype="f8")
            ds = g[name]
            n = ds.shape[0]
            ds.resize(n + 1, axis=0)
            ds[n] = value
        self.maybe_flush()

    def truncate(self, group: str, length: int) -> None:
        """Cut every dataset of ``group`` to ``length`` rows (on resume from a checkpoint)."""
        if group not in self.h5:
            return
        for ds in self.h5[group].values():
            if isinstance(ds, h5py.Dataset) and ds.shape and ds.shape[0] > length:
                ds.resize(length, axis=0)

    def rows(self, group: str) -> int:
        """Number of records of ``group`` (rows of its ``time`` dataset; 0 if absent)."""
        if group not in self.h5 or "time" not in self.h5[group]:
            return 0
        return int(self.h5[group]["time"].shape[0])

    def particle_snapshots(self) -> int:
        """Number of particle snapshot groups."""
        return len(self.h5["snapshots/particles"]) if "snapshots/particles" in self.h5 else 0

    def delete_particle_snapshots(self, first: int) -> None:
        """Delete the particle snapshots of index ``first`` and later."""
        if "snapshots/particles" not in self.h5:
            return
        g = self.h5["snapshots/particles"]
        for name in [n for n in g if int(n) >= first]:
            del g[name]

    def write_particles(self, index: int, time: float, arrays: dict) -> None:
        g = self.h5.require_group("snapshots/particles")
        name = f"{index:06d}"
        if name in g:
            del g[name]
        s = g.create_group(name)
        s.attrs["time"] = time
        for key, value in arrays.items():
            s.create_dataset(key, data=value, compression="gzip", compression_opts=4)
        self.maybe_flush()

    def write_statistics(self, stats: dict, spinup: list) -> None:
        if "statistics" in self.h5:
            del self.h5["statistics"]
        g = self.h5.create_group("statistics")
        for key, value in stats.items():
            if isinstance(value, np.ndarray):
                g[key] = value
            elif value is None:
                continue
            else:
                g.attrs[key] = value
        if "spinup" in self.h5:
            del self.h5["spinup"]
        s = self.h5.create_group("spinup")
        hist = np.array(spinup, dtype=float).reshape(-1, 3)
        s["time"], s["n_grains"], s["q_s"] = hist[:, 0], hist[:, 1], hist[:, 2]
        self.flush()

    def maybe_flush(self) -> None:
        if wallclock.monotonic() - self._last_flush >= self.flush_every:
            self.flush()

    def flush(self, durable: bool = False) -> None:
        """Write the file's buffers to the operating system; ``durable`` also fsyncs them."""
        self.h5.flush()
        if durable:
            try:
                os.fsync(self.h5.id.get_vfd_handle())
            except (OSError, ValueError, TypeError):  # a driver without a file descriptor
                pass
        self._last_flush = wallclock.monotonic()

    def close(self) -> None:
        if self.h5.id.valid:
            self.h5.flush()
            self.h5.close()
