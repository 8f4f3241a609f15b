"""The ``bedload`` command line.

Subcommands: run, cases, report, verify, clearwater, bench, doctor. A user mistake (a
bad setting, a missing file, an existing run directory) ends with exit code 2 and one
message, never a traceback; a run stopped by a guard ends with exit code 3 and its
reason; a failure of the engine is reported with its ERROR line and the command that
caused it.

``--allow-engine-commands`` (run, check) lifts the allow-list of the case's LIGGGHTS
commands (``coupling.config.engine_commands``) for this invocation only.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import logging
import os
import subprocess
import sys
from pathlib import Path

from coupling.config.engine_commands import unrestricted_engine_commands
from coupling.config.settings import BedKind
from coupling.tools.common import UserError, builtin_case_names, mpi_comm, resolve_case, under_mpirun

EXIT_USAGE = 2
EXIT_STOPPED = 3

log = logging.getLogger("bedload")


# -- cases -------------------------------------------------------------------------------
def cmd_cases(args) -> int:
    from coupling.config.case import Case

    rows = []
    for name in builtin_case_names():
        case = resolve_case(name)
        rows.append({"case": name, "model": case.particles.model, "bed": case.bed.kind, "slope": case.flow.slope,
                     "depth": case.flow.depth, "diameter": case.particles.diameter, "q_s": case.supply.q_s,
                     "shields": round(case.shields, 4), "sim_time": case.run.sim_time})
    if args.defaults:
        data = Case().to_dict()
        print(json.dumps(data, indent=2) if args.json else _toml_dump(data))
        return 0
    if args.json:
        print(json.dumps(rows))
        return 0
    print(f"{'case':<8}{'model':<11}{'bed':<10}{'slope':>7}{'depth[m]':>10}{'q_s[m2/s]':>11}{'Shields':>9}"
          f"{'sim_time[s]':>12}")
    for r in rows:
        print(f"{r['case']:<8}{r['model']:<11}{r['bed']:<10}{r['slope']:>7.3f}{r['depth']:>10.4f}"
              f"{r['q_s']:>11.3e}{r['shields']:>9.3f}{r['sim_time']:>12.1f}")
    return 0


def _toml_dump(data: dict) -> str:
    lines = [f'name = "{data["name"]}"']
    for section, values in data.items():
        if not isinstance(values, dict):
            continue
        lines.append(f"\n[{section}]")
        for k, v in values.items():
            lines.append(f"{k} = {json.dumps(v)}")
    return "\n".join(lines)


# -- run -----------------------------------------------------------------------------------
SUPERVISED = "BEDLOAD_SUPERVISED"
EXIT_ENGINE = 4


def _set_parent_death_signal() -> None:
    """In the child: die with the supervisor (Linux prctl PR_SET_PDEATHSIG = SIGKILL)."""
    import ctypes
    import signal

    try:
        ctypes.CDLL(None).prctl(1, signal.SIGKILL)
    except (OSError, AttributeError):
        pass


def supervise(command: list[str], out: Path, env: dict | None = None) -> int:
    """Run ``command`` (the run itself) in a child process and report an engine failure.

    A LIGGGHTS ERROR ends the process that holds the engine (no exception reaches Python),
    so the run happens in a child: when it dies without a summary, this process names the
    ERROR line of the engine's log and the last command of the journal. SIGINT and SIGTERM
    are passed on (once) to the child, which checkpoints and stops; the child dies with its
    supervisor.
    """
    import signal

    child_env = dict(env or os.environ)
    child_env[SUPERVISED] = "1"
    proc = subprocess.Popen(command, env=child_env, process_group=0, preexec_fn=_set_parent_death_signal)

    def forward(signum, frame):
        try:
            proc.send_signal(signum)
        except ProcessLookupError:
            pass

    previous = {s: signal.signal(s, forward) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        code = proc.wait()
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)
    if code in (0, EXIT_USAGE, EXIT_STOPPED, 130):
        return code
    print(f"bedload: error: {engine_failure(out, code)}", file=sys.stderr)
    return EXIT_ENGINE


def engine_failure(out: Path, code: int) -> str:
    """What the run directory tells of a run that died (engine ERROR line, last command)."""
    from coupling.engine.liggghts import last_error_in

    error = None
    for name in ("liggghts.log", "liggghts.log.screen"):
        error = error or last_error_in(out / name)
    last = None
    journal = out / "journal.in"
    if journal.is_file():
        lines = [line for line in journal.read_text(errors="replace").splitlines() if line.strip()]
        last = lines[-1] if lines else None
    how = f"exit code {code}" if code >= 0 else f"signal {-code}"
    if error:
        message = f"the DEM engine stopped the run ({how}): {error}"
    else:
        message = (f"the run died ({how}) without an engine message (an error raised on one rank is "
                   "written nowhere, or the process was killed)")
    if last:
        message += f"; last LIGGGHTS command: {last!r}"
    return message + f". Logs: {out}/liggghts.log, {out}/run.log"


def _case_and_run_directory(args):
    """The case of ``bedload run`` with its command-line changes, and its run directory."""
    from coupling.config.case import ConfigError

    try:
        case = resolve_case(args.case)
        changes = {}
        if args.model:
            changes["particles"] = {"model": args.model}
        if args.sim_time is not None:
            changes["run"] = {"sim_time": args.sim_time}
        if args.seed is not None:
            changes.setdefault("run", {})["seed"] = args.seed
        if changes:
            case = case.replace(**changes)
    except ConfigError as exc:
        raise UserError(str(exc)) from None
    return case, Path(args.out or Path("runs") / f"{case.name}-{case.particles.model}")


def _refuse_existing(out: Path, force: bool) -> None:
    if out.exists() and any(out.iterdir()) and not force:
        raise UserError(f"run directory {str(out)!r} exists; use --force to overwrite or --out to choose another")


def cmd_run(args) -> int:
    if args.ranks and args.ranks > 1 and not under_mpirun():
        return _launch_mpi(args.ranks, args)
    from coupling.config.case import ConfigError
    from coupling.driver.run import Run, RunDirectoryExists

    supervise_here = not os.environ.get(SUPERVISED) and not under_mpirun()
    if args.resume:
        if supervise_here:
            return supervise([sys.executable, "-m", "coupling", *sys.argv[1:]], Path(args.resume))
        return _resume_run(args)
    case, out = _case_and_run_directory(args)
    if supervise_here:
        _refuse_existing(out, args.force)
        return supervise([sys.executable, "-m", "coupling", *sys.argv[1:]], out)
    comm = mpi_comm()
    rank = 0 if comm is None else comm.Get_rank()
    if rank == 0:
        _refuse_existing(out, args.force)
        out.mkdir(parents=True, exist_ok=True)
        (out / "run.log").unlink(missing_ok=True)
    _log_to(out / "run.log" if rank == 0 else None, quiet=args.json)
    try:
        from coupling.driver.guards import preflight
        for warning in preflight(case):
            log.warning("%s", warning)
        run = Run(case, out, comm=comm, progress=not args.no_progress, force=True,
                  command=" ".join(sys.argv))
        summary = run.execute()
    except RunDirectoryExists as exc:
        raise UserError(str(exc)) from None
    except ConfigError as exc:
        raise UserError(str(exc)) from None
    return _report_run(args, summary, out, rank, run)


def _report_run(args, summary: dict, out: Path, rank: int, run) -> int:
    if rank != 0:
        return 0
    if args.json:
        print(json.dumps(summary))
    else:
        print(_format_summary(summary, out))
    reason = summary.get("stop_reason", "")
    if reason.startswith("interrupted") and run.last_checkpoint_time is not None:
        print(f"bedload: run {reason} at t = {run.coupler.time:.3f} s; checkpoint written at "
              f"t = {run.last_checkpoint_time:.3f} s. Continue with: bedload run --resume {out}", file=sys.stderr)
    return 0 if reason in ("stop_time",) else EXIT_STOPPED


def _resume_run(args) -> int:
    """``bedload run --resume DIR``: continue the run of DIR from its last checkpoint."""
    from coupling.config.case import ConfigError
    from coupling.driver.checkpoint import CheckpointFormatError, NoCheckpoint, read_checkpoint
    from coupling.driver.run import Run

    given = [name for name, value in (("a case", args.case), ("--model", args.model), ("--sim-time", args.sim_time),
                                      ("--seed", args.seed), ("--out", args.out), ("--force", args.force))
             if value not in (None, False)]
    if given:
        raise UserError(f"--resume continues a run as it was started: drop {', '.join(given)}")
    out = Path(args.resume)
    if not out.is_dir():
        raise UserError(f"run directory {str(out)!r} does not exist")
    try:
        state = read_checkpoint(out)
    except (NoCheckpoint, CheckpointFormatError) as exc:
        raise UserError(f"cannot resume: {exc}") from None
    done = out / "summary.json"
    if done.is_file():
        try:
            finished = json.loads(done.read_text()).get("stop_reason") == "stop_time"
        except (OSError, ValueError):
            finished = False
        if finished:
            raise UserError(f"the run in {str(out)!r} is complete (summary.json says stop_time); nothing to resume")
    comm = mpi_comm()
    rank = 0 if comm is None else comm.Get_rank()
    _log_to(out / "run.log" if rank == 0 else None, quiet=args.json)
    log.info("resuming %s from t = %.6f s", out, state["time"])
    try:
        run = Run.resume(out, comm=comm, progress=not args.no_progress, command=" ".join(sys.argv))
        summary = run.execute()
    except (ConfigError, ValueError, NoCheckpoint) as exc:
        raise UserError(f"cannot resume {str(out)!r}: {exc}") from None
    return _report_run(args, summary, out, rank, run)


def _format_summary(s: dict, out: Path) -> str:
    def f(v, fmt):
        return "n/a" if v is None else format(v, fmt)
    lines = [f"{s['case']} ({s['model']} model, {s['bed']} bed): {s['stop_reason']}",
             f"  measured {s['sim_time']:.2f} s after {s['spinup_time']:.2f} s spin-up, {s['n_mobile']} mobile grains",
             f"  U_mean = {s['U_mean']:.4f} m/s (clear water {s['U_mean_clear_water']:.4f}), "
             f"u* = {s['u_star']:.4f} m/s, Shields = {s['shields']:.3f}",
             f"  q_s = {s['q_s']:.3e} m2/s (target {f(s['q_s_target'], '.3e')}), "
             f"H_mean = {f(s['H_mean'], '.4f')} m, H_max = {f(s['H_max'], '.4f')} m",
             f"  grain contacts = {s['grain_contacts']:.1f}, steady = {s['steady_state'].get('steady')}, "
             f"wall time {s['wall_time']:.1f} s",
             f"  results in {out}/"]
    return "\n".join(lines)


def _launch_mpi(ranks: int, args) -> int:
    import shutil

    mpirun = shutil.which("mpirun")
    if mpirun is None:
        raise UserError("--ranks needs mpirun (apt-get install openmpi-bin) and mpi4py")
    cleaned, skip = [], False
    for a in sys.argv[1:]:
        if skip:
            skip = False
            continue
        if a == "--ranks":
            skip = True
            continue
        if a.startswith("--ranks="):
            continue
        cleaned.append(a)
    from coupling.tools.doctor import mpi_env

    cmd = [mpirun, "-np", str(ranks), sys.executable, "-m", "coupling"] + cleaned
    if args.resume:
        out = Path(args.resume)
    else:
        _, out = _case_and_run_directory(args)
        _refuse_existing(out, args.force)
    return supervise(cmd, out, env=mpi_env())


def _log_to(path: Path | None, quiet: bool) -> None:
    root = logging.getLogger()
    root.setLevel(logging.INFO)
    fmt = logging.Formatter("%(asctime)s %(levelname)s %(name)s: %(message)s")
    if path is not None:
        fh = logging.FileHandler(path)
        fh.setFormatter(fmt)
        root.addHandler(fh)
    sh = logging.StreamHandler(sys.stderr)
    sh.setLevel(logging.WARNING)
    sh.setFormatter(logging.Formatter("bedload: %(levelname)s: %(message)s"))
    root.addHandler(sh)


def cmd_check(args) -> int:
    """Validate a case, run the guards, build both phases and advance a few intervals."""
    import tempfile

    from coupling.config.case import ConfigError
    from coupling.coupler.coupler import Coupler
    from coupling.driver.guards import preflight
    from coupling.engine.liggghts import Liggghts

    try:
        case = resolve_case(args.case)
        warnings = preflight(case)
    except ConfigError as exc:
        raise UserError(str(exc)) from None
    for w in warnings:
        print(f"bedload: warning: {w}", file=sys.stderr)
    with tempfile.TemporaryDirectory() as tmp:
        with Liggghts(Path(tmp) / "liggghts.log", journal=Path(tmp) / "journal.in") as lmp, \
                Coupler(case, lmp) as coupler:
            if case.bed.kind is BedKind.FIXED:
                coupler.add_grains(max(1, min(case.supply.initial_grains or 20, 200)))
            for _ in range(args.intervals):
                coupler.step()
            n = coupler.dem.mobile_count()
    print(f"{case.name}: valid; DEM and fluid built, {args.intervals} coupling intervals run with {n} mobile grains")
    return 0


# -- other commands -------------------------------------------------------------------------
def cmd_doctor(args) -> int:
    from coupling.tools.doctor import diagnose, format_report

    report = diagnose()
    print(json.dumps(report) if args.json else format_report(report))
    return 0 if report["usable"] else 1


def cmd_clearwater(args) -> int:
    from cfd.clearwater import clearwater_json

    try:
        result = clearwater_json(slope=args.slope, depth=args.depth, ks=args.ks, nx=args.nx, ny=args.ny)
    except ValueError as exc:
        raise UserError(str(exc)) from None
    if args.json:
        print(json.dumps(result))
        return 0
    print(f"u* = {result['u_star']:.5f} m/s, U_mean = {result['U_mean']:.5f} m/s")
    p = result["profile"]
    print(f"{'y[m]':>10}{'U[m/s]':>10}{'k[m2/s2]':>12}{'eps[m2/s3]':>12}{'nu_t[m2/s]':>12}{'-uv[m2/s2]':>12}")
    for row in zip(p["y"], p["U"], p["k"], p["eps"], p["nu_t"], p["reynolds_stress"]):
        print(f"{row[0]:>10.5f}{row[1]:>10.4f}{row[2]:>12.3e}{row[3]:>12.3e}{row[4]:>12.3e}{row[5]:>12.3e}")
    return 0


def cmd_verify(args) -> int:
    import tempfile

    from coupling.engine.liggghts import _stdout_to
    from coupling.tools.verify import CHECKS, format_checks, run_checks

    unknown = set(args.only or ()) - set(CHECKS)
    if unknown:
        raise UserError(f"unknown check(s) {', '.join(sorted(unknown))}; known: {', '.join(CHECKS)}")
    # several engine instances open in this process; LIGGGHTS then prints style-table
    # warnings on stdout, which must not mix with the report
    with tempfile.TemporaryDirectory() as tmp, _stdout_to(Path(tmp) / "engine.stdout"):
        checks = run_checks(only=args.only)
    print(json.dumps(checks) if args.json else format_checks(checks))
    return 0 if all(c["passed"] for c in checks) else 1


def cmd_report(args) -> int:
    from coupling.tools.report import make_report

    for d in args.run_dirs:
        if not (Path(d) / "run.h5").is_file():
            raise UserError(f"{d!r} is not a run directory (no run.h5)")
    if args.observations and not Path(args.observations).is_file():
        raise UserError(f"observations file {args.observations!r} does not exist")
    try:
        page = make_report([Path(d) for d in args.run_dirs], out=Path(args.out), observations=args.observations)
    except ValueError as exc:
        raise UserError(str(exc)) from None
    print(page)
    return 0


def cmd_bench(args) -> int:
    from coupling.tools.bench import format_bench, run_bench

    result = run_bench(case_name=args.case, quick=args.quick, ranks=args.ranks)
    print(json.dumps(result) if args.json else format_bench(result))
    return 0


ENGINE_COMMANDS_HELP = ("pass the case's dem.extra_commands to LIGGGHTS without the allow-list "
                        "(only for case files you wrote yourself: a command such as 'shell' can run "
                        "any program)")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="bedload", description="CFD-DEM bed-load transport on LIGGGHTS")
    sub = parser.add_subparsers(dest="command")

    p = sub.add_parser("run", help="run a case (default: the built-in default case)")
    p.add_argument("case", nargs="?", help="built-in case name or a .toml file")
    p.add_argument("--model", choices=["saltation", "collision"])
    p.add_argument("--sim-time", type=float, help="simulated time of the measured phase [s]")
    p.add_argument("--seed", type=int)
    p.add_argument("--out", help="run directory (default runs/CASE-MODEL)")
    p.add_argument("--force", action="store_true", help="overwrite an existing run directory")
    p.add_argument("--resume", metavar="DIR", help="continue the run of DIR from its last checkpoint "
                   "(the case is read from the checkpoint)")
    p.add_argument("--json", action="store_true", help="print the summary as JSON (last line)")
    p.add_argument("--ranks", type=int, default=0, help="launch on N MPI ranks through mpirun")
    p.add_argument("--no-progress", action="store_true")
    p.add_argument("--allow-engine-commands", action="store_true", help=ENGINE_COMMANDS_HELP)
    p.set_defaults(func=cmd_run)

    p = sub.add_parser("check", help="validate a case and try it: build both phases, run a few intervals")
    p.add_argument("case", nargs="?", help="built-in case name or a .toml file")
    p.add_argument("--intervals", type=int, default=5)
    p.add_argument("--allow-engine-commands", action="store_true", help=ENGINE_COMMANDS_HELP)
    p.set_defaults(func=cmd_check)

    p = sub.add_parser("cases", help="list the built-in cases")
    p.add_argument("--json", action="store_true")
    p.add_argument("--defaults", action="store_true", help="print every setting with its default")
    p.set_defaults(func=cmd_cases)

    p = sub.add_parser("report", help="figures and a report page for run directories")
    p.add_argument("run_dirs", nargs="+")
    p.add_argument("--observations", help="CSV of measured profiles (y, U) or transport rates")
    p.add_argument("--out", default="report")
    p.set_defaults(func=cmd_report)

    p = sub.add_parser("verify", help="the verification suite")
    p.add_argument("--json", action="store_true")
    p.add_argument("--only", nargs="*", help="names of the checks to run")
    p.set_defaults(func=cmd_verify)

    p = sub.add_parser("clearwater", help="steady clear-water k-epsilon solution")
    p.add_argument("--slope", type=float, required=True)
    p.add_argument("--depth", type=float, required=True)
    p.add_argument("--ks", type=float, default=0.005)
    p.add_argument("--nx", type=int, default=1)
    p.add_argument("--ny", type=int, default=32)
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_clearwater)

    p = sub.add_parser("bench", help="benchmark: coupled run against LIGGGHTS alone")
    p.add_argument("--case", default="default")
    p.add_argument("--quick", action="store_true", help="tiny configuration (for tests)")
    p.add_argument("--ranks", type=int, default=2)
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_bench)

    p = sub.add_parser("doctor", help="check the installation")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_doctor)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return EXIT_USAGE
    # the opt-in is a property of this invocation, never of the case: the case validation
    # consults the context (coupling.config.engine_commands); a supervised or MPI child
    # gets the same command line and so the same opt-in
    unrestricted = (unrestricted_engine_commands() if getattr(args, "allow_engine_commands", False)
                    else contextlib.nullcontext())
    try:
        with unrestricted:
            return args.func(args)
    except UserError as exc:
        print(f"bedload: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print("bedload: interrupted; results written so far are kept", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
