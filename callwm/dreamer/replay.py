"""Sequence replay over many parallel streams (one per agent), uint8 images.

Each stream is a FIFO ring of steps; a step is one frame with the action that led to
it, that transition's reward, and ``is_first`` / ``is_terminal`` flags (see
``world_model``). Slices may cross episode boundaries: the world model resets its state
at ``is_first``, and the first frame of every sampled slice is marked ``is_first``
because the slice starts from the initial state.
"""

from __future__ import annotations

import io
import zipfile
from pathlib import Path

import numpy as np

from callwm.errors import UserError
from callwm.io import atomic_write_bytes

FORMAT = "callwm-replay"
VERSION = 2  # 2: only the filled part is stored, with the ring length
FIELDS = ("image", "action", "reward", "is_first", "is_terminal")


class Replay:
    def __init__(
        self,
        streams: int,
        capacity: int,
        image_shape: tuple[int, int, int],
        max_bytes: int = 8 * 2**30,
    ):
        """``capacity`` transitions in total, split evenly over ``streams``."""
        if streams <= 0 or capacity < streams:
            raise UserError(
                f"replay needs at least one step per stream: capacity {capacity}, streams {streams}"
            )
        self.streams = streams
        self.length = capacity // streams  # steps kept per stream
        self.image_shape = tuple(image_shape)
        need = self.length * streams * self.bytes_per_step()
        if need > max_bytes:
            raise UserError(
                f"replay of {capacity} transitions of {self.image_shape} images needs "
                f"{need / 2**30:.1f} GiB, over its {max_bytes / 2**30:.1f} GiB bound; "
                f"lower train.replay_capacity or model.image"
            )
        s, n = streams, self.length
        self.data = {
            "image": np.zeros((s, n, *self.image_shape), np.uint8),
            "action": np.zeros((s, n), np.int64),
            "reward": np.zeros((s, n), np.float32),
            "is_first": np.zeros((s, n), bool),
            "is_terminal": np.zeros((s, n), bool),
        }
        self.pos = np.zeros(s, np.int64)  # next write index per stream
        self.count = np.zeros(s, np.int64)  # steps held per stream

    def bytes_per_step(self) -> int:
        return int(np.prod(self.image_shape)) + 8 + 4 + 1 + 1

    def __len__(self) -> int:
        return int(self.count.sum())

    def add(
        self,
        image: np.ndarray,
        action: np.ndarray,
        reward: np.ndarray,
        is_first: np.ndarray,
        is_terminal: np.ndarray,
        streams: np.ndarray | None = None,
    ) -> None:
        """Append one step to each of ``streams`` (default: all, in order).

        image (N, C, H, W) uint8, action (N,) int (the action that led to the image),
        reward (N,), is_first (N,), is_terminal (N,); N = len(streams).
        """
        idx = np.arange(self.streams) if streams is None else np.asarray(streams, np.int64)
        image = np.asarray(image)
        if image.dtype != np.uint8 or image.shape != (len(idx), *self.image_shape):
            raise UserError(
                f"replay images must be uint8 of shape {(len(idx), *self.image_shape)}, "
                f"got {image.dtype} {image.shape}"
            )
        if len(np.unique(idx)) != len(idx):
            raise UserError("replay.add got the same stream twice in one step")
        pos = self.pos[idx]
        self.data["image"][idx, pos] = image
        self.data["action"][idx, pos] = action
        self.data["reward"][idx, pos] = reward
        self.data["is_first"][idx, pos] = is_first
        self.data["is_terminal"][idx, pos] = is_terminal
        self.pos[idx] = (pos + 1) % self.length
        self.count[idx] = np.minimum(self.count[idx] + 1, self.length)

    def can_sample(self, length: int) -> bool:
        return bool((self.count >= length).any())

    def sample(self, batch: int, length: int, rng: np.random.Generator) -> dict[str, np.ndarray]:
        """Uniform over all (stream, start) slices of ``length`` steps -> (B, T, ...) arrays."""
        starts = np.maximum(self.count - length + 1, 0)  # valid slice starts per stream
        if length > self.length or starts.sum() == 0:
            raise UserError(
                f"replay holds no slice of {length} steps yet (longest stream "
                f"{int(self.count.max())}, per-stream capacity {self.length})"
            )
        stream = rng.choice(self.streams, size=batch, p=starts / starts.sum())  # (B,)
        offset = (rng.random(batch) * starts[stream]).astype(np.int64)  # (B,)
        oldest = (self.pos[stream] - self.count[stream]) % self.length
        t = (oldest + offset)[:, None] + np.arange(length)[None]  # (B, T)
        t %= self.length
        out = {k: v[stream[:, None], t] for k, v in self.data.items()}
        out["is_first"][:, 0] = True
        return out

    # ------------------------------------------------------------------ save / restore

    def save(self, path: str | Path) -> Path:
        """Write the filled part only: until a stream wraps, its steps are [0, count)."""
        used = int(self.count.max())
        buf = io.BytesIO()
        np.savez(
            buf,
            format=np.array(FORMAT),
            version=np.array(VERSION),
            length=np.array(self.length),
            pos=self.pos,
            count=self.count,
            **{k: v[:, :used] for k, v in self.data.items()},
        )
        return atomic_write_bytes(path, buf.getvalue())

    @classmethod
    def load(cls, path: str | Path, max_bytes: int = 8 * 2**30) -> Replay:
        path = Path(path)
        if not path.is_file():
            raise UserError(f"replay file '{path}' not found")
        try:
            with np.load(path, allow_pickle=False) as f:
                arrays = {k: f[k] for k in f.files}
        except (OSError, ValueError, EOFError, zipfile.BadZipFile) as exc:
            raise UserError(f"replay file '{path}' is corrupt or not a replay: {exc}") from None
        if str(arrays.get("format", "")) != FORMAT or any(k not in arrays for k in FIELDS):
            raise UserError(f"'{path}' is not a callwm replay file")
        if int(arrays["version"]) != VERSION:
            raise UserError(
                f"replay file '{path}' has format version {int(arrays['version'])}; "
                f"this callwm reads version {VERSION}"
            )
        image, length = arrays["image"], int(arrays["length"])
        damage = _damage(arrays, length)
        if damage:
            raise UserError(f"replay file '{path}' is damaged: {damage}")
        replay = cls(image.shape[0], image.shape[0] * length, image.shape[2:], max_bytes)
        for k in FIELDS:
            replay.data[k][:, : arrays[k].shape[1]] = arrays[k]
        replay.pos[...] = arrays["pos"]
        replay.count[...] = arrays["count"]
        return replay


def _damage(arrays: dict[str, np.ndarray], length: int) -> str | None:
    """What is wrong with the arrays of a replay file, if anything."""
    image = arrays["image"]
    if image.ndim != 5 or image.dtype != np.uint8 or image.shape[0] < 1:
        return f"'image' is {image.dtype} {image.shape}, not (streams, steps, C, H, W) uint8"
    streams, used = image.shape[:2]
    if not 0 <= used <= length:
        return f"'image' holds {used} steps per stream, its ring length is {length}"
    for k in FIELDS[1:]:
        if arrays[k].shape != (streams, used):
            return f"'{k}' has shape {arrays[k].shape}, 'image' makes {(streams, used)}"
    for k, top in (("pos", length - 1), ("count", used)):
        a = arrays.get(k)
        if a is None or a.shape != (streams,) or a.min() < 0 or a.max() > top:
            return f"'{k}' is missing or outside [0, {top}] per stream"
    return None
