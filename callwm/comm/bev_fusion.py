"""BEV fusion: received local BEVs warped into each receiver's frame and fused into its BEV.

Agents whose world models differ cannot decode each other's latents; they send their
local BEVs instead (``callwm.comm.bev_message.LocalBevCodec``). A receiver takes from each
accepted one the vehicle layers (the sender's own box and the vehicles it sees, as
``latent_view.VEHICLE_CHANNELS``) and the sender's planned path (its ``ego_route``), warps
them by the relative pose with the overlay's warp (``overlay.warp_union``: one
``cv2.warpAffine`` per receiver and sender, pixel-centre exact), writes the vehicles into
``shared`` where the receiver does not see a vehicle directly (``Overlay.draw``, one pixel
of margin) and the paths into ``intentions``. Paths are warped nearest-neighbour so that a
one-pixel stroke survives the resampling; vehicles bilinearly, as decoded layers are.
"""

from __future__ import annotations

import cv2
import numpy as np

from callwm.bev.frame import CHANNEL_INDEX, BevFrame
from callwm.comm.overlay import Overlay, warp_union

EGO, SEEN, ROUTE = (CHANNEL_INDEX[c] for c in ("ego", "seen", "ego_route"))
# what a receiver fuses of a sender's BEV: what ``LocalBevCodec(channels=...)`` need send
FUSED_CHANNELS = ("ego", "ego_route", "seen")


def fuse_bevs(
    frame: BevFrame,
    bev: np.ndarray,
    receiver_pose: np.ndarray,
    sender_pose: np.ndarray,
    masks: np.ndarray,
    accepted: np.ndarray | None = None,
) -> np.ndarray:
    """The receivers' fused BEVs.

    bev (A, C, H, W) uint8 the receivers' local BEVs, receiver_pose (A, 3), sender_pose
    (M, 3), masks (M, C, H, W) uint8 the senders' local BEVs (``BevMessages.masks``),
    accepted (A, M) bool the messages each receiver accepted (None: all). Returns an
    updated copy of ``bev``: ``shared`` and ``intentions`` gain what the senders show.
    """
    overlay = Overlay(frame)
    if accepted is None:
        accepted = np.ones((len(receiver_pose), len(sender_pose)), bool)
    accepted = accepted & overlay.reachable(receiver_pose, sender_pose)
    vehicles = np.maximum(masks[:, EGO], masks[:, SEEN])
    out = overlay.draw(bev, receiver_pose, accepted, sender_pose, vehicles)
    paths = warp_union(
        frame, masks[:, ROUTE], receiver_pose, accepted, sender_pose, cv2.INTER_NEAREST
    )
    intentions = out[:, CHANNEL_INDEX["intentions"]]
    np.maximum(intentions, paths, out=intentions)
    return out
