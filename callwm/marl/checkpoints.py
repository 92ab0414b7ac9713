"""Run checkpoints: every stateful part of a run saved as one unit.

The parts of a run (the learner, model selection, the in-process rollout and its range
policy, or the Ray worker pool) register on one ``Checkpoint`` under a name. A checkpoint
holds each part's ``state_dict`` under its name in ``progress.json``, beside the files of
the parts that keep some (``FileState``: the learner's weights and replay, the selected
weights); ``Checkpoint.restore`` is the one place a resumed run gets them back.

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
from typing import Any, Protocol, runtime_checkable

from numpy.random import Generator

from callwm.comm.ranges import RangePolicy
from callwm.dreamer.protocol import AgentProtocol
from callwm.errors import UserError
from callwm.io import atomic_write_json, atomic_write_text
from callwm.layout import CheckpointDir, RunDir

KEEP = 2  # complete checkpoints kept on disk
RANGES = RunDir("").ranges.name  # the range policy's state training ended with


class State(Protocol):
    """A part of a run that a checkpoint saves: a JSON-safe state and its restore, which
    raises ``UserError`` naming the key at fault (the checkpoint names the file)."""

    def state_dict(self) -> dict[str, Any]: ...

    def load_state_dict(self, state: dict[str, Any]) -> None: ...


@runtime_checkable
class FileState(Protocol):
    """A part that also keeps files in the checkpoint (weights, the replay); they are
    loaded after its ``state_dict``."""

    def save_files(self, folder: CheckpointDir) -> None: ...

    def load_files(self, folder: CheckpointDir) -> None: ...


class Checkpoint:
    """The parts of one run, each under its name, saved and restored together."""

    def __init__(self, run_dir: Path):
        self.run = RunDir(run_dir)
        self.parts: dict[str, State] = {}

    def register(self, name: str, part: State) -> None:
        """Save ``part`` under ``name``; parts restore in the order they registered."""
        if name in self.parts:
            raise ValueError(f"a checkpoint part named {name!r} is registered already")
        self.parts[name] = part

    def save(self, step: int) -> Path:
        """The checkpoint of ``step``."""
        final = self.run.checkpoint(step)
        staged = CheckpointDir(final.staging)
        shutil.rmtree(staged.path, ignore_errors=True)
        staged.path.mkdir(parents=True)
        progress = {name: part.state_dict() for name, part in self.parts.items()}
        for part in self.parts.values():
            if isinstance(part, FileState):
                part.save_files(staged)
        atomic_write_json(staged.progress, progress)
        shutil.rmtree(final.path, ignore_errors=True)
        os.replace(staged.path, final.path)
        atomic_write_text(self.run.latest, final.path.name + "\n")
        for old in self.run.saved_checkpoints()[:-KEEP]:
            shutil.rmtree(old.path, ignore_errors=True)
        return final.path

    def restore(self, path: Path) -> None:
        """Every registered part from the checkpoint at ``path``."""
        folder = CheckpointDir(path)
        file = folder.progress
        try:
            progress = json.loads(file.read_text())
        except (OSError, ValueError) as exc:
            raise UserError(f"checkpoint '{path}' has an unreadable progress.json: {exc}") from None
        if not isinstance(progress, dict):
            raise UserError(f"'{file}' is damaged: it holds no record")
        if "step" in progress and "learner" not in progress:
            raise UserError(
                f"'{file}' is of an earlier callwm (one record, not one per part); resume it "
                "with that version, or start a new run"
            )
        for name, part in self.parts.items():
            try:
                state = saved_value(progress, name, dict)
            except UserError as exc:
                raise UserError(f"'{file}' is damaged: {exc}") from None
            try:
                part.load_state_dict(state)
            except UserError as exc:
                raise UserError(f"'{file}' is damaged: in '{name}', {exc}") from None
            if isinstance(part, FileState):
                part.load_files(folder)


def latest_checkpoint(run_dir: Path) -> Path:
    run = RunDir(run_dir)
    if not run.latest.is_file():
        raise UserError(f"'{run_dir}' has no checkpoint to resume from (no {run.latest})")
    ckpt = run.checkpoint_named(run.latest.read_text().strip())
    if not ckpt.progress.is_file():
        raise UserError(f"checkpoint '{ckpt.path}' is incomplete; delete it and its 'latest' entry")
    return ckpt.path


def saved_value(state: dict[str, Any], key: str, kind: type) -> Any:
    """``state[key]`` when it is there and a ``kind`` (a float may be written as int);
    else a ``UserError`` naming the key."""
    value = state.get(key)
    kinds = (int, float) if kind is float else kind
    if not isinstance(value, kinds) or isinstance(value, bool):
        what = "missing" if key not in state else f"{value!r}, not a {kind.__name__}"
        raise UserError(f"'{key}' is {what}")
    return value


def restore_rng(rng: Generator, state: dict[str, Any], key: str) -> None:
    """Set ``rng`` to the generator state saved under ``key``."""
    try:
        rng.bit_generator.state = saved_value(state, key, dict)
    except (KeyError, TypeError, ValueError):
        raise UserError(f"'{key}' is not a generator state") from None


def load_trainer(trainer: AgentProtocol, file: Path) -> None:
    """``trainer``'s weights (and optimisers) from ``file``: a checkpoint's
    ``trainer.pt`` or a run's ``model.pt``; a file that does not fit is one line naming it."""
    try:
        trainer.load(file)
    except KeyError as exc:
        raise UserError(f"'{file}' is damaged: it has no '{exc.args[0]}'") from None
    except (RuntimeError, TypeError, ValueError) as exc:
        first = (str(exc).strip().splitlines() or [type(exc).__name__])[0]
        raise UserError(f"'{file}' does not fit the run's model: {first}") from None


def save_ranges(run_dir: Path, state: dict[str, Any]) -> None:
    atomic_write_json(RunDir(run_dir).ranges, state)


def load_ranges(run_dir: Path) -> dict[str, Any] | None:
    """The ranges training ended with (None for a run trained before they were saved)."""
    path = RunDir(run_dir).ranges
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
