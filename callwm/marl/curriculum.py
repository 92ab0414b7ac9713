"""``train.curriculum``: the world a run trains in changes with the training step.

Each stage holds from its ``step`` on (environment steps, as ``train.steps`` counts them)
and sets the background vehicle count (``sim.vehicles``), the agents' kind of route
(``sim.ego_path``) and whether the BEVs show waypoints (``bev.waypoints``). A key a stage
leaves out keeps the previous stage's value; the config's own values hold for the first
stage's missing keys and before the first stage's step. When the stage in force changes,
the rollout's open episodes end there (cut, as by the time limit) and the next episode
starts in the new world; the replay, the model, its optimisers and the communication
ranges carry on. A resumed run puts the stage of its checkpoint's step in force before its
first step: the step decides the stage, so a checkpoint holds nothing of the curriculum.

The stage in force goes into every curve record (``curriculum/stage``, its index in the
list, -1 before the first; ``curriculum/vehicles``) and, each time it changes, into
``curriculum.json`` in the run directory.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path

from callwm.config import Config
from callwm.io import atomic_write_json
from callwm.layout import RunDir
from callwm.log import get_logger
from callwm.marl.rollout import Rollout

log = get_logger(__name__)


@dataclass(frozen=True)
class Stage:
    """A stage with every value filled in."""

    index: int  # position in train.curriculum; -1: the config's world before the first
    step: int
    vehicles: int
    ego_path: str
    waypoints: bool


def stages(cfg: Config) -> list[Stage]:
    """The config's world from step 0, then each stage of ``train.curriculum`` filled in."""
    cur = Stage(-1, 0, cfg.sim.vehicles, cfg.sim.ego_path, cfg.bev.waypoints)
    out = [cur]
    for i, s in enumerate(cfg.train.curriculum):
        cur = Stage(
            i,
            s.step,
            cur.vehicles if s.vehicles is None else s.vehicles,
            cur.ego_path if s.ego_path is None else s.ego_path,
            cur.waypoints if s.waypoints is None else s.waypoints,
        )
        out.append(cur)
    return out


class Curriculum:
    """Follows the stage in force; without ``train.curriculum`` it does nothing."""

    def __init__(self, cfg: Config):
        self.stages = stages(cfg) if cfg.train.curriculum else []
        self.current: Stage | None = None
        self._written: Stage | None = None

    def at(self, step: int) -> Stage:
        """The stage in force for environment step ``step`` (counted from 0)."""
        return [s for s in self.stages if s.step <= step][-1]

    def apply(self, step: int, rollout: Rollout | None = None) -> None:
        """Put the stage in force for environment step ``step`` into ``rollout``'s world
        (ending its open episodes when the stage changes); without a rollout, only follow
        the stage (the Ray driver, whose workers apply it)."""
        if not self.stages:
            return
        stage = self.at(step)
        if stage == self.current:
            return
        if rollout is not None:
            rollout.set_task(stage.vehicles, stage.ego_path, stage.waypoints)
        self.current = stage

    def note(self, run_dir: Path) -> dict[str, float]:
        """The stage in force as curve values; ``curriculum.json`` written when it changed."""
        stage = self.current
        if stage is None:
            return {}
        if stage != self._written:
            atomic_write_json(RunDir(run_dir).curriculum, asdict(stage))
            log.info(
                "curriculum stage %d from step %d: %d vehicles, %s ego path, waypoints %s",
                stage.index, stage.step, stage.vehicles, stage.ego_path,
                "on" if stage.waypoints else "off",
            )  # fmt: skip
            self._written = stage
        return {
            "curriculum/stage": float(stage.index),
            "curriculum/vehicles": float(stage.vehicles),
        }
