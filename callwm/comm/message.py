"""What a vehicle shares each step: its latent state (z, h) and latent intention (waypoints).

A message is a keyframe, which carries h, or a delta, which carries instead the action
that led from the sender's previous state to this one: a receiver that holds the previous
state rolls h forward itself with the shared world model (``callwm.comm.keyframes``).
With ``comm.delta_history`` K > 1 a delta also repeats the (z, action) of up to K - 1
steps before it, so that a receiver that lost those messages (deltas, or a keyframe that
did not restart the sender's chain) can still roll forward.

``Messages`` holds a batch of messages as arrays (one row per message); ``Message`` is one
of them. ``Requests`` are the receivers' resync requests (``comm.resync``): a receiver that
lacks a sender's chain asks it for a keyframe. Waypoints travel as cells of a 128x128 grid laid over the sender's own BEV
window (7 bits per axis, 14 bits per waypoint, as the paper counts them), whatever the
raster size of the BEV itself.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import TYPE_CHECKING, Literal

import numpy as np

from callwm.bev.frame import BevFrame

if TYPE_CHECKING:  # messages need no torch
    from callwm.dreamer.protocol import WorldModelProtocol

HDtype = Literal["float16", "float32", "int8"]
WAYPOINT_GRID = 128  # cells per side of the waypoint grid (7 bits per axis)


@dataclass(frozen=True)
class LatentFormat:
    """The shape of the shared latents, fixed by the (shared) world model and the config."""

    groups: int = 32  # z: number of categorical variables
    classes: int = 32  # z: classes per variable
    deter: int = 2048  # D: size of the recurrent state h (the paper's model: 2048)
    h_dtype: HDtype = "float16"  # precision h travels in
    max_waypoints: int = 10  # W: waypoints per message at most
    actions: int = 15  # size of the action table a delta's action indexes
    # |h| an honest sender can send: DreamerV3's h starts at tanh(h0) and each GRU step
    # mixes it with a tanh output, so it stays within [-1, 1]; the margin is int8 rounding
    h_bound: float = 1.0 + 1e-3

    @classmethod
    def of(cls, model: WorldModelProtocol, h_dtype: HDtype, max_waypoints: int) -> LatentFormat:
        """The format of ``model``'s latents (``model.latent``) and action table."""
        latent = model.latent
        return cls(
            latent.stoch, latent.classes, latent.deter, h_dtype, max_waypoints, model.actions
        )

    @property
    def z_bits(self) -> int:
        """Bits per categorical index: ceil(log2(classes)), 5 for 32 classes."""
        return max(1, (self.classes - 1).bit_length())


@dataclass(frozen=True, eq=False)
class Message:
    sender: int  # vehicle id
    seq: int  # per-sender sequence number, +1 per message
    time_ms: int  # send time, ms of the run clock (it goes on across episodes)
    pose: np.ndarray  # (3,) x, y, yaw of the sender (world frame, float32 precision)
    z: np.ndarray  # (G,) category index of each stochastic variable
    h: np.ndarray  # (D,) recurrent state
    waypoints: np.ndarray  # (n, 2) (column, row) cells of the sender's waypoint grid, n <= W
    action: int = 0  # the action that led to this state (carried by a delta)
    keyframe: bool = True  # carries h; otherwise a delta


@dataclass(frozen=True, eq=False)
class Messages:
    """M messages as arrays; waypoints beyond a row's ``n_waypoints`` are ignored.

    A delta's history (``past_z``, ``past_action``): the steps before it, newest first, that
    it repeats; slot j holds z of the step j + 1 back and the action that led to it, and
    an action of -1 marks an empty slot (the filled slots come first). None: no history.
    """

    sender: np.ndarray  # (M,) int64
    seq: np.ndarray  # (M,) int64
    time_ms: np.ndarray  # (M,) int64
    pose: np.ndarray  # (M, 3) float32
    z: np.ndarray  # (M, G) int64
    h: np.ndarray  # (M, D) float32
    waypoints: np.ndarray  # (M, W, 2) int64 cells
    n_waypoints: np.ndarray  # (M,) int64
    action: np.ndarray  # (M,) int64 the action that led to this state
    keyframe: np.ndarray  # (M,) bool: carries h (a delta's h is the receiver's to roll)
    past_z: np.ndarray | None = None  # (M, P, G) int64, P <= K - 1 slots
    past_action: np.ndarray | None = None  # (M, P) int64, -1: empty

    def __post_init__(self) -> None:
        if self.past_action is None:  # no slots
            object.__setattr__(self, "past_z", np.zeros((len(self), 0, self.z.shape[1]), np.int64))
            object.__setattr__(self, "past_action", np.zeros((len(self), 0), np.int64))

    def __len__(self) -> int:
        return int(self.sender.shape[0])

    def take(self, idx: np.ndarray) -> Messages:
        return Messages(**{f.name: getattr(self, f.name)[idx] for f in fields(self)})

    @staticmethod
    def of(messages: list[Message], fmt: LatentFormat) -> Messages:
        m = len(messages)
        wp = np.zeros((m, fmt.max_waypoints, 2), np.int64)
        for i, msg in enumerate(messages):
            wp[i, : len(msg.waypoints)] = msg.waypoints
        return Messages(
            sender=np.array([msg.sender for msg in messages], np.int64),
            seq=np.array([msg.seq for msg in messages], np.int64),
            time_ms=np.array([msg.time_ms for msg in messages], np.int64),
            pose=np.array([msg.pose for msg in messages], np.float32).reshape(m, 3),
            z=np.array([msg.z for msg in messages], np.int64).reshape(m, fmt.groups),
            h=np.array([msg.h for msg in messages], np.float32).reshape(m, fmt.deter),
            waypoints=wp,
            n_waypoints=np.array([len(msg.waypoints) for msg in messages], np.int64),
            action=np.array([msg.action for msg in messages], np.int64),
            keyframe=np.array([msg.keyframe for msg in messages], bool),
        )

    @staticmethod
    def concat(parts: list[Messages], fmt: LatentFormat) -> Messages:
        parts = [p for p in parts if len(p)]  # an empty batch has no history slots
        if not parts:
            return Messages.of([], fmt)
        return Messages(
            **{
                f.name: np.concatenate([getattr(p, f.name) for p in parts])
                for f in fields(Messages)
            }
        )


@dataclass(frozen=True, eq=False)
class Requests:
    """R resync requests: ``sender`` asks ``target`` for a keyframe at its next message."""

    sender: np.ndarray  # (R,) int64 the requester's vehicle id
    seq: np.ndarray  # (R,) int64 the requester's request counter, +1 per step it asks
    time_ms: np.ndarray  # (R,) int64 send time, ms of the run clock
    target: np.ndarray  # (R,) int64 the sender whose chain the requester lacks

    def __len__(self) -> int:
        return int(self.sender.shape[0])


def within_bound(h: np.ndarray, bound: float) -> np.ndarray:
    """(M,) bool: every value of the row of h (M, D) is finite and within [-bound, bound]."""
    return (np.isfinite(h) & (np.abs(h) <= bound)).all(axis=1)


def waypoint_grid(frame: BevFrame) -> BevFrame:
    """The 128x128 grid over the same window as ``frame``, in which waypoints are quantised."""
    return BevFrame(size=WAYPOINT_GRID, meters=frame.meters, ego_offset=frame.ego_offset)


def quantise_waypoints(
    frame: BevFrame, points: np.ndarray, valid: np.ndarray, pose: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """World waypoints -> grid cells of each sender's window, valid ones first.

    points (M, W, 2) world metres, valid (M, W), pose (M, 3). Waypoints outside the
    sender's window cannot be expressed in 14 bits and are left out.
    Returns cells (M, W, 2) int64 (column, row) and n_waypoints (M,).
    """
    grid = waypoint_grid(frame)
    uv = grid.world_to_pixel(points, pose[:, :2], pose[:, 2])  # (M, W, 2)
    cells = np.floor(uv).astype(np.int64)
    inside = valid & np.all((cells >= 0) & (cells < WAYPOINT_GRID), axis=-1)  # (M, W)
    order = np.argsort(~inside, axis=1, kind="stable")  # valid first, in route order
    cells = np.take_along_axis(cells, order[..., None], axis=1)
    n = inside.sum(axis=1)
    cells[np.arange(cells.shape[1])[None, :] >= n[:, None]] = 0
    return cells, n.astype(np.int64)


def waypoints_to_world(frame: BevFrame, cells: np.ndarray, pose: np.ndarray) -> np.ndarray:
    """Cell centres back to world metres: cells (M, W, 2), pose (M, 3) -> (M, W, 2)."""
    grid = waypoint_grid(frame)
    ego = grid.pixel_to_ego(cells.astype(np.float64) + 0.5)
    return grid.ego_to_world(ego, pose[:, :2].astype(np.float64), pose[:, 2].astype(np.float64))
