"""Vehicle boxes in the world frame: corners and the points a sight line may reach."""

from __future__ import annotations

import numpy as np

# Unit-box corners (forward, left) in drawing order, for half extents (1, 1).
_CORNERS = np.array([[1.0, 1.0], [1.0, -1.0], [-1.0, -1.0], [-1.0, 1.0]])

# Points a sensor may see on a box, in half extents: 5 along each long side (corners
# included) and the middle of each short side. They sit slightly inside the outline so
# that a sight line to one never grazes a touching neighbour's box.
_INSET = 0.95
_ALONG = np.linspace(-1.0, 1.0, 5)
_SAMPLES = _INSET * np.concatenate(
    [
        np.stack([_ALONG, np.ones(5)], axis=1),
        np.stack([_ALONG, -np.ones(5)], axis=1),
        np.array([[1.0, 0.0], [-1.0, 0.0]]),
    ]
)  # (P=12, 2)


def _place(unit: np.ndarray, pos: np.ndarray, yaw: np.ndarray, size: np.ndarray) -> np.ndarray:
    """Unit-box points (P, 2) onto N boxes: pos (N, 2), yaw (N,), size (N, 2) -> (N, P, 2)."""
    local = unit[None] * (0.5 * size)[:, None, :]  # (N, P, 2)
    c, s = np.cos(yaw)[:, None], np.sin(yaw)[:, None]
    x = c * local[..., 0] - s * local[..., 1]
    y = s * local[..., 0] + c * local[..., 1]
    return np.stack([x, y], axis=-1) + pos[:, None, :]


def box_corners(pos: np.ndarray, yaw: np.ndarray, size: np.ndarray) -> np.ndarray:
    """(N, 4, 2) corners of each vehicle's box (size is length, width)."""
    return _place(_CORNERS, pos, yaw, size)


def sight_points(pos: np.ndarray, yaw: np.ndarray, size: np.ndarray) -> np.ndarray:
    """(N, P, 2) points on each box; a vehicle is seen when a sight line reaches one."""
    return _place(_SAMPLES, pos, yaw, size)
