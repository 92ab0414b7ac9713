"""callwm maps"""

from __future__ import annotations

import argparse

from callwm.commands import not_implemented


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="maps_command", metavar="ACTION", required=True)
    sub.add_parser("list", help="built-in and imported maps")
    imp = sub.add_parser("import", help="import an OpenDRIVE (.xodr) map")
    imp.add_argument("file", metavar="FILE.xodr")
    imp.add_argument("--name", help="name to store it under (default: the file's stem)")
    show = sub.add_parser("show", help="draw a map to a PNG")
    show.add_argument("name")
    show.add_argument("--out", required=True, help="output PNG")


def run(args: argparse.Namespace) -> int:
    return not_implemented("maps", "the SUMO traffic world issue")
