"""The ``lss`` / ``lsi`` settings as the BEV observer's ``Fusion``.

Each step: the vehicles within reach of an agent (the farthest its range policy can
ever listen: ``comm.range_max`` for ``call``) render their local BEVs (agents' are
the observer's local rasters), step their world-model state on them in one batch, and
send (z, h) and, under ``lsi``, their waypoints; the agents receive, check, decode and
fuse. The agents' ranges come from the range policy, which the training loop feeds with
prediction errors (``observe_errors``).
"""

from __future__ import annotations

import numpy as np

from callwm.bev.frame import BevFrame
from callwm.bev.raster import Rasteriser
from callwm.bev.road import RoadCanvas
from callwm.bev.visibility import Sensor, visible
from callwm.comm.latent_view import layer_decoder
from callwm.comm.message import LatentFormat
from callwm.comm.ranges import RangePolicy
from callwm.comm.senders import SenderStates
from callwm.comm.sharing import Sharing, within_reach
from callwm.comm.table import KeyTable
from callwm.config import Config
from callwm.dreamer.world_model import WorldModel
from callwm.errors import UserError
from callwm.sim.world_state import RoadGeometry, WorldState

# (acceleration 0, steering 0) in the paper's 3 x 5 action table (DESIGN.md): the previous
# action assumed for a sender whose action is unknown (background vehicles SUMO drives)
IDLE_ACTION = 7


class LatentFusion:
    def __init__(
        self,
        cfg: Config,
        model: WorldModel,
        rng: np.random.Generator,
    ) -> None:
        if cfg.setting not in ("lss", "lsi"):
            raise UserError(f"latent fusion serves settings lss and lsi, not '{cfg.setting}'")
        b, rssm = cfg.bev, model.rssm
        self.frame = BevFrame(size=b.size, meters=b.meters, ego_offset=b.ego_offset)
        self.sensor = Sensor(range=b.sensor_range, fov=np.deg2rad(b.fov_deg), occlusion=b.occlusion)
        fmt = LatentFormat(
            rssm.stoch, rssm.classes, rssm.deter, cfg.comm.h_dtype, cfg.sim.waypoints
        )
        self.sharing = Sharing(cfg.comm, self.frame, fmt, rng, cfg.setting == "lsi", cfg.sim.dt)
        self.policy = RangePolicy(cfg.comm)
        self.senders = SenderStates(model)
        self.decode = layer_decoder(model, self.frame)
        self._road: RoadGeometry | None = None
        self._raster: Rasteriser | None = None
        self._actions = KeyTable()  # vehicle id -> the action it took last step

    def set_actions(self, actions: dict[int, int]) -> None:
        """The agents' actions of the last step, by vehicle id (others: ``IDLE_ACTION``)."""
        self._actions = KeyTable()
        self._actions.set(np.array(list(actions), np.int64), np.array(list(actions.values())))

    def reset(self) -> None:
        self._actions = KeyTable()
        self.sharing.reset()
        self.senders.reset()
        self.policy.reset()

    def observe_errors(self, ids: np.ndarray, errors: np.ndarray) -> np.ndarray:
        """One step of prediction errors (A,) of the agents ``ids`` (A,); returns their
        ranges (A,)."""
        return self.policy.observe(ids, errors)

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

    def __call__(self, state: WorldState, rows: np.ndarray, rasters: np.ndarray) -> None:
        """Fill ``shared`` and ``intentions`` of the agents' rasters (A, C, S, S) in place."""
        ranges = self.policy.ranges(state.ids[rows])  # (A,)
        send = np.flatnonzero(within_reach(state, self.policy.reach))
        if len(send):
            ids = state.ids[send]
            acts = self._actions.get(ids, IDLE_ACTION)
            z, h = self.senders.step(ids, self._local_views(state, send, rows, rasters), acts)
        else:
            z, h = np.zeros((0, self.sharing.fmt.groups)), np.zeros((0, self.sharing.fmt.deter))
        self.sharing.send(state, send, z, h, ranges)
        rasters[:] = self.sharing.fuse(state, rasters, self.decode)
