"""Benchmark figures as data: record ``callwm bench ... --json`` runs, render the docs' tables.

    python scripts/results.py record NAME --note TEXT -- callwm bench sim ... --json [-- ...]
    python scripts/results.py add NAME --note TEXT [LABEL=]RUN_DIR/learn.json [...]
    python scripts/results.py compare NAME --note TEXT [--minutes M] COMPARE_DIR
    python scripts/results.py render           # rewrite the tables in docs/ from results/
    python scripts/results.py render --check   # exit 1 if a table differs from its JSON
    python scripts/results.py figures          # redraw the docs' figures from results/

``add`` files what ``callwm bench learn`` wrote into its run directories (long runs are
started by hand, not by ``record``) in the same form, ``compare`` the metrics of a
``callwm compare`` directory's runs. ``record`` runs each command (``--``
separates them) under ``nice``, and writes
``results/NAME.json``: the date, the machine (CPU model, cores, load, Python, torch, SUMO
and callwm versions), the note, and every command with the JSON object it printed
(``scripts/filing.py``). In ``README.md`` and ``docs/*.md`` a table lives between
``<!-- results NAME TABLE -->`` and ``<!-- /results -->``; ``render`` replaces what is
between them from ``results/NAME.json`` (``scripts/renderers/``); ``figures`` draws the
PNGs of ``scripts/renderers/figures.py`` from theirs.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if __package__ in (None, ""):  # run as a file: the repository root holds the package
    sys.path.insert(0, str(ROOT))

from scripts import filing  # noqa: E402
from scripts.renderers import figures, render  # noqa: E402

PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]


def build_parser() -> tuple[argparse.ArgumentParser, dict[str, argparse.ArgumentParser]]:
    """The command line and its actions' parsers."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    sub = parser.add_subparsers(dest="action", required=True)
    rec = sub.add_parser("record", help="run bench commands and write results/NAME.json")
    rec.add_argument("name")
    rec.add_argument("--note", required=True, help="how the machine was used meanwhile")
    new = sub.add_parser("add", help="file bench learn's learn.json files as results/NAME.json")
    new.add_argument("name")
    new.add_argument("--note", required=True, help="how the machine was used meanwhile")
    new.add_argument("files", nargs="+", help="[LABEL=]RUN_DIR/learn.json files")
    cmp = sub.add_parser("compare", help="file a callwm compare directory as results/NAME.json")
    cmp.add_argument("name")
    cmp.add_argument("--note", required=True, help="how the machine was used meanwhile")
    cmp.add_argument("--minutes", type=float, help="the compare's wall time")
    cmp.add_argument("--command", help="its command line (default: callwm compare --preset P)")
    cmp.add_argument("dir", help="the compare's --out directory")
    ren = sub.add_parser("render", help="rewrite the results tables in README.md and docs/")
    ren.add_argument("--check", action="store_true", help="only report tables that differ")
    sub.add_parser("figures", help="redraw the docs' figures from results/")
    return parser, sub.choices


def main(argv: list[str] | None = None) -> int:
    parser, _ = build_parser()
    argv = sys.argv[1:] if argv is None else argv
    cut = argv.index("--") if "--" in argv else len(argv)
    args = parser.parse_args(argv[:cut])
    if args.action == "record":
        commands, cur = [], []
        for word in [*argv[cut:], "--"]:
            if word != "--":
                cur.append(word)
            elif cur:
                commands.append(cur)
                cur = []
        if not commands:
            parser.error("record needs commands after --, e.g. -- callwm bench sim --json")
        print(filing.record(args.name, args.note, commands))
        return 0
    if args.action == "add":
        print(filing.add(args.name, args.note, args.files))
        return 0
    if args.action == "compare":
        print(filing.compare(args.name, args.note, args.dir, args.minutes, args.command))
        return 0
    if args.action == "figures":
        for name in figures.FIGURES:
            print(f"drawn: {figures.draw(name).relative_to(ROOT)}")
        return 0
    stale = []
    for path in PAGES:
        text = path.read_text()
        try:
            new = render(text)
        except (OSError, ValueError) as error:
            print(f"results: {path.relative_to(ROOT)}: {error}", file=sys.stderr)
            return 2
        if new != text:
            stale.append(path.relative_to(ROOT))
            if not args.check:
                path.write_text(new)
    for path in stale:
        print(f"{'stale' if args.check else 'rendered'}: {path}")
    return 1 if stale and args.check else 0


if __name__ == "__main__":
    sys.exit(main())
