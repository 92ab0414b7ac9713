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
    def __init__(self, cfg: CommConfig, n_agents: int) -> None:
        if cfg.window < 1 or cfg.eval_every < 1:
            raise UserError("comm.window and comm.eval_every must be at least 1")
        if not 0 <= cfg.range_init <= cfg.range_max or cfg.range_step <= 0:
            raise UserError(
                "comm ranges need 0 <= comm.range_init <= comm.range_max and comm.range_step > 0"
            )
        self.cfg = cfg
        self.n = n_agents
        self.reset()

    def reset(self) -> None:
        cfg = self.cfg
        start = {"none": -np.inf, "all": np.inf, "fixed": cfg.fixed_range, "call": cfg.range_init}
        self.ranges = np.full(self.n, start[cfg.policy], np.float64)  # (A,) metres
        self._errors = np.full((cfg.window, self.n), np.nan)  # (K, A) ring buffer
        self._steps = 0

    def window_error(self) -> np.ndarray:
        """(A,) mean prediction error over the last K steps (NaN before any)."""
        seen = ~np.isnan(self._errors)
        total = np.where(seen, self._errors, 0.0).sum(axis=0)
        count = seen.sum(axis=0)
        return np.where(count > 0, total / np.maximum(count, 1), np.nan)

    def observe(self, errors: np.ndarray) -> np.ndarray:
        """Record one step's errors (A,), NaN where undefined; returns the ranges (A,)."""
        self._errors[self._steps % self.cfg.window] = errors
        self._steps += 1
        if self.cfg.policy == "call" and self._steps % self.cfg.eval_every == 0:
            cfg, err = self.cfg, self.window_error()
            wider = np.minimum(self.ranges + cfg.range_step, cfg.range_max)
            self.ranges = np.where(err > cfg.c, wider, self.ranges)
            if cfg.narrow_below is not None:
                narrower = np.maximum(self.ranges - cfg.range_step, cfg.range_init)
                self.ranges = np.where(err < cfg.narrow_below, narrower, self.ranges)
        return self.ranges
