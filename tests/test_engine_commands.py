"""Case files are data: the engine commands of a case file (issue 14, point 1).

``dem.extra_commands`` reaches LIGGGHTS only through the allow-list of
``coupling.config.engine_commands``; a refused command ends ``bedload run`` with exit 2
and one line naming the setting and the command, before anything reaches the engine, and
leaves no file behind (the filesystem is listed before and after).
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from coupling.config.case import Case, ConfigError
from coupling.config.engine_commands import (EngineCommandError, parse_engine_command, place_in_directory,
                                             reserved_ids, unrestricted_engine_commands)

ROOT = Path(__file__).resolve().parents[1]
SMALL_CASE = ('[domain]\nlength_x = 0.05\nwidth = 0.03\n[supply]\ninitial_grains = 5\ncontrol = false\n'
              '[run]\nsim_time = 0.1\n')


def _tree(root: Path) -> set[str]:
    return {str(p.relative_to(root)) for p in root.rglob("*")}


def _run_case(tmp_path: Path, command: str, *options: str) -> subprocess.CompletedProcess:
    """``bedload run`` of a small case with one extra command, from a working directory
    ``work`` inside ``tmp_path`` and a run directory ``work/out``."""
    work = tmp_path / "work"
    work.mkdir()
    case = work / "case.toml"
    case.write_text(SMALL_CASE + f"[dem]\nextra_commands = [{command!r}]\n".replace("'", '"'))
    return subprocess.run([sys.executable, "-m", "coupling", "run", str(case), "--out", str(work / "out"),
                           "--no-progress", *options], capture_output=True, text=True, cwd=work, timeout=120,
                          env={**os.environ, "PYTHONPATH": str(ROOT)})


@pytest.mark.parametrize("template,name", [
    ("shell touch {victim}", "shell"),
    ("python pwn input 0 format s here {victim}", "python"),
    ("dump mine all custom 1 ../elsewhere id x y z", "dump"),
])
def test_a_refused_command_ends_with_exit_2_one_line_and_no_file(tmp_path, template, name):
    victim = tmp_path / "pwned"
    command = template.format(victim=victim)
    proc = _run_case(tmp_path, command)
    assert proc.returncode == 2, proc.stderr
    assert "Traceback" not in proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert lines[0].startswith("bedload: error: case.toml: dem.extra_commands entry ")
    assert repr(command) in lines[0] and "is not allowed" in lines[0]
    # nothing but the case file exists: no victim, no ../elsewhere, no run directory
    assert _tree(tmp_path) == {"work", "work/case.toml"}
    assert not victim.exists() and not (tmp_path / "elsewhere").exists()


@pytest.mark.parametrize("line", [
    "dump mine all custom 100 grains.*.txt id type x y z vx vy",
    "dump mine all xyz 50 dump.%.xyz",
    "dump_modify mine sort id append yes",
    "undump mine",
    "compute myke all ke",
    "compute mycontacts all contact/atom",
    "uncompute myke",
    "fix avg all ave/time 50 1 50 c_myke file ke_average.txt",
    "fix prof all ave/spatial 100 1 100 y lower 0.001 vx file profile.txt",
    "variable speed atom sqrt(vx*vx+vy*vy)",
    "variable half equal c_myke/2",
    "group high region top",
    "region top block INF INF 0.02 INF INF INF",
    "thermo 500",
    "thermo_style custom step atoms ke",
    "thermo_modify lost ignore flush yes",
])
def test_the_allowed_commands_pass(line):
    parse_engine_command(line)


@pytest.mark.parametrize("line,fragment", [
    ("shell touch x", "command 'shell'"),
    ("python f input 0 format s", "command 'python'"),
    ("include other.in", "command 'include'"),
    ("read_restart other.restart", "command 'read_restart'"),
    ("read_data data.txt", "command 'read_data'"),
    ("write_restart here.restart", "command 'write_restart'"),
    ("write_dump all atom here.txt", "command 'write_dump'"),
    ("log /tmp/log.txt", "command 'log'"),
    ("print hello file x.txt", "command 'print'"),
    ("fix out all print 100 hello file x.txt", "fix style 'print'"),
    ("fix push all addforce 1.0 0.0 0.0", "fix style 'addforce'"),
    ("variable v python f", "variable style 'python'"),
    ("variable v file values.txt", "variable style 'file'"),
    ("variable v getenv HOME", "variable style 'getenv'"),
    ("variable drag_x atom 0", "engine itself defines"),
    ("fix drag all ave/atom 1 1 1 vx", "engine itself defines"),
    ("group bed delete", "engine itself defines"),
    ("group mine delete", "group style 'delete'"),
    ("region mesh mesh/tet file mesh.vtk scale 1", "region style 'mesh/tet'"),
    ("dump mine all custom 1 /tmp/abs.txt id", "file name '/tmp/abs.txt'"),
    ("dump mine all custom 1 ../up.txt id", "file name '../up.txt'"),
    ("dump mine all custom 1 sub/dir.txt id", "file name 'sub/dir.txt'"),
    ("dump mine all custom 1 ..", "file name '..'"),
    ("dump mine all custom 1 x.gz id", "file name 'x.gz'"),
    ("dump mine all image 1 x.jpg type type", "dump style 'image'"),
    ("dump mine all movie 1 x.mpg type type", "dump style 'movie'"),
    ("fix avg all ave/time 1 1 1 c_ke file ../ke.txt", "file name '../ke.txt'"),
    ("fix avg all ave/time 1 1 1 c_ke file", "needs a file name"),
    ("dump mine all custom 1 ${f} id", "'$'"),
    ("variable f equal $(1+1)", "'$'"),
    ('dump mine all custom 1 "../x y" id', "quoting"),
    ("thermo 100 # shell touch x", "comments"),
    ("thermo_modify format float %n", "keyword 'format'"),
    ("dump_modify mine format %n", "keyword 'format'"),
    ("dump mine all custom 1", "at least 5 arguments"),
    ("compute c all ke\nshell touch x", "one line"),
    ("", "empty"),
])
def test_the_refused_commands_name_the_setting_and_the_command(line, fragment):
    with pytest.raises(EngineCommandError) as info:
        parse_engine_command(line)
    message = str(info.value)
    assert message.startswith(f"dem.extra_commands entry {line!r} is not allowed")
    assert fragment in message, message
    assert "\n" not in message.replace(repr(line), "")


def test_the_case_refuses_them_at_construction():
    with pytest.raises(ConfigError, match=r"dem\.extra_commands entry 'shell touch x' is not allowed"):
        Case().replace(dem={"extra_commands": ["shell touch x"]})


def test_the_reserved_ids_are_those_of_the_engine_templates():
    ids = reserved_ids()
    # written out from dem_inputs/drag_hook.in, lid.in, contacts.in and bed_fixed.in
    assert {"drag", "drag_x", "drag_y", "drag_z", "drag_add", "lid", "contacts", "bed", "frozen"} <= ids


def test_file_names_are_placed_in_the_run_directory(tmp_path):
    line = "dump mine all custom 100 grains.*.txt id x"
    placed = place_in_directory(line, tmp_path)
    assert placed == f"dump mine all custom 100 {tmp_path.resolve()}/grains.*.txt id x"
    assert place_in_directory("compute myke all ke", tmp_path) == "compute myke all ke"
    line = "fix avg all ave/time 1 1 1 c_ke file ke.txt ave running"
    assert place_in_directory(line, tmp_path).split() == [
        "fix", "avg", "all", "ave/time", "1", "1", "1", "c_ke", "file", f"{tmp_path.resolve()}/ke.txt", "ave",
        "running"]


def test_a_symbolic_link_in_the_run_directory_is_refused(tmp_path):
    outside = tmp_path / "outside"
    outside.mkdir()
    run_dir = tmp_path / "run"
    run_dir.mkdir()
    (run_dir / "grains.100.txt").symlink_to(outside / "target")
    with pytest.raises(EngineCommandError, match="symbolic link"):
        place_in_directory("dump mine all custom 100 grains.*.txt id x", run_dir)
    (run_dir / "ke.txt").symlink_to(outside / "ke.txt")
    with pytest.raises(EngineCommandError, match="symbolic link"):
        place_in_directory("fix avg all ave/time 1 1 1 c_ke file ke.txt", run_dir)


def test_the_opt_in_is_a_context_not_a_case_setting():
    with unrestricted_engine_commands():
        case = Case().replace(dem={"extra_commands": ["fix push all addforce 1.0 0.0 0.0"]})
    assert "allow" not in str(case.to_dict()).lower()
    # outside the context the same case is refused again (e.g. when it is read back)
    with pytest.raises(ConfigError, match="fix style 'addforce'"):
        Case().replace(dem={"extra_commands": list(case.dem.extra_commands)})
