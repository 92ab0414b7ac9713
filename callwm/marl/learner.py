"""The learner half of a run, shared by both rollout paths (in-process, ``callwm.marl.train``,
and Ray workers, ``callwm.marl.distributed``): the replay, the updates the train ratio
owes, curves, TensorBoard and checkpoints.
"""

from __future__ import annotations

import json
from collections import defaultdict
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from rich.progress import Progress, TaskID
from torch.utils.tensorboard import SummaryWriter

from callwm.config import Config
from callwm.dreamer.protocol import AgentProtocol
from callwm.dreamer.replay import Replay
from callwm.errors import UserError
from callwm.io import atomic_write_json, atomic_write_text
from callwm.log import get_logger
from callwm.marl.checkpoints import (
    load_progress,
    load_trainer,
    restore_rng,
    save_checkpoint,
)
from callwm.marl.rollout import StepLog
from callwm.marl.selection import Selection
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
    """Drop curve records written after the checkpoint a resumed run restarts from, and a
    last line torn by a kill mid-write (the checkpoint decides where the run goes on)."""
    if not path.is_file():
        return
    lines = path.read_text().splitlines()
    keep = []
    for n, line in enumerate(lines, 1):
        try:
            record = json.loads(line)
            if not isinstance(record, dict) or not isinstance(record.get("step"), int):
                raise ValueError
        except ValueError:
            if n == len(lines):
                log.warning("%s: dropped a torn last line (%d bytes)", path, len(line))
                break
            raise UserError(f"'{path}' is damaged: line {n} is not a curve record") from None
        if record["step"] <= step:
            keep.append(line)
    atomic_write_text(path, "".join(line + "\n" for line in keep))


def open_run(cfg: Config, out: str | Path | None, resume: str | Path | None) -> Path:
    """The run's directory: the resumed one, or a fresh one holding the config."""
    if resume is not None:
        return Path(resume)
    return create_run_dir(cfg, f"train-{cfg.setting}", out)


class Learner:
    """The learner half of a run: the replay, the updates the train ratio owes, curves,
    TensorBoard and checkpoints. ``step`` counts environment steps (summed over workers)."""

    def __init__(
        self,
        cfg: Config,
        run_dir: Path,
        trainer: AgentProtocol,
        replay: Replay,
        ckpt: Path | None,
    ):
        self.cfg, self.run_dir, self.trainer, self.replay = cfg, run_dir, trainer, replay
        self.tcfg = cfg.train
        self.step, self.owed = 0, 0.0
        self.rng = np.random.default_rng(cfg.seed + 1)
        self.progress: dict[str, Any] = {}  # the resumed checkpoint's progress record
        self.selection = Selection(cfg, run_dir)
        if ckpt is not None:
            load_trainer(trainer, ckpt)
            self.replay = Replay.load(ckpt / "replay.npz")
            if self.replay.streams != replay.streams:
                raise UserError(
                    f"checkpoint '{ckpt}' holds {self.replay.streams} replay streams, the "
                    f"run's config makes {replay.streams} (train.workers x sim.agents); "
                    f"was its config.yaml edited?"
                )
            self.progress = load_progress(ckpt)
            self.step, self.owed = self.progress["step"], self.progress["owed"]
            restore_rng(self.rng, self.progress, "rng", ckpt)
            self.selection.restore(self.progress.get("selection"), ckpt)
            _truncate_curves(run_dir / CURVES, self.step)
            log.info("resuming %s from step %d (%s)", run_dir, self.step, ckpt.name)
        self.writer = SummaryWriter(str(run_dir / "tb"), purge_step=self.step if ckpt else None)
        self.window = _Window()
        self.last: dict[str, float] = {}

    def __enter__(self) -> Learner:
        return self

    def __exit__(self, *exc) -> None:
        self.writer.close()

    @property
    def prefill(self) -> bool:
        """Whether the next environment step is still in the random prefill."""
        return self.step < self.tcfg.prefill

    def add_step(self, out_log: StepLog) -> None:
        """Count one environment step (its transitions are in the replay already): log
        what it produced, then do the updates it owes."""
        prefill = self.prefill
        self.step += 1
        window = self.window
        window.add("train/return", out_log.episode_returns)
        window.add("train/success_rate", out_log.episode_success)
        window.add("train/step_reward", out_log.rewards)
        window.add("train/collisions", [out_log.collisions])
        window.add("comm/bandwidth_mb", [out_log.sent_bytes / 1e6])
        for k, v in out_log.comm.items():
            window.add(k, [v])
        for k, v in out_log.reward_terms.items():
            window.add(f"reward/{k}", v)
        tcfg = self.tcfg
        if not prefill and self.replay.can_sample(tcfg.length):
            if self.trainer.updates == 0:
                self._pretrain()
            self.owed += tcfg.train_ratio * out_log.agents / (tcfg.batch * tcfg.length)
            while self.owed >= 1.0:
                batch = self.replay.sample(tcfg.batch, tcfg.length, self.rng)
                for k, v in self.trainer.update(batch).items():
                    window.add(k, [v])
                self.owed -= 1.0

    def _pretrain(self) -> None:
        """``train.pretrain`` world-model-only updates on what the prefill collected."""
        tcfg = self.tcfg
        for _ in range(tcfg.pretrain):
            batch = self.replay.sample(tcfg.batch, tcfg.length, self.rng)
            for k, v in self.trainer.update(batch, behavior=False).items():
                self.window.add(k, [v])

    def end_step(
        self,
        bar: Progress,
        task: TaskID,
        progress: Callable[[], dict[str, Any]],
        record: dict[str, float] | None = None,
        ranges: Callable[[], dict[str, Any] | None] = lambda: None,
    ) -> None:
        """Validate, write the log line and the checkpoint when due. ``progress``: what
        the rollout side needs to resume (asked for only when a checkpoint is written);
        ``record``: values every log line carries as they are; ``ranges``: the range
        policy's state a validation listens at (``callwm.marl.selection``)."""
        step, tcfg = self.step, self.tcfg
        if self.selection.due(step, self.trainer.updates):
            point = self.selection.validate(self.trainer, step, bar, ranges())
            for k in ("success_rate", "collision_rate", "avg_return"):
                self.window.add(f"val/{k}", [point[k]])
        if step % tcfg.log_every == 0 or step == tcfg.steps:
            self.last = {**self.window.means(), **(record or {})}
            line = {"step": step, "updates": self.trainer.updates, **self.last}
            for k, v in self.last.items():
                self.writer.add_scalar(k, v, step)
            with open(self.run_dir / CURVES, "a") as f:
                f.write(json.dumps(line) + "\n")
            ret = self.last.get("train/return")
            bar.update(task, status=f"return {ret:.1f}" if ret is not None else "")
        if step % tcfg.checkpoint_every == 0 or step == tcfg.steps:
            own = {
                "step": step,
                "owed": self.owed,
                "rng": self.rng.bit_generator.state,
                "selection": self.selection.state_dict(),
            }
            state = {**own, **progress()}
            files = self.selection.files()
            save_checkpoint(self.run_dir, step, self.trainer, self.replay, state, files)
        bar.update(task, completed=step)

    def finish(self, extra: dict[str, Any] | None = None) -> Path:
        """The final model (the selected one, with ``train.validate_every``) and
        ``train_summary.json``; returns the run directory."""
        model = self.run_dir / "model.pt"
        selected = self.selection.finish(model)
        if not selected:
            self.trainer.save(model)
        summary = {"steps": self.step, "updates": self.trainer.updates, **self.last, **selected}
        atomic_write_json(self.run_dir / "train_summary.json", {**summary, **(extra or {})})
        return self.run_dir
