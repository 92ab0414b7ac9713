"""Metering: what each information setting puts on the air, one ``Metering`` per setting.

Each step the rollout asks its setting's metering the bytes the step put on the air
(they enter ``curves.jsonl``) and the metering's own metrics. What the setting ``sends``
(``callwm.settings``) picks the metering (``make_metering``):

- ``messages`` (``lss``, ``lsi``, ``local_wp``, ``hetero``): ``LinkMetering`` meters the
  bytes the observer's V2V links carried (``callwm.comm.link``; ``hetero``'s BEV link too,
  by kind) and counts the messages they refused.
- ``raw_bev`` (``full``, ``full_nowp``): ``RawBevMetering`` meters what sharing every raw
  BEV would cost (every connected vehicle within the BEV window of some agent sends its
  C x H x W masks).
- ``raw_bev_heard`` (``oracle``): ``OracleMetering`` meters what the observer's sharing
  would cost as raw-BEV messages: one per connected vehicle some agent hears.
- ``nothing`` (``local``): ``Metering`` itself.

Who listens at what range, and the actions the fusion's senders follow, belong to the
sharing side (``callwm.comm.sharing``). The ranges come from the rollout's range policy
(``callwm.comm.ranges``), which the rollout feeds each training step with every agent's
prediction error (``callwm.marl.slot_errors``).
"""

from __future__ import annotations

from callwm.bev.frame import CHANNELS
from callwm.bev.observer import BevObserver
from callwm.comm.bev_message import BevCodec
from callwm.comm.hetero_fusion import HeteroFusion
from callwm.comm.latent_fusion import LatentFusion
from callwm.comm.link import within_reach
from callwm.config import Config
from callwm.settings import setting_named
from callwm.sim.world_state import WorldState

BYTES_PREFIX = "comm/bytes_"  # a step's bytes of one message kind: comm/bytes_<kind>


class Metering:
    """The base of every setting's metering, and ``local``'s: nothing is sent."""

    def step_bytes(self, state: WorldState) -> float:
        """The bytes the step that led to ``state`` put on the air."""
        return 0.0

    def metrics(self) -> dict[str, float]:
        return {}


class LinkMetering(Metering):
    """The real encoded bytes the fusion's links carried; by kind (``comm/bytes_latent``,
    ``comm/bytes_bev``: bytes of the step) where there are several (``hetero`` with
    several groups)."""

    def __init__(self, fusion: LatentFusion | HeteroFusion):
        self.fusion = fusion
        self._on_air: dict[str, int] = {}  # bytes on the air by kind at the last step metered
        self._sent: dict[str, int] = {}  # by kind, in the last step metered

    def step_bytes(self, state: WorldState) -> float:
        on_air = self.fusion.on_air()
        self._sent = {k: v - self._on_air.get(k, 0) for k, v in on_air.items()}
        self._on_air = on_air
        return float(sum(self._sent.values()))

    def metrics(self) -> dict[str, float]:
        out = {"comm/rejected": float(sum(self.fusion.refused().values()))}
        if len(self._sent) > 1:
            out.update({f"{BYTES_PREFIX}{k}": float(v) for k, v in self._sent.items()})
        return out


class RawBevMetering(Metering):
    def __init__(self, cfg: Config, channels: int):
        b = cfg.bev
        self.codec = BevCodec((channels, b.size, b.size), keyring=None)
        self.message = sum(self.codec.sizes.values())
        self.radius = b.meters  # a vehicle whose BEV window can overlap an agent's

    def step_bytes(self, state: WorldState) -> float:
        return float(int(within_reach(state, self.radius).sum()) * self.message)


class OracleMetering(RawBevMetering):
    def __init__(self, cfg: Config, channels: int, observer: BevObserver):
        super().__init__(cfg, channels)
        self.observer = observer

    def step_bytes(self, state: WorldState) -> float:
        heard = self.observer.links(state, state.agent_rows).any(axis=0)  # (N,) senders
        return float(int(heard.sum()) * self.message)


def make_metering(cfg: Config, observer: BevObserver, fusion: LatentFusion | None) -> Metering:
    """The metering of what ``cfg.setting`` sends; ``fusion`` is the observer's, where the
    setting sends messages."""
    sends = setting_named(cfg.setting).sends
    if sends == "messages":
        return LinkMetering(fusion)
    if sends == "raw_bev":
        return RawBevMetering(cfg, len(CHANNELS))
    if sends == "raw_bev_heard":
        return OracleMetering(cfg, len(CHANNELS), observer)
    return Metering()
