"""The persistence baseline: the floor every prediction figure is read against.

A world model's open-loop prediction is worth something only where it beats simply
holding what the agent last saw. Two such predictions, from the same start as the
model's:

- ``held``: the last observed vehicle occupancy, unchanged at every horizon;
- ``held, ego motion compensated``: the same frame warped by the ego's own motion from
  the start to each predicted step (every other vehicle frozen where it was last seen,
  the ego's displacement and turn taken from its true poses), as a BEV shifts when only
  the ego drives.

The latent baseline holds the last posterior's classes (the latent accuracy of a model
that predicts no change).
"""

from __future__ import annotations

import cv2
import numpy as np

from callwm.bev.frame import BevFrame
from callwm.comm.overlay import pixel_transforms


def held(last: np.ndarray, horizon: int) -> np.ndarray:
    """last (B, H, W) occupancy in [0, 1] -> (B, K, H, W), the same frame K times."""
    return np.repeat(np.asarray(last)[:, None], horizon, axis=1)


def ego_compensated(
    last: np.ndarray, start_pose: np.ndarray, future_pose: np.ndarray, frame: BevFrame
) -> np.ndarray:
    """The last frame seen from each future pose of its ego.

    last (B, H, W) occupancy in [0, 1] in the ego frame at ``start_pose`` (B, 3) as
    (x, y, yaw); future_pose (B, K, 3) the ego's true poses at the predicted steps;
    ``frame`` the geometry of these images (``frame.size`` = H). Returns (B, K, H, W);
    pixels that come into view from outside the last frame are vacant.
    """
    b, k = future_pose.shape[:2]
    size = frame.size
    out = np.zeros((b, k, size, size), np.float32)
    for i in range(b):
        mats = pixel_transforms(frame, start_pose[i : i + 1], future_pose[i])  # (K, 1, 2, 3)
        image = np.asarray(last[i], np.float32)
        for j in range(k):
            out[i, j] = cv2.warpAffine(image, mats[j, 0], (size, size), flags=cv2.INTER_LINEAR)
    return out
