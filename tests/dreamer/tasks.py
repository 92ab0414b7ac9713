"""Tiny synthetic tasks for the learning tests."""

from __future__ import annotations

import numpy as np

MOVES = np.array([[0, 0], [-1, 0], [1, 0], [0, -1], [0, 1]])  # stay, up, down, left, right


def moving_boxes(rng: np.random.Generator, streams: int, steps: int, size: int = 16, box: int = 3):
    """A BEV-like sequence: channel 0 a box drifting at constant velocity (bouncing off
    the edges), channel 1 an ego box moved by the action (MOVES). Actions are random.

    Returns images (S, T, 2, size, size) uint8 0/255 and the actions that led to each
    frame (S, T) int (0 on the first frame).
    """
    hi = size - box
    pos = rng.integers(0, hi + 1, (streams, 2))
    vel = rng.choice([-1, 1], (streams, 2))
    ego = rng.integers(0, hi + 1, (streams, 2))
    images = np.zeros((streams, steps, 2, size, size), np.uint8)
    actions = np.zeros((streams, steps), np.int64)
    rows = np.arange(size)
    for t in range(steps):
        if t > 0:
            a = rng.integers(0, len(MOVES), streams)
            actions[:, t] = a
            ego = np.clip(ego + MOVES[a], 0, hi)
            nxt = pos + vel
            bounce = (nxt < 0) | (nxt > hi)
            vel = np.where(bounce, -vel, vel)
            pos = pos + vel
        for ch, p in ((0, pos), (1, ego)):
            inside_r = (rows[None] >= p[:, :1]) & (rows[None] < p[:, :1] + box)  # (S, size)
            inside_c = (rows[None] >= p[:, 1:]) & (rows[None] < p[:, 1:] + box)
            images[:, t, ch] = (inside_r[:, :, None] & inside_c[:, None, :]) * 255
    return images, actions


def lamp_frames(prev_action: np.ndarray, size: int = 16) -> np.ndarray:
    """The lamp task: the action ``LAMP_ACTION`` lights the lamp and earns reward 1 on
    the next step; the frame shows the lamp. prev_action (n,) -> images (n, 1, size, size)."""
    images = np.zeros((len(prev_action), 1, size, size), np.uint8)
    images[prev_action == LAMP_ACTION, :, 4:12, 4:12] = 255
    return images


LAMP_ACTION = 2  # of 3 actions
