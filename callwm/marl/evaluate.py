"""``callwm evaluate RUN_DIR``: the paper's testing metrics and prediction accuracy.

Testing metrics (see ``callwm.marl.metrics``) come from ``eval.steps`` steps of the
trained policy (its mode, no exploration) on a held-out traffic seed.

Prediction accuracy is measured on ``eval.prediction_steps`` (default ``eval.steps``)
more steps of the same traffic seed in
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
that frames with no vehicle do not count as perfect), the average precision of the
predicted probabilities, pooled the same way, and the paper's pixel error (0-255 scale)
at every step 1..K. The latent accuracy at each horizon is the percentage of the 32
latents whose open-loop prediction (the prior's mode) equals the mode of the posterior
filtered over the real frames up to that step (``WorldModel.filter_frames``), which also
gives the one-step-ahead predictions: the paper's single-step pixel error over the whole
BEV, beside the accumulated (open-loop) one, both against the agent's own frames.
"""

from __future__ import annotations

import dataclasses
import functools
import io
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import torch

from callwm.bev.frame import CHANNEL_INDEX, OCCUPANCY_CHANNELS, BevFrame
from callwm.bev.observer import make_observer
from callwm.config import Config, load_run_config
from callwm.dreamer.protocol import AgentProtocol
from callwm.errors import UserError
from callwm.io import atomic_write_bytes, atomic_write_json, atomic_write_text
from callwm.layout import RunDir, of_group
from callwm.marl.checkpoints import load_ranges, load_trainer
from callwm.marl.groups import group_of_slot
from callwm.marl.metering import BYTES_PREFIX
from callwm.marl.metrics import (
    MetricsRecorder,
    OccupancyScore,
    latent_accuracy,
    pixel_error,
)
from callwm.marl.persistence import ego_compensated, held
from callwm.marl.rollout import Episode, Rollout, Transitions, model_view
from callwm.marl.runtime import Agents, Runtime, as_agents, build_runtime, make_trainers
from callwm.progress import progress_bar
from callwm.sim.dynamics import IDLE
from callwm.sim.env import vehicle_id
from callwm.tables import markdown_table

PREDICTION_STRIDE = 5  # steps between open-loop prediction starts
EVAL_SEED_OFFSET = 10_000  # evaluation traffic never repeats a training seed
# the pixel-error curves (0-255, at every step 1..K) of metrics.json: vehicle occupancy
# against the full observation's, and the whole BEV open-loop and one step ahead
PREDICTION_CURVES = ("pixel_error_curve", "pixel_error_accumulated", "pixel_error_single_step")
# the persistence baselines scored beside the model (``callwm.marl.persistence``), by the
# prefix of their metrics: the last observed frame held, and held with the ego's motion
FLOORS = ("hold_", "hold_ego_")


@dataclasses.dataclass
class Sequence:
    images: list[np.ndarray] = dataclasses.field(default_factory=list)  # (C, H, W) uint8
    actions: list[int] = dataclasses.field(default_factory=list)  # action that led here
    truth: list[np.ndarray] = dataclasses.field(default_factory=list)  # (H, W) uint8
    poses: list[np.ndarray] = dataclasses.field(default_factory=list)  # (3,) x, y, yaw
    group: int = 0  # the agent's group (``callwm.marl.groups``): whose model predicts it


def trained_agents(run_dir: Path, cfg: Config) -> tuple[AgentProtocol, ...]:
    """The policy a run ended with (``model.pt``; each group's copy of it), in the agents
    its config builds, one per group."""
    trainers = make_trainers(cfg, seed=cfg.seed)
    for i, trainer in enumerate(trainers):
        model = of_group(RunDir(run_dir).model, i)
        if not model.is_file():
            raise UserError(
                f"'{run_dir}' has no {model.name}; train it to the end (or resume) first"
            )
        load_trainer(trainer, model)
    return trainers


def evaluation_runtime(run_dir: Path) -> tuple[Config, Runtime]:
    """A trained run's config and its policy in the evaluation traffic, starting from the
    ranges training ended with as ``evaluate`` does, for measurements that drive it step by
    step (``scripts/measure``)."""
    cfg = load_run_config(run_dir)
    trainers = trained_agents(run_dir, cfg)
    return cfg, _runtime(cfg, cfg.seed + EVAL_SEED_OFFSET, trainers, load_ranges(run_dir))


def _runtime(cfg: Config, seed: int, trainer: Agents, ranges: dict[str, Any] | None) -> Runtime:
    """The policy in traffic ``seed``, its range policy starting from ``ranges`` (the state
    training ended with; None: from ``comm.range_init``)."""
    rt = build_runtime(cfg, seed=seed, trainer=trainer)
    if ranges is not None:  # start from the ranges training ended with; call adapts on
        rt.rollout.ranges.load_state_dict(ranges)
    return rt


def _by_group(
    trainers: tuple[AgentProtocol, ...], seqs: list[Sequence], starts: list[tuple[int, int]]
) -> Iterator[tuple[AgentProtocol, list[tuple[int, int]]]]:
    """The prediction ``starts`` (sequence, step) up to 8 at a time, each part with the
    agent of its sequences' group."""
    for g, trainer in enumerate(trainers):
        mine = [(s, t) for s, t in starts if seqs[s].group == g]
        for i in range(0, len(mine), 8):
            yield trainer, mine[i : i + 8]


def _predict(
    trainers: tuple[AgentProtocol, ...],
    seqs: list[Sequence],
    context: int,
    k: int,
    frame: BevFrame,
) -> dict[str, Any]:
    """Open-loop and one-step predictions from every start of every sequence long enough,
    each by its agent's group's world model (``trainers``, one per group), and the
    persistence baselines' from the same starts (``frame``: the images' geometry)."""
    starts = [
        (s, t)
        for s, seq in enumerate(seqs)
        for t in range(context - 1, len(seq.images) - k, PREDICTION_STRIDE)
    ]
    if not starts:
        return {}
    example = None
    scores = {prefix: OccupancyScore() for prefix in ("", *FLOORS)}  # the model's: ""
    errors: dict[str, list[np.ndarray]] = {key: [] for key in PREDICTION_CURVES}
    accuracy, held_accuracy = [], []
    for trainer, part in _by_group(trainers, seqs, starts):
        frames = np.stack(
            [np.stack(seqs[s].images[t - context + 1 : t + 1 + k]) for s, t in part]
        )  # (B, Tc + K, C, H, W): the context, then the real frames predicted
        prev = np.array([seqs[s].actions[t - context + 1 : t + 1 + k] for s, t in part])
        first = np.zeros(prev.shape, bool)
        first[:, 0] = True
        truth = np.stack([np.stack(seqs[s].truth[t + 1 : t + 1 + k]) for s, t in part])
        occupied = truth / 255.0  # (B, K, H, W) the full observation's vehicles
        tensor = functools.partial(torch.as_tensor, device=trainer.device)
        with torch.inference_mode():
            out = trainer.wm.open_loop(
                tensor(frames[:, :context]),
                tensor(prev[:, :context]),
                tensor(first[:, :context]),
                tensor(prev[:, context:]),  # the actions into the predicted frames
            )
            real = trainer.wm.filter_frames(tensor(frames), tensor(prev), tensor(first))
        image = out["image"].float().cpu().numpy()  # (B, K, C, H, W) probabilities
        occ = image[:, :, list(OCCUPANCY_CHANNELS)].max(axis=2)  # (B, K, H, W)
        scores[""].add(occ, occupied)
        last = frames[:, context - 1, list(OCCUPANCY_CHANNELS)].max(axis=1) / 255.0  # (B, H, W)
        start = np.stack([seqs[s].poses[t] for s, t in part])  # (B, 3)
        ahead = np.stack([np.stack(seqs[s].poses[t + 1 : t + 1 + k]) for s, t in part])
        scores["hold_"].add(held(last, k), occupied)
        scores["hold_ego_"].add(ego_compensated(last, start, ahead, frame), occupied)
        # (B, K) each; the whole BEV is scored against the agent's own frames
        errors["pixel_error_curve"].append(pixel_error(occ[:, :, None] * 255.0, truth[:, :, None]))
        future = frames[:, context:]
        errors["pixel_error_accumulated"].append(pixel_error(image * 255.0, future))
        one_step = real["one_step"][:, context:].float().cpu().numpy()
        errors["pixel_error_single_step"].append(pixel_error(one_step * 255.0, future))
        posterior = real["z"][:, context:].cpu().numpy()
        accuracy.append(latent_accuracy(out["z"].cpu().numpy(), posterior))  # (B, K)
        context_z = real["z"][:, context - 1 : context].cpu().numpy()  # (B, 1, S) held
        held_accuracy.append(latent_accuracy(context_z, posterior))
        if example is None:
            example = {"context": frames[0, :context], "predicted": image[0], "truth": truth[0]}
    return {
        **{f"{prefix}iou": score.iou() for prefix, score in scores.items()},  # (K,) each
        **{f"{prefix}occupancy_ap": score.average_precision() for prefix, score in scores.items()},
        "latent_accuracy": np.concatenate(accuracy),  # (N, K) percent
        "hold_latent_accuracy": np.concatenate(held_accuracy),  # (N, K) percent
        **{key: np.concatenate(e) for key, e in errors.items()},  # (N, K) each
        "example": example,
        "starts": len(starts),
    }


def _drive(
    cfg: Config,
    seed: int,
    trainer: Agents,
    bar,
    what: str,
    on_policy: bool,
    recorder: MetricsRecorder | None = None,
    record: bool = False,
    ranges: dict[str, Any] | None = None,
    steps: int | None = None,
) -> list[Sequence]:
    """``steps`` (default ``eval.steps``) steps on traffic ``seed``, by the policy's mode
    or with every agent keeping its lane; ``recorder`` gets the testing metrics, and with
    ``record`` each agent's observations, actions and full-observation truth are returned,
    one sequence per agent and episode. ``ranges``: the range policy's state to start from."""
    rt = _runtime(cfg, seed, trainer, ranges)
    if recorder is not None:
        _record_metrics(rt.rollout, recorder)
    seqs: list[Sequence] = []
    open_seqs: dict[str, Sequence] = {}  # agent name -> its sequence in this episode
    cache: dict[str, Any] = {"step": None}

    def truth_of(name: str) -> tuple[np.ndarray, np.ndarray]:
        """The agent's full-observation occupancy (H, W) and its pose (3,) this step."""
        state = rt.env.world_state
        if cache["step"] is None:
            truth_observer.reset(state)
        if cache["step"] != state.step:
            batch = truth_observer.observe(state)
            rows = {int(v): r for r, v in enumerate(state.ids)}
            cache.update(step=state.step, views=batch, rows=rows)
        vid = vehicle_id(name)
        full = cache["views"][vid][None]
        row = cache["rows"][vid]
        pose = np.array([*state.pos[row], state.yaw[row]])
        return model_view(full, cfg.model.image)[0, CHANNEL_INDEX["seen"]], pose

    def tap(batch: Transitions) -> None:
        groups = slot_group[batch.slots]
        rows = zip(batch.names, batch.image, batch.action, batch.is_first, groups, strict=True)
        for name, img, act, first, group in rows:
            if first or name not in open_seqs:  # names repeat in the next episode
                open_seqs[name] = Sequence(group=int(group))
                seqs.append(open_seqs[name])
            seq = open_seqs[name]
            seq.images.append(img)
            seq.actions.append(int(act))
            truth, pose = truth_of(name)
            seq.truth.append(truth)
            seq.poses.append(pose)

    if record:
        truth_observer = make_observer(dataclasses.replace(cfg, setting="full"))
        slot_group = group_of_slot(cfg)
        rt.rollout.on_step(tap)
    fixed = None if on_policy else IDLE
    try:
        steps = cfg.eval.steps if steps is None else steps
        task = bar.add_task(what, total=steps, status="")
        for _ in range(steps):
            rt.rollout.step(explore=False, fixed=fixed)
            bar.advance(task)
        if recorder is not None:
            rt.rollout.close_open_episodes()
    finally:
        rt.close()
    return seqs


def _record_metrics(rollout: Rollout, recorder: MetricsRecorder) -> None:
    """``recorder`` gets every agent-step and agent episode of ``rollout`` from now on."""

    def steps(batch: Transitions) -> None:
        m = batch.measures
        if m is not None:  # an env step, not a join
            recorder.add_step(m.ttc, m.closing, m.collision, m.sent_bytes, batch.action)
            kinds = {
                k.removeprefix(BYTES_PREFIX): v
                for k, v in rollout.metering.metrics().items()
                if k.startswith(BYTES_PREFIX)
            }
            if kinds:
                recorder.add_kind_bytes(kinds)

    def episodes(ep: Episode) -> None:
        recorder.add_episode(ep.ret, ep.reached, ep.planned, ep.steps, ep.collided)

    rollout.on_step(steps)
    rollout.on_episode(episodes)


def measure(
    cfg: Config,
    trainer: Agents,
    bar,
    prediction: bool = True,
    ranges: dict[str, Any] | None = None,
    seed: int | None = None,
) -> tuple[dict[str, Any], dict[str, Any]]:
    """The testing metrics of ``trainer``'s policy (an agent, or one per group) on the
    held-out traffic seed (or ``seed``) and (with ``prediction``) its prediction accuracy, the range policy starting
    from ``ranges``; returns (metrics, the raw prediction record)."""
    ecfg = cfg.eval
    seed = cfg.seed + EVAL_SEED_OFFSET if seed is None else seed
    recorder = MetricsRecorder()
    on_policy = ecfg.prediction_drive == "policy"
    seqs = _drive(
        cfg, seed, trainer, bar, "evaluate", on_policy=True, recorder=recorder,
        record=prediction and on_policy, ranges=ranges,
    )  # fmt: skip
    if prediction and not on_policy:
        seqs = _drive(
            cfg, seed, trainer, bar, "predict (keep lane)", on_policy=False, record=True,
            ranges=ranges, steps=ecfg.prediction_steps,
        )  # fmt: skip
    metrics: dict[str, Any] = {
        "setting": cfg.setting,
        "map": cfg.sim.map,
        "eval_seed": seed,
        "steps": ecfg.steps,
        **recorder.summary().as_dict(),
        "per_episode": recorder.episode_records(),
    }
    pred: dict[str, Any] = {}
    if prediction:
        frame = BevFrame(cfg.model.image, cfg.bev.meters, cfg.bev.ego_offset)
        pred = _predict(as_agents(trainer), seqs, ecfg.context, max(ecfg.horizons), frame)
        metrics["prediction_drive"] = ecfg.prediction_drive
        metrics["prediction_starts"] = pred.get("starts", 0)
        if pred:
            metrics.update(_prediction_metrics(pred, ecfg.horizons))
    return metrics, pred


def _prediction_metrics(pred: dict[str, Any], horizons) -> dict[str, Any]:
    """The metrics.json entries of a prediction record: at each horizon, and curves."""
    out: dict[str, Any] = {}
    for prefix in ("", "hold_"):
        accuracy = pred[f"{prefix}latent_accuracy"].mean(axis=0)  # (K,) % over all windows
        for h in horizons:
            out[f"{prefix}latent_accuracy@{h}"] = float(accuracy[h - 1])
    for prefix in ("", *FLOORS):
        for h in horizons:
            out[f"{prefix}iou@{h}"] = float(pred[f"{prefix}iou"][h - 1])
            ap = pred[f"{prefix}occupancy_ap"][h - 1]
            if np.isfinite(ap):  # undefined with no vehicle pixel
                out[f"{prefix}occupancy_ap@{h}"] = float(ap)
    for key in PREDICTION_CURVES:
        out[key] = pred[key].mean(axis=0).tolist()
    return out


def idle_metrics(cfg: Config, trainer: Agents, bar) -> dict[str, float]:
    """The testing metrics of every agent keeping its lane and speed (the idle action) on
    the held-out traffic seed: the level a learned policy has to beat."""
    recorder = MetricsRecorder()
    seed = cfg.seed + EVAL_SEED_OFFSET
    _drive(cfg, seed, trainer, bar, "idle reference", on_policy=False, recorder=recorder)
    return recorder.summary().as_dict()


def map_eval_dir(run_dir: Path, map_name: str) -> Path:
    """Where ``evaluate(run_dir, map_name)`` writes: a folder of the run per other road."""
    return RunDir(run_dir).map_eval(map_name).path


def evaluate(run_dir: str | Path, map_name: str | None = None) -> Path:
    """Evaluate a trained run; returns the directory holding metrics.json and metrics.md."""
    run_dir = Path(run_dir)
    cfg = load_run_config(run_dir)
    if map_name is not None:
        cfg = dataclasses.replace(cfg, sim=dataclasses.replace(cfg.sim, map=map_name))
    run = RunDir(run_dir)
    out = run if map_name is None else run.map_eval(map_name)
    ranges = load_ranges(run_dir)  # a damaged file fails before the model loads
    trainers = trained_agents(run_dir, cfg)
    with progress_bar() as bar:
        measured, pred = measure(cfg, trainers, bar, ranges=ranges)
    metrics: dict[str, Any] = {"run": str(run_dir), **measured}
    if pred:
        atomic_write_bytes(out.prediction_example, _npz(pred["example"]))
    atomic_write_json(out.metrics, metrics)
    atomic_write_text(out.metrics_table, metrics_markdown(metrics, cfg.eval.horizons))
    return out.path


def _npz(arrays: dict[str, np.ndarray]) -> bytes:
    buf = io.BytesIO()
    np.savez_compressed(buf, **arrays)
    return buf.getvalue()


def _or_dash(value: float | None) -> float | str:
    return "-" if value is None else value


def metrics_markdown(m: dict[str, Any], horizons) -> str:
    rows = [
        ["success rate (% waypoints reached)", m["success_rate"]],
        ["collision rate (% agent-steps)", m["collision_rate"]],
        ["average TTC (s), every agent-step, capped", m["avg_ttc"]],
        ["average TTC (s), agent-steps with a vehicle closing in", _or_dash(m["avg_ttc_closing"])],
        ["average return", m["avg_return"]],
        ["bandwidth (MB per 0.1 s)", m["bandwidth_mb"]],
        *[[f"bandwidth of {k} messages", v] for k, v in (m.get("bandwidth_by_kind") or {}).items()],
        ["agent-steps", m["agent_steps"]],
        ["agent episodes", m["episodes"]],
    ]
    if m.get("collapsed"):
        rows.append(["evaluates as one action (collapsed)", f"{m['action_share']:.1f} %"])
    drive = {"keep": "keep-lane drive", "policy": "the policy's drive"}[m["prediction_drive"]]
    rows.append([f"prediction windows (on the {drive})", m["prediction_starts"]])
    head = f"# Evaluation of {m['run']}\n\nsetting `{m['setting']}`, map `{m['map']}`, "
    head += f"{m['steps']} steps, traffic seed {m['eval_seed']}\n\n"
    prediction = []
    for name, key in (
        ("latent accuracy (% of the 32 latents)", "latent_accuracy"),
        ("vehicle-occupancy IoU", "iou"),
        ("vehicle-occupancy average precision", "occupancy_ap"),
    ):
        for h in horizons:
            if f"{key}@{h}" in m:
                floors = [_or_dash(m.get(f"{p}{key}@{h}")) for p in FLOORS]
                prediction.append([f"{name} at {h} steps", m[f"{key}@{h}"], *floors])
    if not prediction:
        return head + markdown_table(["metric", "value"], rows)
    floor_head = ["last frame held", "held, ego motion compensated"]
    return (
        head
        + markdown_table(["metric", "value"], rows)
        + "\nPrediction, beside the persistence baselines from the same starts:\n\n"
        + markdown_table(["metric", "world model", *floor_head], prediction)
    )
