"""The ``rover-hil`` console script: one subcommand per verb, each living beside its package.

Each verb module offers ``add_arguments(parser, verb)`` and ``run(args) -> int``. Only the module of
the verb being run is imported, so ``rover-hil reproduce motor`` does not pay for zenoh.
Errors reach the user as one ``error: ...`` line and a non-zero exit; ``--debug`` shows the
traceback. A closed output pipe (``rover-hil status | head -1``) ends a verb quietly, as it
does for the standard Unix tools.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
from collections.abc import Sequence

from rover_hil import __version__

#: verb -> (module implementing it, one-line help)
COMMANDS: dict[str, tuple[str, str]] = {
    "emulate": ("emulator.cli_emulate", "run the rover twin and publish CAN telemetry"),
    "inject": ("emulator.cli_control", "inject a short-circuit fault into a running emulator"),
    "clear": ("emulator.cli_control", "clear faults in a running emulator"),
    "status": ("emulator.cli_control", "show a running emulator's faults, time and counters"),
    "monitor": ("ground_station.cli_monitor", "detect faults live from CAN telemetry"),
    "replay": ("ground_station.cli_replay", "run detection offline on a recorded CAN log"),
    "report": ("rover_hil.report", "figures and a summary of a recorded CAN log"),
    "uplink": ("emulator.uplink", "publish a rover's CAN bus on zenoh in batches (rover/<id>/can)"),
    "router": ("rover_hil.router", "run a zenoh router for the fleet (clients connect to it)"),
    "demo": ("rover_hil.demo", "emulator + monitor + injected fault, end to end"),
    "reproduce": ("rover_hil.reproduce", "reproduce the paper's figures and tables"),
    "evaluate": ("rover_hil.evaluate", "measure detection quality over a simulated campaign"),
}


class UsageError(Exception):
    """A command line that cannot be carried out as written."""


def _verb_of(argv: Sequence[str]) -> str | None:
    for arg in argv:
        if arg in COMMANDS:
            return arg
        if not arg.startswith("-"):
            return None
    return None


def build_parser(argv: Sequence[str]) -> argparse.ArgumentParser:
    """Build the parser; only the chosen verb's module is imported to add its options."""
    parser = argparse.ArgumentParser(
        prog="rover-hil",
        description="Rover telemetry emulator and ground-station fault monitor.",
    )
    parser.add_argument("--version", action="version", version=f"rover-hil {__version__}")
    parser.add_argument("--debug", action="store_true", help="show tracebacks on errors")
    sub = parser.add_subparsers(dest="verb", metavar="VERB")
    chosen = _verb_of(argv)
    for verb, (module_name, help_text) in COMMANDS.items():
        p = sub.add_parser(verb, help=help_text, description=help_text)
        p.set_defaults(_module=module_name)
        if verb == chosen:
            importlib.import_module(module_name).add_arguments(p, verb)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``rover-hil`` with ``argv`` (default ``sys.argv[1:]``); return the exit code."""
    args_list = list(sys.argv[1:] if argv is None else argv)
    debug = "--debug" in args_list
    try:
        parser = build_parser(args_list)
        args = parser.parse_args(args_list)
        if args.verb is None:
            parser.print_help()
            return 2
        module = importlib.import_module(args._module)
        code = int(module.run(args) or 0)
        sys.stdout.flush()  # a closed pipe shows here, not at exit
        return code
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        return _broken_pipe()
    except SystemExit as exc:  # argparse: usage errors already printed
        return int(exc.code) if isinstance(exc.code, int) else 2
    except Exception as exc:  # the one place where anything becomes a one-line error
        if debug:
            raise
        message = str(exc) or type(exc).__name__
        print(f"error: {message.splitlines()[0]}", file=sys.stderr)
        return 1


def _broken_pipe() -> int:
    """The reader of stdout went away: say nothing, and keep Python's exit-time flush from
    raising again on the dead pipe. Exit 141 (128 + SIGPIPE), as a shell reports it."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)
    except (OSError, ValueError):  # stdout is not a real file (tests capture it)
        pass
    return 141


if __name__ == "__main__":
    sys.exit(main())
