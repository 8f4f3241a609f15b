"""Thin ctypes wrapper of the LIGGGHTS C library interface (``library.h``).

LIGGGHTS 3.8 ships the LAMMPS-derived C API (``lammps_open``, ``lammps_command``,
``lammps_extract_atom`` ...) but no Python module. This wrapper declares the
argument and result types once, encodes strings inside, and returns per-atom
data as zero-copy numpy views.

Views and staleness
-------------------
``atom_array`` and ``fix_array`` return numpy arrays that *view* LIGGGHTS
memory for the ``nlocal`` atoms owned by this process. They go stale -- and
must be fetched again -- after any command that can create, delete, migrate
or reorder atoms: every ``run``, ``create_atoms``, ``delete_atoms`` or
insertion. Reading or writing a stale view is undefined behaviour. ``gather``
returns a *copy* ordered by atom id.

Errors
------
A LIGGGHTS ERROR ends the process; the C API raises no exceptions. So every
command is first written, flushed, to a journal file: when the process dies
the supervising process can name the failing command. An error raised on all
ranks (``Error::all``) is written to the log file; one raised on a single rank
(``Error::one``: written to that rank's screen only, then ``MPI_Abort``) would be
lost, because LIGGGHTS gives ranks other than 0 no screen at all when ``-screen``
is set and its own screen file is block-buffered. So every rank gets a screen file
of its own, ``<log stem>.screen.<rank>``, opened here line-buffered and handed to
the engine (``_InstanceHead``): the ERROR line is on disk before ``MPI_Abort``
(``last_error``, ``last_error_in``).
"""

from __future__ import annotations

import ctypes
import ctypes.util
import logging
import os
from pathlib import Path
from typing import Iterable

import numpy as np

log = logging.getLogger(__name__)

INSTALL_ADVICE = (
    "Install LIGGGHTS with: sudo apt-get install liggghts libliggghts3 libliggghts-dev liggghts-doc, "
    "or point LIGGGHTS_LIBRARY at libliggghts.so."
)

_SYSTEM_NAMES = ("libliggghts.so.3", "libliggghts.so")


class LiggghtsNotFound(RuntimeError):
    """The LIGGGHTS shared library could not be loaded."""


def find_library() -> str:
    """Path or soname of the LIGGGHTS library to load.

    The ``LIGGGHTS_LIBRARY`` environment variable wins; otherwise the system
    library. Raises ``LiggghtsNotFound`` with install advice when neither loads.
    """
    override = os.environ.get("LIGGGHTS_LIBRARY")
    if override:
        if not Path(override).is_file():
            raise LiggghtsNotFound(f"LIGGGHTS_LIBRARY={override!r} is not a file. {INSTALL_ADVICE}")
        return override
    for name in _SYSTEM_NAMES:
        try:
            ctypes.CDLL(name, mode=ctypes.RTLD_GLOBAL)
            return name
        except OSError:
            continue
    found = ctypes.util.find_library("liggghts")
    if found:
        return found
    raise LiggghtsNotFound(f"the LIGGGHTS library (libliggghts.so.3) was not found. {INSTALL_ADVICE}")


_lib_cache: dict[str, ctypes.CDLL] = {}


def load_library(path: str | None = None) -> ctypes.CDLL:
    """Load libliggghts once and declare the C prototypes."""
    path = path or find_library()
    if path in _lib_cache:
        return _lib_cache[path]
    try:
        lib = ctypes.CDLL(path, mode=ctypes.RTLD_GLOBAL)
    except OSError as exc:
        raise LiggghtsNotFound(f"could not load {path!r}: {exc}. {INSTALL_ADVICE}") from exc
    vp, cp, ci = ctypes.c_void_p, ctypes.c_char_p, ctypes.c_int
    lib.lammps_open_no_mpi.argtypes = [ci, ctypes.POINTER(cp), ctypes.POINTER(vp)]
    lib.lammps_open_no_mpi.restype = None
    lib.lammps_close.argtypes = [vp]
    lib.lammps_close.restype = None
    lib.lammps_file.argtypes = [vp, cp]
    lib.lammps_file.restype = None
    lib.lammps_command.argtypes = [vp, cp]
    lib.lammps_command.restype = cp
    lib.lammps_extract_global.argtypes = [vp, cp]
    lib.lammps_extract_global.restype = vp
    lib.lammps_extract_atom.argtypes = [vp, cp]
    lib.lammps_extract_atom.restype = vp
    lib.lammps_extract_fix.argtypes = [vp, cp, ci, ci, ci, ci]
    lib.lammps_extract_fix.restype = vp
    lib.lammps_extract_compute.argtypes = [vp, cp, ci, ci]
    lib.lammps_extract_compute.restype = vp
    lib.lammps_extract_variable.argtypes = [vp, cp, cp]
    lib.lammps_extract_variable.restype = vp
    lib.lammps_free.argtypes = [vp]
    lib.lammps_free.restype = None
    lib.lammps_get_natoms.argtypes = [vp]
    lib.lammps_get_natoms.restype = ci
    lib.lammps_gather_atoms.argtypes = [vp, cp, ci, ci, vp]
    lib.lammps_gather_atoms.restype = None
    lib.lammps_scatter_atoms.argtypes = [vp, cp, ci, ci, vp]
    lib.lammps_scatter_atoms.restype = None
    # lammps_open takes an MPI_Comm, whose C type depends on the MPI library;
    # its argtypes are set when a communicator is given (see Liggghts.__init__).
    _lib_cache[path] = lib
    return lib


# Per-atom arrays of the granular atom style: (ctype, columns); columns None = scalar.
_ATOM_FIELDS: dict[str, tuple[type, int | None]] = {
    "x": (ctypes.c_double, 3),
    "v": (ctypes.c_double, 3),
    "f": (ctypes.c_double, 3),
    "omega": (ctypes.c_double, 3),
    "torque": (ctypes.c_double, 3),
    "radius": (ctypes.c_double, None),
    "rmass": (ctypes.c_double, None),
    "density": (ctypes.c_double, None),
    "id": (ctypes.c_int, None),
    "type": (ctypes.c_int, None),
    "mask": (ctypes.c_int, None),
    "image": (ctypes.c_int, None),
}


class _InstanceHead(ctypes.Structure):
    """The leading data members of ``class LAMMPS`` (``/usr/include/liggghts/lammps.h`` of
    LIGGGHTS 3.8, no virtual functions, so the handle points at ``memory``): fourteen
    pointers, the communicator, then the ``infile``, ``screen`` and ``logfile`` streams.
    ``world`` is declared as a pointer (Open MPI's ``MPI_Comm``); ``_verified_head``
    checks the layout on the open instance before anything is written through it."""

    _fields_ = [(name, ctypes.c_void_p) for name in (
        "memory", "error", "universe", "input", "atom", "update", "neighbor", "comm", "domain",
        "force", "modify", "group", "output", "timer", "world", "infile", "screen", "logfile")]


_IOLBF = 1  # glibc's line-buffering mode for setvbuf


_libc_cache: list[ctypes.CDLL] = []


def _libc() -> ctypes.CDLL:
    """The C library, with the stdio prototypes the screen files need (declared once)."""
    if not _libc_cache:
        libc = ctypes.CDLL(None, use_errno=True)
        libc.fopen.argtypes = [ctypes.c_char_p, ctypes.c_char_p]
        libc.fopen.restype = ctypes.c_void_p
        libc.fclose.argtypes = [ctypes.c_void_p]
        libc.fflush.argtypes = [ctypes.c_void_p]
        libc.setvbuf.argtypes = [ctypes.c_void_p, ctypes.c_char_p, ctypes.c_int, ctypes.c_size_t]
        libc.fileno.argtypes = [ctypes.c_void_p]
        libc.rewind.argtypes = [ctypes.c_void_p]
        libc.rewind.restype = None
        _libc_cache.append(libc)
    return _libc_cache[0]


# Global quantities understood by lammps_extract_global of this version, and their C types.
_GLOBAL_TYPES: dict[str, type] = {
    "dt": ctypes.c_double,
    "boxxlo": ctypes.c_double,
    "boxxhi": ctypes.c_double,
    "boxylo": ctypes.c_double,
    "boxyhi": ctypes.c_double,
    "boxzlo": ctypes.c_double,
    "boxzhi": ctypes.c_double,
    "natoms": ctypes.c_int64,
    "nlocal": ctypes.c_int,
    "ntimestep": ctypes.c_int64,
}


class Liggghts:
    """One LIGGGHTS instance, serial or on an mpi4py communicator.

    Parameters
    ----------
    log_file : path
        Where LIGGGHTS writes its log (``-log``). ERROR lines of errors raised on all
        ranks land here; ``rotate_logs`` keeps it short on long runs. Each rank's screen
        output (with the ERROR line of an error raised on that rank alone) goes to
        ``<log stem>.screen.<rank>`` beside it (``screen_file``), line-buffered.
    comm : mpi4py communicator, optional
        Run domain-decomposed on this communicator; ``None`` opens without MPI.
    journal : path, optional
        Every command is appended and flushed here before it is executed, so
        the command that killed the process can be named afterwards.
    library : str, optional
        Library path; default from ``find_library``.
    """

    def __init__(self, log_file: str | os.PathLike = "log.liggghts", comm=None,
                 journal: str | os.PathLike | None = None, library: str | None = None):
        self.lib = load_library(library)
        self.log_file = Path(log_file)
        self.comm = comm
        rank = 0 if comm is None else comm.Get_rank()
        self.rank = rank
        self.screen_file = screen_file_of(self.log_file, rank)
        self._screen = None
        self._views: dict = {}  # key -> (block address, rows, view): ``_view``
        self._globals: dict = {}  # name -> ctypes value at its address: ``extract_global``
        # the engine's own screen (rank 0 only) goes to /dev/null: ``_open_screen`` replaces
        # it (``-screen none`` crashes LIGGGHTS 3.8)
        args = ["liggghts", "-log", str(self.log_file), "-screen", "/dev/null", "-echo", "log"]
        argv = (ctypes.c_char_p * len(args))(*[a.encode() for a in args])
        handle = ctypes.c_void_p()
        # LIGGGHTS prints style-table warnings (about 240 lines, to stderr) when a second
        # instance opens in one process: into the log's ``.stdout`` file, with whatever it
        # prints to stdout, which must stay clean for the CLI's JSON output
        self.stdout_file = self.log_file.with_name(self.log_file.name + ".stdout")
        with _stdout_to(self.stdout_file, stderr=True):
            self._open(args, argv, comm, handle)
        self.handle = handle
        self._open_screen()
        self.journal_file = Path(journal) if journal else None
        self._journal = open(journal, "a", encoding="utf-8") if (journal and rank == 0) else None

    def _open(self, args, argv, comm, handle) -> None:
        if comm is None:
            self.lib.lammps_open_no_mpi(len(args), argv, ctypes.byref(handle))
        else:
            from mpi4py import MPI
            comm_t = ctypes.c_int if MPI._sizeof(MPI.Comm) == ctypes.sizeof(ctypes.c_int) else ctypes.c_void_p
            self.lib.lammps_open.argtypes = [ctypes.c_int, ctypes.POINTER(ctypes.c_char_p), comm_t,
                                             ctypes.POINTER(ctypes.c_void_p)]
            self.lib.lammps_open.restype = None
            comm_ptr = comm_t.from_address(MPI._addressof(comm))
            self.lib.lammps_open(len(args), argv, comm_ptr, ctypes.byref(handle))

    def _verified_head(self) -> _InstanceHead | None:
        """The instance's leading members, or None if they do not look as ``lammps.h`` says:
        on rank 0 ``infile`` is the C library's ``stdin`` (no ``-in`` switch), on the other
        ranks it and ``screen`` are NULL; with a communicator, ``world`` is its handle."""
        head = _InstanceHead.from_address(self.handle.value)
        stdin = ctypes.c_void_p.in_dll(_libc(), "stdin").value
        expected_infile = stdin if self.rank == 0 else None
        if head.infile != expected_infile or (self.rank > 0 and head.screen is not None):
            return None
        if self.comm is not None:
            from mpi4py import MPI
            if MPI._sizeof(MPI.Comm) == ctypes.sizeof(ctypes.c_void_p) and head.world != MPI._handleof(self.comm):
                return None
        return head

    def _open_screen(self) -> None:
        """Give the engine this rank's screen file, line-buffered (see the module docstring)."""
        head = self._verified_head()
        if head is None:
            log.warning("the LIGGGHTS instance does not have the layout of lammps.h 3.8; an error raised "
                        "on one rank alone will not be reported")
            return
        libc = _libc()
        stream = libc.fopen(str(self.screen_file).encode(), b"w")
        if not stream:
            err = ctypes.get_errno()
            raise OSError(err, f"cannot open the LIGGGHTS screen file: {os.strerror(err)}", str(self.screen_file))
        libc.setvbuf(stream, None, _IOLBF, 0)
        self._libc, self._screen = libc, stream
        head.screen = stream

    def _truncate_screen(self) -> None:
        if self._screen:
            self._libc.fflush(self._screen)
            os.ftruncate(self._libc.fileno(self._screen), 0)
            self._libc.rewind(self._screen)

    # -- lifetime ----------------------------------------------------------------
    def close(self) -> None:
        """Close the LIGGGHTS instance (idempotent)."""
        if self.handle:
            self.lib.lammps_close(self.handle)
            self.handle = ctypes.c_void_p()
            self._globals.clear()
            self._views.clear()
        if self._screen:
            self._libc.fclose(self._screen)  # LIGGGHTS does not close a single world's screen
            self._screen = None
        if self._journal:
            self._journal.close()
            self._journal = None

    def __enter__(self) -> "Liggghts":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # -- commands ----------------------------------------------------------------
    def command(self, line: str, before_call=None) -> None:
        """Execute one LIGGGHTS command (journalled and flushed first).

        ``before_call``, if given, is called after the journal is written and right
        before the C call (the coupler starts its worker thread there, so that this
        thread's last Python work is done when the worker takes the GIL).
        """
        if not self.handle:
            raise RuntimeError("this LIGGGHTS instance is closed")
        if self._journal:
            # flushed to the OS, which keeps it when this process dies (LIGGGHTS' exit or
            # MPI_Abort); no fsync: it only guards against a crash of the OS and cost
            # about 0.9 ms per command, 20 % of a 50-step interval of the default case
            try:
                self._journal.write(line + "\n")
                self._journal.flush()
            except OSError as exc:
                raise OSError(exc.errno, exc.strerror, str(self.journal_file)) from exc
        encoded = line.encode()
        if line.split(None, 1)[:1] == ["clear"]:
            self._globals.clear()  # the objects their addresses point into are deleted
            self._views.clear()
        if before_call is not None:
            before_call()
        self.lib.lammps_command(self.handle, encoded)

    def rotate_logs(self) -> None:
        """Start the engine log, the screen file and the journal afresh (they grow by a few
        lines per ``run``); the newest commands and any ERROR line are what they are kept for."""
        self.command(f"log {self.log_file}")
        self._truncate_screen()
        if self._journal:
            self._journal.close()
            self._journal = open(self.journal_file, "w", encoding="utf-8")
            self._journal.write(f"# journal restarted at step {self.timestep}\n")
            self._journal.flush()

    def commands(self, text: str | Iterable[str]) -> None:
        """Execute several commands: a multi-line string or an iterable of lines.

        Blank lines and ``#`` comments are skipped; a trailing ``&`` continues a line.
        """
        lines = text.splitlines() if isinstance(text, str) else list(text)
        pending = ""
        for raw in lines:
            line = raw.split("#", 1)[0].rstrip()
            if line.endswith("&"):
                pending += line[:-1] + " "
                continue
            line = (pending + line).strip()
            pending = ""
            if line:
                self.command(line)

    def file(self, path: str | os.PathLike) -> None:
        """Execute an input file (through ``commands`` so each line is journalled)."""
        self.commands(Path(path).read_text())

    # -- globals -------------------------------------------------------------------
    def extract_global(self, name: str):
        """A global quantity as a Python number (copy): dt, natoms, nlocal, ntimestep, box bounds.

        ``lammps_extract_global`` returns the address of a member of the instance's ``Atom``,
        ``Update`` or ``Domain`` object (``&atom->nlocal``, ...), which live as long as the
        instance: the address is asked for once and the value read there at every call (the
        coupler reads nlocal at each of its per-atom views and the time step every interval;
        each ``lammps_extract_global`` is a ctypes call). A ``clear`` command deletes and
        recreates those objects, so ``command`` forgets the addresses then.
        """
        value = self._globals.get(name)
        if value is None:
            if not self.handle:
                raise RuntimeError("this LIGGGHTS instance is closed")
            ctype = _GLOBAL_TYPES.get(name)
            if ctype is None:
                raise KeyError(f"extract_global({name!r}): known names are {sorted(_GLOBAL_TYPES)}")
            ptr = self.lib.lammps_extract_global(self.handle, name.encode())
            if not ptr:
                raise KeyError(f"LIGGGHTS does not know the global {name!r}")
            value = self._globals[name] = ctype.from_address(ptr)
        return value.value

    @property
    def natoms(self) -> int:
        """Total number of atoms on all ranks."""
        return int(self.lib.lammps_get_natoms(self.handle))

    @property
    def nlocal(self) -> int:
        """Number of atoms owned by this rank."""
        return int(self.extract_global("nlocal"))

    @property
    def timestep(self) -> int:
        return int(self.extract_global("ntimestep"))

    # -- per-atom views ---------------------------------------------------------
    def atom_array(self, name: str) -> np.ndarray:
        """Zero-copy view of a per-atom array for the local atoms ``[0:nlocal]``.

        The view is stale after any run or atom creation/deletion; fetch it again.
        Vector quantities have shape (nlocal, 3), scalars (nlocal,).
        """
        if name not in _ATOM_FIELDS:
            raise KeyError(f"atom_array({name!r}): known names are {sorted(_ATOM_FIELDS)}")
        ctype, cols = _ATOM_FIELDS[name]
        n = self.nlocal
        ptr = self.lib.lammps_extract_atom(self.handle, name.encode())
        if not ptr:
            raise KeyError(f"LIGGGHTS has no per-atom array {name!r} in this atom style")
        if n == 0:
            return np.zeros((0, cols) if cols else (0,), dtype=np.dtype(ctype))
        return self._view(name, ptr, n, ctype, cols)

    def fix_array(self, fix_id: str, columns: int = 3) -> np.ndarray:
        """Zero-copy view ``(nlocal, columns)`` of the per-atom array of a fix.

        Used for ``fix property/atom`` vectors (e.g. the drag hook). Stale after any run
        or atom creation/deletion.
        """
        n = self.nlocal
        ptr = self.lib.lammps_extract_fix(self.handle, fix_id.encode(), 1, 2, 0, 0)
        if not ptr:
            raise KeyError(f"LIGGGHTS has no per-atom array fix {fix_id!r}")
        if n == 0:
            return np.zeros((0, columns))
        return self._view(("fix", fix_id), ptr, n, ctypes.c_double, columns)

    def _view(self, key, ptr: int, n: int, ctype, cols: int | None) -> np.ndarray:
        """The numpy view of ``n`` rows of a per-atom array at ``ptr`` (``cols`` None: the
        array itself; else a ``T**`` whose first row pointer is the block: LAMMPS allocates
        2-d per-atom arrays contiguously). The view of the last call under ``key`` is
        returned again when the block's address and ``n`` are unchanged (it is a view of
        the same memory; building one costs more than the rest of the call)."""
        address = ptr if cols is None else ctypes.c_void_p.from_address(ptr).value
        cached = self._views.get(key)
        if cached is not None and cached[0] == address and cached[1] == n:
            return cached[2]
        data = ctypes.cast(address, ctypes.POINTER(ctype))
        view = np.ctypeslib.as_array(data, shape=(n,) if cols is None else (n, cols))
        self._views[key] = (address, n, view)
        return view

    def fix_atom_vector(self, fix_id: str) -> np.ndarray:
        """Zero-copy view ``(nlocal,)`` of the per-atom vector of a fix (e.g. ``fix ave/atom``
        of one value). Stale after any run or atom creation/deletion."""
        n = self.nlocal
        ptr = self.lib.lammps_extract_fix(self.handle, fix_id.encode(), 1, 1, 0, 0)
        if not ptr:
            raise KeyError(f"LIGGGHTS has no per-atom vector fix {fix_id!r}")
        if n == 0:
            return np.zeros(0)
        return np.ctypeslib.as_array(ctypes.cast(ptr, ctypes.POINTER(ctypes.c_double)), shape=(n,))

    def fix_vector(self, fix_id: str, index: int) -> float:
        """One element of the global vector of a fix (copy); LIGGGHTS allocates it, we free it."""
        ptr = self.lib.lammps_extract_fix(self.handle, fix_id.encode(), 0, 1, index, 0)
        if not ptr:
            raise KeyError(f"fix {fix_id!r} has no global vector element {index}")
        value = ctypes.cast(ptr, ctypes.POINTER(ctypes.c_double))[0]
        self.lib.lammps_free(ptr)
        return float(value)

    def compute_scalar(self, compute_id: str) -> float:
        """Global scalar of a compute (copy)."""
        ptr = self.lib.lammps_extract_compute(self.handle, compute_id.encode(), 0, 0)
        if not ptr:
            raise KeyError(f"no compute {compute_id!r} with a global scalar")
        return float(ctypes.cast(ptr, ctypes.POINTER(ctypes.c_double))[0])

    def variable(self, name: str) -> float:
        """Value of an equal-style variable (copy)."""
        ptr = self.lib.lammps_extract_variable(self.handle, name.encode(), None)
        if not ptr:
            raise KeyError(f"no equal-style variable {name!r}")
        value = ctypes.cast(ptr, ctypes.POINTER(ctypes.c_double))[0]
        self.lib.lammps_free(ptr)
        return float(value)

    # -- gather / scatter by id ----------------------------------------------------
    def gather(self, name: str) -> np.ndarray:
        """Copy of a per-atom quantity of all atoms on all ranks, ordered by atom id.

        Requires consecutive ids 1..natoms and ``atom_modify map array``.
        """
        ctype, cols = _ATOM_FIELDS[name]
        count = cols or 1
        n = self.natoms
        kind = 0 if ctype is ctypes.c_int else 1
        buf = (ctype * (n * count))()
        self.lib.lammps_gather_atoms(self.handle, name.encode(), kind, count, buf)
        out = np.ctypeslib.as_array(buf).copy()
        return out.reshape(n, count) if cols else out

    def scatter(self, name: str, values: np.ndarray) -> None:
        """Set a per-atom quantity of all atoms from an array ordered by atom id."""
        ctype, cols = _ATOM_FIELDS[name]
        count = cols or 1
        n = self.natoms
        arr = np.ascontiguousarray(values, dtype=np.dtype(ctype)).reshape(-1)
        if arr.size != n * count:
            raise ValueError(f"scatter({name!r}): expected {n * count} values, got {arr.size}")
        kind = 0 if ctype is ctypes.c_int else 1
        self.lib.lammps_scatter_atoms(self.handle, name.encode(), kind, count,
                                      arr.ctypes.data_as(ctypes.c_void_p))

    # -- diagnostics -------------------------------------------------------------
    def last_error(self) -> str | None:
        """The last ERROR line in the log or this rank's screen file, if any."""
        for path in (self.log_file, self.screen_file):
            err = last_error_in(path)
            if err:
                return err
        return None


class _stdout_to:
    """Redirect the process's file descriptor 1 (and 2, with ``stderr``) to a file for the
    duration of a block, the C library's buffers flushed into it before they are restored."""

    def __init__(self, path: Path, stderr: bool = False):
        self.path = path
        self.fds = (1, 2) if stderr else (1,)

    def __enter__(self):
        import sys
        sys.stdout.flush()
        sys.stderr.flush()
        self.saved = [os.dup(fd) for fd in self.fds]
        target = os.open(self.path, os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o644)
        for fd in self.fds:
            os.dup2(target, fd)
        os.close(target)

    def __exit__(self, *exc):
        import sys
        sys.stdout.flush()
        sys.stderr.flush()
        _libc().fflush(None)
        for fd, saved in zip(self.fds, self.saved):
            os.dup2(saved, fd)
            os.close(saved)


def screen_file_of(log_file: str | os.PathLike, rank: int) -> Path:
    """The screen file of ``rank`` of an instance logging to ``log_file``:
    ``liggghts.log`` -> ``liggghts.screen.<rank>``."""
    log_file = Path(log_file)
    return log_file.with_name(f"{log_file.stem}.screen.{rank}")


def last_error_in(path: str | os.PathLike) -> str | None:
    """The last line starting with ``ERROR`` in a LIGGGHTS log or screen file, or None
    (``ERROR: ...`` from an error raised on all ranks, ``ERROR on proc N: ...`` from one
    raised on rank N alone)."""
    try:
        text = Path(path).read_text(errors="replace")
    except OSError:
        return None
    errors = [line for line in text.splitlines() if line.startswith("ERROR")]
    return errors[-1] if errors else None


def version_line(log_file: str | os.PathLike) -> str | None:
    """The ``LIGGGHTS (Version ...)`` line a log file starts with."""
    try:
        for line in Path(log_file).read_text(errors="replace").splitlines():
            if line.startswith("LIGGGHTS") or "Version" in line:
                return line.strip()
    except OSError:
        return None
    return None
