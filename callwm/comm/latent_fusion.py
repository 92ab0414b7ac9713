"""Latent fusion: the settings whose view is ``link`` (``callwm.settings``: ``lss``,
``lsi``, ``local_wp``) as the BEV observer's ``Fusion``.

Each step the vehicles within reach of an agent (the farthest its range policy can ever
listen: ``comm.range_max`` for ``call``) send over the ``V2VLink``; the agents receive,
check and fuse. In a setting with ``latents`` the senders render their local BEVs
(agents' are the observer's local rasters), step their world-model state on them in one
batch and send (z, h) (h in keyframes only under ``comm.h_wire: keyframe``), which the
receivers decode into ``shared``; without, a message carries no z and no h at all. In a
setting with ``intentions`` a message carries the sender's waypoints, which the receivers
draw into ``intentions``. Each agent receives over the range the observer says it
listens at (its ``ListeningRanges``, which the rollout's range policy sets:
``callwm.comm.sharing``).

A sender's previous action conditions the h it sends: an agent's is the action it took
(``set_actions``); a background vehicle SUMO drives is given the table action nearest to
what it did, its acceleration from its speed change and its steering from its yaw rate
through the bicycle model (``callwm.sim.dynamics.steering_of``).

A pickled copy (what SB3's subprocess vectors and Ray do with an env) is a new fusion
built from the same config, world model and generator: its own run authority and
credentials, no message, key or secret of the original.
"""

from __future__ import annotations

import dataclasses
from collections import Counter

import numpy as np

from callwm.bev.frame import BevFrame
from callwm.bev.observer import Fusion
from callwm.bev.raster import Rasteriser
from callwm.bev.road import RoadCanvas
from callwm.bev.visibility import Sensor, visible
from callwm.comm.latent_view import layer_decoder, roll
from callwm.comm.link import V2VLink, within_reach
from callwm.comm.message import LatentFormat
from callwm.comm.ranges import policy_class
from callwm.comm.senders import SenderStates
from callwm.comm.table import KeyTable
from callwm.config import Config
from callwm.dreamer.protocol import WorldModelProtocol
from callwm.errors import UserError
from callwm.settings import setting_named
from callwm.sim.dynamics import IDLE, Bicycle, nearest_action, steering_of, wrap
from callwm.sim.world_state import RoadGeometry, WorldState


class LatentFusion(Fusion):
    """The observer's fusion under a ``link`` setting: every sender's world-model state
    (with ``latents``), its messages over the V2V link, and what they carry overlaid on
    the agents' BEVs."""

    def __init__(
        self,
        cfg: Config,
        model: WorldModelProtocol,
        rng: np.random.Generator,
    ) -> None:
        self._args = cfg, model, rng  # what a pickled copy is built from
        spec = setting_named(cfg.setting)
        if spec.view != "link":
            raise UserError(
                f"latent fusion serves the settings that send messages, not '{cfg.setting}'"
            )
        self.frame = BevFrame.from_config(cfg.bev)
        self.sensor = Sensor.from_config(cfg.bev)
        self.latents = spec.latents
        fmt = LatentFormat.of(model, cfg.comm.h_dtype, cfg.sim.waypoints)
        if not self.latents:  # no z, no h on the air
            fmt = dataclasses.replace(fmt, groups=0, deter=0)
        self.link = V2VLink(
            cfg.comm, self.frame, fmt, rng, spec.intentions, cfg.sim.dt, roll(model)
        )
        self.reach = policy_class(cfg.comm).reach(cfg.comm)
        self.dt, self.car = cfg.sim.dt, Bicycle(max_speed=cfg.sim.agent_max_speed)
        self.senders = SenderStates(model)
        self.decode = layer_decoder(model, self.frame) if self.latents else None
        self._road: RoadGeometry | None = None
        self._raster: Rasteriser | None = None
        self._actions = KeyTable()  # vehicle id -> the action it took last step
        self._last = (np.zeros(0, np.int64), np.zeros(0), np.zeros(0))  # ids, speed, yaw

    def __reduce__(self):
        return LatentFusion, self._args

    def set_actions(self, actions: dict[int, int]) -> None:
        """The agents' actions of the last step, by vehicle id."""
        self._actions = KeyTable()
        self._actions.set(np.array(list(actions), np.int64), np.array(list(actions.values())))

    def reset(self) -> None:
        self._actions = KeyTable()
        self._last = (np.zeros(0, np.int64), np.zeros(0), np.zeros(0))
        self.link.reset()
        self.senders.reset()

    def measured_actions(self, state: WorldState, rows: np.ndarray) -> np.ndarray:
        """(S,) the table action nearest to what the vehicles at ``rows`` did since the
        last step (``IDLE`` for one not present then)."""
        ids, speed, yaw = self._last
        out = np.full(len(rows), IDLE, np.int64)
        if len(ids):
            at = np.minimum(np.searchsorted(ids, state.ids[rows]), len(ids) - 1)
            known = ids[at] == state.ids[rows]
            v0, v1 = speed[at[known]], state.speed[rows[known]]
            accel = (v1 - v0) / self.dt
            yaw_rate = wrap(state.yaw[rows[known]] - yaw[at[known]]) / self.dt
            out[known] = nearest_action(accel, steering_of((v0 + v1) / 2, yaw_rate, self.car))
        return out

    def _local_views(
        self, state: WorldState, send: np.ndarray, rows: np.ndarray, rasters: np.ndarray
    ):
        """(S, C, H, W) local BEVs of the sender rows: the agents' from ``rasters``."""
        if self._road is not state.road:
            self._raster = Rasteriser(self.frame, RoadCanvas(state.road, self.frame.ppm))
            self._road = state.road
        out = np.empty((len(send), *rasters.shape[1:]), np.uint8)
        order = np.argsort(rows)
        at = order[np.minimum(np.searchsorted(rows[order], send), len(rows) - 1)]  # (S,)
        is_agent = rows[at] == send
        out[is_agent] = rasters[at[is_agent]]
        others = send[~is_agent]
        if len(others):
            none = np.zeros((len(others), state.n), bool)
            seen = visible(state, others, self.sensor)
            out[~is_agent] = self._raster.render(state, others, seen, none, none)
        return out

    def set_groups(self, ids: np.ndarray, groups: np.ndarray, joining: np.ndarray) -> None:
        """The agents' model groups (one shared model here: nothing to do; ``hetero``)."""

    def on_air(self) -> dict[str, int]:
        """Bytes put on the air so far, by message kind."""
        return {"latent": self.link.meter.on_air}

    def refused(self) -> Counter:
        """Messages refused so far, by reason."""
        return self.link.rejected

    def clock_state(self) -> dict:
        return self.link.clock_state()

    def load_clock_state(self, state) -> None:
        self.link.load_clock_state(state)

    def __call__(
        self, state: WorldState, rows: np.ndarray, rasters: np.ndarray, ranges: np.ndarray
    ) -> None:
        """Fill ``shared`` and ``intentions`` of the agents' rasters (A, C, S, S) in place;
        the agents receive over ``ranges`` (A,)."""
        send = np.flatnonzero(within_reach(state, self.reach))
        views = self.local_views(state, send, rows, rasters) if self.latents else None
        self.transmit(state, send, views, ranges)
        rasters[:] = self.link.deliver(state, rasters, self.decode)

    def local_views(
        self, state: WorldState, send: np.ndarray, rows: np.ndarray, rasters: np.ndarray
    ) -> np.ndarray | None:
        """The sender rows' local BEVs (None: no sender)."""
        return self._local_views(state, send, rows, rasters) if len(send) else None

    def transmit(
        self, state: WorldState, send: np.ndarray, views: np.ndarray | None, ranges: np.ndarray
    ) -> None:
        """The sender rows ``send`` (S,) step their states on ``views`` (S, C, S, S), their
        local BEVs (None: no latents), and send; the agents listen over ``ranges`` (A,)."""
        ids = state.ids[send]
        acts = self._actions.get(ids, -1)
        driven = acts < 0  # background vehicles: what SUMO made them do
        acts[driven] = self.measured_actions(state, send[driven])
        if len(send) and self.latents:
            z, h = self.senders.step(ids, views, acts)
        else:
            fmt = self.link.fmt  # no sender, or a format without latents
            z, h = np.zeros((len(send), fmt.groups), np.int64), np.zeros((len(send), fmt.deter))
        self.link.send(state, send, z, h, ranges, actions=acts)
        order = np.argsort(state.ids)
        self._last = (state.ids[order], state.speed[order], state.yaw[order])
