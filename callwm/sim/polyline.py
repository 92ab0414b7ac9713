"""Polyline helpers: arc length, resampling, offsets (all plain numpy)."""

from __future__ import annotations

import numpy as np


def arc_length(pts: np.ndarray) -> np.ndarray:
    """(P, 2) points -> (P,) cumulative distance from the first point."""
    seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    return np.concatenate([[0.0], np.cumsum(seg)])


def interpolate(pts: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Points at distances ``s`` (any shape) along (P, 2) ``pts``; clamped to the ends."""
    cum = arc_length(pts)
    s = np.clip(s, 0.0, cum[-1])
    return np.stack([np.interp(s, cum, pts[:, 0]), np.interp(s, cum, pts[:, 1])], axis=-1)


def resample(pts: np.ndarray, step: float) -> np.ndarray:
    """Points every ``step`` m along ``pts``, both ends kept: (Q, 2)."""
    total = arc_length(pts)[-1]
    n = max(int(np.ceil(total / step)), 1)
    return interpolate(pts, np.linspace(0.0, total, n + 1))


def normals(pts: np.ndarray) -> np.ndarray:
    """(P, 2) unit left normals at each vertex (mean of the adjacent segment directions)."""
    d = np.diff(pts, axis=0)
    d /= np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-9)
    tangent = np.concatenate([d[:1], d[:-1] + d[1:], d[-1:]], axis=0)
    tangent /= np.maximum(np.linalg.norm(tangent, axis=1, keepdims=True), 1e-9)
    return np.stack([-tangent[:, 1], tangent[:, 0]], axis=1)


def headings(pts: np.ndarray) -> np.ndarray:
    """(P,) direction of travel at each vertex, radians."""
    n = normals(pts)
    return np.arctan2(-n[:, 0], n[:, 1])


def offset(pts: np.ndarray, dist: float | np.ndarray) -> np.ndarray:
    """The polyline shifted ``dist`` m to its left (negative: right)."""
    return pts + normals(pts) * np.asarray(dist)[..., None]
