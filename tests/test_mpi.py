"""The wrapper runs LIGGGHTS domain-decomposed on 2 MPI ranks from Python."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

HERE = Path(__file__).resolve().parent

pytestmark = pytest.mark.mpi


def _env():
    env = dict(os.environ)
    env.update(OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1",
               OMPI_MCA_rmaps_base_oversubscribe="1")
    return env


@pytest.mark.skipif(shutil.which("mpirun") is None, reason="mpirun not installed")
def test_two_ranks_give_the_serial_positions(tmp_path):
    serial, parallel = tmp_path / "serial.npy", tmp_path / "parallel.npy"
    subprocess.run([sys.executable, str(HERE / "mpi_positions.py"), str(serial)], check=True,
                   env=_env(), timeout=120)
    subprocess.run(["mpirun", "-np", "2", sys.executable, str(HERE / "mpi_positions.py"), str(parallel),
                    "--mpi"], check=True, env=_env(), timeout=300)
    a, b = np.load(serial), np.load(parallel)
    assert a.shape == b.shape == (24, 3)
    # grains collided with the floor and each other: the trajectories are not trivial
    assert np.ptp(a[:, 1]) > 0.001
    # identical physics; only the order of force summation may differ between ranks
    assert np.max(np.abs(a - b)) < 1e-9
