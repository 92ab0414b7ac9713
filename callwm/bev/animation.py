"""Animations for people: agents' BEVs side by side over a top-down overview.

The overview camera follows the agents' centre with one fixed span for the whole film,
wide enough for every frame's agents plus their communication ranges.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import cv2
import imageio.v3 as iio
import numpy as np

from callwm.bev.observer import BevObserver
from callwm.bev.overview import overview
from callwm.bev.rgb import to_rgb
from callwm.errors import UserError
from callwm.io import atomic_write_bytes
from callwm.sim.world_state import WorldState

SUFFIXES = (".gif", ".mp4", ".png")  # .png: the last frame, as a still
MIN_TILE = 128  # px: small BEVs are enlarged to at least this for viewing
_FONT = cv2.FONT_HERSHEY_SIMPLEX


def views_row(views: np.ndarray, labels: list[str], slots: int) -> np.ndarray:
    """Agents' RGB views (A, S, S, 3) in one labelled row of ``slots`` tiles.

    Views are enlarged to at least MIN_TILE; empty slots stay black, so frames keep one
    size while agents leave and join.
    """
    a, s = views.shape[:2]
    k = max(1, -(-MIN_TILE // s))  # whole-number enlargement
    t = k * s
    row = np.zeros((t, slots * t, 3), np.uint8)
    for i in range(min(a, slots)):
        row[:, i * t : (i + 1) * t] = views[i].repeat(k, axis=0).repeat(k, axis=1)
        cv2.putText(row, labels[i], (i * t + 3, 14), _FONT, 0.45, (255, 255, 255), 1, cv2.LINE_AA)
    row[:, t::t] = 255  # a white line between views
    return row


def stack(row: np.ndarray, top_down: np.ndarray) -> np.ndarray:
    """The views above the overview, cropped to even sides (video codecs need them)."""
    frame = np.concatenate([row, top_down], axis=0)
    h, w = frame.shape[0] // 2 * 2, frame.shape[1] // 2 * 2
    return np.ascontiguousarray(frame[:h, :w])


def film(observer: BevObserver, states: list[WorldState]) -> list[np.ndarray]:
    """RGB frames of ``states``: each agent's debug view, then the overview below."""
    slots = max(max(s.agent_rows.size for s in states), 1)
    extent, margin = np.zeros(2), observer.frame.meters
    for s in states:
        if s.agent_rows.size:
            pos = s.pos[s.agent_rows]
            extent = np.maximum(extent, pos.max(axis=0) - pos.min(axis=0))
            margin = max(margin, observer.ranges(s, s.agent_rows).max())
    span = extent + 2 * (margin + 5.0)  # (2,) metres the overview shows
    xmin, ymin, xmax, ymax = states[0].road.bounds
    centre = np.array([(xmin + xmax) / 2, (ymin + ymax) / 2])
    frames = []
    for s in states:
        rows = s.agent_rows
        b = observer.batch(s)
        views = to_rgb(b.rasters, observer.unobserved(s, b))
        row = views_row(views, [f"agent {i}" for i in s.ids[rows]], slots)  # ids as in the overview
        if rows.size:  # follow the agents; keep the last centre while none is present
            pos = s.pos[rows]
            centre = (pos.min(axis=0) + pos.max(axis=0)) / 2
        width = row.shape[1]
        height = int(np.clip(width * span[1] / span[0], MIN_TILE, 3 * MIN_TILE))
        canvas = observer.rasteriser.canvas
        top = overview(s, b, observer.ranges(s, rows), canvas, centre, tuple(span), width, height)
        frames.append(stack(row, top))
    return frames


def check_suffix(path: str | os.PathLike) -> Path:
    path = Path(path)
    if path.suffix.lower() not in SUFFIXES:
        raise UserError(f"output '{path}' must end in {', '.join(SUFFIXES[:-1])} or {SUFFIXES[-1]}")
    return path


def write_animation(path: str | os.PathLike, frames: list[np.ndarray], fps: float = 10.0) -> Path:
    """Write RGB frames (H, W, 3) as a GIF or MP4, or the last as a PNG (by the suffix), atomically."""
    path = check_suffix(path)
    if path.suffix.lower() == ".png":
        return atomic_write_bytes(path, iio.imwrite("<bytes>", frames[-1], extension=".png"))
    if path.suffix.lower() == ".gif":
        data = iio.imwrite(
            "<bytes>", np.stack(frames), extension=".gif", duration=1000 / fps, loop=0
        )
        return atomic_write_bytes(path, data)
    h, w = frames[0].shape[:2]
    with tempfile.TemporaryDirectory() as tmp:  # cv2 writes to a path; publish atomically
        video = os.path.join(tmp, "video.mp4")
        writer = cv2.VideoWriter(video, cv2.VideoWriter_fourcc(*"mp4v"), fps, (w, h))
        if not writer.isOpened():
            raise UserError("this OpenCV build cannot write MP4; write a .gif instead")
        for f in frames:
            writer.write(np.ascontiguousarray(f[..., ::-1]))  # cv2 wants BGR
        writer.release()
        return atomic_write_bytes(path, Path(video).read_bytes())
