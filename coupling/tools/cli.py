"""The ``bedload`` command line.

Subcommands: run, cases, report, verify, clearwater, bench, doctor. A user mistake (a
bad setting, a missing file, an existing run directory, one that cannot be written) ends
with exit code 2 and one message, never a traceback; a run stopped by a guard ends with
exit code 3 and its reason; a run whose engine or one of whose ranks died ends with exit
code 4, reported by the supervising process with the rank, its ERROR line or signal and
the command that caused it; a run whose output could not be written (a full disk) ends
with exit code 5, naming the file and the cause. Under mpirun, a rank that fails stops
every rank (``MPI_Abort``).

``bedload run CASE --seeds N`` runs N seeds one after another into one directory and
summarises them (``coupling.driver.seeds``).

``--allow-engine-commands`` (run, check) lifts the allow-list of the case's LIGGGHTS
commands (``coupling.config.engine_commands``) for this invocation only.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import logging
import os
import re
import subprocess
import sys
import threading
from pathlib import Path

from coupling.config.engine_commands import unrestricted_engine_commands
from coupling.config.settings import BedKind
from coupling.kernels import native
from coupling.tools.common import UserError, builtin_case_names, mpi_comm, resolve_case, under_mpirun, world_rank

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
                     "shields": round(case.shields, 4), "sim_time": case.run.sim_time,
                     "flow": case.coupling.flow, "density": case.particles.density,
                     "spinup_time": case.supply.max_spinup if case.bed.kind == "erodible" else None})
    if args.defaults:
        data = Case().to_dict()
        print(json.dumps(data, indent=2) if args.json else _toml_dump(data))
        return 0
    if args.json:
        print(json.dumps(rows))
        return 0
    print(f"{'case':<8}{'model':<11}{'bed':<10}{'flow':<10}{'slope':>7}{'depth[m]':>10}{'q_s[m2/s]':>11}"
          f"{'Shields':>9}{'sim_time[s]':>12}")
    for r in rows:
        print(f"{r['case']:<8}{r['model']:<11}{r['bed']:<10}{r['flow']:<10}{r['slope']:>7.4f}{r['depth']:>10.4f}"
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
EXIT_OUTPUT = 5
# exit codes a run reports itself (its message is printed already): the supervisor adds nothing
_REPORTED = (0, EXIT_USAGE, EXIT_STOPPED, EXIT_OUTPUT, 130)


def _set_parent_death_signal() -> None:
    """In a child: die with the parent (Linux prctl PR_SET_PDEATHSIG = SIGKILL)."""
    import ctypes
    import signal

    try:
        ctypes.CDLL(None).prctl(1, signal.SIGKILL)
    except (OSError, AttributeError):
        pass


class LauncherReport:
    """What mpirun writes on standard error, passed on as it comes, except its framed
    notices (blocks between lines of dashes), which are kept: the supervisor reads from
    them which rank died and how, and reports that in one line instead.

    Open MPI 4 phrases them (verified on this machine) as "process rank 1 with PID ...
    exited on signal 9 (Killed)", "MPI_ABORT was invoked on rank 1 in communicator
    MPI_COMM_WORLD with errorcode 1" and "Process name: [[...,0],1] Exit code: 1".
    """

    _PATTERNS = (
        (re.compile(r"process rank (\d+) with PID \d+ on node \S+ exited on signal (\d+)"), "signal"),
        (re.compile(r"MPI_ABORT was invoked on rank (\d+) in communicator \S+\s+with errorcode (\d+)"), "abort"),
        (re.compile(r"Process name: \[\[\d+,\d+\],(\d+)\]\s+Exit code:\s+(\d+)"), "exit"),
    )

    def __init__(self, stream, sink):
        self.stream, self.sink = stream, sink
        self.notices: list[str] = []
        self._thread = threading.Thread(target=self._pump, name="mpirun-stderr", daemon=True)
        self._thread.start()

    def _pump(self) -> None:
        pending, notice = b"", None
        fd = self.stream.fileno()
        while True:
            chunk = os.read(fd, 65536)
            if not chunk:
                break
            pending += chunk
            *lines, pending = pending.split(b"\n")
            for line in lines:
                framing = len(line.strip()) >= 20 and set(line.strip()) == {ord("-")}
                if notice is None and framing:
                    notice = []
                elif notice is not None and framing:
                    self.notices.append(b"\n".join(notice).decode(errors="replace"))
                    notice = None
                elif notice is not None:
                    notice.append(line)
                else:
                    self._write(line + b"\n")
            if notice is None and b"\r" in pending:  # a progress bar redraws without a newline
                head, _, pending = pending.rpartition(b"\r")
                self._write(head + b"\r")
        if notice:
            self.notices.append(b"\n".join(notice).decode(errors="replace"))
        if pending:
            self._write(pending)

    def _write(self, data: bytes) -> None:
        self.sink.write(data)
        self.sink.flush()

    def wait(self) -> None:
        self._thread.join()

    def first_failure(self) -> dict | None:
        """The first rank the notices name as having died: {rank, how, value} with how one of
        "signal", "abort" (MPI_Abort with an error code) or "exit" (a non-zero exit code)."""
        for notice in self.notices:
            for pattern, how in self._PATTERNS:
                m = pattern.search(notice)
                if m:
                    return {"rank": int(m.group(1)), "how": how, "value": int(m.group(2))}
        return None


def supervise(command: list[str], out: Path, env: dict | None = None, ranks: int = 1) -> int:
    """Run ``command`` (the run itself, or mpirun starting it on ``ranks`` ranks) in a child
    process and report how it ended if it died.

    A LIGGGHTS ERROR ends the process that holds the engine (no exception reaches Python),
    so the run happens in a child: when it dies without a summary, this process names the
    rank that died, the cause (its signal, or the engine's ERROR line from the log or that
    rank's screen file), the last command of the journal and the last checkpoint. SIGINT
    and SIGTERM are passed on (once) to the child, which checkpoints and stops; the child
    (and, under mpirun, every rank) dies with its supervisor, and whatever is left of the
    child's process group when it ends is killed.
    """
    import signal

    child_env = dict(env or os.environ)
    child_env[SUPERVISED] = "1"
    launcher = ranks > 1
    proc = subprocess.Popen(command, env=child_env, process_group=0, preexec_fn=_set_parent_death_signal,
                            stderr=subprocess.PIPE if launcher else None)
    report = LauncherReport(proc.stderr, sys.stderr.buffer) if launcher else None

    def forward(signum, frame):
        try:
            proc.send_signal(signum)
        except ProcessLookupError:
            pass

    previous = {s: signal.signal(s, forward) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        # wait for the child to end without reaping it: until it is reaped its pid, and so
        # the id of its process group (process_group=0), cannot be taken by another process
        os.waitid(os.P_PID, proc.pid, os.WEXITED | os.WNOWAIT)
        try:
            os.killpg(proc.pid, signal.SIGKILL)  # whatever of the run is left in the child's group
        except (ProcessLookupError, PermissionError):
            pass
        code = proc.wait()
        if report is not None:
            report.wait()
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)
    if code in _REPORTED:
        return code
    failure = report.first_failure() if report is not None else None
    if failure is None and code < 0:
        failure = {"rank": None, "how": "signal", "value": -code}
    print(f"bedload: error: {engine_failure(out, code, failure, ranks)}", file=sys.stderr)
    if report is not None and failure is None:
        for notice in report.notices:  # unexplained: show what mpirun said
            print(notice, file=sys.stderr)
    return EXIT_ENGINE


def _signal_name(number: int) -> str:
    import signal

    try:
        return signal.Signals(number).name
    except ValueError:
        return f"signal {number}"


def engine_failure(out: Path, code: int, failure: dict | None = None, ranks: int = 1) -> str:
    """One line on a run that died: which rank and why (its signal, or the engine's ERROR
    line: from ``liggghts.log`` for an error raised on all ranks, from the rank's screen
    file ``liggghts.screen.N`` for one raised on rank N alone), the last command of the
    journal (rank 0's), the last checkpoint and how to continue from it."""
    from coupling.engine.liggghts import last_error_in

    screens = sorted(out.glob("liggghts.screen.[0-9]*"), key=lambda p: int(p.suffix[1:]))
    one_rank = [(int(p.suffix[1:]), e) for p in screens if (e := last_error_in(p)) and e.startswith("ERROR on proc")]
    all_ranks = last_error_in(out / "liggghts.log")
    who = "the run" if ranks == 1 else "the run on {} ranks".format(ranks)
    if failure is not None and failure["rank"] is not None and ranks > 1:
        who = f"rank {failure['rank']} of {ranks}"
    if one_rank:
        rank, error = one_rank[0]
        who = "the run" if ranks == 1 else f"rank {rank} of {ranks}"
        message = f"the DEM engine stopped {who}: {error}"
    elif all_ranks:
        message = f"the DEM engine stopped {who}: {all_ranks}"
    elif failure is not None and failure["how"] == "signal":
        message = f"{who} was killed by {_signal_name(failure['value'])} (signal {failure['value']})"
    elif failure is not None:
        message = f"{who} ended with exit code {failure['value']} without an engine message"
    else:
        message = f"{who} died (exit code {code}) without an engine message"
    if ranks > 1 and failure is not None:
        message += "; mpirun stopped the other ranks"
    journal = out / "journal.in"
    if journal.is_file():
        lines = [line for line in journal.read_text(errors="replace").splitlines()
                 if line.strip() and not line.startswith("#")]
        if lines:
            message += f"; last LIGGGHTS command: {lines[-1]!r}"
    checkpoint = _last_checkpoint_time(out)
    if checkpoint is not None:
        resume = f"bedload run --resume {out}" + (f" --ranks {ranks}" if ranks > 1 else "")
        message += f"; last checkpoint at t = {checkpoint:.3f} s, continue with: {resume}"
    return message + f". Logs: {out}/run.log, {out}/liggghts.log"


def _last_checkpoint_time(out: Path) -> float | None:
    """Simulated time of the last checkpoint the run logged (``run.log``), if any."""
    try:
        text = (out / "run.log").read_text(errors="replace")
    except OSError:
        return None
    times = re.findall(r"checkpoint at t = ([0-9.]+) s", text)
    return float(times[-1]) if times else None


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


def _writable_directory(out: Path, option: str, create: bool = True) -> None:
    """Make sure the run directory ``out`` (given with ``option``) exists, or can be made,
    and takes files: a user mistake (exit 2) otherwise, named with the cause."""
    probe = out / ".bedload-write-test"
    try:
        if create:
            out.mkdir(parents=True, exist_ok=True)
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as exc:
        cause = exc.strerror or str(exc)
        raise UserError(f"{option} {str(out)!r}: cannot write the run directory there ({cause}); "
                        "give a directory you can write to") from None


def _output_failed(exc, run, out: Path) -> int:
    """A file of the run directory could not be written: one line with the file, the cause,
    where the run stopped and how to continue; every rank is stopped."""
    from coupling.tools.common import world_size

    if world_rank() == 0:
        where = f" at t = {run.coupler.time:.3f} s" if run is not None and hasattr(run, "coupler") else ""
        message = f"bedload: error: {exc}; the run stopped{where}"
        checkpoint = getattr(run, "last_checkpoint_time", None)
        if checkpoint is not None:
            ranks = f" --ranks {world_size()}" if world_size() > 1 else ""
            message += (f"; its last checkpoint (t = {checkpoint:.3f} s) is complete: make room, then continue "
                        f"with: bedload run --resume {out}{ranks}")
        print(message, file=sys.stderr)
    return _stop_all_ranks(EXIT_OUTPUT)


MAX_SEEDS = 1000


def _run_seeds(args) -> int:
    """``bedload run CASE --seeds N``: N runs of the case with the seeds S, S+1, ... S+N-1 (S the
    case's seed, or ``--seed``), one after another, each an ordinary ``bedload run`` (with
    ``--ranks`` if given) into ``DIR/seed-K/``; then ``DIR/summary.json``, the mean and 95 %
    Student-t interval of every headline number across them (``coupling.driver.seeds``). A run
    that does not end normally stops the series with its exit code."""
    from coupling.driver.output import write_json_atomic
    from coupling.driver.seeds import SEED_DIRECTORY, seed_summary

    n = args.seeds
    if not 2 <= n <= MAX_SEEDS:
        raise UserError(f"--seeds {n}: the number of seeds must be an integer from 2 to {MAX_SEEDS} "
                        "(an interval across seeds needs at least two runs)")
    if args.resume:
        raise UserError("--seeds starts new runs: it cannot be combined with --resume (resume each "
                        "DIR/seed-K on its own)")
    case, out = _case_and_run_directory(args)
    seeds = [case.run.seed + i for i in range(n)]
    if seeds[-1] >= 2 ** 31:
        raise UserError(f"--seeds {n} from seed {seeds[0]}: the last seed {seeds[-1]} is not below 2^31; "
                        "choose a smaller --seed")
    _refuse_existing(out, args.force)
    _writable_directory(out, "--out")
    (out / "summary.json").unlink(missing_ok=True)
    summaries = []
    for seed in seeds:
        run_dir = out / SEED_DIRECTORY.format(seed=seed)
        command = [sys.executable, "-m", "coupling", "run"] + ([args.case] if args.case else []) + [
            "--seed", str(seed), "--out", str(run_dir), "--json", "--force"]
        for option, value in (("--model", args.model), ("--sim-time", args.sim_time),
                              ("--ranks", args.ranks if args.ranks and args.ranks > 1 else None)):
            if value is not None:
                command += [option, str(value)]
        command += [flag for flag, on in (("--no-progress", args.no_progress),
                                          ("--allow-engine-commands", args.allow_engine_commands)) if on]
        print(f"bedload: seed {seed} ({seeds.index(seed) + 1} of {n}) into {run_dir}", file=sys.stderr)
        child = subprocess.run(command, stdout=subprocess.PIPE, text=True)
        if child.returncode != 0:
            print(f"bedload: error: the run of seed {seed} ended with exit code {child.returncode} "
                  f"(see {run_dir}/run.log); the runs of seeds {seeds[0]}..{seed} are in {out}, "
                  "no summary across seeds was written", file=sys.stderr)
            return child.returncode
        try:
            summaries.append(json.loads((run_dir / "summary.json").read_text()))
        except (OSError, ValueError) as exc:
            print(f"bedload: error: cannot read the summary of seed {seed} ({exc})", file=sys.stderr)
            return EXIT_OUTPUT
    summary = seed_summary(summaries, seeds)
    write_json_atomic(out / "summary.json", summary)
    if args.json:
        print(json.dumps(summary))
    else:
        print(_format_seed_summary(summary, out))
    return 0


def _format_seed_summary(s: dict, out: Path) -> str:
    lines = [f"{s['case']} ({s['model']} model), seeds {s['seeds'][0]}..{s['seeds'][-1]}: mean and 95 % interval"]
    for key in ("U_mean", "q_s", "H_mean", "u_p_mean", "hop_length_mean"):
        if s.get(key) is not None:
            low, high = s[f"{key}_ci95"]
            lines.append(f"  {key} = {s[key]:.4g} [{low:.4g}, {high:.4g}]")
    lines.append(f"  results in {out}/")
    return "\n".join(lines)


def cmd_run(args) -> int:
    if args.seeds is not None:
        if under_mpirun():
            raise UserError("--seeds runs its seeds one after another: start it without mpirun, and give "
                            "--ranks N to run each seed on N ranks")
        return _run_seeds(args)
    if args.ranks and args.ranks > 1 and not under_mpirun():
        return _launch_mpi(args.ranks, args)
    if under_mpirun():
        _set_parent_death_signal()  # a rank must not outlive mpirun
    from coupling.config.case import ConfigError
    from coupling.driver.output import OutputError
    from coupling.driver.run import Run, RunDirectoryExists

    supervise_here = not os.environ.get(SUPERVISED) and not under_mpirun()
    if args.resume:
        if supervise_here:
            if Path(args.resume).is_dir():
                _writable_directory(Path(args.resume), "--resume", create=False)
            return supervise([sys.executable, "-m", "coupling", *sys.argv[1:]], Path(args.resume))
        return _resume_run(args)
    case, out = _case_and_run_directory(args)
    if supervise_here:
        _refuse_existing(out, args.force)
        _writable_directory(out, "--out")
        return supervise([sys.executable, "-m", "coupling", *sys.argv[1:]], out)
    comm = mpi_comm()
    rank = 0 if comm is None else comm.Get_rank()
    if rank == 0:
        _refuse_existing(out, args.force)
        _writable_directory(out, "--out")
        (out / "run.log").unlink(missing_ok=True)
    _log_to(out / "run.log" if rank == 0 else None, quiet=args.json)
    run = None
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
    except OutputError as exc:
        return _output_failed(exc, run, out)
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
    from coupling.driver.output import OutputError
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
    if rank == 0:
        _writable_directory(out, "--resume", create=False)
    _log_to(out / "run.log" if rank == 0 else None, quiet=args.json)
    log.info("resuming %s from t = %.6f s", out, state["time"])
    run = None
    try:
        run = Run.resume(out, comm=comm, progress=not args.no_progress, command=" ".join(sys.argv))
        summary = run.execute()
    except OutputError as exc:
        return _output_failed(exc, run, out)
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
             f"  u_p_mean = {f(s.get('u_p_mean'), '.4f')} m/s (moving grains), hop length = "
             f"{f(s.get('hop_length_mean'), '.4f')} m, impact St median = {f(s.get('impact_stokes_median'), '.3g')}",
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
    return supervise(cmd, out, env=mpi_env(), ranks=ranks)


class _RunLogHandler(logging.FileHandler):
    """``run.log``: when it cannot be written (a full disk), say so once on standard error
    and stop writing it, instead of logging's traceback per record; the run goes on until
    an output it needs fails."""

    def handleError(self, record) -> None:
        exc = sys.exc_info()[1]
        print(f"bedload: warning: cannot write {self.baseFilename}: "
              f"{getattr(exc, 'strerror', None) or exc}; the run log stops here", file=sys.stderr)
        logging.getLogger().removeHandler(self)


def _log_to(path: Path | None, quiet: bool) -> None:
    root = logging.getLogger()
    root.setLevel(logging.INFO)
    fmt = logging.Formatter("%(asctime)s %(levelname)s %(name)s: %(message)s")
    if path is not None:
        fh = _RunLogHandler(path)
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

    run_dirs = []
    for d in args.run_dirs:
        if Path(d).is_file():  # a glob DIR/* also names the files beside the run directories
            log.warning("skipping %r: a file, not a run directory", d)
            continue
        if not (Path(d) / "run.h5").is_file():
            raise UserError(f"{d!r} is not a run directory (no run.h5)")
        run_dirs.append(d)
    if not run_dirs:
        raise UserError("no run directory among " + ", ".join(repr(d) for d in args.run_dirs))
    if args.observations and not Path(args.observations).is_file():
        raise UserError(f"observations file {args.observations!r} does not exist")
    try:
        page = make_report([Path(d) for d in run_dirs], out=Path(args.out), observations=args.observations)
    except ValueError as exc:
        raise UserError(str(exc)) from None
    print(page)
    return 0


def cmd_bench(args) -> int:
    from coupling.tools.bench import format_bench, run_bench

    if args.repeat < 1:
        raise UserError(f"--repeat {args.repeat} is not allowed: must be an integer >= 1")
    if args.ranks < 1:
        raise UserError(f"--ranks {args.ranks} is not allowed: must be an integer >= 1")
    result = run_bench(case_name=args.case, quick=args.quick, ranks=args.ranks, repeat=args.repeat)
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
    p.add_argument("--seeds", type=int, metavar="N", help="run N seeds one after another (the case's seed, "
                   "or --seed, and the next N-1) into DIR/seed-K/, and write DIR/summary.json with the mean "
                   "and 95 %% interval of each headline number across them")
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
    p.add_argument("--repeat", type=int, default=1, metavar="N",
                   help="run every point N times, each in its own process, the points in turn; report "
                   "the run of median coupled/DEM and every run's figure (the machine's speed moves between runs)")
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
        try:
            if args.func is not cmd_doctor:  # the doctor reports it instead
                native.check()  # BEDLOAD_KERNELS names loops that can be had
        except ValueError as exc:
            raise UserError(str(exc)) from None
        with unrestricted:
            return args.func(args)
    except UserError as exc:
        if world_rank() == 0:
            print(f"bedload: error: {exc}", file=sys.stderr)
        return _stop_all_ranks(EXIT_USAGE)
    except KeyboardInterrupt:
        if world_rank() == 0:
            print("bedload: interrupted; results written so far are kept", file=sys.stderr)
        return _stop_all_ranks(130)
    except Exception:
        if not under_mpirun():
            raise
        import traceback
        traceback.print_exc()
        return _stop_all_ranks(1)


def _stop_all_ranks(code: int) -> int:
    """Under mpirun, end every rank now with ``code`` (``MPI_Abort``): a rank that merely
    returned would wait in ``MPI_Finalize`` for ranks that wait in a collective for it.
    Outside mpirun, return ``code``."""
    mpi = sys.modules.get("mpi4py.MPI")
    if under_mpirun() and mpi is not None and mpi.Is_initialized() and not mpi.Is_finalized():
        sys.stdout.flush()
        sys.stderr.flush()
        mpi.COMM_WORLD.Abort(code)
    return code


if __name__ == "__main__":
    sys.exit(main())
