"""TensorBoard-style exponential moving average, as the paper's learning curves use."""

from __future__ import annotations

import numpy as np


def ema(values: np.ndarray, weight: float = 0.72) -> np.ndarray:
    """Debiased EMA: s_t = w s_{t-1} + (1 - w) x_t, divided by 1 - w^(t+1).

    The debiasing keeps the first points from being pulled towards zero (TensorBoard's
    smoothing slider does the same). NaNs are skipped and carried as NaN.
    """
    if not 0.0 <= weight < 1.0:
        raise ValueError(f"smoothing weight must be in [0, 1), got {weight}")
    x = np.asarray(values, dtype=np.float64)
    out = np.full_like(x, np.nan)
    acc, n = 0.0, 0
    for i, v in enumerate(x):
        if np.isnan(v):
            continue
        acc = weight * acc + (1.0 - weight) * v
        n += 1
        out[i] = acc / (1.0 - weight**n)
    return out
