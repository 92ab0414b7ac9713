"""No path of the machine a figure was measured on in the docs, the examples or results/.

Runs are named relative to the experiment that made them (``runs/S20``,
``compare-drive/runs/lsi-seed0``), so a results file or a page reads the same on any
machine. Every text file is checked, whoever filed it.
"""

import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))  # scripts/, the programs beside the package
from scripts.filing import ABSOLUTE, relative  # noqa: E402

FILES = sorted(
    p
    for p in [
        ROOT / "README.md",
        *(ROOT / "docs").rglob("*"),
        *(ROOT / "results").rglob("*"),
        *(ROOT / "examples").rglob("*"),
    ]
    if p.is_file() and p.suffix in {".md", ".json", ".jsonl", ".ipynb", ".py", ".yaml", ".txt"}
)


def machine_paths(text: str) -> list[str]:
    """The absolute paths in ``text``; a URL's path is not one."""
    return [m.group(0) for m in ABSOLUTE.finditer(text)]


def test_the_pattern_finds_absolute_paths_and_nothing_else():
    found = machine_paths('"run": "/work/exp/runs/S20", --out /home/me/runs/x')
    assert found == ["/work/exp/runs/S20", "/home/me/runs/x"]
    assert not machine_paths(
        "runs/S20, https://download.pytorch.org/whl/cpu, 0.1 MB / 0.1 s, 0/255, km/h,"
        " ~/.cache/callwm/maps, <!-- /results -->, RUN_DIR/tb"
    )


def test_filing_names_runs_relative(tmp_path):
    inside = tmp_path / "runs" / "S20"
    text = f"--out {inside} and /elsewhere/exp/runs/E1"
    assert relative(text, cwd=tmp_path) == "--out runs/S20 and runs/E1"
    assert not machine_paths(relative(text, cwd=tmp_path))


@pytest.mark.parametrize("path", FILES, ids=[str(p.relative_to(ROOT)) for p in FILES])
def test_no_absolute_path_in_docs_or_results(path):
    found = machine_paths(path.read_text(errors="replace"))
    assert not found, f"{path.relative_to(ROOT)}: machine paths {found[:3]}; name runs relative"
