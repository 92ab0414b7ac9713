"""The ego-centric multi-agent loop: every agent acts from its group's world model (one
shared model without ``model.groups``, ``callwm.marl.groups``).

Agents come and go (an agent that finishes leaves, a new one joins under a new id), but
the replay has a fixed number of streams, one per agent *slot*: a joining agent takes a
free slot, and its first step is marked ``is_first`` so that neither the world model's
recurrent state nor a replayed sequence crosses from one agent's life into another's.

Each slot also keeps its communication range (``callwm.comm.ranges``): the range belongs
to the learner's slot, not to one agent's life, so it survives episodes and respawns.
Every step the policy gets each slot's prediction error and each live agent listens at
its slot's range.

The rollout publishes what it makes to its subscribers (``on_step``, ``on_episode``):
each batch of transitions (``Transitions``: the first observations of agents that join,
and each env step of the agents that acted) and each agent episode that ends
(``Episode``). The learner's replay, evaluation's metrics and sequence records and a Ray
worker's chunk are such subscribers.

Replay convention (DreamerV3): each entry is an observation, the action that led to it,
the reward received on arriving at it, and whether it is the first of an episode or
terminal (collision, off road, destination). A time-limit truncation is not terminal.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from callwm.comm.latent_view import model_input
from callwm.comm.ranges import Decision, make_range_policy
from callwm.comm.sharing import Sharing
from callwm.config import Config
from callwm.dreamer.protocol import AgentProtocol
from callwm.dreamer.replay import Replay
from callwm.marl.checkpoints import restore_rng, saved_value
from callwm.marl.groups import AgentGroup, agent_groups, group_of_slot
from callwm.marl.metering import Metering
from callwm.marl.slot_errors import SlotErrors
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
    group_agents: list[int] = field(default_factory=list)  # of those agents, by group
    sent_bytes: float = 0.0  # what the scene sent on the channel this step
    comm: dict[str, float] = field(default_factory=dict)  # range, prediction error, ...
    rewards: list[float] = field(default_factory=list)
    reward_terms: dict[str, list[float]] = field(default_factory=dict)
    episode_returns: list[float] = field(default_factory=list)
    episode_success: list[float] = field(default_factory=list)
    collisions: int = 0
    decision: Decision | None = None  # the range policy's, when it took one this step


@dataclass(frozen=True)
class Measures:
    """What the simulator measured of the agents that acted in one env step (the testing
    metrics, ``callwm.marl.metrics``)."""

    ttc: np.ndarray  # (n,) s, capped
    closing: np.ndarray  # (n,) bool: some vehicle in the agent's path closes in
    collision: np.ndarray  # (n,) bool
    sent_bytes: float  # what the scene sent on the channel this step


@dataclass(frozen=True)
class Transitions:
    """One batch of transitions as the rollout makes them: the first observations of the
    agents that join (``is_first``, no action, no reward), or one env step of the agents
    that acted. Row i is agent ``names[i]`` in slot ``slots[i]``."""

    names: list[str]  # (n,)
    slots: np.ndarray  # (n,) int64
    image: np.ndarray  # (n, C, H, W) uint8 at the model's resolution
    action: np.ndarray  # (n,) int64: the action that led to the image
    reward: np.ndarray  # (n,): received on arriving at it
    is_first: np.ndarray  # (n,) bool
    is_terminal: np.ndarray  # (n,) bool: collision, off road, destination
    measures: Measures | None = None  # None on a join

    def add_to(
        self, replay: Replay, first_stream: int = 0, group: AgentGroup | None = None
    ) -> None:
        """Append the batch to ``replay``, slot s to stream ``first_stream + s``; with
        ``group``, only its slots' rows, its slot s to ``first_stream + s - its first``."""
        rows, first = slice(None), 0
        if group is not None:
            rows, first = group.holds(self.slots), group.slots.start
        streams = first_stream + self.slots[rows] - first
        if len(streams):
            replay.add(
                self.image[rows], self.action[rows], self.reward[rows], self.is_first[rows],
                self.is_terminal[rows], streams,
            )  # fmt: skip


@dataclass
class Acting:
    """One group's acting half: its agent, the recurrent state of its slots and what
    measures their prediction errors (``comm.error``)."""

    group: AgentGroup
    agent: AgentProtocol
    errors: SlotErrors
    state: Any = None


@dataclass(frozen=True)
class Episode:
    """One agent episode that ended (or was cut, see ``Rollout.close_open_episodes``)."""

    slot: int
    ret: float  # undiscounted return
    reached: int  # waypoints reached
    planned: int  # waypoints planned, or those due by then for an episode cut short
    steps: int  # agent-steps
    collided: bool  # it ended in a collision


class Rollout:
    """Steps one env with all its agents and publishes what it makes to its subscribers:
    ``on_step`` gets every batch of transitions, ``on_episode`` every agent episode.
    ``agents``: one per group of ``cfg`` (``callwm.marl.groups``), which acts its slots."""

    def __init__(
        self,
        cfg: Config,
        env: TrafficEnv,
        agents: tuple[AgentProtocol, ...],
        seed: int,
        metering: Metering | None = None,
        sharing: Sharing | None = None,
    ):
        self.cfg, self.env = cfg, env
        groups = agent_groups(cfg)
        if len(agents) != len(groups):
            raise ValueError(f"{len(agents)} agents for {len(groups)} groups")
        self.groups = [
            Acting(g, agent, SlotErrors(cfg.comm, g.agents))
            for g, agent in zip(groups, agents, strict=True)
        ]
        self.metering = metering if metering is not None else Metering()
        self.sharing = sharing if sharing is not None else Sharing()
        self._step_subscribers: list[Callable[[Transitions], None]] = []
        self._episode_subscribers: list[Callable[[Episode], None]] = []
        self.n = cfg.sim.agents
        self.image = cfg.model.image
        self.rng = np.random.default_rng(seed)
        self.actions = env.action_space(env.possible_agents[0]).n
        self.slots = AgentSlots(self.n)
        self.slot_group = group_of_slot(cfg)  # (A,) each slot's group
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
        self.ranges = make_range_policy(cfg.comm, self.n)  # each slot's range, kept over lives
        self.episode_seed = int(self.rng.integers(2**31 - 1))
        self.errors = np.full(self.n, np.nan)  # (A,) the latest prediction errors

    # ------------------------------------------------------------------ subscribers

    def on_step(self, fn: Callable[[Transitions], None]) -> None:
        """Call ``fn`` with every batch of transitions from now on, in the order made."""
        self._step_subscribers.append(fn)

    def on_episode(self, fn: Callable[[Episode], None]) -> None:
        """Call ``fn`` with every agent episode that ends from now on."""
        self._episode_subscribers.append(fn)

    def _publish(self, batch: Transitions) -> None:
        for fn in self._step_subscribers:
            fn(batch)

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

    def set_task(self, vehicles: int, ego_path: str, waypoints: bool) -> None:
        """Drive in another world from here on (a curriculum stage): ``vehicles``
        background vehicles, agents' routes of kind ``ego_path``, BEVs with or without
        waypoints; the open episodes end here (``restart``)."""
        self.env.set_task(vehicles, ego_path, waypoints)
        self.restart()

    def state_dict(self) -> dict[str, Any]:
        """What a resumed run goes on from: the generator, the next episode's seed and
        the V2V link's clock and sequence numbers (None: no link). The range policy
        (``ranges``) is a part of its own; the paper error's window (each group's
        ``errors``) is not saved, and a resumed run refills it in ``comm.error_window``
        steps."""
        return {
            "rng": self.rng.bit_generator.state,
            "episode_seed": self.episode_seed,
            "link": self.link_state(),
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        restore_rng(self.rng, state, "rng")
        self.episode_seed = saved_value(state, "episode_seed", int)
        if state.get("link") is not None:
            self.load_link_state(state["link"])

    def link_state(self) -> dict[str, Any] | None:
        """The V2V link's run clock and sequence numbers (None: no link)."""
        return self.sharing.clock_state()

    def load_link_state(self, state: dict[str, Any]) -> None:
        """Go on from ``link_state``: the clock never runs back."""
        self.sharing.load_clock_state(state)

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
        first = np.ones(k, bool)
        no_action, no_reward = np.zeros(k, np.int64), np.zeros(k, np.float32)
        self._publish(Transitions(names, slots, imgs, no_action, no_reward, first, ~first))

    # ------------------------------------------------------------------ acting

    def choose(self, explore: bool, random: bool, fixed: int | None = None) -> np.ndarray:
        """(A,) actions of every slot: random, sampled or the policy's mode, or ``fixed``
        for all (the world model still filters and the range policy still sees its
        errors, as under the policy)."""
        if random:  # the prefill: no world-model step, no errors
            for acting in self.groups:
                acting.errors.skip()
            self.ranges.observe(np.full(self.n, np.nan))
            renew = self.hold_left <= 0  # each slot's random action, held train.prefill_hold
            self.held[renew] = self.rng.integers(self.actions, size=int(renew.sum()))
            self.hold_left[renew] = self.cfg.train.prefill_hold
            self.hold_left -= 1
            return self.held.copy()
        actions, errors = np.zeros(self.n, np.int64), np.full(self.n, np.nan)
        for acting in self.groups:  # one batched policy step per group, on its slots
            rows, agent = acting.group.slots, acting.agent
            obs, prev, first = self.obs[rows], self.prev_action[rows], self.is_first[rows]
            action, acting.state = agent.policy_step(obs, acting.state, prev, first, sample=explore)
            errors[rows] = acting.errors(agent.wm, acting.state, obs, prev, first, self.live[rows])
            actions[rows] = action.cpu().numpy()
        self.errors = errors
        self.ranges.observe(self.errors)
        if fixed is not None:
            return np.full(self.n, fixed, np.int64)
        return actions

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
        live_slots = np.array([self.slots.of[n] for n in names], np.int64)
        log = StepLog(
            agents=len(names),
            group_agents=[int(a.group.holds(live_slots).sum()) for a in self.groups],
            sent_bytes=self.metering.step_bytes(self.env.world_state),
        )
        if self.sharing.uses_ranges:  # where the ranges decide what the agents receive
            log.decision = self.ranges.decision
        log.comm = {**self.metering.metrics(), **self._comm_metrics()}

        # transitions of the agents that acted
        acted = [n for n in names if n in rewards]
        slots = np.array([self.slots.of[n] for n in acted], np.int64)
        if len(acted):
            imgs = model_view(np.stack([obs[n] for n in acted]), self.image)
            act = np.array([actions[n] for n in acted], np.int64)
            rew = np.array([rewards[n] for n in acted])
            terminal = np.array([term[n] for n in acted])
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
            measures = Measures(np.array(ttc), np.array(closing), np.array(hit), log.sent_bytes)
            not_first = np.zeros(len(acted), bool)
            self._publish(Transitions(acted, slots, imgs, act, rew, not_first, terminal, measures))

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
        """Each live agent listens at its slot's range and is of its slot's group; an agent
        joining this step listens at the range of the first free slot (the one it takes),
        and agents joining take the free slots' groups in order."""
        ranges = self.ranges.ranges()
        names = list(self.slots.of)
        slots = np.array([self.slots.of[n] for n in names], np.int64)
        free = np.flatnonzero(~self.live)
        default = ranges[free[0]] if len(free) else ranges[0]
        ids = np.array([vehicle_id(n) for n in names], np.int64)
        self.sharing.set_ranges(ids, ranges[slots], float(default))
        self.sharing.set_groups(ids, self.slot_group[slots], self.slot_group[free])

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
        ret = float(self.ep_return[slot])
        if log is not None:
            log.episode_returns.append(ret)
            log.episode_success.append(100.0 * reached / planned)
        episode = Episode(
            slot, ret, reached, planned, int(self.ep_steps[slot]), bool(self.ep_hit[slot])
        )
        for fn in self._episode_subscribers:
            fn(episode)

    def close_open_episodes(self) -> None:
        """Record the agents still driving as episodes (evaluation over a fixed number of
        steps counts every agent, not only those whose episode happened to end)."""
        for slot in np.flatnonzero(self.live & (self.ep_planned > 0)):
            self._end_episode(int(slot), None, cut=True)
