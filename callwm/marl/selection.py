"""Model selection: a run ends with the policy that drove best on a validation seed.

A short run's policy does not improve monotonically: its success rate on held-out
traffic moves by tens of points between evaluations a few hundred updates apart. With
``train.validate_every`` > 0 the learner drives the current policy (its mode, as
``callwm evaluate`` does) for ``eval.validation_steps`` (default ``eval.steps``) steps on
the validation traffic seed every that many env steps once updates have begun, and keeps
the weights that reached the highest success rate (a tie goes to the higher return) as
``best.pt`` (each group's, ``callwm.marl.groups``). The run's final
``model.pt`` is then that policy; ``selection.json`` lists every validation and the step
chosen. The validation seed (``seed + VALIDATION_SEED_OFFSET``) is neither a training
seed nor the evaluation seed, so what ``callwm evaluate`` reports of the selected policy
is not the score it was selected by. A checkpoint holds the selection so far, so a
resumed run selects among the same points.
"""

from __future__ import annotations

import dataclasses
import shutil
from pathlib import Path
from typing import Any

from callwm.config import Config
from callwm.errors import UserError
from callwm.io import atomic_write_bytes, atomic_write_json
from callwm.layout import CheckpointDir, RunDir, of_group
from callwm.marl.evaluate import measure
from callwm.marl.groups import agent_groups
from callwm.marl.runtime import Agents, as_agents

VALIDATION_SEED_OFFSET = 20_000  # training seeds count up from the run's seed; evaluation
# traffic is at EVAL_SEED_OFFSET (10,000)
KEPT = ("success_rate", "collision_rate", "avg_return", "episodes")  # per validation


def _score(point: dict[str, Any]) -> tuple[float, float]:
    return point["success_rate"], point["avg_return"]


class Selection:
    """The validations so far and the best of them; a checkpoint part, with the best
    weights (``best.pt``) as its file."""

    def __init__(self, cfg: Config, run_dir: Path):
        steps = cfg.eval.validation_steps
        if steps is not None:  # validations as long as eval.validation_steps
            cfg = dataclasses.replace(cfg, eval=dataclasses.replace(cfg.eval, steps=steps))
        self.cfg, self.run = cfg, RunDir(run_dir)
        self.seed = cfg.seed + VALIDATION_SEED_OFFSET
        self.groups = len(agent_groups(cfg))
        self.points: list[dict[str, Any]] = []
        self.best: dict[str, Any] | None = None

    def validate(
        self, trainers: Agents, step: int, bar, ranges: dict[str, Any] | None
    ) -> dict[str, Any]:
        """Drive the current policy (of every group: ``trainers``, one per group) on the
        validation seed; keep its weights if best."""
        trainers = as_agents(trainers)
        metrics, _ = measure(self.cfg, trainers, bar, False, ranges, seed=self.seed)
        updates = sum(t.updates for t in trainers)
        point = {"step": step, "updates": updates, **{k: metrics[k] for k in KEPT}}
        self.points.append(point)
        if self.best is None or _score(point) > _score(self.best):
            for trainer, best in zip(trainers, self._best_files(), strict=True):
                trainer.save(best)
            self.best = point
        atomic_write_json(self.run.selection, self.state_dict())
        return point

    def state_dict(self) -> dict[str, Any]:
        return {"validation_seed": self.seed, "points": self.points, "best": self.best}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        points, best = state.get("points"), state.get("best")
        if not isinstance(points, list) or not isinstance(best, dict | None):
            raise UserError("'points' is not a list or 'best' not a record")
        self.points, self.best = points, best

    def _best_files(self) -> list[Path]:
        """Every group's best weights."""
        return [of_group(self.run.best, i) for i in range(self.groups)]

    def save_files(self, folder: CheckpointDir) -> None:
        if self.best is not None:
            for best in self._best_files():
                shutil.copyfile(best, folder.copy_of(best))

    def load_files(self, folder: CheckpointDir) -> None:
        """The best weights so far back into the run directory, beside ``selection.json``."""
        if self.best is not None:
            for best in self._best_files():
                saved = folder.copy_of(best)
                if not saved.is_file():
                    raise UserError(
                        f"checkpoint '{folder.path}' is incomplete: it has no {saved.name}"
                    )
                atomic_write_bytes(best, saved.read_bytes())
        atomic_write_json(self.run.selection, self.state_dict())

    def finish(self, model: Path) -> dict[str, Any]:
        """Write the selected weights to ``model`` (each group's to its copy of it;
        nothing without a validation yet); returns the summary's entries."""
        if self.best is None:
            return {}
        for i, best in enumerate(self._best_files()):
            atomic_write_bytes(of_group(model, i), best.read_bytes())
        return {"selected_step": self.best["step"], "selected_updates": self.best["updates"]}
