"""BEV observers: the env's ``Observer`` for each information setting.

Each step the observer decides, per agent, which vehicles go into the ``seen``,
``shared`` and ``intentions`` channels, then draws every agent's raster in one call. The
setting's ``view`` (``callwm.settings``) says how:

- ``own``: what the agent's own sensor sees (``local``).
- ``truth``: every vehicle in the BEV window (no range, FOV or occlusion) (``full``).
- ``relayed``: own, plus the connected vehicles within the agent's communication range
  (its senders) and what they see, from ground truth (``oracle``, the upper bound of
  perfect decoding for ``lsi``). With ``hops`` > 1 visibility is recursive: the senders'
  own senders (within their listening range) and what those see are added too, as if
  messages were relayed.
- ``link``: own, then a ``Fusion`` supplied from outside (``callwm.comm``) writes the
  ``shared`` and ``intentions`` channels from the messages each agent receives over its
  listening range (``lss``, ``lsi``, ``local_wp``).

The observer's ``listening`` holds the range each agent listens at, in ``relayed`` and
``link`` alike; every agent listens at ``start_range`` (``comm.fixed_range``) until the
rollout's range policy sets the ranges (``callwm.comm.sharing``).

Others' intentions are drawn only where the setting carries them (``intentions``): the
planned waypoints of every vehicle in the window (``truth``) or of the senders
(``relayed``). In every setting ``shared`` holds only what is not seen directly: pixels
already in ``seen`` are cleared from it after any fusion. Without ``waypoints``
(``bev.waypoints`` false) the ``ego_route`` and ``intentions`` channels stay empty.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import gymnasium
import numpy as np

from callwm.bev.frame import CHANNEL_INDEX, CHANNELS, BevFrame
from callwm.bev.raster import Rasteriser
from callwm.bev.road import RoadCanvas
from callwm.bev.visibility import DEFAULT_SENSOR, Sensor, relayed, visible
from callwm.config import CommConfig, Config
from callwm.errors import UserError
from callwm.settings import ground_truth_settings, setting_named
from callwm.sim.world_state import RoadGeometry, WorldState

WAYPOINT_CHANNELS = [CHANNEL_INDEX["ego_route"], CHANNEL_INDEX["intentions"]]


class Fusion(Protocol):
    """What fills an agent's shared channels from received messages under a ``link``
    setting: ``callwm.comm.latent_fusion.LatentFusion``."""

    def __call__(
        self, state: WorldState, rows: np.ndarray, rasters: np.ndarray, ranges: np.ndarray
    ) -> None:
        """Fill the ``shared`` and ``intentions`` channels of rasters (A, C, S, S) in place.

        rows (A,) are the agents' rows in ``state`` and ranges (A,) the ranges they listen
        at; the other channels already hold the agents' local views.
        """
        ...


class ListeningRanges:
    """The communication range (m) each agent listens at, by vehicle id; an agent not
    listed (one joining this step) listens at ``default``. The rollout's range policy
    sets them (``callwm.comm.sharing``); the ``oracle`` view and the fusion read them."""

    def __init__(self, default: float) -> None:
        self.set(np.zeros(0, np.int64), np.zeros(0), default)

    def set(self, ids: np.ndarray, ranges: np.ndarray, default: float) -> None:
        """The ranges (A,) of agents ``ids`` (A,); any other agent listens at ``default``."""
        order = np.argsort(ids)
        self.ids, self.ranges = np.asarray(ids, np.int64)[order], np.asarray(ranges)[order]
        self.default = float(default)

    def of(self, ids: np.ndarray) -> np.ndarray:
        """(A,) the range each agent of ``ids`` listens at."""
        out = np.full(len(ids), self.default, np.float64)
        if len(self.ids):
            at = np.minimum(np.searchsorted(self.ids, ids), len(self.ids) - 1)
            found = self.ids[at] == ids
            out[found] = self.ranges[at[found]]
        return out


@dataclass(frozen=True)
class BevBatch:
    """One step's rasters for all agents, with the masks they were drawn from."""

    rows: np.ndarray  # (A,) agents' rows in the state
    rasters: np.ndarray  # (A, C, S, S) uint8 0/255
    seen: np.ndarray  # (A, N) bool: vehicles seen directly
    shared: np.ndarray  # (A, N) bool: vehicles known only through sharing (ground truth)
    intentions: np.ndarray  # (A, N) bool: vehicles whose waypoints are drawn


class BevObserver:
    def __init__(
        self,
        frame: BevFrame,
        setting: str,
        sensor: Sensor = DEFAULT_SENSOR,
        start_range: float = CommConfig.fixed_range,
        fusion: Fusion | None = None,
        hops: int = 1,
        waypoints: bool = True,
    ):
        self.spec = setting_named(setting)
        if self.spec.view == "link" and fusion is None:
            raise UserError(
                f"setting '{setting}' fills its BEVs from received messages and needs a "
                f"fusion from callwm.comm; use {', '.join(ground_truth_settings())} for "
                "BEVs from ground truth"
            )
        if hops < 1:
            raise UserError(f"bev.oracle_hops must be at least 1, got {hops}")
        self.frame = frame
        self.setting = setting
        self.hops = hops
        self.waypoints = waypoints  # a curriculum stage may change it between episodes
        self.sensor = sensor
        self.listening = ListeningRanges(start_range)  # until a range policy sets them
        self.fusion = fusion
        self._road: RoadGeometry | None = None
        self.rasteriser: Rasteriser | None = None

    def observation_space(self) -> gymnasium.spaces.Box:
        shape = (len(CHANNELS), self.frame.size, self.frame.size)
        return gymnasium.spaces.Box(0, 255, shape, np.uint8)

    def reset(self, state: WorldState) -> None:
        """Draw the map's road layers, once per map."""
        if self._road is not state.road:
            self.rasteriser = Rasteriser(self.frame, RoadCanvas(state.road, self.frame.ppm))
            self._road = state.road

    def ranges(self, state: WorldState, rows: np.ndarray) -> np.ndarray:
        """(A,) communication range of each agent at ``rows``."""
        return self.listening.of(state.ids[rows])

    def links(self, state: WorldState, rows: np.ndarray) -> np.ndarray:
        """(A, N) bool: the connected vehicles each agent hears (within its range)."""
        d = np.linalg.norm(state.pos[None, :, :] - state.pos[rows][:, None, :], axis=-1)
        hear = (d <= self.ranges(state, rows)[:, None]) & state.is_connected[None, :]
        hear &= state.is_connected[rows][:, None]
        hear[np.arange(rows.shape[0]), rows] = False
        return hear

    def _masks(self, state: WorldState, rows: np.ndarray):
        """(seen, shared, intentions), each (A, N) bool, for this setting."""
        a, n = rows.shape[0], state.n
        none = np.zeros((a, n), bool)
        view = self.spec.view
        if view == "truth":
            return ~none, none, ~none if self.spec.intentions else none
        seen = visible(state, rows, self.sensor)
        if view != "relayed":  # own, or link: the fusion fills in what it receives
            return seen, none, none
        ego = np.zeros((a, n), bool)
        ego[np.arange(a), rows] = True
        near = self.rasteriser.near(state, rows).any(axis=0)  # only these can be drawn
        known, frontier = seen.copy(), self.links(state, rows)  # frontier: new senders
        reached = frontier.copy()
        for hop in range(self.hops):
            senders = np.flatnonzero(frontier.any(axis=0))  # (M,)
            links = frontier[:, senders]  # (A, M)
            known |= relayed(links, senders, visible(state, senders, self.sensor, targets=near))
            if hop + 1 < self.hops:  # the senders' own senders, not heard before
                frontier = relayed(links, senders, self.links(state, senders)) & ~reached & ~ego
                reached |= frontier
        return seen, known & ~seen & ~ego, reached if self.spec.intentions else none

    def batch(self, state: WorldState) -> BevBatch:
        """Every agent's raster of this step, drawn in one call."""
        if self.rasteriser is None or self._road is not state.road:
            self.reset(state)
        rows = state.agent_rows
        seen, shared, intentions = self._masks(state, rows)
        rasters = self.rasteriser.render(state, rows, seen, shared, intentions)
        if self.fusion is not None:
            self.fusion(state, rows, rasters, self.ranges(state, rows))
        if self.spec.view in ("relayed", "link"):  # the others share nothing
            shared_px = rasters[:, CHANNEL_INDEX["shared"]]
            shared_px[rasters[:, CHANNEL_INDEX["seen"]] > 0] = 0
        if not self.waypoints:
            rasters[:, WAYPOINT_CHANNELS] = 0
        return BevBatch(rows, rasters, seen, shared, intentions)

    def observe(self, state: WorldState) -> dict[int, np.ndarray]:
        b = self.batch(state)
        return {int(state.ids[r]): b.rasters[i] for i, r in enumerate(b.rows)}

    def unobserved(self, state: WorldState, b: BevBatch) -> np.ndarray:
        """(A, S, S) uint8: boxes of vehicles in the window the agents do not know (debug view)."""
        unknown = ~(b.seen | b.shared)
        unknown[np.arange(b.rows.shape[0]), b.rows] = False
        out = np.zeros((b.rows.shape[0], self.frame.size, self.frame.size), np.uint8)
        r = self.rasteriser
        r.draw_boxes(state, b.rows, r.project(state, b.rows), [unknown], [out])
        return out


def make_observer(cfg: Config, fusion: Fusion | None = None) -> BevObserver:
    """The BEV observer a config describes."""
    return BevObserver(
        BevFrame.from_config(cfg.bev),
        cfg.setting,
        Sensor.from_config(cfg.bev),
        start_range=cfg.comm.fixed_range,
        fusion=fusion,
        hops=cfg.bev.oracle_hops,
        waypoints=cfg.bev.waypoints,
    )
