"""The README and docs/: commands that parse, links that resolve, tables that match results/."""

import json
import re
import shlex
import sys
from pathlib import Path

import pytest

from callwm.cli import build_parser

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))  # scripts/, the programs beside the package
from scripts import renderers  # noqa: E402

PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
NOTEBOOKS = sorted((ROOT / "examples").glob("*.ipynb"))
FENCE = re.compile(r"^```[^\n]*\n(.*?)^```", re.S | re.M)
LINK = re.compile(r"!?\[[^\]]*\]\(([^)\s]+)\)")


def _text(page: Path) -> str:
    """A page's Markdown; of a notebook, its Markdown cells."""
    if page.suffix != ".ipynb":
        return page.read_text()
    cells = json.loads(page.read_text())["cells"]
    return "\n\n".join("".join(c["source"]) for c in cells if c["cell_type"] == "markdown")


def _commands(page: Path) -> list[list[str]]:
    """Every ``callwm ...`` command in the page's code blocks, and in the README's inline code."""
    text = _text(page)
    lines = []
    for block in FENCE.findall(text):
        lines += block.replace("\\\n", " ").splitlines()
    if page.name == "README.md":
        lines += re.findall(r"`(callwm [^`]+)`", FENCE.sub("", text))
    found = []
    for line in lines:
        line = line.strip().removeprefix("$ ")
        if not re.search(r"(^|&& |-- )callwm ", line):
            continue  # not a command line (code, output, an error message)
        for part in re.split(r"&&|\|\||;|\||\s--\s", line.split(" #")[0]):
            words = shlex.split(part)
            if words[:1] == ["callwm"]:
                found.append(words[1:])
    return found


COMMANDS = [(p.relative_to(ROOT), c) for p in [*PAGES, *NOTEBOOKS] for c in _commands(p)]


def test_the_pages_show_commands():
    assert len(COMMANDS) > 30
    assert {c[0] for _, c in COMMANDS if c} >= {"compare", "train", "maps", "render", "bench"}


@pytest.mark.parametrize("page, args", COMMANDS, ids=[" ".join(c) for _, c in COMMANDS])
def test_a_shown_command_parses_and_its_help_works(page, args, capsys):
    parser = build_parser()
    try:
        parser.parse_args(args)  # an unknown command, flag or value is a UserError here
    except SystemExit as done:  # --version
        assert done.code == 0
    path = [a for a in args if not a.startswith("-")][:1]
    if path and path[0] in ("bench", "maps"):
        path = [a for a in args if not a.startswith("-")][:2]
    with pytest.raises(SystemExit) as done:
        parser.parse_args([*path, "--help"])
    assert done.value.code == 0, f"{page}: callwm {' '.join(path)} --help"
    assert "usage: callwm" in capsys.readouterr().out


@pytest.mark.parametrize("page", [*PAGES, *NOTEBOOKS], ids=[p.name for p in [*PAGES, *NOTEBOOKS]])
def test_relative_links_resolve_to_files(page):
    for target in LINK.findall(_text(page)):
        if re.match(r"[a-z]+:", target) or target.startswith("#"):
            continue
        path = (page.parent / target.split("#")[0]).resolve()
        assert path.is_file() and path.is_relative_to(ROOT), f"{page.name}: broken link {target}"


SCRIPT = re.compile(
    r"python (?:-m scripts\.measure\.([a-z_]+)|scripts/results\.py ([a-z]+))([^`\n|]*)"
)


def test_the_notebooks_are_linted_as_pages():
    assert NOTEBOOKS, "examples/quickstart.ipynb"
    assert any(LINK.findall(_text(n)) for n in NOTEBOOKS)


@pytest.mark.parametrize("page", PAGES, ids=[p.name for p in PAGES])
def test_a_shown_script_exists_and_takes_its_flags(page):
    """``python -m scripts.measure.NAME --flag`` and ``python scripts/results.py ACTION``
    in a page name a program there is, and flags it takes."""
    from scripts import results

    _, actions = results.build_parser()
    for program, action, rest in SCRIPT.findall(_text(page)):
        if action:
            assert action in actions, f"{page.name}: no action results.py {action}"
            for flag in re.findall(r"--[a-z][\w-]*", rest):
                assert flag in actions[action]._option_string_actions, f"{page.name}: {flag}"
            continue
        source = ROOT / "scripts" / "measure" / f"{program}.py"
        assert source.is_file(), f"{page.name}: no program scripts/measure/{program}.py"
        for flag in re.findall(r"--[a-z][\w-]*", rest):
            assert f'"{flag}"' in source.read_text(), f"{page.name}: {program} has no {flag}"


def test_performance_tables_are_rendered_from_results_json():
    rendered = set()  # the results files a page's table is rendered from
    for page in PAGES:
        text = page.read_text()
        rendered |= {n for m in renderers.BLOCK.finditer(text) for n in renderers.names(m)}
        assert renderers.render(text) == text, f"{page.name}: run python scripts/results.py render"
    assert len(rendered) >= 5
    for path in sorted((ROOT / "results").glob("*.json")):
        data = json.loads(path.read_text())
        assert re.fullmatch(r"\d{4}-\d{2}-\d{2}", data["date"]), path.name
        if path.stem not in rendered:
            continue  # a study's own record (e.g. the range error measurements)
        assert {"cpu", "cores", "torch", "sumo"} <= data["machine"].keys() and data["note"]
        command = r"callwm (-q )?(bench|compare) |python -m scripts\.measure\.\w+ "
        assert all(re.match(command, r["command"]) for r in data["runs"])


def test_each_figure_drawn_from_results_is_shown_and_draws(tmp_path):
    from scripts.renderers import figures

    shown = "\n".join(_text(p) for p in PAGES)
    for name, (_, files) in figures.FIGURES.items():
        assert f"]({Path(name).name})" in shown, f"no page shows {name}"
        assert all((ROOT / "results" / f"{f}.json").is_file() for f in files)
        out = figures.draw(name, tmp_path / Path(name).name)
        assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
