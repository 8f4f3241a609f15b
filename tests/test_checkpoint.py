"""Checkpoint and resume on the real LIGGGHTS (issue 7).

A short run (0.5 s spin-up + 1.5 s measured, 60 saltating grains on a 10 cm x 3 cm bed)
is run straight; then again in a subprocess stopped by SIGTERM after about 1 s of
simulated time and resumed with ``bedload run --resume``: every number of the summary
and every row of run.h5 must be identical (serial resume is bit-exact, see
``coupling.driver.checkpoint``). A run killed with SIGKILL must leave a readable run.h5 and a
resumable directory.
"""

from __future__ import annotations

import json
import signal
import time
from pathlib import Path

import h5py
import numpy as np
import pytest

from tests.processes import bedload_run, numbers, finish, wait_for_log

ROOT = Path(__file__).resolve().parents[1]

CASE = """
name = "ckpt"
[domain]
length_x = 0.1
width = 0.03
[particles]
model = "saltation"
[supply]
initial_grains = 60
control = false
max_spinup = 0.5
min_spinup = 0.0
[run]
sim_time = 1.5
[output]
profile_every = 0.05
snapshot_every = 0.5
checkpoint_every = 0.5
"""


def bedload(*args, **kw):
    return bedload_run(*args, **kw)


@pytest.fixture(scope="module")
def straight(tmp_path_factory):
    """The uninterrupted run: (case file, run directory, summary)."""
    tmp = tmp_path_factory.mktemp("checkpoint")
    case = tmp / "ckpt.toml"
    case.write_text(CASE)
    code, summary, err = finish(bedload(str(case), "--out", str(tmp / "straight")))
    assert code == 0, err
    return case, tmp / "straight", summary


def test_sigterm_then_resume_reproduces_the_uninterrupted_run_exactly(straight, tmp_path):
    case, straight_dir, expected = straight
    run_dir = tmp_path / "interrupted"
    proc = bedload(str(case), "--out", str(run_dir))
    wait_for_log(run_dir, "checkpoint at t = 1.000000 s", proc)
    proc.send_signal(signal.SIGTERM)
    code, summary, err = finish(proc)
    assert code == 3, err
    assert summary["stop_reason"] == "interrupted by SIGTERM"
    assert f"bedload run --resume {run_dir}" in err
    assert 1.0 < summary["spinup_time"] + summary["sim_time"] < 2.0

    # a resumed run needs no --force and refuses options that would change the run
    code, _, err = finish(bedload("--resume", str(run_dir), "--sim-time", "3"))
    assert code == 2 and "--sim-time" in err
    code, resumed, err = finish(bedload("--resume", str(run_dir)))
    assert code == 0, err

    got, want = numbers(resumed), numbers(expected)
    assert got.keys() == want.keys()
    assert {k: v for k, v in got.items() if v != want[k]} == {}
    with h5py.File(straight_dir / "run.h5", "r") as a, h5py.File(run_dir / "run.h5", "r") as b:
        for group in ("profiles", "snapshots/fluid", "statistics"):
            for name, ds in a[group].items():
                assert np.array_equal(ds[()], b[group][name][()], equal_nan=True), f"/{group}/{name}"
        assert sorted(a["snapshots/particles"]) == sorted(b["snapshots/particles"])
        for name in a["snapshots/particles"]:
            for key in ("ids", "x", "y", "u", "v"):
                assert np.array_equal(a["snapshots/particles"][name][key][()],
                                      b["snapshots/particles"][name][key][()])
        assert b.attrs["resumed"] == 1

    # a complete run is not resumed again
    code, _, err = finish(bedload("--resume", str(run_dir)))
    assert code == 2 and "complete" in err


def test_sigkill_leaves_a_readable_file_and_a_resumable_directory(straight, tmp_path):
    case, _, expected = straight
    run_dir = tmp_path / "killed"
    proc = bedload(str(case), "--out", str(run_dir))
    wait_for_log(run_dir, "checkpoint at t = 1.000000 s", proc)
    time.sleep(0.7)  # mid-interval, somewhere after the checkpoint
    proc.kill()
    proc.communicate()
    assert proc.returncode == -signal.SIGKILL
    with h5py.File(run_dir / "run.h5", "r") as f:
        times = f["profiles/time"][()]
        assert len(times) >= 20 and np.all(np.diff(times) > 0)
        assert "case" in f.attrs
    assert not (run_dir / "checkpoint" / "state.h5.tmp").exists() or (run_dir / "checkpoint" / "state.h5").exists()

    # the directory is not overwritten without --force, and resumes without it
    code, _, err = finish(bedload(str(case), "--out", str(run_dir)))
    assert code == 2 and "--force" in err
    code, resumed, err = finish(bedload("--resume", str(run_dir)))
    assert code == 0, err
    assert resumed["stop_reason"] == "stop_time"
    # resumed from the checkpoint at t >= 1 s: the same run, bit for bit
    got, want = numbers(resumed), numbers(expected)
    assert {k: v for k, v in got.items() if v != want[k]} == {}
    with h5py.File(run_dir / "run.h5", "r") as f:
        assert np.allclose(np.diff(f["profiles/time"][()]), 0.05)


def test_resume_needs_a_checkpoint(tmp_path):
    (tmp_path / "empty").mkdir()
    code, _, err = finish(bedload("--resume", str(tmp_path / "empty")))
    assert code == 2 and "no checkpoint" in err


def test_ctrl_c_stops_with_a_checkpoint_and_a_readable_file(straight, tmp_path):
    """SIGINT (Ctrl-C) to the bedload process: the run stops at the next sync point,
    writes its checkpoint, and run.h5 holds the rows written up to then."""
    case, _, _ = straight
    run_dir = tmp_path / "ctrl_c"
    proc = bedload(str(case), "--out", str(run_dir))
    wait_for_log(run_dir, "checkpoint at t = 0.500000 s", proc)
    proc.send_signal(signal.SIGINT)
    code, summary, err = finish(proc)
    assert code == 3, err
    assert summary["stop_reason"] == "interrupted by SIGINT"
    assert (run_dir / "checkpoint" / "state.h5").is_file()
    with h5py.File(run_dir / "run.h5", "r") as f:
        t = f["profiles/time"][()]
        assert t.size >= 10 and t[-1] >= 0.5
        assert json.loads(f.attrs["case"])["name"] == "ckpt"
