"""The overlay: received neighbours' views drawn into each receiver's BEV.

Each accepted message brings a vehicle layer (the sender's BEV vehicles, decoded once per
sender from its latents) in the sender's frame, and the sender's waypoints. The layer is
warped into the receiver's frame by the relative pose and written into the "shared"
channel where the receiver does not see directly; the waypoints are drawn into the
"intentions" channel.
"""

from __future__ import annotations

import cv2
import numpy as np

from callwm.bev.frame import CHANNEL_INDEX, BevFrame
from callwm.bev.raster import PATH_WIDTH
from callwm.bev.road import SHIFT, line_px, to_fixed
from callwm.comm.message import waypoints_to_world

# Pixel centres spanning an affine map: cv2 indexes pixel (r, c) at its centre, which the
# BevFrame's continuous coordinates put at (c + 0.5, r + 0.5).
_BASIS = np.array([[0.5, 0.5], [1.5, 0.5], [0.5, 1.5]])
_MARGIN = np.ones((3, 3), np.uint8)


def pixel_transforms(
    frame: BevFrame, sender_pose: np.ndarray, receiver_pose: np.ndarray
) -> np.ndarray:
    """Affine maps from sender pixel indices to receiver pixel indices.

    sender_pose (M, 3), receiver_pose (A, 3) -> (A, M, 2, 3) as cv2.warpAffine takes them.
    """
    ego = frame.pixel_to_ego(_BASIS)  # (3, 2)
    world = frame.ego_to_world(ego[None], sender_pose[:, :2], sender_pose[:, 2])  # (M, 3, 2)
    pos = receiver_pose[:, None, :2]  # (A, 1, 2)
    uv = frame.world_to_pixel(world[None], pos, receiver_pose[:, None, 2])  # (A, M, 3, 2)
    origin = uv[..., 0, :] - 0.5  # (A, M, 2): where sender index (0, 0) lands
    return np.stack([uv[..., 1, :] - uv[..., 0, :], uv[..., 2, :] - uv[..., 0, :], origin], axis=-1)


def warp_union(
    frame: BevFrame,
    layers: np.ndarray,
    receiver_pose: np.ndarray,
    accepted: np.ndarray,
    sender_pose: np.ndarray,
    flags: int = cv2.INTER_LINEAR,
) -> np.ndarray:
    """(A, H, W) uint8: per receiver, the pixelwise max of its accepted senders' layers
    (M, H, W), each warped from its sender's frame into the receiver's (``flags``: the
    cv2 interpolation); zero where a receiver accepted none."""
    size = frame.size
    known = np.zeros((len(receiver_pose), size, size), np.uint8)
    if not accepted.any():
        return known
    mats = pixel_transforms(frame, sender_pose, receiver_pose)  # (A, M, 2, 3)
    for a, m in zip(*np.nonzero(accepted), strict=True):
        warped = cv2.warpAffine(layers[m], mats[a, m], (size, size), flags=flags)
        np.maximum(known[a], warped, out=known[a])
    return known


class Overlay:
    def __init__(self, frame: BevFrame) -> None:
        self.frame = frame
        self.path_px = line_px(frame.ppm, PATH_WIDTH)  # the stroke bev draws paths with
        m, off = frame.meters, frame.ego_offset
        self.window_radius = float(np.hypot(max(off, m - off), m / 2))  # ego to farthest corner

    def reachable(self, receiver_pose: np.ndarray, sender_pose: np.ndarray) -> np.ndarray:
        """(A, M) bool: the sender's window (and so its waypoints, which lie in it) can
        overlap the receiver's: their poses are closer than two window radii."""
        gap = np.linalg.norm(receiver_pose[:, None, :2] - sender_pose[None, :, :2], axis=-1)
        return gap <= 2 * self.window_radius

    def draw(
        self,
        bev: np.ndarray,
        receiver_pose: np.ndarray,
        accepted: np.ndarray,
        sender_pose: np.ndarray,
        layers: np.ndarray | None,
        waypoints: np.ndarray | None = None,
        n_waypoints: np.ndarray | None = None,
    ) -> np.ndarray:
        """The receivers' updated BEVs.

        bev (A, C, H, W) uint8 local BEVs, receiver_pose (A, 3), accepted (A, M) bool,
        sender_pose (M, 3), layers (M, H, W) uint8 vehicle layers in each sender's frame
        (None: states not shared), waypoints (M, W, 2) grid cells with n_waypoints (M,)
        (None: intentions not shared). Returns an updated copy of ``bev``.
        """
        out = bev.copy()
        accepted = accepted & self.reachable(receiver_pose, sender_pose)  # (A, M)
        if layers is not None:
            known = warp_union(self.frame, layers, receiver_pose, accepted, sender_pose)
            own = np.maximum(bev[:, CHANNEL_INDEX["seen"]], bev[:, CHANNEL_INDEX["ego"]])
            for a in np.flatnonzero(accepted.any(axis=1)):
                # one pixel of margin: a resampled box seen directly leaves no sliver
                new = (known[a] >= 128) & (cv2.dilate(own[a], _MARGIN) == 0)
                out[a, CHANNEL_INDEX["shared"]][new] = 255
        if waypoints is not None:
            self._intentions(
                out[:, CHANNEL_INDEX["intentions"]],
                receiver_pose,
                accepted,
                sender_pose,
                waypoints,
                n_waypoints,
            )
        return out

    def _intentions(
        self, out, receiver_pose, accepted, sender_pose, waypoints, n_waypoints
    ) -> None:
        """Draw each accepted sender's path (its position, then its waypoints) into out (A, H, W)."""
        world = waypoints_to_world(self.frame, waypoints, sender_pose)  # (M, W, 2)
        path = np.concatenate([sender_pose[:, None, :2], world], axis=1)  # (M, W+1, 2)
        m_count, p_count = path.shape[:2]
        uv = self.frame.world_to_pixel(
            path.reshape(1, m_count * p_count, 2), receiver_pose[:, :2], receiver_pose[:, 2]
        )  # (A, M*(W+1), 2)
        fixed = to_fixed(uv).reshape(receiver_pose.shape[0], m_count, p_count, 2)
        for a, m in zip(*np.nonzero(accepted & (n_waypoints > 0)[None, :]), strict=True):
            line = fixed[a, m, : n_waypoints[m] + 1]
            cv2.polylines(out[a], [line], False, 255, self.path_px, cv2.LINE_8, SHIFT)
