"""Input validation and run guards (issue "Reliability", items 3 and 4).

The fuzz test mutates a valid case file at random and runs ``bedload check`` on every
variant in a subprocess (validation, guards, building both phases on the real LIGGGHTS and
a few coupling intervals): each must end in a clean check (exit 0) or in one clear
exit-2 message that names a setting -- never a traceback, never a LIGGGHTS crash.
"""

from __future__ import annotations

import copy
import json
import math
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pytest

from coupling.config.case import Case, ConfigError, case_from_dict, load_case
from coupling.driver.guards import hertz_contact_time, preflight, rayleigh_time, response_time

BASE = {
    "name": "fuzz",
    "flow": {"slope": 0.03, "depth": 0.0385, "roughness": 0.005, "surface": "damped"},
    "grid": {"nx": 1, "ny": 32, "stretching": 1.0},
    "domain": {"length_x": 0.05, "width": 0.03},
    "particles": {"diameter": 0.005, "density": 2600.0, "added_mass": 0.5, "restitution": 0.8,
                  "friction": 0.4, "youngs_modulus": 5.0e6, "model": "saltation", "drag_law": "reference",
                  "streamwise_gravity": True},
    "bed": {"kind": "fixed", "crest_offset": 0.25},
    "dem": {"timestep": 2.0e-5},
    "dispersion": {"enabled": True, "c_u": 1.052, "c_v": 0.581},
    "coupling": {"interval": 1.0e-3, "source_window": 0.05, "two_way": True, "flow": "kepsilon"},
    "supply": {"q_s": 5.21e-4, "initial_grains": 10, "tolerance": 0.1},
    "run": {"sim_time": 1.0, "seed": 3},
}


def toml_value(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return json.dumps(value)
    if isinstance(value, float):
        return repr(value) if math.isfinite(value) else ("nan" if math.isnan(value) else ("inf" if value > 0 else "-inf"))
    if isinstance(value, list):
        return "[" + ", ".join(toml_value(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{" + ", ".join(f"{k} = {toml_value(v)}" for k, v in value.items()) + "}"
    return str(value)


def to_toml(data: dict) -> str:
    lines = []
    for key, value in data.items():
        if not isinstance(value, dict):
            lines.append(f"{key} = {toml_value(value)}")
    for key, value in data.items():
        if isinstance(value, dict):
            lines.append(f"\n[{key}]")
            lines += [f"{k} = {toml_value(v)}" for k, v in value.items()]
    return "\n".join(lines) + "\n"


# engine commands of dem.extra_commands (coupling.config.engine_commands): allowed ones that
# the engine accepts, and ones the allow-list refuses; a fuzzed list mixes them, and
# corrupts allowed ones with what must never pass (a path out, a substitution, a quote)
GOOD_COMMANDS = [
    "compute fz_ke all ke", "variable fz_v equal 2*3", "thermo_style custom step atoms ke",
    "thermo_modify lost ignore", "dump fz_d all custom 100000 fz.*.txt id type x y z",
    "dump fz_a all xyz 100000 fz.xyz", "region fz_r block INF INF INF INF INF INF",
    "variable fz_s atom sqrt(vx*vx+vy*vy)",
]
BAD_COMMANDS = [
    "shell touch fuzz-pwned", "python fz input 0 format s here", "include other.in", "log fuzz.log",
    "read_restart fz.restart", "write_restart fz.restart", "print hi file fz.txt", "fix fz all print 1 hi",
    "fix fz all addforce 1 0 0", "variable fz python f", "variable fz file fz.txt", "variable drag_x atom 0",
    "dump fz all custom 1 ../fz.txt id", "dump fz all custom 1 /tmp/fz.txt id", "dump fz all custom 1 fz.gz id",
    "fix fz all ave/time 1 1 1 c_thermo_temp file ../fz.txt", "thermo_modify format float %n",
    "group bed delete", "unfix lid", "run 100",
]
# what replaces the file name of an allowed dump (every one must be refused)
CORRUPTIONS = ["../fz", "/etc/fz", "${fz}", "$(1)", "sub/fz", "..", "fz.gz", '"x"', "'x'", "fz # x",
               "fz\nshell touch x"]


def mutate_engine_commands(rng: np.random.Generator, data: dict) -> str:
    """Set dem.extra_commands to a random mix; returns what was done."""
    n_good = int(rng.integers(0, 3))
    commands = [str(c) for c in rng.choice(GOOD_COMMANDS, size=n_good, replace=False)]
    how = str(rng.choice(["good", "bad", "corrupt", "retype"]))
    if how == "bad":
        commands.insert(int(rng.integers(len(commands) + 1)), str(rng.choice(BAD_COMMANDS)))
    elif how == "corrupt":
        good = str(rng.choice([c for c in GOOD_COMMANDS if c.startswith("dump")])).split(" ")
        good[5] = str(rng.choice(CORRUPTIONS))
        commands.append(" ".join(good))
    elif how == "retype":
        commands = [7, "shell ls", [1, 2]][int(rng.integers(3))]
    data["dem"]["extra_commands"] = commands
    return f"engine dem.extra_commands ({how})"


def mutate(rng: np.random.Generator, base: dict) -> tuple[str, dict]:
    data = copy.deepcopy(base)
    tables = [k for k, v in data.items() if isinstance(v, dict)]
    table = tables[rng.integers(len(tables))]
    keys = list(data[table])
    key = keys[rng.integers(len(keys))]
    value = data[table][key]
    kind = str(rng.choice(["remove", "add", "retype", "range", "perturb", "table"]))
    if kind == "remove":
        del data[table][key]
    elif kind == "add":
        data[table][f"unknown_{rng.integers(100)}"] = 1.0
    elif kind == "table":
        data[f"section_{rng.integers(100)}"] = {"x": 1}
    elif kind == "retype":
        options = ["text", True, [1, 2], {"a": 1}, 7]
        data[table][key] = options[rng.integers(len(options))]
    elif kind == "range":
        if isinstance(value, bool) or isinstance(value, str):
            data[table][key] = "bogus" if isinstance(value, str) else 3
        else:
            data[table][key] = float(rng.choice([-1.0, 0.0, 1e6, 1e-9, -1e3])) if isinstance(value, float) \
                else int(rng.choice([-5, 0, 10**7]))
    else:  # perturb within a factor of a few, often valid
        if isinstance(value, bool):
            data[table][key] = not value
        elif isinstance(value, (int, float)):
            factor = float(np.exp(rng.normal(0.0, 0.7)))
            data[table][key] = type(value)(value * factor) if isinstance(value, float) else max(1, int(value * factor))
        else:
            choices = {"surface": ["damped", "symmetry"], "model": ["saltation", "collision"],
                       "drag_law": ["reference", "di_felice"], "kind": ["fixed", "erodible"],
                       "flow": ["kepsilon", "log_law", "still"]}.get(key, [value])
            data[table][key] = str(rng.choice(choices))
    return f"{kind} {table}.{key}", data


def _check(path: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "coupling", "check", str(path), "--intervals", "3"],
                          capture_output=True, text=True, timeout=300, cwd=Path(__file__).resolve().parents[1])


def _in_process(main, path: Path) -> subprocess.CompletedProcess:
    import contextlib
    import io

    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(["check", str(path)])
    return subprocess.CompletedProcess(["check", str(path)], code, out.getvalue(), err.getvalue())


def test_fuzzed_case_files_end_cleanly(tmp_path):
    rng = np.random.default_rng(20261212)
    variants = []
    for i in range(200):
        what, data = mutate(rng, BASE)
        path = tmp_path / f"variant_{i:03d}.toml"
        path.write_text(to_toml(data))
        variants.append((what, path))
    # engine-command variants: dem.extra_commands of allowed, refused and corrupted commands
    for i in range(48):
        data = copy.deepcopy(BASE)
        what = mutate_engine_commands(rng, data)
        path = tmp_path / f"engine_{i:03d}.toml"
        path.write_text(to_toml(data))
        variants.append((what, path))
    # a handful of broken files too
    (tmp_path / "broken_syntax.toml").write_text("[flow\nslope = \n")
    variants.append(("syntax", tmp_path / "broken_syntax.toml"))
    (tmp_path / "binary.toml").write_bytes(b"\xff\xfe\x00garbage")
    variants.append(("binary", tmp_path / "binary.toml"))

    # Variants that fail validation end before LIGGGHTS is touched: run the CLI on them in
    # this process (fast); the valid ones build the real DEM in a subprocess, one for each
    # distinct case: many mutations leave the case as it was (a key removed that has the
    # same default, a perturbed value that rounds back), and two files that parse to the
    # same case give the engine the same input (27 of the 69 valid variants are the base
    # case itself). Every file is still parsed, in this process and by its subprocess twin.
    from coupling.tools.cli import main

    results = []
    to_run = {}  # parsed case -> the variants that parse to it
    for what, path in variants:
        try:
            case = load_case(path)
            preflight(case)
        except ConfigError:
            results.append(((what, path), _in_process(main, path)))
        except Exception as exc:  # anything else would be a traceback for the user
            raise AssertionError(f"{what} ({path.name}): {type(exc).__name__}: {exc}") from exc
        else:
            to_run.setdefault(json.dumps(case.to_dict(), sort_keys=True), []).append((what, path))
    groups = list(to_run.values())
    assert len(groups) >= 40, len(groups)  # distinct cases on the engine
    with ThreadPoolExecutor(max_workers=2) as pool:
        checked = list(pool.map(lambda group: _check(group[0][1]), groups))
    results += [(variant, proc) for group, proc in zip(groups, checked) for variant in group]
    outcomes = {0: 0, 2: 0}
    for (what, path), proc in results:
        assert "Traceback" not in proc.stderr, f"{what}: traceback\n{proc.stderr}"
        assert proc.returncode in (0, 2), f"{what} ({path.name}): exit {proc.returncode}\n{proc.stderr[-2000:]}"
        outcomes[proc.returncode] += 1
        if proc.returncode == 2:
            errors = [line for line in proc.stderr.splitlines() if line.startswith("bedload: error:")]
            assert len(errors) == 1, f"{what}: {proc.stderr}"
        else:
            assert "valid" in proc.stdout
    # the mutations exercise both outcomes
    assert outcomes[0] >= 20 and outcomes[2] >= 60, outcomes


@pytest.mark.parametrize("section,key,value,fragment", [
    ("particles", "diameter", 0.0, "particles.diameter = 0.0"),
    ("particles", "density", 900.0, "particles.density = 900.0"),
    ("flow", "slope", 0.6, "flow.slope = 0.6"),
    ("flow", "depth", 0.004, "flow.roughness = 0.005"),
    ("coupling", "interval", 1.05e-3, "multiple of dem.timestep"),
    ("grid", "ny", 4, "grid.ny = 4"),
    ("particles", "model", "sheet", "particles.model = 'sheet'"),
])
def test_bad_values_name_the_setting(section, key, value, fragment):
    data = copy.deepcopy(BASE)
    data[section][key] = value
    with pytest.raises(ConfigError, match=fragment.replace(".", r"\.").replace("(", r"\(")):
        case_from_dict(data)


def test_erodible_bed_needs_the_collision_model():
    data = copy.deepcopy(BASE)
    data["bed"]["kind"] = "erodible"
    with pytest.raises(ConfigError, match="erodible needs particles.model = 'collision'"):
        case_from_dict(data)


def test_unknown_keys_and_tables_are_refused():
    data = copy.deepcopy(BASE)
    data["flow"]["slop"] = 0.03
    with pytest.raises(ConfigError, match="no setting 'slop'"):
        case_from_dict(data)
    data = copy.deepcopy(BASE)
    data["flwo"] = {}
    with pytest.raises(ConfigError, match="unknown table or key 'flwo'"):
        case_from_dict(data)


def test_cli_reports_a_bad_case_in_one_line_with_exit_code_2(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text("[particles]\ndiameter = -0.005\n")
    proc = subprocess.run([sys.executable, "-m", "coupling", "run", str(path), "--out", str(tmp_path / "out")],
                          capture_output=True, text=True, cwd=Path(__file__).resolve().parents[1])
    assert proc.returncode == 2
    assert proc.stderr.strip().splitlines() == [
        "bedload: error: bad.toml: particles.diameter = -0.005 is not allowed: must be in [1e-5, 0.05] m"]


# -- guards --------------------------------------------------------------------------------
def test_guards_do_not_fire_on_the_builtin_cases():
    from coupling.tools.common import builtin_case_names, resolve_case

    for name in builtin_case_names():
        assert preflight(resolve_case(name)) == [], name


def test_dem_step_guard_against_the_hertz_contact_time():
    # 5 MPa with the 2e-5 s step of earlier versions resolves a contact at 10 u* with 36 steps;
    # 100 x stiffer, t_c / 6.3: 6 steps
    case = Case().replace(particles={"youngs_modulus": 5e8}, dem={"timestep": 2e-5})
    t_c = hertz_contact_time(case)
    assert t_c / case.dem.timestep < 20
    with pytest.raises(ConfigError, match=r"dem.timestep = 2e-05 s resolves a Hertz contact .* use dem.timestep <="):
        preflight(case)


def test_dem_step_guard_against_the_rayleigh_time():
    # For stiff grains (glass-like E) the Rayleigh time is the tighter limit: choose a step
    # between 0.3 T_R and t_c/20, where only the Rayleigh guard can fire.
    stiff = Case().replace(particles={"youngs_modulus": 1e12})
    t_r, t_c = rayleigh_time(stiff), hertz_contact_time(stiff)
    assert t_c / 20 > 0.3 * t_r
    dt = 0.5 * (t_c / 20 + 0.3 * t_r)
    case = stiff.replace(dem={"timestep": dt}, coupling={"interval": 1000 * dt})
    with pytest.raises(ConfigError, match="Rayleigh time"):
        preflight(case)


def test_coupling_interval_guard_against_the_grain_response_time():
    case = Case().replace(coupling={"interval": 0.02})
    assert 0.02 > 0.1 * response_time(case)
    with pytest.raises(ConfigError, match="grain response time"):
        preflight(case)


def test_fluid_cfl_guard():
    # the default DEM step (1e-3/192 s) divides the 4 ms interval and passes the contact guard
    case = Case().replace(grid={"nx": 200}, coupling={"interval": 4e-3})
    with pytest.raises(ConfigError, match="CFL"):
        preflight(case)


def test_an_engine_error_reaches_the_user_with_its_error_line_and_command(tmp_path):
    """A LIGGGHTS ERROR ends the engine's process; the supervising CLI names it."""
    path = tmp_path / "engine_error.toml"
    path.write_text('[domain]\nlength_x = 0.05\nwidth = 0.03\n[supply]\ninitial_grains = 5\ncontrol = false\n'
                    '[run]\nsim_time = 0.1\n[dem]\nextra_commands = ["fix bogus all nonexistent_style"]\n')
    # an unknown fix style is not on the allow-list of case-file commands: the opt-in of
    # the command line lets it reach the engine
    proc = subprocess.run([sys.executable, "-m", "coupling", "run", str(path), "--out", str(tmp_path / "out"),
                           "--no-progress", "--allow-engine-commands"], capture_output=True, text=True,
                          cwd=Path(__file__).resolve().parents[1], timeout=120)
    assert proc.returncode == 4
    assert "Traceback" not in proc.stderr
    message = proc.stderr.strip().splitlines()[-1]
    assert 'ERROR: Invalid fix style: "nonexistent_style"' in message
    assert "last LIGGGHTS command: 'fix bogus all nonexistent_style'" in message


def test_runaway_grains_stop_the_run_cleanly_and_keep_a_checkpoint(tmp_path):
    """A force of 100 N on every grain (60 000 g on the default 5 mm grain), switched on at
    0.1 s, makes the grains run away within an interval: the run stops with exit code 3, says
    why, and keeps its checkpoint and the profiles recorded before (at 0.05 and 0.1 s).

    The force must drive the grains past the guard's 50 m/s against their drag. A 5 mm grain
    moving at 50 m/s through water has a drag of 12 N (the standard curve, C_D = 0.49 at
    Re = 2.5e5); 100 N balances the drag only at about 160 m/s. Under the 1 N this test
    applied from the start until 2026-12-21 (terminal speed 14 m/s) the run reached its stop
    time on this machine, with 40 m/s the fastest grain of its snapshots."""
    path = tmp_path / "runaway.toml"
    path.write_text('[domain]\nlength_x = 0.05\nwidth = 0.03\n[supply]\ninitial_grains = 5\ncontrol = false\n'
                    'max_spinup = 0.2\nmin_spinup = 0.0\n[run]\nsim_time = 0.5\n'
                    '[dem]\nextra_commands = ["variable kick equal 100.0*(time>0.1)", '
                    '"fix kick all addforce v_kick 0.0 0.0"]\n')
    out = tmp_path / "out"
    # fix addforce changes the model, so it is not on the allow-list: the opt-in lets it through
    proc = subprocess.run([sys.executable, "-m", "coupling", "run", str(path), "--out", str(out), "--no-progress",
                           "--json", "--allow-engine-commands"], capture_output=True, text=True,
                          cwd=Path(__file__).resolve().parents[1], timeout=300)
    assert proc.returncode == 3, proc.stderr[-2000:]
    assert "Traceback" not in proc.stderr
    summary = json.loads(proc.stdout.strip().splitlines()[-1])
    assert "the DEM blew up" in summary["stop_reason"]
    assert (out / "checkpoint" / "state.h5").is_file()
    import h5py

    with h5py.File(out / "run.h5", "r") as h5:
        assert h5["profiles/time"].shape[0] >= 1


def test_grains_that_leave_the_domain_are_counted(tmp_path):
    from coupling.coupler.coupler import Coupler
    from coupling.engine.bed import MOBILE_TYPE
    from coupling.engine.liggghts import Liggghts

    case = Case().replace(domain={"length_x": 0.05, "width": 0.03}, supply={"q_s": 0.0})
    with Liggghts(tmp_path / "log") as lmp, Coupler(case, lmp) as c:
        c.add_grains(10)
        c.step()
        assert c.grains_lost == 0
        # no lid: grains thrown upward leave through the top of the box (the fix averaging the
        # lid's force goes first: LIGGGHTS does not check that a fix it reads still exists)
        lmp.command("unfix lid_touch")
        lmp.command("unfix lid")
        c.needs_setup = True  # a changed fix list needs a setup run
        mobile = lmp.atom_array("type") == MOBILE_TYPE
        v = lmp.atom_array("v")
        v[np.flatnonzero(mobile)[:4], 1] = 8.0
        for _ in range(40):
            c.step()
        assert c.grains_lost == 4
        assert c.dem.mobile_count() == 6
