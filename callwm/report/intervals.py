"""95 % intervals over seeds and episodes, for the tables of ``compare``, ``sweep`` and
``bench information``.

A run's testing metrics are statistics of its agent episodes (``metrics.json``'s
``per_episode``, ``callwm.marl.metrics``): success is waypoints reached over waypoints
planned, collisions are episodes ended in a collision over agent-steps, return is the
mean episode return. The interval is a two-level percentile bootstrap: draw the seeds
with replacement, then each drawn seed's episodes with replacement, and take the mean
over the drawn seeds of each one's statistic. With one seed only the episodes are drawn.
A metric without episode records (TTC, bandwidth, prediction accuracy) is drawn over
seeds alone, so one seed gives its value without an interval.

A difference between two settings is paired by seed (the evaluation traffic seed both
runs drove): the seeds are drawn together, the episodes of each run apart, and the mean
over seeds of the per-seed differences is the statistic.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

LEVEL = 95.0  # %
RESAMPLES = 2000
SEED = 0  # the bootstrap's own draws: a report repeats exactly from the same runs

# metric -> its episode records' ratio: numerator, denominator (None: one per episode), scale
EPISODE_RATIOS: dict[str, tuple[str, str | None, float]] = {
    "success_rate": ("reached", "planned", 100.0),
    "collision_rate": ("collided", "steps", 100.0),
    "avg_return": ("returns", None, 1.0),
}


@dataclass(frozen=True)
class Interval:
    mean: float
    low: float
    high: float

    def cell(self, digits: int = 3) -> str:
        """ "mean [low, high]", or the mean alone where nothing was drawn (one value)."""
        if self.low == self.high == self.mean:
            return f"{self.mean:.{digits}f}"
        return f"{self.mean:.{digits}f} [{self.low:.{digits}f}, {self.high:.{digits}f}]"

    def excludes(self, value: float = 0.0) -> bool:
        return not self.low <= value <= self.high

    def overlaps(self, other: Interval) -> bool:
        return self.low <= other.high and other.low <= self.high

    def as_dict(self) -> dict[str, float]:
        return {"mean": self.mean, "low": self.low, "high": self.high}


def cell(iv: Interval | None, digits: int = 3) -> str:
    """A table cell: the interval's ``cell``, "-" for none."""
    return "-" if iv is None else iv.cell(digits)


def _bounds(draws: np.ndarray, mean: float) -> Interval:
    tail = (100.0 - LEVEL) / 2
    low, high = np.percentile(draws, [tail, 100.0 - tail])
    return Interval(float(mean), float(min(low, mean)), float(max(high, mean)))


def _ratio_draws(records: dict[str, Sequence], key: str, shape: tuple[int, ...], rng) -> np.ndarray:
    """The statistic ``key`` of one run's episodes drawn with replacement, ``shape`` times."""
    num_key, den_key, scale = EPISODE_RATIOS[key]
    num = np.asarray(records[num_key], np.float64)
    den = np.ones_like(num) if den_key is None else np.asarray(records[den_key], np.float64)
    at = rng.integers(len(num), size=(*shape, len(num)))
    return scale * num[at].sum(-1) / np.maximum(den[at].sum(-1), 1e-12)


def _ratio(records: dict[str, Sequence], key: str) -> float:
    num_key, den_key, scale = EPISODE_RATIOS[key]
    num = np.asarray(records[num_key], np.float64)
    den = np.ones_like(num) if den_key is None else np.asarray(records[den_key], np.float64)
    return float(scale * num.sum() / max(den.sum(), 1e-12))


def episode_interval(
    groups: Sequence[dict[str, Sequence]],
    key: str,
    minus: Sequence[dict[str, Sequence]] | None = None,
) -> Interval:
    """The interval of ``key`` (of ``EPISODE_RATIOS``) over ``groups``, one record dict
    per seed (``MetricsRecorder.episode_records``), each with at least one episode; with
    ``minus`` (the same seeds, in the same order), of the difference, paired by seed."""
    for side in (groups, minus or groups):
        if not side or any(not g[EPISODE_RATIOS[key][0]] for g in side):
            raise ValueError(f"every seed needs at least one episode to draw {key} from")
    if minus is not None and len(minus) != len(groups):
        raise ValueError("a paired difference needs the same seeds on both sides")
    rng = np.random.default_rng(SEED)
    n = len(groups)
    point = [_ratio(g, key) for g in groups]
    if minus is not None:
        point = [p - _ratio(g, key) for p, g in zip(point, minus, strict=True)]
    seeds = rng.integers(n, size=(RESAMPLES, n))
    draws = np.zeros((RESAMPLES, n))
    for s in range(n):  # every slot that drew seed s gets its own episode draw
        stat = _ratio_draws(groups[s], key, (RESAMPLES, n), rng)
        if minus is not None:
            stat = stat - _ratio_draws(minus[s], key, (RESAMPLES, n), rng)
        draws = np.where(seeds == s, stat, draws)
    return _bounds(draws.mean(axis=1), float(np.mean(point)))


def seed_interval(values: Sequence[float | None]) -> Interval | None:
    """The mean of the values that are not None, drawn over them; None when none is."""
    kept = np.array([v for v in values if v is not None], np.float64)
    if not kept.size:
        return None
    if kept.size == 1:
        return Interval(float(kept[0]), float(kept[0]), float(kept[0]))
    rng = np.random.default_rng(SEED)
    draws = kept[rng.integers(kept.size, size=(RESAMPLES, kept.size))].mean(axis=1)
    return _bounds(draws, float(kept.mean()))


def _records(runs: Sequence[dict[str, Any]], key: str) -> list[dict[str, Sequence]] | None:
    """The runs' episode records, when ``key`` is drawn over episodes and every run has
    some; None otherwise (then the runs' values are drawn over seeds)."""
    if key not in EPISODE_RATIOS:
        return None
    recs = [m.get("per_episode") for m in runs]
    if not recs or any(r is None or not r.get("planned") for r in recs):
        return None
    return recs


def run_interval(runs: Sequence[dict[str, Any]], key: str) -> Interval | None:
    """The interval of ``key`` over the runs' ``metrics.json`` dicts (one per seed): over
    seeds and episodes where they keep episode records, over seeds otherwise."""
    recs = _records(runs, key)
    if recs is not None:
        return episode_interval(recs, key)
    return seed_interval([m.get(key) for m in runs])


def paired_difference(
    a: Sequence[dict[str, Any]], b: Sequence[dict[str, Any]], key: str
) -> tuple[Interval, list[int]] | None:
    """a minus b on ``key`` over the evaluation seeds both have (``eval_seed`` of their
    ``metrics.json``), paired by seed; with the seeds. None without a common seed."""
    by_a = {m["eval_seed"]: m for m in a if m.get(key) is not None}
    by_b = {m["eval_seed"]: m for m in b if m.get(key) is not None}
    seeds = sorted(set(by_a) & set(by_b))
    if not seeds:
        return None
    ra, rb = _records([by_a[s] for s in seeds], key), _records([by_b[s] for s in seeds], key)
    if ra is not None and rb is not None:
        return episode_interval(ra, key, minus=rb), seeds
    return seed_interval([by_a[s][key] - by_b[s][key] for s in seeds]), seeds
