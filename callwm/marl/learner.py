"""The learner half of a run, shared by both sources of env steps (in-process,
``callwm.marl.train``, and Ray workers, ``callwm.marl.distributed``): the replay, the
updates the train ratio owes, validations, curves and TensorBoard. The training loop
(``callwm.marl.loop``) decides when it validates and logs, and checkpoints it.
"""

from __future__ import annotations

import json
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np
from torch.utils.tensorboard import SummaryWriter

from callwm.config import Config
from callwm.dreamer.protocol import AgentProtocol
from callwm.dreamer.replay import Replay
from callwm.errors import UserError
from callwm.io import atomic_write_json, atomic_write_text
from callwm.layout import CheckpointDir, RunDir
from callwm.log import get_logger
from callwm.marl.checkpoints import load_trainer, restore_rng, saved_value
from callwm.marl.learners import Ranks
from callwm.marl.rollout import StepLog
from callwm.marl.selection import Selection

log = get_logger(__name__)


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


def _truncate_records(path: Path, step: int) -> None:
    """Drop the records (curves, range decisions) written after the checkpoint a resumed
    run restarts from, and a last line torn by a kill mid-write (the checkpoint decides
    where the run goes on)."""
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
            raise UserError(f"'{path}' is damaged: line {n} is not a step's record") from None
        if record["step"] <= step:
            keep.append(line)
    atomic_write_text(path, "".join(line + "\n" for line in keep))


class Learner:
    """The learner half of a run: the replay, the updates the train ratio owes, curves,
    TensorBoard and model selection. ``step`` counts environment steps (summed over
    workers). A checkpoint part: its step, debt of updates and generator, with the
    trainer's weights and the replay as files."""

    def __init__(
        self,
        cfg: Config,
        run_dir: Path,
        trainer: AgentProtocol,
        replay: Replay,
        ranks: Ranks | None = None,
    ):
        self.cfg, self.run_dir, self.trainer, self.replay = cfg, run_dir, trainer, replay
        self.ranks = ranks  # data-parallel learners (callwm.marl.learners); None: one
        if ranks is not None:
            ranks.opened(run_dir)
        self.run = RunDir(run_dir)
        self.tcfg = cfg.train
        self.step, self.owed = 0, 0.0
        self.rng = np.random.default_rng(cfg.seed + 1)
        self.selection = Selection(cfg, run_dir)
        self.resumed_at: int | None = None  # the step of the checkpoint resumed from
        self.writer: SummaryWriter | None = None  # open while the learner is entered
        self.window = _Window()
        self.last: dict[str, float] = {}

    def __enter__(self) -> Learner:
        self.writer = SummaryWriter(str(self.run.tensorboard), purge_step=self.resumed_at)
        return self

    def __exit__(self, *exc) -> None:
        self.writer.close()

    # ------------------------------------------------------------------ checkpoint part

    def state_dict(self) -> dict[str, Any]:
        return {"step": self.step, "owed": self.owed, "rng": self.rng.bit_generator.state}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        step = saved_value(state, "step", int)
        if step < 0:
            raise UserError(f"'step' is {step}")
        owed = saved_value(state, "owed", float)
        restore_rng(self.rng, state, "rng")
        self.step, self.owed, self.resumed_at = step, owed, step

    def save_files(self, folder: CheckpointDir) -> None:
        self.trainer.save(folder.trainer)
        self.replay.save(folder.replay)

    def load_files(self, folder: CheckpointDir) -> None:
        load_trainer(self.trainer, folder.trainer)
        replay = Replay.load(folder.replay)
        if replay.streams != self.replay.streams:
            raise UserError(
                f"checkpoint '{folder.path}' holds {replay.streams} replay streams, the "
                f"run's config makes {self.replay.streams} (train.workers x sim.agents); "
                f"was its config.yaml edited?"
            )
        self.replay = replay
        for records in (self.run.curves, self.run.range_decisions):  # back to the checkpoint
            _truncate_records(records, self.step)
        log.info("resuming %s from step %d (%s)", self.run_dir, self.step, folder.path.name)

    # ------------------------------------------------------------------ the loop's steps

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
        if out_log.decision is not None:
            with open(self.run.range_decisions, "a") as f:
                f.write(json.dumps(out_log.decision.record(self.step)) + "\n")
        tcfg = self.tcfg
        if not prefill and self.replay.can_sample(tcfg.length):
            if self.trainer.updates == 0:
                self._pretrain()
            self.owed += tcfg.train_ratio * out_log.agents / (tcfg.batch * tcfg.length)
            behavior = tcfg.mode == "full"  # world_model: the world model's update alone
            while self.owed >= 1.0:
                batch = self.replay.sample(tcfg.batch, tcfg.length, self.rng)
                for k, v in self.update(batch, behavior).items():
                    window.add(k, [v])
                self.owed -= 1.0

    def _pretrain(self) -> None:
        """``train.pretrain`` world-model-only updates on what the prefill collected."""
        tcfg = self.tcfg
        for _ in range(tcfg.pretrain):
            batch = self.replay.sample(tcfg.batch, tcfg.length, self.rng)
            for k, v in self.update(batch, False).items():
                self.window.add(k, [v])

    def update(self, batch: dict[str, Any], behavior: bool) -> dict[str, float]:
        """One update on ``batch``: here, or shared out over the learners."""
        if self.ranks is None:
            return self.trainer.update(batch, behavior=behavior)
        return self.ranks.update(self.trainer, batch, behavior)

    def validate(self, bar, ranges: dict[str, Any] | None) -> None:
        """Drive the current policy on the validation seed, listening at ``ranges``
        (``callwm.marl.selection``); the next log line carries its scores."""
        point = self.selection.validate(self.trainer, self.step, bar, ranges)
        for k in ("success_rate", "collision_rate", "avg_return"):
            self.window.add(f"val/{k}", [point[k]])

    def write_log(self, record: dict[str, float]) -> dict[str, float]:
        """This step's log line: the means of everything logged since the last one, then
        ``record`` as it is; into ``curves.jsonl`` and TensorBoard. Returns its values."""
        self.last = {**self.window.means(), **record}
        line = {"step": self.step, "updates": self.trainer.updates, **self.last}
        for k, v in self.last.items():
            self.writer.add_scalar(k, v, self.step)
        with open(self.run.curves, "a") as f:
            f.write(json.dumps(line) + "\n")
        return self.last

    def finish(self, extra: dict[str, Any] | None = None) -> Path:
        """The final model (the selected one, with ``train.validate_every``) and
        ``train_summary.json``; returns the run directory."""
        selected = self.selection.finish(self.run.model)
        if not selected:
            self.trainer.save(self.run.model)
        summary = {"steps": self.step, "updates": self.trainer.updates, **self.last, **selected}
        atomic_write_json(self.run.summary, {**summary, **(extra or {})})
        return self.run_dir
