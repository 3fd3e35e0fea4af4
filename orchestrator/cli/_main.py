"""The ``niswarm`` command line.

Subcommands: ``validate``, ``check``, ``schema`` (here), ``run`` (the master),
``fmus build|info`` (niswarm.fmus) and ``replay``, ``view``, ``plot`` (niswarm.viz).
Bad input exits with a message naming what and where, never with a traceback.
"""

from __future__ import annotations

import argparse
import importlib
import json
import os
import select
import sys
import time
import traceback
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING

from niswarm.models import Certificate, __version__

from ..scenario import Problem, ScenarioError, inspect_file, validate_file

if TYPE_CHECKING:
    from ..scenario import Scenario

__all__ = ["build_parser", "run_command_line"]

Handler = Callable[[argparse.Namespace], int]

# Modules (or packages) that add their own subcommands through a ``register(subparsers)``
# function; niswarm.viz is optional (the ``viz`` extra).
_PLUGINS = ("niswarm.orchestrator.cli._fmus", "niswarm.viz", "niswarm.orchestrator.cli._run",
            "niswarm.orchestrator.cli._sweep", "niswarm.orchestrator.cli._export")


def _cmd_validate(args: argparse.Namespace) -> int:
    problems = validate_file(args.scenario, allow_unstable=args.allow_unstable)
    if args.json:
        print(json.dumps([p.to_dict() for p in problems], indent=2))
    else:
        for problem in problems:
            print(problem)
        if not problems:
            print(f"{args.scenario}: valid")
        else:
            print(f"{len(problems)} problem{'s' if len(problems) != 1 else ''}", file=sys.stderr)
    return min(len(problems), 255)


def _cmd_check(args: argparse.Namespace) -> int:
    from ..scenario import certify

    found = inspect_file(args.scenario, allow_unstable=True)  # check says why it is unstable
    for problem in found.problems:
        print(problem, file=sys.stderr)
    if found.scenario is None or not found.certifiable:
        print(f"niswarm check: no certificate: it needs a valid [controller], a name-consistent "
              f"graph and a time grid a run can take ({len(found.problems)} problem(s) above)",
              file=sys.stderr)
        return min(len(found.problems), 255) or 1
    if found.problems:
        print(f"niswarm check: {len(found.problems)} problem(s) above; the certificate of what "
              "is valid follows (the file does not run as it is)", file=sys.stderr)
        return _print_certificate(args, certify(found.scenario), after=[], problems=found.problems)
    return _print_certificate(args, certify(found.scenario), after=_after_failures(found.scenario),
                              problems=())


def _after_failures(scenario: Scenario) -> list[tuple[float, tuple[str, ...], Certificate | None]]:
    """The certificates of the graphs left by ``[[failures]]`` (ahead of the run)."""
    from ..scenario import certify_remaining, planned_removals

    return [(t, removed, certify_remaining(scenario, topology) if topology else None)
            for t, removed, topology in planned_removals(scenario)]


def _print_certificate(args: argparse.Namespace, cert: Certificate,
                       after: list[tuple[float, tuple[str, ...], Certificate | None]],
                       problems: Sequence[Problem]) -> int:
    from ..scenario import format_certificate

    if args.json:
        data = cert.to_dict()
        if after:  # the graphs left by [[failures]], certified ahead of the run
            data["after_failures"] = [{"t_detected_s": t, "removed": list(removed),
                                       "certificate": c.to_dict() if c else None}
                                      for t, removed, c in after]
        if problems:
            data["ok"] = False
            data["scenario_problems"] = [p.to_dict() for p in problems]
        print(json.dumps(data, indent=2))
    else:
        print(format_certificate(cert, title=str(args.scenario)))
        for t, removed, c in after:
            title = f"{args.scenario} without {', '.join(removed)} (removed at t = {t:g} s)"
            print("\n" + (format_certificate(c, title=title) if c else f"{title}: no agent remains"))
        if problems:
            print(f"  => the scenario has {len(problems)} problem(s) (stderr): it does not run as it is")
    return 0 if cert.ok and not problems else 1


def _cmd_schema(args: argparse.Namespace) -> int:
    if args.metrics:
        from ..stages import metrics_schema

        schema = metrics_schema()
    else:
        from ..scenario import Scenario

        schema = Scenario.model_json_schema()
    text = json.dumps(schema, indent=2) + "\n"
    if args.out:
        from ..results import write_text_atomic

        write_text_atomic(Path(args.out), text)
    else:
        sys.stdout.write(text)
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="niswarm",
        description="Co-simulate quadcopter swarms under negative-imaginary formation control.")
    parser.add_argument("--version", action="version", version=f"niswarm {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)

    p = sub.add_parser("validate", help="report every problem in a scenario file")
    p.add_argument("scenario", type=Path)
    p.add_argument("--json", action="store_true", help="print problems as JSON")
    p.add_argument("--allow-unstable", action="store_true",
                   help="do not count an unstable stability certificate as a problem")
    p.set_defaults(handler=_cmd_validate)

    p = sub.add_parser("check", help="print the stability certificate of a scenario")
    p.add_argument("scenario", type=Path)
    p.add_argument("--json", action="store_true", help="print the certificate as JSON")
    p.set_defaults(handler=_cmd_check)

    p = sub.add_parser("schema", help="print the scenario JSON Schema (or metrics.json's)")
    p.add_argument("--metrics", action="store_true", help="the JSON Schema of a run's metrics.json instead")
    p.add_argument("--out", type=Path, help="write the schema to this file")
    p.set_defaults(handler=_cmd_schema)

    for module_name in _PLUGINS:
        try:
            module = importlib.import_module(module_name)
        except ModuleNotFoundError as exc:
            if exc.name != module_name:
                raise
            continue
        module.register(sub)
    return parser


_EXIT_INTERRUPTED = 130
_EXIT_INTERNAL = 70  # EX_SOFTWARE: a niswarm bug, not bad input
_EXIT_BROKEN_PIPE = 141  # 128 + SIGPIPE: what a shell reports for `seq 1e6 | head -1`'s seq


def run_command_line(argv: Sequence[str] | None = None, *, started: float | None = None) -> int:
    """The command line behind :func:`niswarm.orchestrator.cli.main`; return the exit code.

    Args:
        argv: the arguments (default ``sys.argv[1:]``).
        started: ``time.perf_counter()`` when the entry point began (before the imports);
            subcommands read it as ``args.started`` (``run --verbose`` prints the imports'
            time from it).  None: now.
    """
    try:
        started = time.perf_counter() if started is None else started
        parser = build_parser()
        args = parser.parse_args(argv)
        args.started = started
        return _dispatch(args)
    except KeyboardInterrupt:
        print("niswarm: interrupted", file=sys.stderr)
        return _EXIT_INTERRUPTED


def _stdout_closed() -> bool:
    """Whether standard output's reader has gone (a pipe whose read end is closed polls as
    an error).  If so, standard output is pointed at /dev/null, so the interpreter's last
    flush at exit cannot fail and print a second message."""
    try:
        fd = sys.stdout.fileno()
        poller = select.poll()
        poller.register(fd, select.POLLOUT)
        broken = any(ev & select.POLLERR for _, ev in poller.poll(0))
    except (AttributeError, OSError, ValueError):  # no poll, or no file behind stdout
        return False
    if broken:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, fd)
        os.close(devnull)
    return broken


def _dispatch(args: argparse.Namespace) -> int:
    handler: Handler = args.handler
    try:
        return handler(args)
    except BrokenPipeError:
        if _stdout_closed():  # `niswarm sweep --list | head`: stop quietly, like coreutils
            return _EXIT_BROKEN_PIPE
        raise
    except ScenarioError as exc:
        for problem in exc.problems:
            print(problem, file=sys.stderr)
        return min(len(exc.problems), 255) or 1
    except (OSError, ValueError) as exc:  # bad paths, unreadable or invalid files
        print(f"niswarm {args.command}: {exc}", file=sys.stderr)
        return 1
    except Exception as exc:  # noqa: BLE001 - last resort: one line, never a traceback
        if os.environ.get("NISWARM_TRACEBACK"):
            traceback.print_exc()
        print(f"niswarm {args.command}: internal error: {type(exc).__name__}: {exc} "
              "(a bug: please report it with the input; NISWARM_TRACEBACK=1 shows where)",
              file=sys.stderr)
        return _EXIT_INTERNAL
