"""Who sees whom: sensor range, field of view and occlusion by other vehicles' boxes.

A vehicle counts as seen by a sensor (at the observer's box centre, facing its heading)
when an unobstructed sight line reaches one of its ``sight_points`` within range and
field of view. A sight line is obstructed when it enters the box of any third vehicle
(not the observer, not the target) before reaching the point. Everything is computed for
all sensors at once: a coarse angular test keeps only the (sensor, target, occluder)
triples whose bounding circles overlap in bearing and depth, and only those get the exact
segment-box test.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from callwm.bev.boxes import sight_points
from callwm.config import BevConfig
from callwm.sim.world_state import WorldState


@dataclass(frozen=True)
class Sensor:
    range: float = 32.0  # m
    fov: float = np.deg2rad(150.0)  # rad, full opening angle centred on the heading
    occlusion: bool = True

    @classmethod
    def from_config(cls, cfg: BevConfig) -> Sensor:
        """The sensor of the ``bev`` section: every agent's and every sender's."""
        return cls(range=cfg.sensor_range, fov=np.deg2rad(cfg.fov_deg), occlusion=cfg.occlusion)


DEFAULT_SENSOR = Sensor()


def _candidates(cand: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per sensor, the indices of vehicles set in cand (M, N), padded: (M, K) index and valid."""
    k = max(int(cand.sum(axis=1).max(initial=0)), 1)
    order = np.argsort(~cand, axis=1, kind="stable")[:, :k]  # (M, K)
    return order, np.take_along_axis(cand, order, axis=1)


def _segment_enters_box(
    start: np.ndarray, end: np.ndarray, centre: np.ndarray, yaw: np.ndarray, half: np.ndarray
) -> np.ndarray:
    """Whether each segment start -> end enters a box after its start (slab test).

    start (Q, 2), end (Q, P, 2), centre (Q, 2), yaw (Q,), half (Q, 2) -> (Q, P) bool.
    A segment that starts inside the box does not count: a vehicle overlapping the
    sensor after a collision does not blind it.
    """
    c, s = np.cos(yaw)[:, None], np.sin(yaw)[:, None]  # (Q, 1)
    d0 = start - centre  # (Q, 2)
    sx = c * d0[:, :1] + s * d0[:, 1:]  # (Q, 1): the start in the box frame
    sy = c * d0[:, 1:] - s * d0[:, :1]
    ex = end[..., 0] - centre[:, :1]  # (Q, P)
    ey = end[..., 1] - centre[:, 1:]
    slabs = []
    for h, s0, delta in (
        (half[:, :1], sx, c * ex + s * ey - sx),  # along the box
        (half[:, 1:], sy, c * ey - s * ex - sy),  # across it
    ):
        delta = np.where(np.abs(delta) < 1e-9, 1e-9, delta)  # (Q, P)
        t1, t2 = (-h - s0) / delta, (h - s0) / delta
        slabs.append((np.minimum(t1, t2), np.maximum(t1, t2)))
    t_in = np.maximum(slabs[0][0], slabs[1][0])  # (Q, P)
    t_out = np.minimum(slabs[0][1], slabs[1][1])
    return (t_in <= t_out) & (t_in > 0.0) & (t_in < 1.0)


def visible(
    state: WorldState,
    sensors: np.ndarray,
    sensor: Sensor = DEFAULT_SENSOR,
    targets: np.ndarray | None = None,
) -> np.ndarray:
    """(M, N) bool: which vehicles each sensor row in ``sensors`` (M,) sees; never itself.

    targets (N,) bool: test only these vehicles (the rest still occlude); default all.
    """
    m = sensors.shape[0]
    out = np.zeros((m, state.n), dtype=bool)
    if m == 0 or state.n == 0:
        return out
    pos, yaw, size = state.pos, state.yaw, state.size
    radius = 0.5 * np.hypot(size[:, 0], size[:, 1])  # (N,) bounding circle
    origin = pos[sensors]  # (M, 2)
    rel = pos[None, :, :] - origin[:, None, :]  # (M, N, 2)
    dist = np.hypot(rel[..., 0], rel[..., 1])  # (M, N)
    dist[np.arange(m), sensors] = np.inf  # a sensor neither sees nor occludes itself
    reach = dist <= sensor.range + radius[None, :]  # (M, N)
    hx, hy = np.cos(yaw[sensors])[:, None], np.sin(yaw[sensors])[:, None]  # (M, 1)
    if sensor.fov < 2 * np.pi:  # only boxes meeting the view cone can be seen or occlude
        # a box may meet the cone when its bounding circle does (sight lines stay in it)
        d = np.maximum(dist, 1e-9)
        off = np.arccos(np.clip((rel[..., 0] * hx + rel[..., 1] * hy) / d, -1.0, 1.0))
        spread = np.where(d > radius, np.arcsin(np.minimum(radius / d, 1.0)), np.pi)  # (M, N)
        reach &= off <= sensor.fov / 2 + spread
    order, valid = _candidates(reach)  # (M, K)

    samples = sight_points(pos, yaw, size)  # (N, P, 2)
    pts = samples[order] - origin[:, None, None, :]  # (M, K, P, 2)
    r = np.hypot(pts[..., 0], pts[..., 1])  # (M, K, P)
    ahead = pts[..., 0] * hx[..., None] + pts[..., 1] * hy[..., None]  # (M, K, P) along heading
    wanted = valid if targets is None else valid & targets[order]
    in_view = (r <= sensor.range) & (ahead >= r * np.cos(sensor.fov / 2)) & wanted[..., None]
    if sensor.occlusion:
        in_view &= ~_occluded(state, sensors, samples, order, valid, in_view, dist, radius, rel)
    rows = np.broadcast_to(np.arange(m)[:, None], order.shape)
    out[rows[valid], order[valid]] = in_view.any(axis=-1)[valid]
    return out


def _occluded(state, sensors, samples, order, valid, in_view, dist, radius, rel) -> np.ndarray:
    """(M, K, P) bool: sight lines to candidate sample points that enter a third box."""
    m, k, p = in_view.shape
    d = np.take_along_axis(dist, order, axis=1)  # (M, K)
    rad = radius[order]
    rel_k = np.take_along_axis(rel, order[..., None], axis=1)  # (M, K, 2)
    # bearing unit vectors and the half-angle each bounding circle subtends (sin, cos)
    unit = rel_k / np.maximum(d, 1e-9)[..., None]
    sin_a = np.minimum(rad / np.maximum(d, 1e-9), 1.0)
    cos_a = np.sqrt(1.0 - sin_a**2)
    # triples (sensor, target t, occluder o): bearings closer than the half-angles' sum
    # (cos of the gap >= cos of the sum) and o may lie in front of t
    cos_gap = unit[:, :, None, 0] * unit[:, None, :, 0] + unit[:, :, None, 1] * unit[:, None, :, 1]
    cos_sum = cos_a[:, :, None] * cos_a[:, None, :] - sin_a[:, :, None] * sin_a[:, None, :]
    inside = (d <= rad)[:, None, :]  # the sensor is in o's bounding circle: o may block all
    overlap = (cos_gap >= cos_sum) | inside
    nearer = (d - rad)[:, None, :] <= (d + rad)[:, :, None]
    pair = overlap & nearer & valid[:, None, :] & in_view.any(axis=-1)[:, :, None]
    pair[:, np.arange(k), np.arange(k)] = False
    mi, ti, oi = np.nonzero(pair)  # (Q,) each
    if mi.size == 0:
        return np.zeros((m, k, p), dtype=bool)
    occ = order[mi, oi]  # (Q,) vehicle rows of the occluders
    target = samples[order[mi, ti]]  # (Q, P, 2)
    hit = _segment_enters_box(
        state.pos[sensors[mi]], target, state.pos[occ], state.yaw[occ], 0.5 * state.size[occ]
    )  # (Q, P)
    flat = ((mi * k + ti)[:, None] * p + np.arange(p)).ravel()
    counts = np.bincount(flat, weights=hit.ravel(), minlength=m * k * p)
    return counts.reshape(m, k, p) > 0


def relayed(links: np.ndarray, senders: np.ndarray, sender_vis: np.ndarray) -> np.ndarray:
    """One hop of recursive visibility: what each receiver learns from its senders.

    links (A, M) bool: receiver a hears sender senders[m]; sender_vis (M, N) what each
    sender sees. Returns (A, N) bool: the senders a receiver hears and what they see.
    """
    known = sender_vis.copy()
    known[np.arange(senders.shape[0]), senders] = True  # a sender reports its own pose
    return (links.astype(np.float32) @ known.astype(np.float32)) > 0
