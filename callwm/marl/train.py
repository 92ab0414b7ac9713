"""``callwm train``: N agents, one shared world model and actor-critic (homogeneous case).

Each environment step every live agent acts from the shared model (one batched policy
step); its transition goes to its own replay stream. The learner then does as many
updates as the train ratio asks: ``train_ratio`` replayed transitions per environment
transition, each update replaying ``batch x length`` of them.
"""

from __future__ import annotations

import json
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np
from torch.utils.tensorboard import SummaryWriter

from callwm.config import Config, load_run_config
from callwm.dreamer.replay import Replay
from callwm.io import atomic_write_json, atomic_write_text
from callwm.log import get_logger
from callwm.marl.checkpoints import latest_checkpoint, load_progress, save_checkpoint
from callwm.marl.runtime import build_runtime
from callwm.progress import progress_bar
from callwm.runs import create_run_dir

log = get_logger(__name__)

CURVES = "curves.jsonl"  # one JSON record per log interval, read by the report


class _Window:
    """Means of everything logged since the last log line."""

    def __init__(self) -> None:
        self.values: dict[str, list[float]] = defaultdict(list)

    def add(self, key: str, values) -> None:
        self.values[key].extend(np.atleast_1d(np.asarray(values, dtype=np.float64)).tolist())

    def means(self) -> dict[str, float]:
        out = {k: float(np.mean(v)) for k, v in self.values.items() if v}
        self.values.clear()
        return out


def _truncate_curves(path: Path, step: int) -> None:
    """Drop curve records written after the checkpoint a resumed run restarts from."""
    if not path.is_file():
        return
    keep = [line for line in path.read_text().splitlines() if json.loads(line)["step"] <= step]
    atomic_write_text(path, "".join(line + "\n" for line in keep))


def train(cfg: Config, out: str | Path | None = None, resume: str | Path | None = None) -> Path:
    """Train (or resume) a run; returns its directory."""
    if resume is not None:
        run_dir = Path(resume)
        cfg = load_run_config(run_dir)
        ckpt = latest_checkpoint(run_dir)
    rt = build_runtime(cfg, seed=cfg.seed)  # bad maps or settings fail before any file
    if resume is None:
        run_dir = create_run_dir(cfg, f"train-{cfg.setting}", out)
        ckpt = None
    trainer, rollout = rt.trainer, rt.rollout
    replay = Replay(
        cfg.sim.agents, cfg.train.replay_capacity, rollout.obs.shape[1:], max_bytes=8 * 2**30
    )
    rollout.replay = replay
    step, owed = 0, 0.0
    rng = np.random.default_rng(cfg.seed + 1)
    if ckpt is not None:
        trainer.load(ckpt / "trainer.pt")
        replay = Replay.load(ckpt / "replay.npz")
        rollout.replay = replay
        progress = load_progress(ckpt)
        step, owed = progress["step"], progress["owed"]
        rng.bit_generator.state = progress["rng"]
        rollout.rng.bit_generator.state = progress["rollout_rng"]
        rollout.episode_seed = progress["episode_seed"]
        _truncate_curves(run_dir / CURVES, step)
        log.info("resuming %s from step %d (%s)", run_dir, step, ckpt.name)

    tcfg = cfg.train
    writer = SummaryWriter(str(run_dir / "tb"), purge_step=step if ckpt else None)
    window = _Window()
    per_update = tcfg.batch * tcfg.length
    last: dict[str, float] = {}
    try:
        with progress_bar() as bar:
            task = bar.add_task(f"train {cfg.setting}", total=tcfg.steps, completed=step, status="")
            while step < tcfg.steps:
                prefill = step < tcfg.prefill
                out_log = rollout.step(explore=True, random=prefill)
                step += 1
                window.add("train/return", out_log.episode_returns)
                window.add("train/success_rate", out_log.episode_success)
                window.add("train/step_reward", out_log.rewards)
                window.add("train/collisions", [out_log.collisions])
                window.add("comm/bandwidth_mb", [out_log.sent_bytes / 1e6])
                for k, v in out_log.comm.items():
                    window.add(k, [v])
                for k, v in out_log.reward_terms.items():
                    window.add(f"reward/{k}", v)
                if not prefill and replay.can_sample(tcfg.length):
                    owed += tcfg.train_ratio * out_log.agents / per_update
                    while owed >= 1.0:
                        batch = replay.sample(tcfg.batch, tcfg.length, rng)
                        for k, v in trainer.update(batch).items():
                            window.add(k, [v])
                        owed -= 1.0
                if step % tcfg.log_every == 0 or step == tcfg.steps:
                    last = window.means()
                    record = {"step": step, "updates": trainer.updates, **last}
                    for k, v in last.items():
                        writer.add_scalar(k, v, step)
                    with open(run_dir / CURVES, "a") as f:
                        f.write(json.dumps(record) + "\n")
                    ret = last.get("train/return")
                    status = f"return {ret:.1f}" if ret is not None else ""
                    bar.update(task, status=status)
                if step % tcfg.checkpoint_every == 0 or step == tcfg.steps:
                    save_checkpoint(
                        run_dir,
                        step,
                        trainer,
                        replay,
                        {
                            "step": step,
                            "owed": owed,
                            "rng": rng.bit_generator.state,
                            "rollout_rng": rollout.rng.bit_generator.state,
                            "episode_seed": rollout.episode_seed,
                        },
                    )
                bar.update(task, completed=step)
    finally:
        writer.close()
        rt.close()
    trainer.save(run_dir / "model.pt")
    summary = {"steps": step, "updates": trainer.updates, **last}
    atomic_write_json(run_dir / "train_summary.json", summary)
    return run_dir


def summary_rows(summary: dict[str, Any]) -> list[tuple[str, str]]:
    """The end-of-run summary as (name, value) rows for the terminal."""
    keys = [
        "steps",
        "updates",
        "train/return",
        "train/success_rate",
        "train/collisions",
        "wm/loss",
        "wm/image",
        "wm/kl",
        "comm/bandwidth_mb",
        "comm/range",
    ]
    rows = []
    for k in keys:
        if k in summary:
            v = summary[k]
            rows.append((k, f"{v:.4g}" if isinstance(v, float) else str(v)))
    return rows
