"""``callwm evaluate RUN_DIR``: the paper's testing metrics and prediction accuracy.

Testing metrics (see ``callwm.marl.metrics``) come from ``eval.steps`` steps of the
trained policy (its mode, no exploration) on a held-out traffic seed.

Prediction accuracy is measured on ``eval.steps`` more steps of the same traffic seed in
which every agent keeps its lane and speed (``eval.prediction_drive: keep``, the default):
every setting of a seed then predicts the same trajectories, so their accuracies compare
pairwise, not through what each trained policy happens to do (a policy that crashes
early leaves fewer and different prediction windows). The world model still filters and
the range policy still adapts as under the policy. ``policy`` measures on the testing
rollout instead. Every agent's observation sequence (one per agent and episode) is
recorded; from each start (every ``PREDICTION_STRIDE`` steps) the world model filters
``eval.context`` frames, then imagines ``max(eval.horizons)`` steps ahead under the
actions the agent actually took.
The predicted vehicle occupancy (the ``seen`` and ``shared`` channels together) is
compared with the true occupancy of the full-observation BEV at the same step: IoU at
each horizon, pooled over all predictions (intersections summed over unions summed, so
that frames with no vehicle do not count as perfect), and the paper's pixel error (0-255
scale) at every step 1..K.
"""

from __future__ import annotations

import dataclasses
import io
from pathlib import Path
from typing import Any

import numpy as np
import torch

from callwm.bev.frame import CHANNEL_INDEX
from callwm.bev.observer import make_observer
from callwm.config import Config, load_run_config
from callwm.dreamer.trainer import Trainer
from callwm.errors import UserError
from callwm.io import atomic_write_bytes, atomic_write_json, atomic_write_text
from callwm.marl.checkpoints import load_ranges
from callwm.marl.metrics import MetricsRecorder, occupancy_overlap, pixel_error, pooled_iou
from callwm.marl.rollout import model_view
from callwm.marl.runtime import OCCUPANCY_CHANNELS, build_runtime, make_trainer
from callwm.progress import progress_bar
from callwm.report.tables import markdown_table
from callwm.sim.env import IDLE, vehicle_id

PREDICTION_STRIDE = 5  # steps between open-loop prediction starts
EVAL_SEED_OFFSET = 10_000  # evaluation traffic never repeats a training seed


@dataclasses.dataclass
class Sequence:
    images: list[np.ndarray] = dataclasses.field(default_factory=list)  # (C, H, W) uint8
    actions: list[int] = dataclasses.field(default_factory=list)  # action that led here
    truth: list[np.ndarray] = dataclasses.field(default_factory=list)  # (H, W) uint8


def load_trainer(run_dir: Path, cfg: Config) -> Trainer:
    model = run_dir / "model.pt"
    if not model.is_file():
        raise UserError(f"'{run_dir}' has no model.pt; train it to the end (or resume) first")
    trainer = make_trainer(cfg, seed=cfg.seed)
    trainer.load(model)
    return trainer


def _predict(trainer: Trainer, seqs: list[Sequence], context: int, k: int) -> dict[str, Any]:
    """Open-loop predictions from every start of every sequence long enough."""
    starts = [
        (s, t)
        for s, seq in enumerate(seqs)
        for t in range(context - 1, len(seq.images) - k, PREDICTION_STRIDE)
    ]
    if not starts:
        return {}
    inter, union, errors, example = 0, 0, [], None
    device = trainer.device
    for chunk in range(0, len(starts), 8):
        part = starts[chunk : chunk + 8]
        obs = np.stack(
            [np.stack(seqs[s].images[t - context + 1 : t + 1]) for s, t in part]
        )  # (B, Tc, C, H, W)
        prev = np.array([seqs[s].actions[t - context + 1 : t + 1] for s, t in part])
        first = np.zeros(prev.shape, bool)
        first[:, 0] = True
        future = np.array([seqs[s].actions[t + 1 : t + 1 + k] for s, t in part])  # (B, K)
        truth = np.stack([np.stack(seqs[s].truth[t + 1 : t + 1 + k]) for s, t in part])
        with torch.inference_mode():
            out = trainer.wm.open_loop(
                torch.as_tensor(obs, device=device),
                torch.as_tensor(prev, device=device),
                torch.as_tensor(first, device=device),
                torch.as_tensor(future, device=device),
            )
        image = out["image"].float().cpu().numpy()  # (B, K, C, H, W) probabilities
        occ = image[:, :, list(OCCUPANCY_CHANNELS)].max(axis=2)  # (B, K, H, W)
        i, u = occupancy_overlap(occ, truth / 255.0)  # (K,) pixel counts
        inter, union = inter + i, union + u
        errors.append(pixel_error(occ[:, :, None] * 255.0, truth[:, :, None]))  # (B, K)
        if example is None:
            example = {"context": obs[0], "predicted": image[0], "truth": truth[0]}
    return {
        "iou": pooled_iou(inter, union),  # (K,)
        "pixel_error": np.concatenate(errors),
        "example": example,
        "starts": len(starts),
    }


def _drive(
    cfg: Config,
    seed: int,
    trainer: Trainer,
    bar,
    what: str,
    on_policy: bool,
    recorder: MetricsRecorder | None = None,
    record: bool = False,
    ranges: dict[str, Any] | None = None,
) -> list[Sequence]:
    """``eval.steps`` steps on traffic ``seed``, by the policy's mode or with every agent
    keeping its lane; ``recorder`` gets the testing metrics, and with ``record`` each
    agent's observations, actions and full-observation truth are returned, one sequence
    per agent and episode. ``ranges``: the range policy's state to start from."""
    rt = build_runtime(cfg, seed=seed, trainer=trainer)
    rt.rollout.recorder = recorder
    if ranges is not None:  # start from the ranges training ended with; call adapts on
        rt.rollout.ranges.load_state_dict(ranges)
    seqs: list[Sequence] = []
    open_seqs: dict[str, Sequence] = {}  # agent name -> its sequence in this episode
    cache: dict[str, Any] = {"step": None}

    def truth_of(name: str) -> np.ndarray:
        state = rt.env.world_state
        if cache["step"] is None:
            truth_observer.reset(state)
        if cache["step"] != state.step:
            batch = truth_observer.observe(state)
            cache.update(step=state.step, views=batch)
        full = cache["views"][vehicle_id(name)][None]
        return model_view(full, cfg.model.image)[0, CHANNEL_INDEX["seen"]]

    def tap(names, imgs, actions, is_first):
        for name, img, act, first in zip(names, imgs, actions, is_first, strict=True):
            if first or name not in open_seqs:  # names repeat in the next episode
                open_seqs[name] = Sequence()
                seqs.append(open_seqs[name])
            seq = open_seqs[name]
            seq.images.append(img)
            seq.actions.append(int(act))
            seq.truth.append(truth_of(name))

    if record:
        truth_observer = make_observer(dataclasses.replace(cfg, setting="full"))
        rt.rollout.tap = tap
    fixed = None if on_policy else IDLE
    try:
        task = bar.add_task(what, total=cfg.eval.steps, status="")
        for _ in range(cfg.eval.steps):
            rt.rollout.step(explore=False, fixed=fixed)
            bar.advance(task)
        if recorder is not None:
            rt.rollout.close_open_episodes()
    finally:
        rt.close()
    return seqs


def measure(
    cfg: Config,
    trainer: Trainer,
    bar,
    prediction: bool = True,
    ranges: dict[str, Any] | None = None,
) -> tuple[dict[str, Any], dict[str, Any]]:
    """The testing metrics of ``trainer``'s policy on the held-out traffic seed and (with
    ``prediction``) its prediction accuracy, the range policy starting from ``ranges``;
    returns (metrics, the raw prediction record)."""
    ecfg = cfg.eval
    seed = cfg.seed + EVAL_SEED_OFFSET
    recorder = MetricsRecorder()
    on_policy = ecfg.prediction_drive == "policy"
    seqs = _drive(
        cfg, seed, trainer, bar, "evaluate", on_policy=True, recorder=recorder,
        record=prediction and on_policy, ranges=ranges,
    )  # fmt: skip
    if prediction and not on_policy:
        seqs = _drive(
            cfg, seed, trainer, bar, "predict (keep lane)", on_policy=False, record=True,
            ranges=ranges,
        )  # fmt: skip
    metrics: dict[str, Any] = {
        "setting": cfg.setting,
        "map": cfg.sim.map,
        "eval_seed": seed,
        "steps": ecfg.steps,
        **recorder.summary().as_dict(),
    }
    pred: dict[str, Any] = {}
    if prediction:
        pred = _predict(trainer, seqs, ecfg.context, max(ecfg.horizons))
        metrics["prediction_drive"] = ecfg.prediction_drive
        metrics["prediction_starts"] = pred.get("starts", 0)
        if pred:
            for h in ecfg.horizons:
                metrics[f"iou@{h}"] = float(pred["iou"][h - 1])
            metrics["pixel_error_curve"] = pred["pixel_error"].mean(axis=0).tolist()
    return metrics, pred


def idle_metrics(cfg: Config, trainer: Trainer, bar) -> dict[str, float]:
    """The testing metrics of every agent keeping its lane and speed (the idle action) on
    the held-out traffic seed: the level a learned policy has to beat."""
    recorder = MetricsRecorder()
    seed = cfg.seed + EVAL_SEED_OFFSET
    _drive(cfg, seed, trainer, bar, "idle reference", on_policy=False, recorder=recorder)
    return recorder.summary().as_dict()


def evaluate(run_dir: str | Path, map_name: str | None = None) -> Path:
    """Evaluate a trained run; returns the directory holding metrics.json and metrics.md."""
    run_dir = Path(run_dir)
    cfg = load_run_config(run_dir)
    if map_name is not None:
        cfg = dataclasses.replace(cfg, sim=dataclasses.replace(cfg.sim, map=map_name))
    out_dir = run_dir if map_name is None else run_dir / f"eval-{Path(map_name).stem}"
    trainer = load_trainer(run_dir, cfg)
    with progress_bar() as bar:
        measured, pred = measure(cfg, trainer, bar, ranges=load_ranges(run_dir))
    metrics: dict[str, Any] = {"run": str(run_dir), **measured}
    if pred:
        atomic_write_bytes(out_dir / "prediction_example.npz", _npz(pred["example"]))
    atomic_write_json(out_dir / "metrics.json", metrics)
    atomic_write_text(out_dir / "metrics.md", metrics_markdown(metrics, cfg.eval.horizons))
    return out_dir


def _npz(arrays: dict[str, np.ndarray]) -> bytes:
    buf = io.BytesIO()
    np.savez_compressed(buf, **arrays)
    return buf.getvalue()


def metrics_markdown(m: dict[str, Any], horizons) -> str:
    rows = [
        ["success rate (% waypoints reached)", m["success_rate"]],
        ["collision rate (% agent-steps)", m["collision_rate"]],
        ["average TTC (s)", m["avg_ttc"]],
        ["average return", m["avg_return"]],
        ["bandwidth (MB per 0.1 s)", m["bandwidth_mb"]],
        ["agent-steps", m["agent_steps"]],
        ["agent episodes", m["episodes"]],
    ]
    for h in horizons:
        if f"iou@{h}" in m:
            rows.append([f"prediction IoU at {h} steps", m[f"iou@{h}"]])
    drive = {"keep": "keep-lane drive", "policy": "the policy's drive"}[m["prediction_drive"]]
    rows.append([f"prediction windows (on the {drive})", m["prediction_starts"]])
    head = f"# Evaluation of {m['run']}\n\nsetting `{m['setting']}`, map `{m['map']}`, "
    head += f"{m['steps']} steps, traffic seed {m['eval_seed']}\n\n"
    return head + markdown_table(["metric", "value"], rows)
