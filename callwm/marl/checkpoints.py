"""Run checkpoints: learner, replay and loop progress saved as one unit.

A checkpoint is a directory ``checkpoints/step-<N>`` written under a temporary name and
renamed when complete; ``checkpoints/latest`` (written atomically) names the newest one.
A run killed at any moment therefore resumes from a whole checkpoint, never a mix.
The range policy's state is part of the loop's progress; the state training ended with
is also written beside the final model (``ranges.json``), where evaluation starts from.
"""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path
from typing import Any

from numpy.random import Generator

from callwm.comm.ranges import RangePolicy
from callwm.dreamer.protocol import AgentProtocol
from callwm.dreamer.replay import Replay
from callwm.errors import UserError
from callwm.io import atomic_write_json, atomic_write_text

KEEP = 2  # complete checkpoints kept on disk


def save_checkpoint(
    run_dir: Path,
    step: int,
    trainer: AgentProtocol,
    replay: Replay,
    progress: dict[str, Any],
    files: tuple[Path, ...] = (),
) -> Path:
    """The checkpoint of ``step``; ``files`` are copied into it as they are."""
    root = Path(run_dir) / "checkpoints"
    final = root / f"step-{step:09d}"
    tmp = root / f".step-{step:09d}.tmp"
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    trainer.save(tmp / "trainer.pt")
    replay.save(tmp / "replay.npz")
    atomic_write_json(tmp / "progress.json", progress)
    for file in files:
        shutil.copyfile(file, tmp / file.name)
    shutil.rmtree(final, ignore_errors=True)
    os.replace(tmp, final)
    atomic_write_text(root / "latest", final.name + "\n")
    for old in sorted(p for p in root.glob("step-*") if p.is_dir())[:-KEEP]:
        shutil.rmtree(old, ignore_errors=True)
    return final


def latest_checkpoint(run_dir: Path) -> Path:
    root = Path(run_dir) / "checkpoints"
    pointer = root / "latest"
    if not pointer.is_file():
        raise UserError(f"'{run_dir}' has no checkpoint to resume from (no {pointer})")
    path = root / pointer.read_text().strip()
    if not (path / "progress.json").is_file():
        raise UserError(f"checkpoint '{path}' is incomplete; delete it and its 'latest' entry")
    return path


def load_progress(path: Path) -> dict[str, Any]:
    file = path / "progress.json"
    try:
        progress = json.loads(file.read_text())
    except (OSError, ValueError) as exc:
        raise UserError(f"checkpoint '{path}' has an unreadable progress.json: {exc}") from None
    if not isinstance(progress, dict):
        raise UserError(f"'{file}' is damaged: it holds no record")
    if progress_value(progress, "step", int, path) < 0:
        raise UserError(f"'{file}' is damaged: 'step' is {progress['step']}")
    progress_value(progress, "owed", float, path)
    return progress


def progress_value(progress: dict[str, Any], key: str, kind: type, path: Path) -> Any:
    """``progress[key]`` when it is there and a ``kind`` (a float may be written as int)."""
    value = progress.get(key)
    kinds = (int, float) if kind is float else kind
    if not isinstance(value, kinds) or isinstance(value, bool):
        what = "missing" if key not in progress else f"{value!r}, not a {kind.__name__}"
        raise UserError(f"'{path / 'progress.json'}' is damaged: '{key}' is {what}")
    return value


def restore_rng(rng: Generator, progress: dict[str, Any], key: str, path: Path) -> None:
    """Set ``rng`` to the generator state saved under ``key``."""
    state = progress_value(progress, key, dict, path)
    try:
        rng.bit_generator.state = state
    except (KeyError, TypeError, ValueError):
        raise UserError(
            f"'{path / 'progress.json'}' is damaged: '{key}' is not a generator state"
        ) from None


def load_trainer(trainer: AgentProtocol, path: Path) -> None:
    """The learner's weights and optimisers from ``path / trainer.pt``."""
    file = path / "trainer.pt"
    try:
        trainer.load(file)
    except KeyError as exc:
        raise UserError(f"'{file}' is damaged: it has no '{exc.args[0]}'") from None
    except (RuntimeError, TypeError, ValueError) as exc:
        first = (str(exc).strip().splitlines() or [type(exc).__name__])[0]
        raise UserError(f"'{file}' does not fit the run's model: {first}") from None


RANGES = "ranges.json"  # the range policy's state training ended with, beside model.pt


def save_ranges(run_dir: Path, state: dict[str, Any]) -> None:
    atomic_write_json(run_dir / RANGES, state)


def load_ranges(run_dir: Path) -> dict[str, Any] | None:
    """The ranges training ended with (None for a run trained before they were saved)."""
    path = run_dir / RANGES
    if not path.is_file():
        return None
    try:
        state = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise UserError(f"'{path}' is unreadable: {exc}") from None
    return ranges_state(state, path)


def ranges_state(state: Any, file: Path) -> dict[str, Any]:
    """``state`` if it is a saved range policy's state; else a one-line error naming
    ``file``, where it was read from."""
    try:
        RangePolicy.check_state(state)
    except UserError as exc:
        raise UserError(f"'{file}' is damaged: {exc}") from None
    return state
