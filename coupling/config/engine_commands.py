"""The LIGGGHTS commands a case file may send to the engine (``dem.extra_commands``).

A case file is data that users exchange, so a command reaching the engine from it must not
be able to run a program, read or write a file outside the run directory, or replace a
part of the model. LIGGGHTS offers all three (``shell``, ``python``, ``include``,
``read_*``/``write_*``, ``log``, file-style variables, gzipped dumps through ``popen``,
printf format strings, redefinition of the engine's own fixes and variables), so every
entry of ``dem.extra_commands`` is checked here, in Python, before anything reaches the
engine, against an allow-list of the output commands a user legitimately needs:

========================  ====================================================================
command                   allowed form (LIGGGHTS 3.8 manual, /usr/share/doc/liggghts/doc)
========================  ====================================================================
``dump``                  ``dump ID group style N file args``, style one of ``DUMP_STYLES``;
                          ``file`` (5th argument) is a file name in the run directory
``dump_modify``           every keyword but ``format`` (a C format string given to printf)
                          and the image/movie keywords
``undump``                of a dump defined here
``compute``               a style of ``COMPUTE_STYLES`` (diagnostics; none takes a file)
``compute_modify``,       of a compute defined here
``uncompute``
``fix``                   only the output fixes ``FIX_STYLES`` (time, spatial, histogram and
                          correlation averages); the argument after a ``file`` keyword is a
                          file name in the run directory
``variable``              ``equal`` and ``atom`` styles (formulas); not ``file``, ``atomfile``,
                          ``getenv``, ``index``/``loop``/``string`` nor ``python``
``group``                 ``region``, ``type``, ``id``, ``molecule``, ``subtract``, ``union``,
                          ``intersect`` (not ``delete``)
``region``                ``block``, ``sphere``, ``cylinder``, ``cone``, ``plane``, ``prism``
                          (not ``mesh/tet``, which reads a file)
``thermo``, ``thermo_style``, ``thermo_modify``    output settings (not ``format``)
========================  ====================================================================

Everywhere: no ``$`` (LIGGGHTS substitutes variables into a command line before it parses
it, so a string variable could smuggle in a path), no quotes and no ``#`` (the engine's
quoting and comment rules would make the line read differently here and there), ASCII
only. The IDs a command defines or changes (fix, compute, dump, variable, group, region)
must be names of the user's own, not those the engine's input templates (``dem_inputs/``)
define: a ``variable drag_x atom 0`` would otherwise switch off the drag.

A file name is a plain name in the run directory: letters, digits, ``._-`` and the
LIGGGHTS wildcards ``*`` (time step) and ``%`` (processor); no directory part (so no
absolute path and no ``..``), not ending in ``.gz`` (LIGGGHTS writes those through
``popen("gzip ...")``). ``place_in_directory`` turns the names into paths in the run
directory when the commands are sent, and refuses a name that is, or matches, a symbolic
link there (a link would let the engine write outside).

The restriction is lifted only by the command line, never by a case file: ``bedload run
--allow-engine-commands`` (and ``bedload check --allow-engine-commands``) runs the CLI
inside ``unrestricted_engine_commands()``, a context that the case validation
(``DemConfig``) consults; the case and its stored configuration stay the same.
"""

from __future__ import annotations

import contextlib
import fnmatch
import os
import re
from contextvars import ContextVar
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

SETTING = "dem.extra_commands"

# the manual also lists atom and atom/vtk, which the installed build does not have
DUMP_STYLES = ("custom", "local", "xyz", "custom/vtk", "local/gran/vtk")
COMPUTE_STYLES = (
    "atom/molecule", "bond/local", "centro/atom", "cluster/atom", "cna/atom", "com", "com/molecule",
    "contact/atom", "coord/atom", "coord/gran", "displace/atom", "erotate", "erotate/asphere",
    "erotate/multisphere", "erotate/sphere", "erotate/sphere/atom", "erotate/superquadric",
    "group/group", "gyration", "gyration/molecule", "inertia/molecule", "ke", "ke/atom",
    "ke/multisphere", "msd", "msd/molecule", "msd/nongauss", "nparticles/tracer/region",
    "pair/gran/local", "pe", "pe/atom", "pressure", "property/atom", "property/local",
    "property/molecule", "rdf", "reduce", "reduce/region", "rigid", "slice", "stress/atom",
)
FIX_STYLES = ("ave/time", "ave/spatial", "ave/histo", "ave/correlate", "ave/atom")
VARIABLE_STYLES = ("equal", "atom")
GROUP_STYLES = ("region", "type", "id", "molecule", "subtract", "union", "intersect")
REGION_STYLES = ("block", "sphere", "cylinder", "cone", "plane", "prism")
# keywords whose value is a printf format string (a %n in it writes memory), or that only
# image/movie dumps take
DUMP_MODIFY_REFUSED = ("format", "image", "acolor", "adiam", "amap", "backcolor", "bcolor", "bdiam",
                       "boxcolor", "color", "bitrate", "framerate")
THERMO_MODIFY_REFUSED = ("format",)
COMMANDS = ("dump", "dump_modify", "undump", "compute", "compute_modify", "uncompute", "fix",
            "variable", "group", "region", "thermo", "thermo_style", "thermo_modify")

_ID = re.compile(r"[A-Za-z0-9_]+\Z")
_FILE_NAME = re.compile(r"[A-Za-z0-9_*%][A-Za-z0-9_.*%-]*\Z")
_LINE = re.compile(r"[ -~\t]*\Z")  # printable ASCII
_TEMPLATE_ID = re.compile(r"^\s*(fix|compute|variable|group|region|dump)\s+(\S+)", re.MULTILINE)
# ids the engine layer defines outside the templates (coupling.engine.bed)
ENGINE_IDS = frozenset({"all", "gone"})

_unrestricted: ContextVar[bool] = ContextVar("engine_commands_unrestricted", default=False)


class EngineCommandError(ValueError):
    """An engine command of a case file is not allowed (the message names it)."""


@contextlib.contextmanager
def unrestricted_engine_commands():
    """Within this context, case validation passes any engine command (CLI opt-in only)."""
    token = _unrestricted.set(True)
    try:
        yield
    finally:
        _unrestricted.reset(token)


def engine_commands_unrestricted() -> bool:
    """True inside ``unrestricted_engine_commands``."""
    return _unrestricted.get()


def reserved_ids() -> frozenset[str]:
    """IDs the engine's input templates (``dem_inputs/*.in``) and the engine layer define."""
    found = set(ENGINE_IDS)
    for entry in resources.files("dem_inputs").iterdir():
        if entry.name.endswith(".in"):
            found.update(m.group(2) for m in _TEMPLATE_ID.finditer(entry.read_text()))
    return frozenset(found)


@dataclass(frozen=True)
class EngineCommand:
    """An allowed engine command: its words and which of them are file names."""

    words: tuple[str, ...]
    file_positions: tuple[int, ...]


def _refuse(line: str, reason: str) -> EngineCommandError:
    return EngineCommandError(f"{SETTING} entry {line!r} is not allowed: {reason} "
                              f"(see README, 'Engine commands'; 'bedload run --allow-engine-commands' "
                              f"lifts this for your own files)")


def _one_of(line: str, what: str, value: str, allowed: tuple[str, ...]) -> None:
    if value not in allowed:
        raise _refuse(line, f"{what} {value!r} is not one of {', '.join(allowed)}")


def _own_id(line: str, what: str, value: str, reserved: frozenset[str]) -> None:
    if not _ID.match(value):
        raise _refuse(line, f"{what} {value!r} must be letters, digits and _")
    if value in reserved:
        raise _refuse(line, f"{what} {value!r} is one the engine itself defines")


def _file_name(line: str, name: str) -> None:
    if not _FILE_NAME.match(name) or name.endswith(".gz"):
        raise _refuse(line, f"file name {name!r} must be a plain name in the run directory "
                            "(letters, digits, ._-*%; no directory, no .gz)")


def parse_engine_command(line: str, reserved: frozenset[str] | None = None) -> EngineCommand:
    """Check one engine command against the allow-list; raise ``EngineCommandError``.

    Returns the command's words and the positions of its file names.
    """
    reserved = reserved_ids() if reserved is None else reserved
    if not isinstance(line, str) or "\n" in line or not _LINE.match(line):
        raise _refuse(str(line), "it must be one line of printable ASCII")
    for char, why in (("$", "variable substitution"), ('"', "quoting"), ("'", "quoting"), ("#", "comments")):
        if char in line:
            raise _refuse(line, f"{char!r} ({why}) is not allowed")
    words = tuple(line.split())
    if not words:
        raise _refuse(line, "it is empty")
    name = words[0]
    if name not in COMMANDS:
        raise _refuse(line, f"LIGGGHTS command {name!r} is not among the allowed {', '.join(COMMANDS)}")
    args = words[1:]

    def need(n: int) -> None:
        if len(args) < n:
            raise _refuse(line, f"{name} needs at least {n} arguments")

    files: list[int] = []
    if name == "dump":
        need(5)
        _own_id(line, "dump ID", args[0], reserved)
        _one_of(line, "dump style", args[2], DUMP_STYLES)
        _file_name(line, args[4])
        files.append(5)
    elif name in ("dump_modify", "undump", "compute_modify", "uncompute"):
        need(1)
        _own_id(line, "ID", args[0], reserved)
        refused = {"dump_modify": DUMP_MODIFY_REFUSED}.get(name, ())
        for word in args[1:]:
            if word in refused:
                raise _refuse(line, f"keyword {word!r} of {name} is not allowed")
    elif name == "compute":
        need(3)
        _own_id(line, "compute ID", args[0], reserved)
        _one_of(line, "compute style", args[2], COMPUTE_STYLES)
    elif name == "fix":
        need(3)
        _own_id(line, "fix ID", args[0], reserved)
        _one_of(line, "fix style", args[2], FIX_STYLES)
        for i, word in enumerate(words):
            if word == "file":
                if i + 1 >= len(words):
                    raise _refuse(line, "keyword 'file' needs a file name")
                _file_name(line, words[i + 1])
                files.append(i + 1)
    elif name == "variable":
        need(2)
        _own_id(line, "variable name", args[0], reserved)
        _one_of(line, "variable style", args[1], VARIABLE_STYLES)
    elif name == "group":
        need(2)
        _own_id(line, "group ID", args[0], reserved)
        _one_of(line, "group style", args[1], GROUP_STYLES)
    elif name == "region":
        need(2)
        _own_id(line, "region ID", args[0], reserved)
        _one_of(line, "region style", args[1], REGION_STYLES)
    elif name == "thermo_modify":
        for word in args:
            if word in THERMO_MODIFY_REFUSED:
                raise _refuse(line, f"keyword {word!r} of thermo_modify is not allowed")
    return EngineCommand(words, tuple(files))


def check_engine_commands(commands) -> None:
    """Check every entry of ``dem.extra_commands`` (nothing, inside the CLI opt-in)."""
    if engine_commands_unrestricted():
        return
    reserved = reserved_ids()
    for line in commands:
        parse_engine_command(line, reserved)


_SAFE_DIRECTORY = re.compile(r"[A-Za-z0-9_./+,:=@~-]+\Z")


def place_in_directory(line: str, directory: Path) -> str:
    """The command with its file names turned into paths inside ``directory``.

    A command that is not on the allow-list (only possible under the CLI opt-in) is
    returned as given. Raises ``EngineCommandError`` when a file name is, or matches, a
    symbolic link in ``directory``, or when the directory's path cannot be written into
    a LIGGGHTS command unchanged.
    """
    try:
        command = parse_engine_command(line)
    except EngineCommandError:
        if engine_commands_unrestricted():
            return line
        raise
    if not command.file_positions:
        return line
    directory = Path(directory).resolve()
    if not _SAFE_DIRECTORY.match(str(directory)):
        raise _refuse(line, f"the run directory {str(directory)!r} has characters a LIGGGHTS "
                            "command cannot carry; use a path of letters, digits and ._-/")
    words = list(command.words)
    for i in command.file_positions:
        # a dangling link counts too: the engine's fopen would create its target
        pattern = re.sub(r"[*%]+", "*", words[i])
        for entry in os.scandir(directory):
            if fnmatch.fnmatchcase(entry.name, pattern) and entry.is_symlink():
                raise _refuse(line, f"{entry.path!r} is a symbolic link")
        words[i] = str(directory / words[i])
    return " ".join(words)
