"""Communication range policies: who each agent listens to.

``none`` hears no one, ``all`` everyone, ``fixed`` everyone within ``fixed_range``.
``call`` is the paper's prediction-accuracy-driven sharing: each agent keeps its
prediction error of the last K steps; every ``eval_every`` steps, an agent whose mean
error over that window exceeds c widens its range by ``range_step`` (5 m), up to
``range_max``. Beyond the paper (off unless ``narrow_below`` is set): an agent whose
error is below ``narrow_below`` narrows its range by ``range_step``, down to
``range_init``, to save bandwidth. The error's unit (and so c's) is that of the error
measure fed to ``observe`` (see ``callwm.comm.error``).
"""

from __future__ import annotations

import numpy as np

from callwm.config import CommConfig
from callwm.errors import UserError


class RangePolicy:
    """Ranges of agents by vehicle id: agents join and leave while the episode runs.

    Each agent keeps its own K-step error window and its own decision clock (every
    ``eval_every`` of its own steps); a new agent starts at the policy's initial range.
    """

    def __init__(self, cfg: CommConfig) -> None:
        if cfg.window < 1 or cfg.eval_every < 1:
            raise UserError("comm.window and comm.eval_every must be at least 1")
        if not 0 <= cfg.range_init <= cfg.range_max or cfg.range_step <= 0:
            raise UserError(
                "comm ranges need 0 <= comm.range_init <= comm.range_max and comm.range_step > 0"
            )
        self.cfg = cfg
        start = {"none": -np.inf, "all": np.inf, "fixed": cfg.fixed_range, "call": cfg.range_init}
        self.start = float(start[cfg.policy])
        # the farthest any agent can ever listen: who must keep a world-model state
        self.reach = cfg.range_max if cfg.policy == "call" else self.start
        self.reset()

    def reset(self) -> None:
        self._row: dict[int, int] = {}  # vehicle id -> row of the arrays below
        self._ranges = np.zeros(0)  # (n,) metres
        self._errors = np.zeros((self.cfg.window, 0))  # (K, n) ring buffers, NaN = none
        self._steps = np.zeros(0, np.int64)  # (n,) errors observed per agent

    def _rows(self, ids: np.ndarray) -> np.ndarray:
        new = [int(i) for i in ids.tolist() if int(i) not in self._row]
        for i in new:
            self._row[i] = len(self._row)
        if new:
            k = len(new)
            self._ranges = np.concatenate([self._ranges, np.full(k, self.start)])
            self._errors = np.concatenate([self._errors, np.full((self.cfg.window, k), np.nan)], 1)
            self._steps = np.concatenate([self._steps, np.zeros(k, np.int64)])
        return np.array([self._row[int(i)] for i in ids.tolist()], np.int64)

    def ranges(self, ids: np.ndarray) -> np.ndarray:
        """(A,) current range of each agent id in ``ids`` (A,)."""
        rows = self._rows(ids)
        return self._ranges[rows].copy()

    def window_error(self, ids: np.ndarray) -> np.ndarray:
        """(A,) mean prediction error over each agent's last K steps (NaN before any)."""
        rows = self._rows(ids)
        err = self._errors[:, rows]  # (K, A)
        seen = ~np.isnan(err)
        total = np.where(seen, err, 0.0).sum(axis=0)
        count = seen.sum(axis=0)
        return np.where(count > 0, total / np.maximum(count, 1), np.nan)

    def observe(self, ids: np.ndarray, errors: np.ndarray) -> np.ndarray:
        """Record one step's errors (A,) of agents ``ids`` (A,), NaN where undefined;
        returns their ranges (A,)."""
        cfg, rows = self.cfg, self._rows(ids)
        self._errors[self._steps[rows] % cfg.window, rows] = errors
        self._steps[rows] += 1
        if cfg.policy == "call":
            decide = self._steps[rows] % cfg.eval_every == 0  # (A,)
            due = rows[decide]
            err = self.window_error(np.asarray(ids)[decide])
            r = self._ranges[due]
            r = np.where(err > cfg.c, np.minimum(r + cfg.range_step, cfg.range_max), r)
            if cfg.narrow_below is not None:
                narrower = np.maximum(r - cfg.range_step, cfg.range_init)
                r = np.where(err < cfg.narrow_below, narrower, r)
            self._ranges[due] = r
        return self._ranges[rows].copy()
