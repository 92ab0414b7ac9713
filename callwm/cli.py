"""The ``callwm`` command.

Each subcommand lives in ``callwm/commands/<name>.py`` with two functions:
``add_arguments(parser)`` and ``run(args) -> int``. Expected user errors (``UserError``)
become one line on stderr and exit code 2, without a traceback.
"""

from __future__ import annotations

import argparse
import importlib
import os
import signal
import sys

from callwm import __version__
from callwm.errors import UserError
from callwm.log import setup_logging
from callwm.options import verbosity_arguments

COMMANDS: dict[str, str] = {
    "train": "train N agents with a shared world model and actor-critic",
    "evaluate": "evaluate a trained run: success, TTC, collisions, bandwidth, prediction accuracy",
    "compare": "train and evaluate every information setting; write the report",
    "sweep": "sweep one config value (e.g. comm.c) and plot return and bandwidth",
    "frontier": "fixed ranges against call: prediction accuracy against bandwidth",
    "render": "render agents' BEVs and a top-down overview to a GIF, an MP4 or a PNG",
    "bench": "benchmarks (throughput, a learning curve), printed as JSON",
    "maps": "list, import and show road networks",
    "doctor": "check the installation (torch, libsumo, netconvert, run directory)",
}


class _Parser(argparse.ArgumentParser):
    """argparse, but usage errors are one line (exit 2) instead of a usage dump."""

    def error(self, message: str) -> None:  # type: ignore[override]
        raise UserError(f"{message} (see {self.prog} --help)")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="callwm",
        description="CALL: communicative world models for autonomous driving on SUMO.",
    )
    parser.add_argument("--version", action="version", version=f"callwm {__version__}")
    verbosity_arguments(parser, "top_")  # `callwm -q compare` as well as `callwm compare -q`
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    for name, help_text in COMMANDS.items():
        p = sub.add_parser(name, help=help_text, description=help_text)
        verbosity_arguments(p, "")
        importlib.import_module(f"callwm.commands.{name}").add_arguments(p)
    return parser


def _log_level(args: argparse.Namespace) -> int:
    # a bench target's own -q / -v come under target_ (``callwm bench model ... -q``)
    quiet = args.quiet or args.top_quiet or getattr(args, "target_quiet", False)
    verbose = args.verbose + args.top_verbose + getattr(args, "target_verbose", 0)
    if quiet and verbose:
        raise UserError("-q and -v contradict each other; give one")
    return -1 if quiet else verbose


def _interrupt(signum, frame) -> None:
    raise KeyboardInterrupt  # SIGTERM ends a command as Ctrl-C does: cleanup blocks run


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    signal.signal(signal.SIGTERM, _interrupt)
    try:
        args = parser.parse_args(argv)
        if args.command is None:
            parser.print_help()
            return 2
        setup_logging(_log_level(args))
        code = importlib.import_module(f"callwm.commands.{args.command}").run(args)
        sys.stdout.flush()  # a reader that left shows here, inside the handlers below
        return code
    except UserError as exc:
        print(f"callwm: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("callwm: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # the reader of stdout left (`callwm bench sim --json | head`)
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())  # no error at exit
        return 141  # as a shell reports a process ended by SIGPIPE


if __name__ == "__main__":
    sys.exit(main())
