"""``callwm train``: N agents, one shared world model and actor-critic (homogeneous case).

Each environment step every live agent acts from the shared model (one batched policy
step); its transition goes to its own replay stream. The learner then does as many
updates as the train ratio asks: ``train_ratio`` replayed transitions per environment
transition, each update replaying ``batch x length`` of them.

The loop is in two halves: the rollout (here one in-process ``Rollout``; with
``train.workers`` > 0, Ray workers, ``callwm.marl.distributed``) and the ``Learner``
(replay, updates, curves, checkpoints; ``callwm.marl.learner``), which both paths share.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

from callwm.config import Config, load_run_config
from callwm.dreamer.replay import Replay
from callwm.errors import UserError
from callwm.marl.checkpoints import (
    latest_checkpoint,
    progress_value,
    ranges_state,
    restore_rng,
    save_ranges,
)
from callwm.marl.curriculum import Curriculum
from callwm.marl.learner import Learner, open_run
from callwm.marl.rollout import Rollout
from callwm.marl.runtime import build_runtime
from callwm.progress import progress_bar
from callwm.runs import refuse_existing_run


def train(
    cfg: Config | None,
    out: str | Path | None = None,
    resume: str | Path | None = None,
    ray_address: str | None = None,
    on_step: Callable[[Learner, Rollout], bool] | None = None,
) -> Path:
    """Train (or resume) a run; returns its directory. With ``train.workers`` > 0 the
    rollouts run on that many Ray workers (``ray_address``: an existing cluster).
    ``on_step`` (in-process rollouts only) sees the learner and the rollout after every
    environment step
    and ends training early by returning True (``callwm bench learn`` evaluates there)."""
    ckpt = None
    if resume is not None:
        cfg = load_run_config(resume)
        ckpt = latest_checkpoint(Path(resume))
    else:
        refuse_existing_run(out)  # before SUMO or Ray start
    if cfg.train.workers > 0:
        if on_step is not None:
            raise UserError("a per-step hook needs in-process rollouts: set train.workers=0")
        from callwm.marl.distributed import train_on_ray

        return train_on_ray(cfg, out, resume, ckpt, ray_address)
    if ray_address is not None:
        raise UserError("a Ray address is for rollout workers: add --workers N (N > 0)")
    rt = build_runtime(cfg, seed=cfg.seed)  # bad maps or settings fail before any file
    run_dir = open_run(cfg, out, resume)
    rollout = rt.rollout
    replay = Replay(cfg.sim.agents, cfg.train.replay_capacity, rollout.obs.shape[1:])
    try:
        with Learner(cfg, run_dir, rt.trainer, replay, ckpt) as learner, progress_bar() as bar:
            rollout.replay = learner.replay
            if ckpt is not None:
                restore_rng(rollout.rng, learner.progress, "rollout_rng", ckpt)
                rollout.episode_seed = progress_value(learner.progress, "episode_seed", int, ckpt)
                saved = progress_value(learner.progress, "ranges", dict, ckpt)
                rollout.ranges.load_state_dict(ranges_state(saved, ckpt / "progress.json"))
                link_clock(rollout, learner.progress.get("link"), ckpt / "progress.json")
            total = cfg.train.steps
            task = bar.add_task(
                f"train {cfg.setting}", total=total, completed=learner.step, status=""
            )

            def progress() -> dict[str, Any]:
                return {
                    "rollout_rng": rollout.rng.bit_generator.state,
                    "episode_seed": rollout.episode_seed,
                    "ranges": rollout.ranges.state_dict(),
                    "link": rollout.sharing.clock_state(),
                }

            curriculum = Curriculum(cfg)
            while learner.step < total:
                curriculum.apply(learner.step, rollout)
                learner.add_step(rollout.step(explore=True, random=learner.prefill))
                record = curriculum.note(run_dir)
                learner.end_step(bar, task, progress, record, rollout.ranges.state_dict)
                if on_step is not None and on_step(learner, rollout):
                    break
            save_ranges(run_dir, rollout.ranges.state_dict())
    finally:
        rt.close()
    return learner.finish()


def link_clock(rollout: Rollout, state: Any, file: Path) -> None:
    """Go on with the V2V link's run clock and sequence numbers saved in ``file`` (none
    saved: a run without a link, or one checkpointed before they were)."""
    if state is None:
        return
    try:
        rollout.sharing.load_clock_state(state)
    except UserError as exc:
        raise UserError(f"'{file}' is damaged: {exc}") from None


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
