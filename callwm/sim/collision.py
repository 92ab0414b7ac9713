"""Exact overlap of oriented boxes (separating-axis test), vectorised over pairs."""

from __future__ import annotations

import numpy as np


def box_corners(pos: np.ndarray, yaw: np.ndarray, size: np.ndarray) -> np.ndarray:
    """Corners, counter-clockwise from front-left: pos (..., 2), yaw (...), size (..., 2)
    length x width -> (..., 4, 2)."""
    c, s = np.cos(yaw), np.sin(yaw)
    fwd = np.stack([c, s], axis=-1) * size[..., :1] / 2  # (..., 2)
    left = np.stack([-s, c], axis=-1) * size[..., 1:] / 2
    return pos[..., None, :] + np.stack([fwd + left, -fwd + left, -fwd - left, fwd - left], axis=-2)


def boxes_overlap(
    pos_a: np.ndarray, yaw_a: np.ndarray, size_a: np.ndarray,
    pos_b: np.ndarray, yaw_b: np.ndarray, size_b: np.ndarray,
) -> np.ndarray:  # fmt: skip
    """(A, N) bool: box a_i overlaps (or touches) box b_j.

    Two convex boxes are disjoint iff one of the four box axes separates them. On a unit
    axis u a box (half-length l, half-width w, forward f, left n) spans l|f.u| + w|n.u|
    about its centre; with D = yaw_b - yaw_a the four axes' dot products are |cos D| and
    |sin D|, so each test is one comparison.
    """
    la, wa = size_a[:, None, 0] / 2, size_a[:, None, 1] / 2  # (A, 1)
    lb, wb = size_b[None, :, 0] / 2, size_b[None, :, 1] / 2  # (1, N)
    dx = pos_b[None, :, 0] - pos_a[:, None, 0]  # (A, N)
    dy = pos_b[None, :, 1] - pos_a[:, None, 1]
    ca, sa = np.cos(yaw_a)[:, None], np.sin(yaw_a)[:, None]
    cb, sb = np.cos(yaw_b)[None, :], np.sin(yaw_b)[None, :]
    cd = np.abs(ca * cb + sa * sb)  # |cos D|
    sd = np.abs(ca * sb - sa * cb)  # |sin D|
    return (
        (np.abs(dx * ca + dy * sa) <= la + lb * cd + wb * sd)
        & (np.abs(dy * ca - dx * sa) <= wa + lb * sd + wb * cd)
        & (np.abs(dx * cb + dy * sb) <= lb + la * cd + wa * sd)
        & (np.abs(dy * cb - dx * sb) <= wb + la * sd + wa * cd)
    )
