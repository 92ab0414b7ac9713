"""The paper's testing metrics, defined once on plain arrays.

All rates are percentages. Inputs are per agent-step records gathered over a fixed number
of evaluation steps (agents that join and leave contribute the steps they were present).

- success rate: waypoints reached / waypoints planned, over every agent episode (%). An
  episode cut by the time limit or by the end of the evaluation counts the waypoints due
  by then: those reached or missed, or those a car at ``sim.reward.target_speed`` would
  have passed since the agent joined, if more (``Fleet.due_waypoints``). Without that, a
  400-step evaluation would charge a perfect driver for the routes it had no time to
  finish (a scripted driver scored 80 % on the planned count, 86 % on the due count).
- collision rate: agent-steps that ended in a collision / agent-steps (%).
- average TTC: mean time-to-collision over agent-steps (s; the simulator caps TTC, so
  steps with nothing ahead count at the cap).
- average TTC while closing: the same mean over only the agent-steps in which some
  vehicle in the agent's path closes in on it (``closing``); undefined (None) when none did.
- average return: mean undiscounted return per agent episode.

Agent episodes still running when the evaluation ends count too, with the return and
the waypoints reached so far.
- bandwidth: mean bytes sent per 0.1 s step over the whole scene, in MB (1e6 bytes);
  where messages of several kinds go on the air (``hetero``: latents within a model
  group, BEVs across groups), the same by kind (``bandwidth_by_kind``).
- action share and entropy: the share (%) of agent-steps that took the most frequent
  action, and the entropy (nats) of the evaluated actions' frequencies. A policy whose
  share is over ``COLLAPSE_SHARE`` or whose entropy is under ``COLLAPSE_ENTROPY`` nats
  evaluates as one action (``collapsed``): most likely keeping its lane, whatever it sees.

Each agent episode is also kept as a record (``episode_records``: waypoints reached and
planned, return, agent-steps, whether it ended in a collision), so that intervals can be
drawn over episodes (``callwm.report.intervals``).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

import numpy as np

COLLAPSE_SHARE = 90.0  # %: a policy taking one action more often than this has collapsed
COLLAPSE_ENTROPY = 0.3  # nats: or one whose evaluated actions are less spread than this


@dataclass
class TestingMetrics:
    success_rate: float
    collision_rate: float
    avg_ttc: float
    avg_ttc_closing: float | None
    avg_return: float
    bandwidth_mb: float
    agent_steps: int
    episodes: int
    action_share: float | None = None  # % of agent-steps taking the most frequent action
    action_entropy: float | None = None  # nats, of the evaluated actions' frequencies
    collapsed: bool = False  # the policy evaluates as one action (see the module doc)
    bandwidth_by_kind: dict[str, float] | None = None  # MB per 0.1 s by message kind

    def as_dict(self) -> dict[str, float]:
        return asdict(self)


@dataclass
class MetricsRecorder:
    """Collects agent-step and agent-episode records during an evaluation."""

    ttc: list[np.ndarray] = field(default_factory=list)  # per step: (A,) seconds
    closing: list[np.ndarray] = field(default_factory=list)  # per step: (A,) bool
    collided: list[np.ndarray] = field(default_factory=list)  # per step: (A,) bool
    step_bytes: list[float] = field(default_factory=list)  # per step: scene bytes sent
    actions: list[np.ndarray] = field(default_factory=list)  # per step: (A,) actions taken
    returns: list[float] = field(default_factory=list)  # per finished agent episode
    reached: list[int] = field(default_factory=list)  # waypoints reached, per episode
    planned: list[int] = field(default_factory=list)  # waypoints planned, per episode
    episode_steps: list[int] = field(default_factory=list)  # agent-steps, per episode
    episode_hit: list[bool] = field(default_factory=list)  # ended in a collision, per episode
    kind_bytes: dict[str, list[float]] = field(default_factory=dict)  # per step, by kind

    def add_step(
        self,
        ttc: np.ndarray,
        closing: np.ndarray,
        collided: np.ndarray,
        sent_bytes: float,
        actions: np.ndarray | None = None,
    ) -> None:
        self.ttc.append(np.asarray(ttc, dtype=np.float64).reshape(-1))
        self.closing.append(np.asarray(closing, dtype=bool).reshape(-1))
        self.collided.append(np.asarray(collided, dtype=bool).reshape(-1))
        self.step_bytes.append(float(sent_bytes))
        if actions is not None:
            self.actions.append(np.asarray(actions, dtype=np.int64).reshape(-1))

    def add_kind_bytes(self, kinds: dict[str, float]) -> None:
        """One step's bytes by message kind (where there are several)."""
        for kind, sent in kinds.items():
            self.kind_bytes.setdefault(kind, []).append(float(sent))

    def add_episode(
        self, ret: float, reached: int, planned: int, steps: int = 0, collided: bool = False
    ) -> None:
        if planned <= 0 or not 0 <= reached <= planned:
            raise ValueError(f"waypoints reached {reached} of {planned} is impossible")
        self.returns.append(float(ret))
        self.reached.append(int(reached))
        self.planned.append(int(planned))
        self.episode_steps.append(int(steps))
        self.episode_hit.append(bool(collided))

    def episode_records(self) -> dict[str, list]:
        """Every agent episode, as parallel lists (``metrics.json``'s ``per_episode``)."""
        return {
            "reached": list(self.reached),
            "planned": list(self.planned),
            "returns": list(self.returns),
            "steps": list(self.episode_steps),
            "collided": list(self.episode_hit),
        }

    def summary(self) -> TestingMetrics:
        ttc = np.concatenate(self.ttc) if self.ttc else np.zeros(0)
        closing = np.concatenate(self.closing) if self.closing else np.zeros(0, bool)
        hit = np.concatenate(self.collided) if self.collided else np.zeros(0, bool)
        steps = int(hit.size)
        share, entropy = action_spread(np.concatenate(self.actions) if self.actions else [])
        return TestingMetrics(
            success_rate=100.0 * sum(self.reached) / sum(self.planned) if self.planned else 0.0,
            collision_rate=100.0 * float(hit.mean()) if steps else 0.0,
            avg_ttc=float(ttc.mean()) if ttc.size else 0.0,
            avg_ttc_closing=closing_ttc(ttc, closing),
            avg_return=float(np.mean(self.returns)) if self.returns else 0.0,
            bandwidth_mb=float(np.mean(self.step_bytes)) / 1e6 if self.step_bytes else 0.0,
            agent_steps=steps,
            episodes=len(self.returns),
            action_share=share,
            action_entropy=entropy,
            collapsed=share is not None and is_collapsed(share, entropy),
            bandwidth_by_kind={k: float(np.mean(v)) / 1e6 for k, v in self.kind_bytes.items()}
            or None,
        )


def action_spread(actions) -> tuple[float | None, float | None]:
    """(share %, entropy in nats) of the actions taken: the share of the most frequent
    one and the entropy of their frequencies; (None, None) without any action."""
    actions = np.asarray(actions, np.int64).reshape(-1)
    if not actions.size:
        return None, None
    p = np.bincount(actions) / actions.size
    p = p[p > 0]
    return 100.0 * float(p.max()), float(-(p * np.log(p)).sum())


def is_collapsed(share: float, entropy: float) -> bool:
    """A policy evaluates as one action: its most frequent action over ``COLLAPSE_SHARE``
    % of the agent-steps, or its actions' entropy under ``COLLAPSE_ENTROPY`` nats."""
    return share > COLLAPSE_SHARE or entropy < COLLAPSE_ENTROPY


def occupancy_overlap(
    pred: np.ndarray, true: np.ndarray, threshold: float = 0.5
) -> tuple[np.ndarray, np.ndarray]:
    """Occupied pixels predicted AND true, and predicted OR true, summed over images.

    pred, true: (B, K, H, W) in [0, 1], binarised at ``threshold``. Returns the
    intersection and union counts per horizon, (K,) each.
    """
    p = np.asarray(pred) >= threshold
    t = np.asarray(true) >= threshold
    return np.logical_and(p, t).sum(axis=(0, 2, 3)), np.logical_or(p, t).sum(axis=(0, 2, 3))


def pooled_iou(inter: np.ndarray, union: np.ndarray) -> np.ndarray:
    """IoU pooled over all predictions: sum of intersections / sum of unions.

    Pooling (rather than averaging per image) keeps images with no vehicle at all from
    counting as perfect predictions. With nothing occupied anywhere the IoU is 1.
    """
    inter, union = np.asarray(inter, np.float64), np.asarray(union, np.float64)
    return np.where(union > 0, inter / np.maximum(union, 1), 1.0)


def pixel_error(pred: np.ndarray, true: np.ndarray) -> np.ndarray:
    """The paper's BEV prediction error: mean absolute pixel difference, 0-255 scale.

    E = 1/(H W) * sum_ij |P(i,j) - G(i,j)| (appendix "Illustrations of Prediction Error"),
    averaged over channels too. pred, true: (..., C, H, W) uint8 or [0, 255] floats.
    Returns (...,).
    """
    diff = np.abs(np.asarray(pred, dtype=np.float64) - np.asarray(true, dtype=np.float64))
    return diff.mean(axis=(-3, -2, -1))


def closing_ttc(ttc: np.ndarray, closing: np.ndarray) -> float | None:
    """Mean TTC over the agent-steps in which some vehicle closes in (``closing``).

    ttc, closing: (N,) per agent-step. Steps with nobody closing in, which the simulator
    counts at the TTC cap, are left out; a closing vehicle further away than the cap
    still counts at the cap. None when no vehicle closed in at all.
    """
    ttc, closing = np.asarray(ttc, np.float64), np.asarray(closing, bool)
    return float(ttc[closing].mean()) if closing.any() else None


def latent_accuracy(predicted: np.ndarray, posterior: np.ndarray) -> np.ndarray:
    """Percentage of latents whose predicted class equals the posterior's.

    predicted, posterior: (..., S) class indices of the S categorical latents (the
    open-loop prior's mode and the mode of the posterior filtered on the real frames).
    Returns (...,) percentages.
    """
    return 100.0 * (np.asarray(predicted) == np.asarray(posterior)).mean(axis=-1)


AP_BINS = 1000  # probability bins of the occupancy score counts (width 0.001)


def score_counts(prob: np.ndarray, true: np.ndarray, bins: int = AP_BINS) -> np.ndarray:
    """Pixels by predicted probability bin, vacant and occupied, per horizon.

    prob, true: (B, K, H, W) in [0, 1], the truth binarised at 0.5. Returns (K, 2, bins)
    counts: ``[:, 0]`` the vacant pixels, ``[:, 1]`` the occupied ones, bin ``i`` holding
    the probabilities in [i / bins, (i + 1) / bins). Counts add over batches, so the
    average precision of all predictions needs no pixel kept.
    """
    prob = np.asarray(prob, np.float64)
    k = prob.shape[1]
    score = np.clip((prob * bins).astype(np.int64), 0, bins - 1)
    occupied = (np.asarray(true) >= 0.5).astype(np.int64)
    horizon = np.arange(k).reshape(1, k, 1, 1)
    index = ((horizon * 2 + occupied) * bins + score).reshape(-1)
    return np.bincount(index, minlength=k * 2 * bins).reshape(k, 2, bins)


def average_precision(counts: np.ndarray) -> np.ndarray:
    """Average precision of scores from their counts (``score_counts``), per horizon.

    Thresholds run down the bins; AP = sum over thresholds of precision times the gain in
    recall, i.e. the area under the precision-recall curve without interpolation. Pixels
    in one bin are tied. A constant score gives the base rate (the share of occupied
    pixels), a score that ranks every occupied pixel above every vacant one gives 1.
    counts (..., 2, bins) -> (...,); NaN where nothing is occupied.
    """
    counts = np.asarray(counts, np.float64)
    neg, pos = counts[..., 0, ::-1], counts[..., 1, ::-1]  # highest scores first
    tp, fp = np.cumsum(pos, -1), np.cumsum(neg, -1)
    precision = np.divide(tp, tp + fp, out=np.zeros_like(tp), where=tp + fp > 0)
    total = pos.sum(-1)
    with np.errstate(invalid="ignore", divide="ignore"):
        return (pos * precision).sum(-1) / np.where(total > 0, total, np.nan)


class OccupancyScore:
    """IoU and average precision of occupancy predictions, pooled over every batch added
    (``occupancy_overlap``, ``score_counts``): one per predictor scored."""

    def __init__(self) -> None:
        self.inter, self.union, self.counts = 0, 0, 0

    def add(self, prob: np.ndarray, true: np.ndarray) -> None:
        """prob, true (B, K, H, W) in [0, 1]."""
        i, u = occupancy_overlap(prob, true)
        self.inter, self.union = self.inter + i, self.union + u
        self.counts = self.counts + score_counts(prob, true)

    def iou(self) -> np.ndarray:
        return pooled_iou(self.inter, self.union)  # (K,)

    def average_precision(self) -> np.ndarray:
        return average_precision(self.counts)  # (K,)
