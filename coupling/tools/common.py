"""What several commands share: the user-error type, the built-in cases, the MPI launch facts.

A module of its own so that the commands (``cli``, ``bench``) import it and not each other.
"""

from __future__ import annotations

import os
from importlib import resources
from pathlib import Path

from coupling.config.case import load_case


class UserError(Exception):
    """A mistake of the user: reported in one line, exit code 2."""


def builtin_case_names() -> list[str]:
    return sorted(p.name[:-5] for p in resources.files("cases").iterdir() if p.name.endswith(".toml"))


def resolve_case(spec: str | None):
    spec = spec or "default"
    path = Path(spec)
    if spec.endswith(".toml") or path.exists():
        if not path.is_file():
            raise UserError(f"case file {spec!r} does not exist")
        return load_case(path)
    if spec not in builtin_case_names():
        raise UserError(f"unknown case {spec!r}: built-in cases are {', '.join(builtin_case_names())} "
                        "(or give a .toml file)")
    with resources.as_file(resources.files("cases").joinpath(f"{spec}.toml")) as p:
        return load_case(p)


def _launch_variable(keys: tuple[str, ...], default: int) -> int:
    for key in keys:
        try:
            return int(os.environ[key])
        except (KeyError, ValueError):
            continue
    return default


def world_size() -> int:
    """Number of ranks mpirun started (1 outside mpirun; a singleton MPI init leaves
    variables such as PMIX_RANK behind that must not count)."""
    return _launch_variable(("OMPI_COMM_WORLD_SIZE", "PMI_SIZE"), 1)


def world_rank() -> int:
    """This process's rank under mpirun (0 outside it)."""
    return _launch_variable(("OMPI_COMM_WORLD_RANK", "PMI_RANK"), 0)


def under_mpirun() -> bool:
    return world_size() > 1


def mpi_comm():
    """The MPI communicator when launched under mpirun with more than one rank, else None."""
    if not under_mpirun():
        return None
    try:
        from mpi4py import MPI
    except ImportError:
        raise UserError("this run was started by mpirun but mpi4py is not installed: pip install mpi4py") from None
    return MPI.COMM_WORLD if MPI.COMM_WORLD.Get_size() > 1 else None
