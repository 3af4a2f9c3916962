"""The ``helixfem`` command: one subcommand per stage, each taking a case directory.

    helixfem mesh CASE         gmsh mesh of the solid rod → CASE/mesh/helix.msh, helix.vtu
    helixfem solve CASE        3D FE path following → CASE/results/history.csv, solution.pvd
    helixfem kirchhoff CASE    biphasic model and Kirchhoff rod → results/biphasic.csv, rod.csv
    helixfem post CASE         plots and report from the files a run left
    helixfem run [CASE]        all of them in order (no CASE: the paper's rod in a new folder)
    helixfem sweep SWEEP       many variants of a base case, through dask.distributed
    helixfem compare CASE...   several cases side by side (the paper's Fig. 2, a table)
    helixfem phase-diagram SWEEP...  the phase diagram (Fig. 1(b)) and its table from sweeps

Exit status:

    0    done
    1    the solve could not continue (a step below [protocol] min_step); every
         converged step is kept
    2    bad input, one message naming the key or file and what to do: case.toml, a
         case directory in use by another process (the message names it: pid, host,
         start), a --resume on other physics than the run's (each changed key with its
         old and new value), a file of the run that cannot be read
    74   a write failed: no space left on the device, or an I/O error; the message
         names the file and the last saved step, no temporary file is left, and
         `helixfem solve CASE --resume` continues exactly once it is fixed
         (74 is EX_IOERR of sysexits.h)
    130  interrupted (Ctrl-C, SIGTERM) after saving; --resume continues

Every command that writes a case directory holds its lock (CASE/.helixfem.lock) while it
runs; a lock left by a process that died is taken over, with a message.
"""

from __future__ import annotations

import argparse
import logging
import signal
import sys
import threading
import time
from pathlib import Path

from casemodel.case import CaseError
from helixfem import __version__

EXIT_INPUT = 2
EXIT_FAILED = 1
EXIT_IO = 74  # EX_IOERR (sysexits.h): a full disk, an I/O error
EXIT_INTERRUPTED = 130


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # argparse's own usage errors are bad input too: exit 2
        self.print_usage(sys.stderr)
        self.exit(EXIT_INPUT, f"helixfem: error: {message}\n")


def _say(msg: str) -> None:
    from helixfem.progress import write_line

    write_line(msg)


class _Say(logging.Handler):
    """The API's messages (logger "helixfem") as the command's lines on stdout."""

    def emit(self, record: logging.LogRecord) -> None:
        _say(record.getMessage())


def _show_messages() -> None:
    log = logging.getLogger("helixfem")
    if not any(isinstance(h, _Say) for h in log.handlers):
        log.addHandler(_Say())
    log.setLevel(logging.INFO)
    log.propagate = False


# ---------------------------------------------------------------------------- stages
# Each opens the case directory first (open_case), so that a missing, unreadable or
# read-only one is named as such before the API would create or fill it.


def cmd_mesh(case_path: str, overwrite: bool = False) -> int:
    from helixfem import api
    from helixfem.casedir import open_case

    _, case = open_case(case_path)
    api.mesh(case, case_path, overwrite=overwrite)
    return 0


def cmd_solve(case_path: str, resume: bool, overwrite: bool) -> int:
    from helixfem import api
    from helixfem.casedir import open_case

    _, case = open_case(case_path)
    try:
        api.solve(case, case_path, resume=resume, overwrite=overwrite)
    except api.SolveError:  # the solve said why and where its states are
        return EXIT_FAILED
    return 0


def cmd_kirchhoff(case_path: str, overwrite: bool) -> int:
    from helixfem import api
    from helixfem.casedir import open_case

    _, case = open_case(case_path)
    try:
        api.kirchhoff(case, case_path, overwrite=overwrite)
    except api.SolveError:  # the stage said why
        return EXIT_FAILED
    return 0


def cmd_post(case_path: str) -> int:
    from helixfem import api

    api.post(case_path)
    return 0


def cmd_run(case_path: str | None, resume: bool, overwrite: bool) -> int:
    from helixfem import api
    from helixfem.casedir import open_case
    from helixfem.stages import new_default_case_dir

    if case_path is None:
        case_path = str(new_default_case_dir(Path.cwd()))
        _say(f"default case (the paper's rod) in {case_path}")
    _, case = open_case(case_path)
    try:
        api.run(case, case_path, resume=resume, overwrite=overwrite)
    except api.SolveError:
        return EXIT_FAILED
    return 0


def cmd_compare(case_paths: list[str], output: str, overwrite: bool) -> int:
    from helixfem.stages import compare_stage

    compare_stage(case_paths, output, overwrite=overwrite, say=_say)
    return 0


def cmd_sweep(sweep_file: str, scheduler: str | None, workers: int) -> int:
    from helixfem.sweep import run_sweep

    return run_sweep(sweep_file, scheduler=scheduler, workers=workers, say=_say)


def cmd_phase_diagram(sweep_files: list[str], output: str) -> int:
    from helixfem.phase_outputs import phase_diagram_command

    return phase_diagram_command(sweep_files, output, say=_say)


# ---------------------------------------------------------------------------- parser


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="helixfem", description=__doc__.split("\n\n")[0],
                epilog=_exit_statuses(), formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--version", action="version", version=f"helixfem {__version__}")
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)

    def case_arg(sp, optional=False):
        if optional:
            sp.add_argument("case", nargs="?", default=None,
                            help="case directory (default: a new folder with the paper's rod)")
        else:
            sp.add_argument("case", help="case directory holding case.toml")

    def run_flags(sp):
        g = sp.add_mutually_exclusive_group()
        g.add_argument("--resume", action="store_true", help="continue an interrupted run")
        g.add_argument("--overwrite", action="store_true", help="replace existing results")

    sp = sub.add_parser("mesh", help="mesh the solid rod (gmsh)")
    case_arg(sp)
    sp.add_argument("--overwrite", action="store_true",
                    help="replace a mesh that results were computed on")
    sp = sub.add_parser("solve", help="3D FE solution along the case's protocol")
    case_arg(sp)
    run_flags(sp)
    sp = sub.add_parser("kirchhoff", help="biphasic and clamped Kirchhoff rod models")
    case_arg(sp)
    sp.add_argument("--overwrite", action="store_true", help="replace existing rod results")
    sp = sub.add_parser("post", help="plots and report from a run's files")
    case_arg(sp)
    sp = sub.add_parser("run", help="mesh, solve, kirchhoff and post in order")
    case_arg(sp, optional=True)
    run_flags(sp)
    sp = sub.add_parser("sweep", help="run the variants of a sweep file on a dask cluster")
    sp.add_argument("sweep", help="sweep TOML file (a base case and the keys to vary)")
    sp.add_argument("--scheduler", default=None,
                    help="address of an existing dask scheduler (default: a LocalCluster)")
    sp.add_argument("--workers", type=int, default=2,
                    help="workers of the LocalCluster (ignored with --scheduler)")
    sp = sub.add_parser("phase-diagram",
                        help="the phase diagram (Fig. 1(b)) and its table from sweeps' outputs")
    sp.add_argument("sweeps", nargs="+", help="sweep TOML files already run by helixfem sweep")
    sp.add_argument("--output", default="phase-diagram",
                    help="folder for phase_diagram.png, phase_table.csv, phase_table.md "
                    "(default: ./phase-diagram)")
    sp = sub.add_parser("compare", help="several cases side by side: T(n), M(n) and a table")
    sp.add_argument("cases", nargs="+", help="case directories with results")
    sp.add_argument("--output", default="compare",
                    help="folder for compare.csv, compare.md, compare_loads.png "
                    "(default: ./compare)")
    sp.add_argument("--overwrite", action="store_true",
                    help="replace the files of an earlier comparison there")
    return p


def _exit_statuses() -> str:
    """The exit statuses and the lock, from this module's docstring, for --help."""
    return "\n\n".join(__doc__.split("\n\n")[1:]).strip()


def _terminate(signum, frame):
    """SIGTERM (``kill PID``) stops a run the way Ctrl-C does: the step being written is
    finished (solver.path), solve.json records the stop, and --resume continues."""
    raise KeyboardInterrupt


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    t0 = time.monotonic()
    _show_messages()
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, _terminate)
    try:
        if args.command == "mesh":
            code = cmd_mesh(args.case, overwrite=args.overwrite)
        elif args.command == "solve":
            code = cmd_solve(args.case, args.resume, args.overwrite)
        elif args.command == "kirchhoff":
            code = cmd_kirchhoff(args.case, args.overwrite)
        elif args.command == "post":
            code = cmd_post(args.case)
        elif args.command == "compare":
            code = cmd_compare(args.cases, args.output, args.overwrite)
        elif args.command == "sweep":
            code = cmd_sweep(args.sweep, args.scheduler, args.workers)
        elif args.command == "phase-diagram":
            code = cmd_phase_diagram(args.sweeps, args.output)
        else:
            code = cmd_run(args.case, args.resume, args.overwrite)
    except CaseError as exc:
        print(f"helixfem: error: {exc}", file=sys.stderr)
        return EXIT_INPUT
    except OSError as exc:  # a write the stages could not make: the disk, not the input
        from helixfem.casedir import WriteError

        if isinstance(exc, WriteError):
            msg = str(exc)
        else:
            where = f": '{exc.filename}'" if exc.filename else ""
            msg = f"{exc.strerror or exc}{where}; run the command again once it is fixed"
        print(f"helixfem: error: {msg}", file=sys.stderr)
        return EXIT_IO
    except KeyboardInterrupt:
        again = ("run the same sweep again: finished variants are skipped, interrupted "
                 "ones resume" if args.command == "sweep" else "continue with --resume")
        print(f"\nhelixfem: interrupted; converged steps are saved ({again})",
              file=sys.stderr)
        return EXIT_INTERRUPTED
    if code == 0:
        _say(f"helixfem {args.command}: done in {time.monotonic() - t0:.1f} s")
    return code


if __name__ == "__main__":
    sys.exit(main())
