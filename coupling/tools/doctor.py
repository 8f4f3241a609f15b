"""``bedload doctor``: is this machine ready to run bedload?

Checks, each in a subprocess so that a crashing library cannot take the doctor down:
the LIGGGHTS library (found where, its version line, opens and runs a command),
mpi4py and mpirun (a 2-rank hello), and the Python packages; and which loops the exchange
kernels run (compiled or numpy: ``coupling.kernels.native``).
"""

from __future__ import annotations

import importlib.metadata
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

from coupling.engine.liggghts import INSTALL_ADVICE, LiggghtsNotFound, find_library
from coupling.kernels import native

PACKAGES = ("numpy", "scipy", "h5py", "matplotlib", "tqdm", "pytest", "mpi4py")

_PROBE = r"""
import sys
sys.path.insert(0, {root!r})
from coupling.engine.liggghts import Liggghts, version_line
log = {log!r}
with Liggghts(log) as lmp:
    lmp.command("units si")
print(version_line(log) or "unknown version")
"""

_MPI_PROBE = "from mpi4py import MPI; c = MPI.COMM_WORLD; print(c.Get_size()) if c.Get_rank() == 0 else None"


def mpi_env() -> dict:
    env = dict(os.environ)
    if os.geteuid() == 0:
        env.setdefault("OMPI_ALLOW_RUN_AS_ROOT", "1")
        env.setdefault("OMPI_ALLOW_RUN_AS_ROOT_CONFIRM", "1")
    return env


def diagnose() -> dict:
    """Collect the facts; ``usable`` is False when bedload cannot run here."""
    report: dict = {"python": sys.version.split()[0], "liggghts": {}, "mpi": {}, "packages": {},
                    "kernels": native.description if native.problem is None
                    else f"{native.description}: {native.problem}"}
    root = str(Path(__file__).resolve().parents[1])
    try:
        path = find_library()
        report["liggghts"]["library"] = path
        with tempfile.TemporaryDirectory() as tmp:
            log = str(Path(tmp) / "log.liggghts")
            proc = subprocess.run([sys.executable, "-c", _PROBE.format(root=root, log=log)],
                                  capture_output=True, text=True, timeout=60)
        if proc.returncode == 0:
            report["liggghts"]["version"] = proc.stdout.strip().splitlines()[-1]
            report["liggghts"]["ok"] = True
        else:
            report["liggghts"]["ok"] = False
            report["liggghts"]["error"] = (proc.stderr.strip().splitlines() or ["exit code %d" % proc.returncode])[-1]
    except LiggghtsNotFound as exc:
        report["liggghts"] = {"ok": False, "error": str(exc)}
    for name in PACKAGES:
        try:
            report["packages"][name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            report["packages"][name] = None
    mpirun = shutil.which("mpirun")
    report["mpi"]["mpirun"] = mpirun
    report["mpi"]["mpi4py"] = report["packages"]["mpi4py"]
    if mpirun and report["packages"]["mpi4py"]:
        try:
            proc = subprocess.run([mpirun, "-np", "2", sys.executable, "-c", _MPI_PROBE], capture_output=True,
                                  text=True, timeout=60, env=mpi_env())
            report["mpi"]["ranks_ok"] = proc.returncode == 0 and proc.stdout.strip() == "2"
        except subprocess.TimeoutExpired:
            report["mpi"]["ranks_ok"] = False
    else:
        report["mpi"]["ranks_ok"] = False
    required = ("numpy", "scipy", "h5py", "matplotlib", "tqdm")
    report["usable"] = bool(report["liggghts"].get("ok")) and all(report["packages"][p] for p in required)
    advice = []
    if not report["liggghts"].get("ok"):
        advice.append(INSTALL_ADVICE)
    missing = [p for p in required if not report["packages"][p]]
    if missing:
        advice.append("Install the Python packages: make install (or pip install -e .)")
    if not report["mpi"]["ranks_ok"]:
        advice.append("Parallel runs need mpirun and mpi4py: apt-get install openmpi-bin; pip install mpi4py "
                      "(serial runs work without them)")
    report["advice"] = advice
    return report


def format_report(report: dict) -> str:
    lines = [f"python      {report['python']}"]
    lig = report["liggghts"]
    if lig.get("ok"):
        lines.append(f"LIGGGHTS    {lig.get('library')}: {lig.get('version')}")
    else:
        lines.append(f"LIGGGHTS    NOT USABLE: {lig.get('error')}")
    mpi = report["mpi"]
    lines.append(f"mpirun      {mpi['mpirun'] or 'not found'}")
    lines.append(f"kernels     {report['kernels']}")
    lines.append(f"mpi4py      {mpi['mpi4py'] or 'not installed'}; 2 ranks {'work' if mpi['ranks_ok'] else 'do not work'}")
    for name, version in report["packages"].items():
        lines.append(f"  {name:<10}{version or 'missing'}")
    lines.append("ready" if report["usable"] else "NOT READY")
    lines += [f"advice: {a}" for a in report["advice"]]
    return "\n".join(lines)
