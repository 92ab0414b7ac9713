"""The training loop, one for both sources of env steps.

A run is one setup and one step loop; what differs between training in process and on
Ray workers is where the env steps come from, one ``Source`` object: the in-process
rollout (``callwm.marl.train.InProcess``) or the Ray worker pool's chunks
(``callwm.marl.distributed.OnRay``). The source puts each env step's transitions into
the learner's replay and hands the loop the step's log; the loop counts the step into
the learner (which does the updates it owes), then validates, logs and checkpoints on
clocks (``Every``). Every stateful part (the learner, model selection, the source's
parts) registers on one ``Checkpoint``, and a resumed run restores them in one place.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

from callwm.bev.frame import CHANNELS
from callwm.config import Config
from callwm.dreamer.protocol import AgentProtocol
from callwm.dreamer.replay import Replay
from callwm.marl.checkpoints import Checkpoint, State, save_ranges
from callwm.marl.curriculum import Curriculum
from callwm.marl.group_actors import GroupActors
from callwm.marl.groups import agent_groups
from callwm.marl.learner import Learner
from callwm.marl.learners import Ranks
from callwm.marl.rollout import StepLog
from callwm.progress import progress_bar
from callwm.runs import create_run_dir


@dataclass(frozen=True)
class Every:
    """A clock that fires at every ``n``-th step (never for ``n`` <= 0) and at
    ``last``, the run's final step."""

    n: int
    last: int | None = None

    def __call__(self, step: int) -> bool:
        return (self.n > 0 and step % self.n == 0) or step == self.last


class Source(Protocol):
    """Where a run's env steps come from."""

    label: str  # the progress bar's
    trainers: tuple[AgentProtocol, ...]  # the agents the learner trains, one per group
    streams: int  # replay streams: agent slots over all worlds

    def parts(self) -> dict[str, State]:
        """The source's own checkpoint parts, by name."""
        ...

    def start(self, step: int) -> None:
        """Be ready to make env steps from the run's step ``step`` on."""
        ...

    def steps(self, learner: Learner, curriculum: Curriculum) -> Iterator[StepLog]:
        """Each env step's log, its transitions in the learner's replays already, until
        the run ends; each step in the world of the stage ``curriculum`` has in force."""
        ...

    def record(self) -> dict[str, float]:
        """Values every log line carries as they are."""
        ...

    def ranges(self) -> dict[str, Any] | None:
        """The range policy's state validations listen at and ``ranges.json`` keeps."""
        ...

    def summary(self) -> dict[str, Any]:
        """The source's entries of ``train_summary.json``."""
        ...


def open_run(cfg: Config, out: str | Path | None, resume: str | Path | None) -> Path:
    """The run's directory: the resumed one, or a fresh one holding the config."""
    if resume is not None:
        return Path(resume)
    return create_run_dir(cfg, f"train-{cfg.setting}", out)


def replays(cfg: Config, streams: int) -> tuple[Replay, ...]:
    """Each group's empty replay (``callwm.marl.groups``): its share of the ``streams``
    (agent slots over all worlds) and of ``train.replay_capacity``, by its slots."""
    shape = (len(CHANNELS), cfg.model.image, cfg.model.image)
    worlds = streams // cfg.sim.agents
    return tuple(Replay(g.agents * worlds, g.replay_capacity, shape) for g in agent_groups(cfg))


def run(
    cfg: Config,
    source: Source,
    out: str | Path | None = None,
    resume: str | Path | None = None,
    ckpt: Path | None = None,
    ranks: Ranks | None = None,
    ray_address: str | None = None,
) -> Path:
    """Train ``cfg`` on ``source``'s env steps, from the checkpoint ``ckpt`` of the run
    ``resume`` or into a fresh run directory (``out``); returns the run directory.
    ``ranks``: the updates run data-parallel with those learners (this is rank 0);
    ``ray_address``: the cluster ``train.group_actors`` places its actors on."""
    tcfg = cfg.train
    if ckpt is None:
        source.start(0)  # bad maps or settings fail before any file
    run_dir = open_run(cfg, out, resume)
    actors = GroupActors(cfg, ray_address) if tcfg.group_actors else None
    learner = Learner(cfg, run_dir, source.trainers, replays(cfg, source.streams), ranks, actors)
    checkpoint = Checkpoint(run_dir)
    checkpoint.register("learner", learner)
    checkpoint.register("selection", learner.selection)
    for name, part in source.parts().items():
        checkpoint.register(name, part)
    if ckpt is not None:
        checkpoint.restore(ckpt)
        source.start(learner.step)
    validate = Every(tcfg.validate_every)
    log_line = Every(tcfg.log_every, last=tcfg.steps)
    save = Every(tcfg.checkpoint_every, last=tcfg.steps)
    curriculum = Curriculum(cfg)
    with learner, progress_bar() as bar:
        task = bar.add_task(source.label, total=tcfg.steps, completed=learner.step, status="")
        for step_log in source.steps(learner, curriculum):
            learner.add_step(step_log)
            step = learner.step
            record = {**source.record(), **curriculum.note(run_dir)}
            if validate(step) and learner.updates > 0:
                learner.validate(bar, source.ranges())
            if log_line(step):
                ret = learner.write_log(record).get("train/return")
                bar.update(task, status=f"return {ret:.1f}" if ret is not None else "")
            if save(step):
                checkpoint.save(step)
            bar.update(task, completed=step)
    ranges = source.ranges()
    if ranges is not None:
        save_ranges(run_dir, ranges)
    return learner.finish(source.summary())
