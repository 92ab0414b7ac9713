"""The ego-centric multi-agent loop: every agent acts from one shared world model.

Agents come and go (an agent that finishes leaves, a new one joins under a new id), but
the replay has a fixed number of streams, one per agent *slot*: a joining agent takes a
free slot, and its first step is marked ``is_first`` so that neither the world model's
recurrent state nor a replayed sequence crosses from one agent's life into another's.

Each slot also keeps its communication range (``callwm.comm.ranges``): the range belongs
to the learner's slot, not to one agent's life, so it survives episodes and respawns.
Every step the policy gets each slot's prediction error and each live agent listens at
its slot's range.

Replay convention (DreamerV3): each entry is an observation, the action that led to it,
the reward received on arriving at it, and whether it is the first of an episode or
terminal (collision, off road, destination). A time-limit truncation is not terminal.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from callwm.comm.latent_view import model_input
from callwm.comm.ranges import make_range_policy
from callwm.comm.sharing import Sharing
from callwm.config import Config
from callwm.dreamer.protocol import AgentProtocol
from callwm.dreamer.replay import Replay
from callwm.marl.metering import Metering, prediction_errors
from callwm.marl.metrics import MetricsRecorder
from callwm.sim.env import TrafficEnv, vehicle_id


def model_view(obs: np.ndarray, size: int) -> np.ndarray:
    """(N, C, S, S) BEV masks at the model's resolution (N, C, size, size): the same
    downsampling senders use before encoding (``callwm.comm.latent_view.model_input``)."""
    return model_input(obs, size).numpy()


class AgentSlots:
    """Live agent names <-> fixed slot indices (replay streams, batch rows)."""

    def __init__(self, n: int):
        self.n = n
        self.of: dict[str, int] = {}

    def assign(self, name: str) -> int:
        used = set(self.of.values())
        free = [s for s in range(self.n) if s not in used]
        if not free:
            raise RuntimeError(f"more than {self.n} live agents: no slot for {name}")
        self.of[name] = free[0]
        return free[0]

    def release(self, name: str) -> int:
        return self.of.pop(name)


@dataclass
class StepLog:
    """What one environment step produced, for logging."""

    agents: int
    sent_bytes: float = 0.0  # what the scene sent on the channel this step
    comm: dict[str, float] = field(default_factory=dict)  # range, prediction error, ...
    rewards: list[float] = field(default_factory=list)
    reward_terms: dict[str, list[float]] = field(default_factory=dict)
    episode_returns: list[float] = field(default_factory=list)
    episode_success: list[float] = field(default_factory=list)
    collisions: int = 0


# names (n,), images (n, C, H, W), the actions that led to them (n,), is_first (n,)
Tap = Callable[[list[str], np.ndarray, np.ndarray, np.ndarray], None]


class Rollout:
    """Steps one env with all its agents; writes transitions into a replay.

    ``tap``, when set, sees every observation the agents receive (evaluation records
    sequences through it).
    """

    def __init__(
        self,
        cfg: Config,
        env: TrafficEnv,
        trainer: AgentProtocol,
        replay: Replay | None,
        seed: int,
        recorder: MetricsRecorder | None = None,
        metering: Metering | None = None,
        sharing: Sharing | None = None,
    ):
        self.cfg, self.env, self.trainer, self.replay = cfg, env, trainer, replay
        self.recorder = recorder
        self.metering = metering if metering is not None else Metering()
        self.sharing = sharing if sharing is not None else Sharing()
        self.tap: Tap | None = None
        self.n = cfg.sim.agents
        self.image = cfg.model.image
        self.rng = np.random.default_rng(seed)
        self.actions = env.action_space(env.possible_agents[0]).n
        self.slots = AgentSlots(self.n)
        c = env.observation_space(env.possible_agents[0]).shape[0]
        self.obs = np.zeros((self.n, c, self.image, self.image), np.uint8)  # (A, C, H, W)
        self.prev_action = np.zeros(self.n, np.int64)
        self.is_first = np.ones(self.n, bool)
        self.live = np.zeros(self.n, bool)
        self.running = False  # the env's episode runs: it may hold no agent while a busy
        # road has no free start point (sim.respawn), and agents join as room appears
        self.ep_return = np.zeros(self.n)
        self.ep_reached = np.zeros(self.n, np.int64)
        self.ep_planned = np.zeros(self.n, np.int64)
        self.ep_due = np.zeros(self.n, np.int64)
        self.ep_steps = np.zeros(self.n, np.int64)
        self.ep_hit = np.zeros(self.n, bool)
        self.held = np.zeros(self.n, np.int64)  # the random prefill action of each slot
        self.hold_left = np.zeros(self.n, np.int64)  # steps it is still held
        self.state = None  # recurrent model state of every slot
        self.ranges = make_range_policy(cfg.comm, self.n)  # each slot's range, kept over lives
        self.episode_seed = int(self.rng.integers(2**31 - 1))
        self.errors = np.full(self.n, np.nan)  # (A,) the latest prediction errors

    # ------------------------------------------------------------------ episode plumbing

    def reset(self) -> None:
        self.sharing.reset()
        self.slots = AgentSlots(self.n)
        self.live[:] = False
        self._share_ranges()
        obs, _ = self.env.reset(seed=self.episode_seed)
        self.running = True
        self.episode_seed = int(self.rng.integers(2**31 - 1))
        self._join(obs, list(obs))

    def restart(self) -> None:
        """End the open episodes here (cut, like a time limit: nothing terminal enters the
        replay); the next step starts a new episode, whose first steps are ``is_first``."""
        self.live[:] = False
        self.running = False

    def _join(self, obs: dict[str, np.ndarray], names: list[str]) -> None:
        if not names:
            return
        slots = np.array([self.slots.assign(n) for n in names])
        imgs = model_view(np.stack([obs[n] for n in names]), self.image)
        self.obs[slots] = imgs
        self.prev_action[slots] = 0
        self.is_first[slots] = True
        self.live[slots] = True
        self.ep_return[slots] = 0.0
        self.ep_reached[slots] = 0
        self.ep_planned[slots] = 0
        self.ep_due[slots] = 0
        self.ep_steps[slots] = 0
        self.ep_hit[slots] = False
        self.hold_left[slots] = 0
        k = len(slots)
        no_action, first = np.zeros(k, np.int64), np.ones(k, bool)
        if self.replay is not None:
            self.replay.add(imgs, no_action, np.zeros(k, np.float32), first, ~first, slots)
        if self.tap is not None:
            self.tap(names, imgs, no_action, first)

    # ------------------------------------------------------------------ acting

    def choose(self, explore: bool, random: bool, fixed: int | None = None) -> np.ndarray:
        """(A,) actions of every slot: random, sampled or the policy's mode, or ``fixed``
        for all (the world model still filters and the range policy still sees its
        errors, as under the policy)."""
        errors = np.full(self.n, np.nan)  # (A,) NaN: no prediction for that slot
        if random:  # the prefill: no world-model step, no errors
            self.ranges.observe(errors)
            renew = self.hold_left <= 0  # each slot's random action, held train.prefill_hold
            self.held[renew] = self.rng.integers(self.actions, size=int(renew.sum()))
            self.hold_left[renew] = self.cfg.train.prefill_hold
            self.hold_left -= 1
            return self.held.copy()
        action, self.state = self.trainer.policy_step(
            self.obs, self.state, self.prev_action, self.is_first, sample=explore
        )
        live = np.flatnonzero(self.live)
        if len(live):
            errors[live] = prediction_errors(
                self.trainer.wm, self.state.index(live), self.obs[live], self.cfg.comm.error
            )
        errors[self.is_first] = np.nan  # nothing was predicted for a first step
        self.errors = errors
        self.ranges.observe(errors)
        if fixed is not None:
            return np.full(self.n, fixed, np.int64)
        return action.cpu().numpy()

    def step(self, explore: bool = True, random: bool = False, fixed: int | None = None) -> StepLog:
        """One env step for all live agents (actions: see ``choose``); returns what it produced."""
        if not self.running:
            self.reset()
        chosen = self.choose(explore, random, fixed)
        self.is_first[:] = False
        names = list(self.slots.of)
        actions = {n: int(chosen[self.slots.of[n]]) for n in names}
        self.sharing.set_actions({vehicle_id(n): a for n, a in actions.items()})
        self._share_ranges()
        obs, rewards, term, trunc, infos = self.env.step(actions)
        self.running = bool(self.env.agents)
        log = StepLog(agents=len(names), sent_bytes=self.metering.step_bytes(self.env.world_state))
        log.comm = {**self.metering.metrics(), **self._comm_metrics()}

        # transitions of the agents that acted
        acted = [n for n in names if n in rewards]
        slots = np.array([self.slots.of[n] for n in acted], np.int64)
        if len(acted):
            imgs = model_view(np.stack([obs[n] for n in acted]), self.image)
            act = np.array([actions[n] for n in acted], np.int64)
            rew = np.array([rewards[n] for n in acted])
            terminal = np.array([term[n] for n in acted])
            not_first = np.zeros(len(acted), bool)
            if self.replay is not None:
                self.replay.add(imgs, act, rew, not_first, terminal, slots)
            if self.tap is not None:
                self.tap(acted, imgs, act, not_first)
            self.obs[slots] = imgs
            self.prev_action[slots] = act
            self.ep_return[slots] += rew
            ttc, closing, hit = [], [], []
            for n, s in zip(acted, slots, strict=True):
                info = infos[n]
                self.ep_reached[s] += info["waypoints_reached"]
                self.ep_planned[s] = info["waypoints_total"]
                self.ep_due[s] = info["waypoints_due"]
                ttc.append(info["ttc"])
                closing.append(info["closing"])
                hit.append(info["collision"])
                for k, v in info["reward_terms"].items():
                    log.reward_terms.setdefault(k, []).append(v)
            log.rewards = rew.tolist()
            log.collisions = int(np.sum(hit))
            self.ep_steps[slots] += 1
            self.ep_hit[slots] |= np.array(hit, bool)
            if self.recorder is not None:
                self.recorder.add_step(
                    np.array(ttc), np.array(closing), np.array(hit), log.sent_bytes, act
                )

        # agents whose episode ended leave their slot
        for n in acted:
            if term[n] or trunc[n]:
                s = self.slots.release(n)
                self.live[s] = False
                self._end_episode(s, log, cut=not term[n])

        # agents that joined this step take the free slots
        joined = [n for n in self.env.agents if n not in self.slots.of]
        self._join(obs, joined)
        return log

    def _share_ranges(self) -> None:
        """Each live agent listens at its slot's range; an agent joining this step, at
        the range of the first free slot (the one it takes)."""
        ranges = self.ranges.ranges()
        names = list(self.slots.of)
        slots = np.array([self.slots.of[n] for n in names], np.int64)
        free = np.flatnonzero(~self.live)
        default = ranges[free[0]] if len(free) else ranges[0]
        ids = np.array([vehicle_id(n) for n in names], np.int64)
        self.sharing.set_ranges(ids, ranges[slots], float(default))

    def _comm_metrics(self) -> dict[str, float]:
        """The mean prediction error of the live slots and, where ranges decide what an
        agent receives, the slots' ranges (mean, min, max)."""
        out = {}
        if np.isfinite(self.errors).any():
            out["comm/pred_error"] = float(np.nanmean(self.errors))
        r = self.ranges.ranges()
        if self.sharing.uses_ranges and np.isfinite(r).all():
            out.update(
                {"comm/range": r.mean(), "comm/range_min": r.min(), "comm/range_max": r.max()}
            )
        return {k: float(v) for k, v in out.items()}

    def _end_episode(self, slot: int, log: StepLog | None, cut: bool) -> None:
        """Record the episode of ``slot``; one ``cut`` by the time limit (or the end of an
        evaluation) is scored on the waypoints due by then (``Fleet.due_waypoints``)."""
        planned = max(int(self.ep_due[slot] if cut else self.ep_planned[slot]), 1)
        reached = min(int(self.ep_reached[slot]), planned)
        if log is not None:
            log.episode_returns.append(float(self.ep_return[slot]))
            log.episode_success.append(100.0 * reached / planned)
        if self.recorder is not None:
            self.recorder.add_episode(
                self.ep_return[slot], reached, planned, self.ep_steps[slot], self.ep_hit[slot]
            )

    def close_open_episodes(self) -> None:
        """Record the agents still driving as episodes (evaluation over a fixed number of
        steps counts every agent, not only those whose episode happened to end)."""
        for slot in np.flatnonzero(self.live & (self.ep_planned > 0)):
            self._end_episode(int(slot), None, cut=True)
