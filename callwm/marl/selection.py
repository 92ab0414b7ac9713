"""Model selection: a run ends with the policy that drove best on a validation seed.

A short run's policy does not improve monotonically: its success rate on held-out
traffic moves by tens of points between evaluations a few hundred updates apart. With
``train.validate_every`` > 0 the learner drives the current policy (its mode, as
``callwm evaluate`` does) for ``eval.validation_steps`` (default ``eval.steps``) steps on
the validation traffic seed every that many env steps once updates have begun, and keeps
the weights that reached the highest success rate (a tie goes to the higher return) as
``best.pt``. The run's final
``model.pt`` is then that policy; ``selection.json`` lists every validation and the step
chosen. The validation seed (``seed + VALIDATION_SEED_OFFSET``) is neither a training
seed nor the evaluation seed, so what ``callwm evaluate`` reports of the selected policy
is not the score it was selected by. A checkpoint holds the selection so far, so a
resumed run selects among the same points.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

from callwm.config import Config
from callwm.dreamer.protocol import AgentProtocol
from callwm.errors import UserError
from callwm.io import atomic_write_bytes, atomic_write_json
from callwm.marl.evaluate import measure

VALIDATION_SEED_OFFSET = 20_000  # training seeds count up from the run's seed; evaluation
# traffic is at EVAL_SEED_OFFSET (10,000)
BEST = "best.pt"  # the selected weights, in the run directory and in every checkpoint
SELECTION = "selection.json"
KEPT = ("success_rate", "collision_rate", "avg_return", "episodes")  # per validation


def _score(point: dict[str, Any]) -> tuple[float, float]:
    return point["success_rate"], point["avg_return"]


class Selection:
    """The validations so far and the best of them; ``state_dict`` goes into checkpoints."""

    def __init__(self, cfg: Config, run_dir: Path):
        steps = cfg.eval.validation_steps
        if steps is not None:  # validations as long as eval.validation_steps
            cfg = dataclasses.replace(cfg, eval=dataclasses.replace(cfg.eval, steps=steps))
        self.cfg, self.run_dir = cfg, Path(run_dir)
        self.every = cfg.train.validate_every
        self.seed = cfg.seed + VALIDATION_SEED_OFFSET
        self.points: list[dict[str, Any]] = []
        self.best: dict[str, Any] | None = None

    def due(self, step: int, updates: int) -> bool:
        return self.every > 0 and updates > 0 and step % self.every == 0

    def validate(
        self, trainer: AgentProtocol, step: int, bar, ranges: dict[str, Any] | None
    ) -> dict[str, Any]:
        """Drive the current policy on the validation seed; keep its weights if best."""
        metrics, _ = measure(self.cfg, trainer, bar, False, ranges, seed=self.seed)
        point = {"step": step, "updates": trainer.updates, **{k: metrics[k] for k in KEPT}}
        self.points.append(point)
        if self.best is None or _score(point) > _score(self.best):
            trainer.save(self.run_dir / BEST)
            self.best = point
        atomic_write_json(self.run_dir / SELECTION, self.state_dict())
        return point

    def state_dict(self) -> dict[str, Any]:
        return {"validation_seed": self.seed, "points": self.points, "best": self.best}

    def restore(self, state: dict[str, Any] | None, ckpt: Path) -> None:
        """The selection a checkpoint holds (none for a checkpoint written without it)."""
        if not state:
            return
        try:
            points, best = list(state["points"]), state["best"]
        except (KeyError, TypeError):
            raise UserError(f"'{ckpt / 'progress.json'}' is damaged: 'selection'") from None
        if best is not None:
            if not (ckpt / BEST).is_file():
                raise UserError(f"checkpoint '{ckpt}' is incomplete: it has no {BEST}")
            atomic_write_bytes(self.run_dir / BEST, (ckpt / BEST).read_bytes())
        self.points, self.best = points, best
        atomic_write_json(self.run_dir / SELECTION, self.state_dict())

    def files(self) -> tuple[Path, ...]:
        """What a checkpoint copies beside the learner's own state."""
        return (self.run_dir / BEST,) if self.best is not None else ()

    def finish(self, model: Path) -> dict[str, Any]:
        """Write the selected weights to ``model`` (nothing without a validation yet);
        returns the summary's entries."""
        if self.best is None:
            return {}
        atomic_write_bytes(model, (self.run_dir / BEST).read_bytes())
        return {"selected_step": self.best["step"], "selected_updates": self.best["updates"]}
