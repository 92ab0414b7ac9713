"""The run-directory layout: every file name of a run is spelled once, in callwm.layout."""

from __future__ import annotations

import ast
import inspect
from pathlib import Path

from callwm import layout
from callwm.layout import CheckpointDir, EvalDir, ExperimentDir, RunDir

ROOT = Path(__file__).resolve().parents[1]
FOLDERS = (EvalDir, CheckpointDir, RunDir, ExperimentDir)  # every file name is a property
PREFIXES = (layout.STEP_PREFIX, layout.EVAL_PREFIX)


def layout_names() -> set[str]:
    """Every name a property of the layout gives, and the ones the methods build on."""
    names = set()
    for cls in FOLDERS:
        folder = cls(Path("run"))
        for attr, value in inspect.getmembers(cls):
            if isinstance(value, property):
                names.add(getattr(folder, attr).name)
    return names - {""}


def spelled(tree: ast.AST, names: set[str]) -> list[tuple[int, str]]:
    """(line, text) of each string literal that is a layout file name, starts with a
    prefix of one (f-strings count by their literal parts), or is a layout folder name
    (no dot: ``tb``, ``latest``) joined to a path with ``/``."""
    joined = {
        id(side)
        for node in ast.walk(tree)
        if isinstance(node, ast.BinOp) and isinstance(node.op, ast.Div)
        for side in (node.left, node.right)
    }
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Constant) and isinstance(node.value, str):
            text = node.value
            named = text in names and ("." in text or id(node) in joined)
            if named or any(text.lstrip(".").startswith(p) for p in PREFIXES):
                found.append((node.lineno, text))
    return found


def test_layout_names_are_the_files_a_run_holds():
    run = RunDir("out")
    assert run.model == Path("out/model.pt")
    assert run.latest == Path("out/checkpoints/latest")
    assert run.checkpoint(42).trainer == Path("out/checkpoints/step-000000042/trainer.pt")
    assert run.checkpoint(42).staging == Path("out/checkpoints/.step-000000042.tmp")
    assert run.map_eval("maps/ring.net.xml").metrics == Path("out/eval-ring.net/metrics.json")
    assert ExperimentDir("exp").run("lsi-seed0").curves == Path("exp/runs/lsi-seed0/curves.jsonl")
    assert {"model.pt", "metrics.json", "train_summary.json", "progress.json"} <= layout_names()


def test_a_run_lists_its_checkpoints_and_evaluations_in_order(tmp_path):
    run = RunDir(tmp_path)
    for step in (20, 3):
        run.checkpoint(step).path.mkdir(parents=True)
    run.checkpoint(9).staging.mkdir()  # unfinished: not a checkpoint
    run.map_eval("b").path.mkdir()
    run.map_eval("a").path.mkdir()
    assert run.saved_checkpoints() == [run.checkpoint(3), run.checkpoint(20)]
    assert run.map_evals() == [run.map_eval("a"), run.map_eval("b")]


def test_the_check_finds_a_spelled_name():
    code = 'p = run / "model.pt"\nq = root / f"eval-{n}"\nr = "a model.pt"\ns = p / "tb", "tb"'
    found = spelled(ast.parse(code), layout_names())
    assert sorted(found) == [(1, "model.pt"), (2, "eval-"), (4, "tb")]


def test_no_module_spells_a_run_file_name():
    names = layout_names()
    found = []
    for base in ("callwm", "scripts"):
        for file in sorted((ROOT / base).rglob("*.py")):
            if file == Path(layout.__file__):
                continue
            for line, text in spelled(ast.parse(file.read_text()), names):
                found.append(f"{file.relative_to(ROOT)}:{line}: {text!r}")
    assert not found, "spelled outside callwm.layout:\n" + "\n".join(found)
