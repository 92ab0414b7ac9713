"""Sharing: the rollout's one handle on who listens at what range, and on the link.

Each step the rollout hands its setting's ``Sharing`` the range every agent listens at
(from its range policy, ``callwm.comm.ranges``) and the actions the agents took
(``make_sharing`` picks the class by the setting's ``view``, ``callwm.settings``):

- ``own`` and ``truth`` (``local``, ``full``, ``full_nowp``): ``Sharing`` itself; no one
  listens, so ranges and actions change nothing.
- ``relayed`` (``oracle``): ``RangedSharing`` sets the BEV observer's ``ListeningRanges``,
  which its ground-truth view follows exactly as ``lsi``'s fusion does.
- ``link`` (``lss``, ``lsi``, ``local_wp``, ``hetero``): ``LinkSharing`` sets the same
  ranges, which the observer hands its fusion (``callwm.comm.latent_fusion``,
  ``callwm.comm.hetero_fusion``) each step, and hands the fusion the agents' model groups
  and actions, which condition the h their messages carry. It also holds the V2V
  link's run clock and sequence numbers (``clock_state`` / ``load_clock_state``), saved in
  each checkpoint so that a resumed run goes on from them.

What a setting puts on the air is metered apart (``callwm.marl.metering``).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from callwm.bev.observer import BevObserver, ListeningRanges
from callwm.comm.latent_fusion import LatentFusion


class Sharing:
    """The base of every setting's sharing side, and that of the settings whose agents
    hear no one."""

    uses_ranges = False  # whether the agents' ranges decide what they receive

    def reset(self) -> None:
        """A new episode starts (called before the env resets)."""

    def set_ranges(self, ids: np.ndarray, ranges: np.ndarray, default: float) -> None:
        """The ranges (A,) of agents ``ids`` (A,) for the next step; agents not yet in a
        slot (joining this step) listen at ``default``."""

    def set_actions(self, actions: dict[int, int]) -> None:
        """The actions the agents took this step, by vehicle id."""

    def set_groups(self, ids: np.ndarray, groups: np.ndarray, joining: np.ndarray) -> None:
        """The model group (A,) of agents ``ids`` (A,) for the next step; agents joining
        this step take the free slots in order, whose groups are ``joining``."""

    def clock_state(self) -> dict[str, Any] | None:
        """The V2V link's run clock and sequence numbers, for a resumed run; None: no link."""
        return None

    def load_clock_state(self, state: Any) -> None:
        """Go on from ``clock_state``."""


class RangedSharing(Sharing):
    """The agents hear whoever is within the range they listen at (``listening``)."""

    uses_ranges = True

    def __init__(self, listening: ListeningRanges) -> None:
        self.listening = listening

    def set_ranges(self, ids: np.ndarray, ranges: np.ndarray, default: float) -> None:
        self.listening.set(ids, ranges, default)


class LinkSharing(RangedSharing):
    """The agents receive messages over the V2V link of ``fusion``."""

    def __init__(self, listening: ListeningRanges, fusion: LatentFusion) -> None:
        super().__init__(listening)
        self.fusion = fusion

    def reset(self) -> None:
        self.fusion.reset()

    def set_actions(self, actions: dict[int, int]) -> None:
        self.fusion.set_actions(actions)

    def set_groups(self, ids: np.ndarray, groups: np.ndarray, joining: np.ndarray) -> None:
        self.fusion.set_groups(ids, groups, joining)

    def clock_state(self) -> dict[str, Any]:
        return self.fusion.clock_state()

    def load_clock_state(self, state: Any) -> None:
        self.fusion.load_clock_state(state)


def make_sharing(observer: BevObserver, fusion: LatentFusion | None) -> Sharing:
    """The sharing side of ``observer``'s setting; ``fusion`` is the observer's, where the
    setting's view is ``link``."""
    view = observer.spec.view
    if view == "link":
        return LinkSharing(observer.listening, fusion)
    if view == "relayed":
        return RangedSharing(observer.listening)
    return Sharing()
