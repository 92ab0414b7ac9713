"""``callwm train``: N agents, one shared world model and actor-critic (homogeneous case),
or one per agent group (``model.groups``, ``callwm.marl.groups``).

Each environment step every live agent acts from its group's model (one batched policy
step per group); its transition goes to its own stream of its group's replay. The learner then does as many
updates as the train ratio asks: ``train_ratio`` replayed transitions per environment
transition, each update replaying ``batch x length`` of them.

The env steps come from one in-process ``Rollout`` (``InProcess``, here) or, with
``train.workers`` > 0, from Ray workers (``callwm.marl.distributed``); both run in the
one training loop, ``callwm.marl.loop``.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

from callwm.config import Config, load_run_config
from callwm.errors import UserError
from callwm.marl.checkpoints import State, latest_checkpoint
from callwm.marl.curriculum import Curriculum
from callwm.marl.learner import Learner
from callwm.marl.learners import Ranks, launch, remap
from callwm.marl.loop import run
from callwm.marl.rollout import Rollout, StepLog
from callwm.marl.runtime import build_runtime
from callwm.runs import refuse_existing_run
from callwm.sim.dynamics import IDLE

# sees the learner and the rollout after every env step; True ends training there
StepHook = Callable[[Learner, Rollout], bool]


def train(
    cfg: Config | None,
    out: str | Path | None = None,
    resume: str | Path | None = None,
    ray_address: str | None = None,
    on_step: StepHook | None = None,
    ranks: Ranks | None = None,
    learners: int | None = None,
) -> Path | None:
    """Train (or resume) a run; returns its directory. With ``train.workers`` > 0 the
    rollouts run on that many Ray workers (``ray_address``: an existing cluster); with
    ``train.learners`` > 1 the updates run data-parallel (``callwm.marl.learners``,
    which trains rank 0 with its ``ranks``; under the user's own ``torchrun`` the other
    ranks return None). ``on_step`` (in-process rollouts; with learners, on rank 0) sees the learner
    and the rollout after every environment step and ends training early by returning
    True (``callwm bench learn`` evaluates there). ``learners`` resumes a run with that
    many learners (``callwm.marl.learners.remap``)."""
    ckpt = None
    if resume is not None:
        cfg = load_run_config(resume)
        ckpt = latest_checkpoint(Path(resume))
        if learners is not None and learners != cfg.train.learners:
            cfg = remap(cfg, learners, Path(resume))
    else:
        refuse_existing_run(out)  # before SUMO or Ray start
    if cfg.train.learners > 1 and ranks is None:
        return launch(cfg, out, resume, ray_address, train, on_step)
    if cfg.train.workers > 0:
        if on_step is not None:
            raise UserError("a per-step hook needs in-process rollouts: set train.workers=0")
        from callwm.marl.distributed import train_on_ray

        return train_on_ray(cfg, out, resume, ckpt, ray_address, ranks=ranks)
    if ray_address is not None and ranks is None and not cfg.train.group_actors:
        raise UserError(
            "a Ray address is for rollout workers or group actors: add --workers N (N > 0) "
            "or --set train.group_actors=true"
        )
    with InProcess(cfg, on_step) as source:
        return run(cfg, source, out, resume, ckpt, ranks=ranks, ray_address=ray_address)


class InProcess:
    """The env steps of one in-process rollout (``callwm.marl.loop.Source``); the
    learner trains the agents (one per group) the rollout acts with."""

    def __init__(self, cfg: Config, on_step: StepHook | None = None):
        self.cfg, self.on_step = cfg, on_step
        self.rt = build_runtime(cfg, seed=cfg.seed)  # bad maps or settings fail before any file
        self.rollout = self.rt.rollout
        self.trainers = self.rt.trainers
        self.streams = cfg.sim.agents
        self.label = f"train {cfg.setting}"
        # world_model: after the prefill every agent keeps its lane and speed
        self.driver = IDLE if cfg.train.mode == "world_model" else None

    def __enter__(self) -> InProcess:
        return self

    def __exit__(self, *exc) -> None:
        self.rt.close()

    def parts(self) -> dict[str, State]:
        return {"rollout": self.rollout, "ranges": self.rollout.ranges}

    def start(self, step: int) -> None:
        """Nothing to start: the rollout's world is built."""

    def steps(self, learner: Learner, curriculum: Curriculum) -> Iterator[StepLog]:
        self.rollout.on_step(learner.add)
        while learner.step < self.cfg.train.steps:
            curriculum.apply(learner.step, self.rollout)
            yield self.rollout.step(explore=True, random=learner.prefill, fixed=self.driver)
            if self.on_step is not None and self.on_step(learner, self.rollout):
                return

    def record(self) -> dict[str, float]:
        return {}

    def ranges(self) -> dict[str, Any]:
        return self.rollout.ranges.state_dict()

    def summary(self) -> dict[str, Any]:
        return {}


def summary_rows(summary: dict[str, Any]) -> list[tuple[str, str]]:
    """The end-of-run summary as (name, value) rows for the terminal."""
    keys = [
        "steps",
        "updates",
        "selected_step",
        "workers",
        "restarts",
        "train/return",
        "train/success_rate",
        "train/collisions",
        "wm/loss",
        "wm/image",
        "wm/kl",
        "comm/bandwidth_mb",
        "comm/range",
        "comm/pred_error",
    ]
    rows = []
    for k in keys:
        if k in summary:
            v = summary[k]
            rows.append((k, f"{v:.4g}" if isinstance(v, float) else str(v)))
    return rows
