"""The PettingZoo ``ParallelEnv`` over the traffic world.

Agent names are ``agent_<vehicle id>``, numbered in the order agents join an episode. Two
modes (``sim.respawn``):

- respawning (the default, callwm's own training): an agent whose episode ends
  (collision, off road, destination) is reported terminated once and leaves; a new agent
  joins under the next name, so ``possible_agents`` is the finite list of every name an
  episode can use (``sim.agents`` at the start plus at most ``sim.agents`` joins per step).
- fixed cohort (``sim.respawn: false``, for other RL libraries): ``possible_agents`` is
  exactly the ``sim.agents`` names placed at reset; they leave as they end and the episode
  ends when all have ended.

In both, at ``sim.max_steps`` every live agent is truncated and the episode ends.

Actions: ``Discrete(15)`` over ``dynamics.ACTIONS``, a Python or numpy integer per live
agent; a live agent given no action takes ``IDLE``. An action for an agent that has ended
this episode is ignored, as PettingZoo's own parallel conversions do (tensor libraries send
one for every agent of a group), and counted in the step's infos (``ignored_actions``). A
value out of range, a float or a string, or a name that has not been live this episode,
raises ``gymnasium.error.InvalidAction`` naming the agent. ``step`` before ``reset``
raises ``gymnasium.error.ResetNeeded``, and so does
``step`` with actions once the episode has ended; ``step({})`` then returns five empty
dicts and simulates nothing (what wrappers that pad ended agents, like SuperSuit's
``black_death_v3``, send).

Infos: every agent's info at reset, on joining and at every step holds the same keys
(``INFO_KEYS``), flat numbers that tensor libraries stack: the reward terms as
``reward/<term>``, the end reason as its index in ``metadata["end_reasons"]``. With
``infos="rich"`` (callwm's own loop) the terms are one dict ``reward_terms`` and ``end``
is the reason or None.

Observations come from an ``Observer`` (default: ``VectorObserver``). ``env.world_state``
is the current ``WorldState`` (all vehicles, their waypoints, the road geometry);
``state()`` a fixed-size vector of it for centralised critics (``state_space``).
``render_mode="rgb_array"``: ``render()`` returns a top-down RGB picture that follows the
agents, (300, 600, 3) uint8 (``RENDER_SIZE``, 150 m x 75 m, north up); ``"human"`` shows
it in a window where there is a display (``callwm.sim.window``).

``callwm.sim.traffic_v0`` holds the PettingZoo-style entry points (``parallel_env``,
``env``) that PettingZoo's own tests call.

Copies in one process: SUMO's in-process library holds one simulation per process, so a
second env in the same process runs on traci (a ``sumo`` subprocess, several times
slower) and warns; run one env per process for speed. Each copy made by pickling (what
vector-env libraries do) draws its own episodes.
"""

from __future__ import annotations

import dataclasses
import itertools
import numbers
from typing import Literal

import gymnasium
import numpy as np
from gymnasium.error import InvalidAction, ResetNeeded
from pettingzoo import ParallelEnv

from callwm.config import Config, SimConfig
from callwm.errors import UserError
from callwm.sim.draw import MapView, draw_road, draw_window
from callwm.sim.dynamics import ACTIONS, IDLE
from callwm.sim.observer import Observer
from callwm.sim.reward import TERMS
from callwm.sim.vector_observer import VectorObserver
from callwm.sim.window import Window
from callwm.sim.world import World
from callwm.sim.world_state import WorldState

RENDER_SIZE = (300, 600)  # px (height, width) of a rendered frame
RENDER_PPM = 4.0  # px per metre: a frame shows 150 m x 75 m
STATE_FEATURES = ("present", "x", "y", "cos_yaw", "sin_yaw", "speed")
STATE_SPEED_MAX = 100.0  # m/s: the state's speed bound (speeds are clipped to it)

END_REASONS = ("none", "collision", "offroad", "destination")  # the flat info's "end" codes
INFO_KEYS = (  # every flat info's keys
    "vehicle_id", "joined", "ignored_actions", "ttc", "closing", "speed", "collision",
    "offroad", "waypoints_reached", "waypoints_missed", "waypoints_total", "waypoints_due",
    "success_rate", "end", *(f"reward/{t}" for t in TERMS),
)  # fmt: skip

_copies = itertools.count(1)  # pickled copies made in this process


def agent_name(vehicle_id: int) -> str:
    return f"agent_{vehicle_id}"


def vehicle_id(name: str) -> int:
    return int(name.rsplit("_", 1)[1])


def flat_info(info: dict) -> dict[str, int | float | bool]:
    """A rich info (``reward_terms`` a dict of terms, ``end`` a reason or None) as flat
    numbers: each term as ``reward/<term>``, the end as its index in ``END_REASONS``."""
    flat = {k: v for k, v in info.items() if k not in ("reward_terms", "end")}
    flat.update({f"reward/{k}": v for k, v in info["reward_terms"].items()})
    flat["end"] = END_REASONS.index(info["end"] or "none")
    return flat


class TrafficEnv(ParallelEnv):
    metadata = {
        "name": "callwm_traffic_v0",
        "render_modes": ["human", "rgb_array"],
        "render_fps": 10,
        "end_reasons": END_REASONS,
    }

    def __init__(
        self,
        cfg: SimConfig,
        seed: int | list[int] = 0,
        observer: Observer | None = None,
        render_mode: str | None = None,
        infos: Literal["flat", "rich"] = "flat",
    ):
        if infos not in ("flat", "rich"):
            raise UserError(f"infos '{infos}' is not one of: flat, rich")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            modes = ", ".join(self.metadata["render_modes"])
            raise UserError(f"render_mode '{render_mode}' is not supported; use None or {modes}")
        self.cfg = cfg
        self.render_mode = render_mode
        self.infos = infos
        self._ended: set[str] = set()  # names whose episode ended (their actions are ignored)
        self.metadata = {**self.metadata, "render_fps": round(1.0 / cfg.dt)}
        self._window = Window(self.metadata["render_fps"]) if render_mode == "human" else None
        self.world = World(cfg)
        self.observer = observer if observer is not None else VectorObserver()
        names = cfg.agents if not cfg.respawn else cfg.agents * (cfg.max_steps + 1)
        self.possible_agents = [agent_name(i) for i in range(names)]
        self.agents: list[str] = []
        self._obs_space = self.observer.observation_space()
        self._action_spaces: dict[str, gymnasium.spaces.Space] = {}
        self._seed = seed
        self._seeds = np.random.default_rng(seed)
        self._running = False  # between reset and the end of the episode
        self._reset_once = False
        self._map_view: tuple[MapView, np.ndarray] | None = None  # built by the first render
        self._render_centre = np.zeros(2)
        self.state_space = self._state_space()

    def __reduce__(self):
        """Pickled copies (SuperSuit, SB3 and RLlib copy envs this way) are new envs, each
        seeded with its own stream: ``[seed, k]`` for the k-th copy made in a process."""
        base = self._seed if isinstance(self._seed, list) else [self._seed]
        return _copy_of, (self.cfg, base, self.observer, self.render_mode, self.infos)

    # ------------------------------------------------------------ spaces

    def observation_space(self, agent: str) -> gymnasium.spaces.Space:
        return self._obs_space

    def action_space(self, agent: str) -> gymnasium.spaces.Space:
        """One space object per agent (PettingZoo seeds them one by one)."""
        space = self._action_spaces.get(agent)
        if space is None:
            space = self._action_spaces[agent] = gymnasium.spaces.Discrete(len(ACTIONS))
        return space

    def _state_space(self) -> gymnasium.spaces.Box:
        xmin, ymin, xmax, ymax = self.world.road.bounds
        half = max(xmax - xmin, ymax - ymin) / 2 + 10.0  # m: the road's half extent, padded
        row_low = np.array([0.0, -half, -half, -1.0, -1.0, 0.0], np.float32)
        row_high = np.array([1.0, half, half, 1.0, 1.0, STATE_SPEED_MAX], np.float32)
        rows = self.cfg.agents + self.cfg.vehicles
        return gymnasium.spaces.Box(np.tile(row_low, rows), np.tile(row_high, rows))

    # ------------------------------------------------------------ world views

    @property
    def world_state(self) -> WorldState:
        return self.world.state

    def state(self) -> np.ndarray:
        """The global state for centralised critics: ``STATE_FEATURES`` for ``sim.agents``
        agent rows, then ``sim.vehicles`` background rows, flattened (``state_space``).
        Positions are metres from the road's centre; rows with ``present`` 0 are empty. The
        agent rows hold the live agents: in a fixed cohort row i is ``agent_i``, otherwise
        the live agents in the order they joined."""
        if not self._reset_once:
            raise ResetNeeded("call reset() before state()")
        s = self.world.state
        xmin, ymin, xmax, ymax = s.road.bounds
        centre = np.array([(xmin + xmax) / 2, (ymin + ymax) / 2])
        live = set(self.agents)  # the state also holds the agents that just left
        agents = np.array(
            [r for r in s.agent_rows.tolist() if agent_name(int(s.ids[r])) in live], np.int64
        )
        bg = np.flatnonzero(~s.is_agent)[: self.cfg.vehicles]
        rows = np.concatenate([agents, bg])
        slot = s.ids[agents] if not self.cfg.respawn else np.arange(len(agents))
        at = np.concatenate([slot, self.cfg.agents + np.arange(len(bg))]).astype(np.int64)
        out = np.zeros((self.cfg.agents + self.cfg.vehicles, len(STATE_FEATURES)), np.float32)
        yaw = s.yaw[rows]
        out[at] = np.column_stack(
            [np.ones(len(rows)), s.pos[rows] - centre, np.cos(yaw), np.sin(yaw), s.speed[rows]]
        )
        return np.clip(out.reshape(-1), self.state_space.low, self.state_space.high)

    def render(self) -> np.ndarray | None:
        """``rgb_array``: a ``RENDER_SIZE`` (300, 600, 3) uint8 RGB picture, north up at
        ``RENDER_PPM``, centred on the live agents (agents red, background traffic gray);
        None without a render mode. ``human``: the same picture in a window on screen
        (``callwm.sim.window``; nothing where there is no display), and None."""
        if self.render_mode is None:
            return None
        if not self._reset_once:
            raise ResetNeeded("call reset() before render()")
        if self._window is not None and not self._window.shows:
            return None
        s = self.world.state
        if self._map_view is None:
            view = MapView(s.road, RENDER_PPM)
            xmin, ymin, xmax, ymax = s.road.bounds
            self._map_view = (view, draw_road(s.road, view))
            self._render_centre = np.array([(xmin + xmax) / 2, (ymin + ymax) / 2])
        view, road_img = self._map_view
        live = np.isin(s.ids, [vehicle_id(n) for n in self.agents]) & s.is_agent
        if live.any():  # follow the agents; keep the last centre while none is live
            pos = s.pos[live]
            self._render_centre = (pos.min(axis=0) + pos.max(axis=0)) / 2
        frame = draw_window(road_img, view, s, self._render_centre, RENDER_SIZE)
        frame = np.ascontiguousarray(frame[..., ::-1])
        if self._window is None:
            return frame
        self._window.show(frame)
        return None

    # ------------------------------------------------------------ episodes

    def set_task(self, vehicles: int, ego_path: str, waypoints: bool) -> None:
        """From the next ``reset`` on, ``vehicles`` background vehicles (``sim.vehicles``),
        agents' routes of kind ``ego_path`` (``sim.ego_path``) and BEVs with or without
        waypoints (``bev.waypoints``): what a curriculum stage changes."""
        self.cfg = dataclasses.replace(self.cfg, vehicles=vehicles, ego_path=ego_path)
        self.world.cfg = self.cfg
        self.state_space = self._state_space()
        self.observer.waypoints = waypoints

    def reset(self, seed: int | None = None, options: dict | None = None):
        if seed is not None:
            self._seeds = np.random.default_rng(seed)
        episode_seed = int(self._seeds.integers(2**31 - 1))
        state = self.world.reset(episode_seed)
        self.observer.reset(state)
        self.agents = [agent_name(i) for i in state.ids[state.agent_rows]]
        self._ended = set()
        self._running = self._reset_once = True
        obs = self._observe(state)
        return obs, self._start_infos(self.agents, ignored=0)

    def _start_infos(self, names: list[str], ignored: int) -> dict[str, dict]:
        """The infos of agents that start now: every field of a step's info, no reward yet."""
        rich = self.world.start_infos([vehicle_id(n) for n in names])
        return {agent_name(i["vehicle_id"]): self._info(i, True, ignored) for i in rich}

    def _info(self, rich: dict, joined: bool, ignored: int) -> dict:
        info = {**rich, "joined": joined, "ignored_actions": ignored}
        return info if self.infos == "rich" else flat_info(info)

    def _observe(self, state: WorldState) -> dict[str, np.ndarray]:
        return {agent_name(k): v for k, v in self.observer.observe(state).items()}

    def _actions(self, actions: dict[str, int]) -> tuple[np.ndarray, int]:
        """(A,) action indices in ``world.fleet.ids`` order, after checking every entry, and
        how many entries were for agents that have ended this episode (ignored)."""
        ids = self.world.fleet.ids.tolist()
        row = {agent_name(i): k for k, i in enumerate(ids)}
        out = np.full(len(ids), IDLE, np.int64)
        n = len(ACTIONS)
        ignored = 0
        for name, action in actions.items():
            if name not in row and name not in self._ended:
                live = ", ".join(self.agents[:4]) + (", ..." if len(self.agents) > 4 else "")
                raise InvalidAction(
                    f"action for '{name}', which is not a live agent (live: {live}); "
                    "give actions only for env.agents"
                )
            a = action.item() if isinstance(action, np.ndarray) and action.ndim == 0 else action
            if isinstance(a, bool | np.bool_) or not isinstance(a, numbers.Integral):
                raise InvalidAction(
                    f"action for '{name}' is {action!r} ({type(action).__name__}); "
                    f"give an integer in [0, {n}) (Discrete({n}))"
                )
            if not 0 <= int(a) < n:
                raise InvalidAction(f"action for '{name}' is {int(a)}; give one in [0, {n})")
            if name in row:
                out[row[name]] = int(a)
            else:
                ignored += 1
        return out, ignored

    def step(self, actions: dict[str, int]):
        if not self._running:
            if self._reset_once and not actions:
                return {}, {}, {}, {}, {}
            raise ResetNeeded(
                "the episode has ended; call reset() first"
                if self._reset_once
                else "call reset() before step()"
            )
        world = self.world
        acts, ignored = self._actions(actions)
        last = world.steps + 1 >= self.cfg.max_steps
        res = world.step(acts, join=self.cfg.respawn and not last)
        state = world.state  # holds agents that just left (final pose) and that just joined
        names = [agent_name(i) for i in res.ids.tolist()]
        rewards = {n: float(r) for n, r in zip(names, res.reward, strict=True)}
        terminated = {n: bool(t) for n, t in zip(names, res.terminated, strict=True)}
        truncated = {n: last and not terminated[n] for n in names}
        infos = {n: self._info(i, False, ignored) for n, i in zip(names, res.info, strict=True)}
        obs = self._observe(state)
        self.agents = [] if last else [agent_name(i) for i in world.fleet.ids.tolist()]
        self._ended.update(n for n in names if n not in self.agents)
        self._running = bool(self.agents)
        joined = [n for n in self.agents if n not in rewards]
        for n in joined:
            rewards[n], terminated[n], truncated[n] = 0.0, False, False
        infos.update(self._start_infos(joined, ignored))
        return obs, rewards, terminated, truncated, infos

    def close(self) -> None:
        self.world.close()
        if self._window is not None:
            self._window.close()


def _copy_of(
    cfg: SimConfig, seed: list[int], observer: Observer, render_mode: str | None, infos: str
) -> TrafficEnv:
    seed = [*seed, next(_copies)]
    return TrafficEnv(cfg, seed=seed, observer=observer, render_mode=render_mode, infos=infos)


def make_env(
    config: Config | SimConfig,
    observer: Observer | None = None,
    seed: int | None = None,
    render_mode: str | None = None,
    infos: Literal["flat", "rich"] = "flat",
) -> TrafficEnv:
    """The PettingZoo env for ``config`` (a full ``Config`` or its ``sim`` section); its
    step infos ``infos`` "flat" (numbers only) or "rich" (see the module docstring)."""
    if isinstance(config, Config):
        seed = config.seed if seed is None else seed
        config = config.sim
    seed = 0 if seed is None else seed
    return TrafficEnv(config, seed=seed, observer=observer, render_mode=render_mode, infos=infos)
