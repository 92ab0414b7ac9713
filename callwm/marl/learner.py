"""The learner half of a run, shared by both sources of env steps (in-process,
``callwm.marl.train``, and Ray workers, ``callwm.marl.distributed``): the replay, the
updates the train ratio owes, validations, curves and TensorBoard. The training loop
(``callwm.marl.loop``) decides when it validates and logs, and checkpoints it.

Each agent group (``callwm.marl.groups``) learns on its own (``GroupLearner``): its agent,
its replay of its slots' streams, its debt of updates and its generator. Without
``model.groups`` there is one group, the single shared model.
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
from callwm.layout import CheckpointDir, RunDir, of_group
from callwm.log import get_logger
from callwm.marl.checkpoints import load_trainer, restore_rng, saved_value
from callwm.marl.group_actors import GroupActors
from callwm.marl.groups import AgentGroup, agent_groups
from callwm.marl.learners import Ranks
from callwm.marl.rollout import StepLog, Transitions
from callwm.marl.runtime import Agents, as_agents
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


class GroupLearner:
    """One group's half of the learner: its agent, its replay, the updates the train
    ratio owes it and the generator its batches are sampled with. Its state is a part of
    the learner's; its files are the group's copies (``callwm.layout.of_group``)."""

    def __init__(self, group: AgentGroup, trainer: AgentProtocol, replay: Replay, seed: int):
        self.group, self.trainer, self.replay = group, trainer, replay
        self.owed = 0.0
        # the first group's generator is a one-model run's, the others' their own
        self.rng = np.random.default_rng(seed + 1 if group.index == 0 else (seed + 1, group.index))

    def state_dict(self) -> dict[str, Any]:
        return {"owed": self.owed, "rng": self.rng.bit_generator.state}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        owed = saved_value(state, "owed", float)
        restore_rng(self.rng, state, "rng")
        self.owed = owed

    def save_files(self, folder: CheckpointDir) -> None:
        i = self.group.index
        self.trainer.save(of_group(folder.trainer, i))
        self.replay.save(of_group(folder.replay, i))

    def load_files(self, folder: CheckpointDir) -> None:
        i = self.group.index
        load_trainer(self.trainer, of_group(folder.trainer, i))
        replay = Replay.load(of_group(folder.replay, i))
        if replay.streams != self.replay.streams:
            raise UserError(
                f"checkpoint '{folder.path}' holds {replay.streams} replay streams of group "
                f"{i}, the run's config makes {self.replay.streams} (train.workers x its "
                f"agent slots); was its config.yaml edited?"
            )
        self.replay = replay


class Learner:
    """The learner half of a run: each group's replay and the updates the train ratio owes
    it (``GroupLearner``), curves, TensorBoard and model selection. ``step`` counts
    environment steps (summed over workers). A checkpoint part: its step and each group's
    debt of updates and generator, with each group's weights and replay as files.
    ``trainers``, ``replays``: one per group (a single agent: the one group's)."""

    def __init__(
        self,
        cfg: Config,
        run_dir: Path,
        trainers: Agents,
        replays: tuple[Replay, ...],
        ranks: Ranks | None = None,
        actors: GroupActors | None = None,
    ):
        self.cfg, self.run_dir = cfg, run_dir
        self.groups = [
            GroupLearner(g, t, r, cfg.seed)
            for g, t, r in zip(agent_groups(cfg), as_agents(trainers), replays, strict=True)
        ]
        self.ranks = ranks  # data-parallel learners (callwm.marl.learners); None: one
        self.actors = actors  # each group's updates in its own process; None: here
        if ranks is not None:
            ranks.opened(run_dir)
        self.run = RunDir(run_dir)
        self.tcfg = cfg.train
        self.step = 0
        self.selection = Selection(cfg, run_dir)
        self.resumed_at: int | None = None  # the step of the checkpoint resumed from
        self.writer: SummaryWriter | None = None  # open while the learner is entered
        self.window = _Window()
        self.last: dict[str, float] = {}

    @property
    def trainers(self) -> tuple[AgentProtocol, ...]:
        """Each group's agent."""
        return tuple(g.trainer for g in self.groups)

    @property
    def trainer(self) -> AgentProtocol:
        """The first group's agent: every agent's without ``model.groups``."""
        return self.groups[0].trainer

    @property
    def replay(self) -> Replay:
        """The first group's replay: every slot's without ``model.groups``."""
        return self.groups[0].replay

    @property
    def updates(self) -> int:
        """Updates over all groups."""
        return sum(g.trainer.updates for g in self.groups)

    def add(self, batch: Transitions, first_stream: int = 0) -> None:
        """A batch of transitions into its groups' replays (a world's slots from stream
        ``first_stream`` of each group's replay on)."""
        for g in self.groups:
            batch.add_to(g.replay, first_stream, group=g.group)

    def __enter__(self) -> Learner:
        if self.actors is not None:
            self.actors.__enter__()
        self.writer = SummaryWriter(str(self.run.tensorboard), purge_step=self.resumed_at)
        return self

    def __exit__(self, *exc) -> None:
        self.writer.close()
        if self.actors is not None:
            self.actors.__exit__(*exc)

    def pull(self) -> None:
        """The group actors' agents into the run's copies (nothing without actors)."""
        if self.actors is not None:
            self.actors.pull(self.groups)

    # ------------------------------------------------------------------ checkpoint part

    def state_dict(self) -> dict[str, Any]:
        """The step and the first group's state (a one-model run's), the other groups'
        under ``groups``."""
        state = {"step": self.step, **self.groups[0].state_dict()}
        if len(self.groups) > 1:
            state["groups"] = [g.state_dict() for g in self.groups[1:]]
        return state

    def load_state_dict(self, state: dict[str, Any]) -> None:
        step = saved_value(state, "step", int)
        if step < 0:
            raise UserError(f"'step' is {step}")
        others = state.get("groups", []) if len(self.groups) > 1 else []
        if not isinstance(others, list) or len(others) != len(self.groups) - 1:
            raise UserError(f"'groups' is not a list of {len(self.groups) - 1} groups' states")
        for g, part in zip(self.groups, [state, *others], strict=True):
            if not isinstance(part, dict):
                raise UserError(f"'groups' holds {part!r}, not a group's state")
            g.load_state_dict(part)
        self.step, self.resumed_at = step, step

    def save_files(self, folder: CheckpointDir) -> None:
        self.pull()
        for g in self.groups:
            g.save_files(folder)

    def load_files(self, folder: CheckpointDir) -> None:
        for g in self.groups:
            g.load_files(folder)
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
        shares = [out_log.agents] if len(self.groups) == 1 else out_log.group_agents
        owed = [
            self._owed(g, agents) if not prefill and g.replay.can_sample(self.tcfg.length) else []
            for g, agents in zip(self.groups, shares, strict=True)
        ]
        if self.actors is None:
            for g, flags in zip(self.groups, owed, strict=True):
                for behavior in flags:
                    self._log_update(g, self.update(g.trainer, self._sample(g), behavior))
            return
        if any(owed):
            done = self.actors.update(self.groups, owed, self._sample)
            for g, metrics in zip(self.groups, done, strict=True):
                for m in metrics:
                    self._log_update(g, m)

    def _owed(self, g: GroupLearner, agents: int) -> list[bool]:
        """The updates group ``g`` owes for its ``agents``' transitions of this step (each
        one's ``behavior`` flag), after ``train.pretrain`` world-model-only updates on what
        the prefill collected the first time."""
        tcfg = self.tcfg
        flags = [False] * tcfg.pretrain if g.trainer.updates == 0 else []
        g.owed += tcfg.train_ratio * agents / (tcfg.batch * tcfg.length)
        behavior = tcfg.mode == "full"  # world_model: the world model's update alone
        while g.owed >= 1.0:
            flags.append(behavior)
            g.owed -= 1.0
        return flags

    def _sample(self, g: GroupLearner) -> dict[str, Any]:
        """A batch of group ``g``'s replay, drawn with its generator."""
        return g.replay.sample(self.tcfg.batch, self.tcfg.length, g.rng)

    def _log_update(self, g: GroupLearner, metrics: dict[str, float]) -> None:
        """One update's values into the window (under ``g<i>/`` with several groups)."""
        prefix = f"g{g.group.index}/" if len(self.groups) > 1 else ""
        for k, v in metrics.items():
            self.window.add(prefix + k, [v])

    def update(
        self, trainer: AgentProtocol, batch: dict[str, Any], behavior: bool
    ) -> dict[str, float]:
        """One update of ``trainer`` on ``batch``: here, or shared out over the learners."""
        if self.ranks is None:
            return trainer.update(batch, behavior=behavior)
        return self.ranks.update(trainer, batch, behavior)

    def validate(self, bar, ranges: dict[str, Any] | None) -> None:
        """Drive the current policy on the validation seed, listening at ``ranges``
        (``callwm.marl.selection``); the next log line carries its scores."""
        self.pull()
        point = self.selection.validate(self.trainers, self.step, bar, ranges)
        for k in ("success_rate", "collision_rate", "avg_return"):
            self.window.add(f"val/{k}", [point[k]])

    def write_log(self, record: dict[str, float]) -> dict[str, float]:
        """This step's log line: the means of everything logged since the last one, then
        ``record`` as it is; into ``curves.jsonl`` and TensorBoard. Returns its values."""
        self.last = {**self.window.means(), **record}
        line = {"step": self.step, "updates": self.updates, **self.last}
        for k, v in self.last.items():
            self.writer.add_scalar(k, v, self.step)
        with open(self.run.curves, "a") as f:
            f.write(json.dumps(line) + "\n")
        return self.last

    def finish(self, extra: dict[str, Any] | None = None) -> Path:
        """The final model (the selected one, with ``train.validate_every``) and
        ``train_summary.json``; returns the run directory."""
        self.pull()
        selected = self.selection.finish(self.run.model)
        if not selected:
            for g in self.groups:
                g.trainer.save(of_group(self.run.model, g.group.index))
        summary = {"steps": self.step, "updates": self.updates, **self.last, **selected}
        atomic_write_json(self.run.summary, {**summary, **(extra or {})})
        return self.run_dir
