"""Animations for people: agents' BEVs side by side over a top-down overview."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import cv2
import imageio.v3 as iio
import numpy as np

from callwm.errors import UserError
from callwm.io import atomic_write_bytes

SUFFIXES = (".gif", ".mp4")
MIN_TILE = 128  # px: small BEVs are enlarged to at least this for viewing
_FONT = cv2.FONT_HERSHEY_SIMPLEX


def views_row(views: np.ndarray) -> np.ndarray:
    """Agents' RGB views (A, S, S, 3) in one labelled row, enlarged to at least MIN_TILE."""
    a, s = views.shape[:2]
    k = max(1, -(-MIN_TILE // s))  # whole-number enlargement
    tiles = views.repeat(k, axis=1).repeat(k, axis=2)  # (A, kS, kS, 3)
    row = np.concatenate(list(tiles), axis=1)  # (kS, A kS, 3)
    row[:, k * s :: k * s] = 255  # a white line between views
    for i in range(a):
        cv2.putText(row, str(i), (i * k * s + 3, 14), _FONT, 0.45, (255, 255, 255), 1, cv2.LINE_AA)
    return row


def stack(row: np.ndarray, top_down: np.ndarray) -> np.ndarray:
    """The views above the overview, cropped to even sides (video codecs need them)."""
    frame = np.concatenate([row, top_down], axis=0)
    h, w = frame.shape[0] // 2 * 2, frame.shape[1] // 2 * 2
    return np.ascontiguousarray(frame[:h, :w])


def check_suffix(path: str | os.PathLike) -> Path:
    path = Path(path)
    if path.suffix.lower() not in SUFFIXES:
        raise UserError(f"output '{path}' must end in {' or '.join(SUFFIXES)}")
    return path


def write_animation(path: str | os.PathLike, frames: list[np.ndarray], fps: float = 10.0) -> Path:
    """Write RGB frames (H, W, 3) as a GIF or MP4 (chosen by the suffix), atomically."""
    path = check_suffix(path)
    if path.suffix.lower() == ".gif":
        data = iio.imwrite(
            "<bytes>", np.stack(frames), extension=".gif", duration=1000 / fps, loop=0
        )
        return atomic_write_bytes(path, data)
    h, w = frames[0].shape[:2]
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".mp4")
    os.close(fd)
    try:
        writer = cv2.VideoWriter(tmp, cv2.VideoWriter_fourcc(*"mp4v"), fps, (w, h))
        if not writer.isOpened():
            raise UserError("this OpenCV build cannot write MP4; write a .gif instead")
        for f in frames:
            writer.write(np.ascontiguousarray(f[..., ::-1]))  # cv2 wants BGR
        writer.release()
        os.replace(tmp, path)
    finally:
        Path(tmp).unlink(missing_ok=True)
    return path
