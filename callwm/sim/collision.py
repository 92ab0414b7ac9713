"""Exact overlap of oriented boxes (separating-axis test), vectorised over pairs: every
pair (``boxes_overlap``), or each agent against every vehicle with a broad phase first
(``agents_hit``, the step's test)."""

from __future__ import annotations

import math

import numpy as np

from callwm.sim.pairs import AgentView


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
    """(A, N) bool: box a_i overlaps (or touches) box b_j."""
    ca, sa = np.cos(yaw_a)[:, None], np.sin(yaw_a)[:, None]
    dx = pos_b[None, :, 0] - pos_a[:, None, 0]  # (A, N)
    dy = pos_b[None, :, 1] - pos_a[:, None, 1]
    return _overlap(
        dx, dy, ca, sa, np.cos(yaw_b)[None, :], np.sin(yaw_b)[None, :],
        size_a[:, None] / 2, size_b[None, :] / 2, dx * ca + dy * sa, dy * ca - dx * sa,
    )  # fmt: skip


def agents_hit(
    view: AgentView, size_a: np.ndarray, yaw: np.ndarray, size: np.ndarray,
    self_index: np.ndarray,
) -> np.ndarray:  # fmt: skip
    """(A,) bool: agent i's box overlaps some vehicle's box other than its own row
    ``self_index[i]``; boxes (A, 2) ``size_a`` and (N, 2) ``size``.

    Broad phase: a box reaches at most its half-diagonal r from its centre, so an agent
    (half-length l, half-width w) can only touch vehicles within l + r ahead or behind
    and w + r beside it (``view.ahead``, ``view.lateral``: the first two separating-axis
    projections, so the bound holds exactly, up to a margin far above rounding). Only
    those pairs get the exact test.
    """
    half_a = size_a / 2
    reach = math.hypot(*size.max(axis=0, initial=0.0).tolist()) / 2 * (1 + 1e-9) + 1e-9
    near = (np.abs(view.ahead) <= half_a[:, :1] + reach) & (
        np.abs(view.lateral) <= half_a[:, 1:] + reach
    )
    near[np.arange(len(self_index)), self_index] = False
    i, j = np.nonzero(near)
    hit = np.zeros(len(size_a), bool)
    if len(i):
        exact = _overlap(
            view.dx[i, j], view.dy[i, j], view.cos[i], view.sin[i], np.cos(yaw[j]),
            np.sin(yaw[j]), half_a[i], size[j] / 2, view.ahead[i, j], view.lateral[i, j],
        )  # fmt: skip
        hit[i[exact]] = True
    return hit


def _overlap(
    dx: np.ndarray, dy: np.ndarray, ca: np.ndarray, sa: np.ndarray, cb: np.ndarray,
    sb: np.ndarray, half_a: np.ndarray, half_b: np.ndarray, ahead: np.ndarray,
    lateral: np.ndarray,
) -> np.ndarray:  # fmt: skip
    """The separating-axis test on broadcastable arrays: centre offsets b - a, cos and sin
    of both yaws, (..., 2) half sizes (length, width), and the offset in a's frame.

    Two convex boxes are disjoint iff one of the four box axes separates them. On a unit
    axis u a box (half-length l, half-width w, forward f, left n) spans l|f.u| + w|n.u|
    about its centre; with D = yaw_b - yaw_a the four axes' dot products are |cos D| and
    |sin D|, so each test is one comparison.
    """
    la, wa = half_a[..., 0], half_a[..., 1]
    lb, wb = half_b[..., 0], half_b[..., 1]
    cd = np.abs(ca * cb + sa * sb)  # |cos D|
    sd = np.abs(ca * sb - sa * cb)  # |sin D|
    return (
        (np.abs(ahead) <= la + lb * cd + wb * sd)
        & (np.abs(lateral) <= wa + lb * sd + wb * cd)
        & (np.abs(dx * cb + dy * sb) <= lb + la * cd + wa * sd)
        & (np.abs(dy * cb - dx * sb) <= wb + la * sd + wa * cd)
    )
