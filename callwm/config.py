"""Typed configuration: one dataclass section per part, presets, overrides.

A configuration is built in layers, each overriding the one before:

1. the defaults written in the dataclasses below,
2. a named preset shipped in ``callwm/presets/NAME.yaml`` (``smoke``, ``quick``, ``drive``, ``paper``),
3. a user YAML file (``--config file.yaml``),
4. command-line overrides (``--set train.steps=1000``, repeatable).

Every key and value is checked against the dataclass types; an unknown key or a wrong
type raises ``ConfigError`` with a one-line message naming the key and the valid choices.
"""

from __future__ import annotations

import contextlib
import dataclasses
import types
import typing
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any, Literal

import yaml

from callwm.errors import ConfigError
from callwm.layout import RunDir
from callwm.registry import AGENTS, RANGE_POLICIES
from callwm.settings import SETTINGS


@dataclass
class RewardConfig:
    """Weights of the paper's reward terms (appendix "Experiments Details")."""

    safety: float = 1.0  # time-to-collision term
    comfort: float = 0.05  # jerk / acceleration term
    time: float = 0.1  # per-step time penalty
    velocity: float = 1.0  # speed above 5 m/s while the leader is too close
    orientation: float = 0.5  # heading against the route direction
    target: float = 1.0  # progress along / distance to the planned waypoints
    collision: float = 10.0  # one-off penalty when an episode ends in a collision
    ttc_threshold: float = 3.0  # s: TTC below this is penalised
    close_leader_distance: float = 10.0  # m: "leader too close" for the velocity term
    offroad: float = 10.0  # one-off penalty when an episode ends off the road
    speed_limit: float = 5.0  # m/s: the velocity term penalises speed above this
    target_speed: float = 8.0  # m/s: progress at this speed earns target term 1 per step
    route_tolerance: float = 2.0  # m from the route at which the distance cost reaches 1
    ttc_max: float = 10.0  # s: TTC cap (no vehicle closing in)
    # corridor: vehicles ahead in the agent's lane-wide path; motion: also cars beside it
    # and lane changes, from both velocities (docs/simulation.md, "Time-to-collision")
    ttc: Literal["corridor", "motion"] = "corridor"


@dataclass
class SimConfig:
    map: str = "four_lane"  # a built-in generator name, an imported map name or an .xodr path
    vehicles: int = 150  # background vehicles kept on the network
    agents: int = 4  # learning vehicles (1-32)
    connected_rate: float = 1.0  # share of background vehicles that communicate
    max_steps: int = 600  # episode time limit, in 0.1 s steps
    dt: float = 0.1  # s per step
    section_length: float = 150.0  # m: the task section agents drive
    waypoints: int = 10  # W: planned waypoints per vehicle (its intention)
    waypoint_spacing: float = 3.0  # m between planned waypoints
    waypoint_radius: float = 2.0  # m: an agent within this of a waypoint has reached it
    lane_changes: int = 2  # at most this many random lane changes on an agent's route
    lane_change_length: float = 25.0  # m over which a planned lane change blends
    # random: up to lane_changes random lane changes on each agent's route; fixed: none,
    # every agent keeps its start lane to the section end (the paper's warm start)
    ego_path: Literal["random", "fixed"] = "random"
    agent_speed: float = 5.0  # m/s when an agent joins
    agent_max_speed: float = 15.0  # m/s, the bicycle model's speed cap
    warmup_steps: int = 50  # SUMO steps of background traffic before agents join
    backend: Literal["auto", "libsumo", "traci"] = "auto"  # auto: libsumo, traci if it is busy
    intention_range: float = 150.0  # m: background waypoints only within this of an agent
    # true: an agent that ends is replaced under a new name (callwm's training); false: a
    # fixed cohort of sim.agents names, the episode ends when all have ended (docs/rl-libraries.md)
    respawn: bool = True
    reward: RewardConfig = field(default_factory=RewardConfig)


@dataclass
class BevConfig:
    size: int = 128  # pixels per side
    meters: float = 32.0  # metres across
    ego_offset: float = 12.0  # m from the bottom edge to the ego
    sensor_range: float = 32.0  # m
    fov_deg: float = 150.0  # sensor field of view
    occlusion: bool = True
    oracle_hops: int = 1  # relays the oracle setting follows; 1: neighbours' own views
    waypoints: bool = True  # false: the ego_route and intentions channels stay empty


@dataclass
class CommConfig:
    # a name in callwm.registry.RANGE_POLICIES: none, all, fixed, call or one registered
    policy: str = "call"
    range_init: float = 5.0  # m: starting communication range r_i
    range_step: float = 5.0  # m added when the prediction error exceeds c
    range_max: float = 60.0  # m: r_max
    fixed_range: float = 30.0  # m: range of the "fixed" policy
    c: float = 21.0  # prediction-error threshold, in the unit of `error` (docs/communication.md)
    # measure behind c: the paper's ||X_hat - X|| over the last error_window steps,
    # KL(posterior || prior) in nats, ||X_hat - X|| one step ahead or BEV pixel MAE
    error: Literal["paper", "kl", "latent", "bev"] = "paper"
    error_window: int = 10  # paper: K, the steps its open-loop predictions span
    intention_weight: float = 1.0  # paper: weight of the ego-route pixels' squared error
    eval_every: int = 20  # training steps between range decisions (the mean error of those)
    range_scope: Literal["slot", "population"] = "slot"  # a range per agent slot, or one for all
    narrow_below: float | None = None  # beyond the paper: shrink r_i when error < this
    h_dtype: Literal["float16", "float32", "int8"] = "float16"  # precision h travels in
    # h in every message, or in keyframes only (receivers roll it forward: docs/keyframes.md)
    h_wire: Literal["full", "keyframe"] = "full"
    keyframe_every: int = 20  # keyframe: messages between a sender's periodic keyframes
    # keyframe: steps whose (z, action) a delta carries, its own and up to K - 1 before it,
    # so that a receiver that lost up to K - 1 messages in a row (deltas, or keyframes
    # that do not restart the sender's chain) still rolls h forward
    delta_history: int = 1
    # keyframe: a receiver that hears a delta it cannot decode asks its sender for a
    # keyframe, which the sender sends at its next message (no request without loss)
    resync: bool = True
    # message tags (callwm.comm.auth): per-vehicle signatures, a shared-secret HMAC or none
    auth: Literal["none", "hmac", "ed25519", "ecdsa-p256"] = "ed25519"
    tag_bytes: int = 16  # hmac: truncated tag length (8-32)
    latency_steps: int = 0  # whole steps between send and delivery
    drop_prob: float = 0.0  # independent loss of each received copy
    max_age_steps: int = 5  # messages older than this are stale and dropped


@dataclass
class ModelGroup:
    """One group of ``model.groups``: the next ``agents`` agent slots, with a model of
    their own; a key left out (null) keeps the ``model`` section's value."""

    agents: int = 1  # agent slots, taken in order after the previous groups'
    agent: str | None = None  # model.agent: a name in callwm.registry.AGENTS
    size: Literal["XS", "S", "M", "L"] | None = None  # model.size
    seed: int | None = None  # its agent's seed (null: the run's seed plus the group's index)
    wm_lr: float | None = None  # model.wm_lr
    actor_lr: float | None = None  # model.actor_lr
    critic_lr: float | None = None  # model.critic_lr


@dataclass
class ModelConfig:
    size: Literal["XS", "S", "M", "L"] = "S"
    image: int = 64  # model input resolution (the BEV is resized to this)
    wm_lr: float = 1e-4
    wm_eps: float = 1e-8
    wm_clip: float = 1000.0
    actor_lr: float = 3e-5
    critic_lr: float = 3e-5
    ac_eps: float = 1e-5
    ac_clip: float = 100.0
    horizon: int = 15
    discount_horizon: float = 333.0
    return_lambda: float = 0.95
    entropy: float = 3e-4
    device: str = "auto"  # "auto", "cpu", "cuda", "cuda:1", ...
    unimix: float = 0.01  # uniform mix of the latent and actor categoricals
    free_nats: float = 1.0  # free bits on the KL summed over the 32 latents
    dyn_scale: float = 0.5  # KL(sg(post) || prior)
    rep_scale: float = 0.1  # KL(post || sg(prior))
    critic_ema: float = 0.98  # decay of the critic's EMA copy
    critic_reg: float = 1.0  # weight of the pull towards the EMA critic
    retnorm_decay: float = 0.99  # EMA decay of the return percentiles
    retnorm_limit: float = 1.0  # floor of the return scale P95 - P5
    # bf16: autocast matmuls and convs (losses and the GRU state stay float32);
    # auto: bf16 on CUDA with bf16 and on CPUs with AMX (a measured 2-3x win), else fp32
    precision: Literal["auto", "fp32", "bf16"] = "auto"
    threads: int = 0  # torch CPU threads; 0 keeps torch's default (one per core)
    # image-loss weight of occupied pixels in the vehicle channels (seen, shared); 1 is the
    # exact likelihood, more trades calibration for recall of the ~2% vehicle pixels
    vehicle_weight: float = 1.0
    # the same for the ego_route channel: the ego's route is a thin line of ~2% of the
    # pixels, and where it lies beside the ego is what the route-distance reward depends on
    route_weight: float = 1.0
    # the learning agent: a name in callwm.registry.AGENTS, dreamerv3 or one registered
    agent: str = "dreamerv3"
    # agent groups, each with its own model and replay (callwm.marl.groups); empty: one
    # model for every agent, as one group of all sim.agents slots
    groups: tuple[ModelGroup, ...] = ()


@dataclass
class CurriculumStage:
    """One stage of ``train.curriculum``: the world from training step ``step`` on. A key
    left out (null) keeps the previous stage's value; the first stage's, the config's own."""

    step: int = 0  # environment steps (as train.steps counts them) before the stage begins
    vehicles: int | None = None  # sim.vehicles
    ego_path: Literal["random", "fixed"] | None = None  # sim.ego_path
    waypoints: bool | None = None  # bev.waypoints


@dataclass
class TrainConfig:
    steps: int = 20000  # environment steps per agent
    train_ratio: float = 32.0  # replayed transitions per environment transition
    batch: int = 16
    length: int = 64
    prefill: int = 1000  # environment steps before the first update
    prefill_hold: int = 1  # steps each random prefill action is held (1: a new one every
    # step, whose accelerations average out: a car that joins at rest stays near rest)
    pretrain: int = 0  # world-model-only updates on the prefill data before the first
    # actor-critic update: the actor then starts from a model that already sees the road
    replay_capacity: int = 500_000  # transitions kept across all agent streams
    log_every: int = 250
    checkpoint_every: int = 2000
    # env steps between validations of the policy on a validation traffic seed; the run
    # ends with the best policy validated (0: with the last; callwm.marl.selection)
    validate_every: int = 0
    workers: int = 0  # 0: in-process rollouts; N>0: N Ray rollout workers
    # learner processes (callwm.marl.learners): each update's batch split over them and
    # the gradients averaged; train.batch must be a multiple. 1: one process
    learners: int = 1
    learner_restarts: int = 1  # times a group whose learner died starts again (resuming)
    # each model group's updates in a Ray actor of its own (callwm.marl.group_actors): the
    # groups learn side by side, one CPU (model.threads) or one GPU each
    group_actors: bool = False
    broadcast_every: int = 10  # learner updates between weight broadcasts to the Ray workers
    chunk: int = 16  # env steps a Ray worker collects per call (one call in flight per worker)
    # stages by training step (vehicles, ego path, waypoints; docs/training.md, "Curriculum")
    curriculum: tuple[CurriculumStage, ...] = ()
    # full: the world model and the actor-critic learn, the actor drives; world_model:
    # after the random prefill every agent keeps its lane and speed and only the world
    # model learns (the prediction axes of callwm frontier, docs/frontier.md)
    mode: Literal["full", "world_model"] = "full"


@dataclass
class EvalConfig:
    steps: int = 1000  # testing steps of the policy (success, collisions, return, TTC)
    # steps of the keep-lane drive prediction accuracy is measured on (None: ``steps``);
    # its open-loop predictions cost several times a testing step
    prediction_steps: int | None = None
    # steps of each validation of train.validate_every (None: ``steps``)
    validation_steps: int | None = None
    horizons: tuple[int, ...] = (5, 30, 60)
    context: int = 5
    # whose driving the prediction accuracy is measured on: "keep" (every agent keeps its
    # lane and speed, the same trajectories for every setting of a seed: a paired test)
    # or "policy" (each run's own trained policy, as the testing metrics)
    prediction_drive: Literal["keep", "policy"] = "keep"
    # roads every run of ``callwm compare`` is evaluated on as well (callwm maps list):
    # the report's generalisation table
    maps: tuple[str, ...] = ()


@dataclass
class Config:
    seed: int = 0
    seeds: tuple[int, ...] = (0, 1, 2)  # the seeds compare and sweep train each setting with
    setting: str = "lsi"  # a name in callwm.settings.SETTINGS
    preset: str = "default"
    run_root: str = "runs"
    sim: SimConfig = field(default_factory=SimConfig)
    bev: BevConfig = field(default_factory=BevConfig)
    comm: CommConfig = field(default_factory=CommConfig)
    model: ModelConfig = field(default_factory=ModelConfig)
    train: TrainConfig = field(default_factory=TrainConfig)
    eval: EvalConfig = field(default_factory=EvalConfig)


# ---------------------------------------------------------------- validation

# The allowed range of every numeric key ("[" / "]" closed, "(" / ")" open; a list key's
# range holds for each item). A number outside it is refused before a run starts.
RANGES: dict[str, str] = {
    "seed": "[0, 2147483647]",  # SUMO takes a 32-bit seed
    "seeds": "[0, 2147483647]",
    **{f"sim.reward.{k}": "[0, 10000]" for k in ("safety", "comfort", "time", "velocity")},
    **{f"sim.reward.{k}": "[0, 10000]" for k in ("orientation", "target", "collision", "offroad")},
    "sim.reward.ttc_threshold": "(0, 60]",
    "sim.reward.close_leader_distance": "[0, 1000]",
    "sim.reward.speed_limit": "[0, 100]",
    "sim.reward.target_speed": "(0, 100]",
    "sim.reward.route_tolerance": "(0, 100]",
    "sim.reward.ttc_max": "(0, 1000]",
    "sim.vehicles": "[0, 2000]",
    "sim.agents": "[1, 32]",
    "sim.connected_rate": "[0, 1]",
    "sim.max_steps": "[1, 1000000]",
    "sim.dt": "(0, 1]",
    "sim.section_length": "(0, 100000]",
    "sim.waypoints": "[1, 255]",  # a message's waypoint count is one byte
    "sim.waypoint_spacing": "(0, 100]",
    "sim.waypoint_radius": "(0, 100]",
    "sim.lane_changes": "[0, 100]",
    "sim.lane_change_length": "(0, 1000]",
    "sim.agent_speed": "[0, 100]",
    "sim.agent_max_speed": "(0, 100]",
    "sim.warmup_steps": "[0, 100000]",
    "sim.intention_range": "[0, 100000]",
    "bev.size": "[8, 1024]",
    "bev.meters": "(0, 1000]",
    "bev.ego_offset": "[0, 1000]",
    "bev.sensor_range": "(0, 1000]",
    "bev.fov_deg": "(0, 360]",
    "bev.oracle_hops": "[1, 16]",
    **{f"comm.{k}": "[0, 10000]" for k in ("range_init", "range_step", "range_max")},
    "comm.fixed_range": "[0, 10000]",
    "comm.c": "[0, 1000000]",
    "comm.eval_every": "[1, 1000000]",
    "comm.error_window": "[1, 1000]",
    "comm.intention_weight": "[0, 1000000]",
    "comm.narrow_below": "[0, 1000000]",
    "comm.tag_bytes": "[8, 32]",
    "comm.keyframe_every": "[1, 100000]",
    "comm.delta_history": "[1, 16]",
    "comm.latency_steps": "[0, 1000]",
    "comm.drop_prob": "[0, 1]",
    "comm.max_age_steps": "[0, 1000]",
    "model.image": "[8, 512]",
    **{f"model.{k}": "(0, 1]" for k in ("wm_lr", "actor_lr", "critic_lr", "wm_eps", "ac_eps")},
    **{f"model.{k}": "(0, 1000000]" for k in ("wm_clip", "ac_clip", "retnorm_limit")},
    "model.horizon": "[1, 1000]",
    "model.discount_horizon": "[1, 1000000]",
    **{f"model.{k}": "[0, 1]" for k in ("return_lambda", "entropy", "critic_ema", "retnorm_decay")},
    "model.unimix": "[0, 1)",
    **{f"model.{k}": "[0, 1000]" for k in ("free_nats", "dyn_scale", "rep_scale", "critic_reg")},
    "model.threads": "[0, 1024]",
    "model.groups.agents": "[1, 32]",  # as sim.agents
    "model.groups.seed": "[0, 2147483647]",
    **{f"model.groups.{k}": "(0, 1]" for k in ("wm_lr", "actor_lr", "critic_lr")},
    "model.vehicle_weight": "(0, 10000]",
    "model.route_weight": "(0, 10000]",
    "train.steps": "[1, 1000000000]",
    "train.train_ratio": "(0, 100000]",
    "train.batch": "[1, 4096]",
    "train.length": "[1, 4096]",
    "train.prefill": "[0, 1000000000]",
    "train.pretrain": "[0, 1000000]",
    "train.prefill_hold": "[1, 100000]",
    "train.replay_capacity": "[1, 1000000000]",
    "train.log_every": "[1, 1000000000]",
    "train.checkpoint_every": "[1, 1000000000]",
    "train.validate_every": "[0, 1000000000]",
    "train.workers": "[0, 1024]",
    "train.learners": "[1, 1024]",
    "train.learner_restarts": "[0, 100]",
    "train.broadcast_every": "[1, 1000000]",
    "train.chunk": "[1, 1000000]",
    "train.curriculum.step": "[0, 1000000000]",
    "train.curriculum.vehicles": "[0, 2000]",  # as sim.vehicles
    "eval.steps": "[1, 1000000000]",
    "eval.prediction_steps": "[1, 1000000000]",  # None: eval.steps
    "eval.validation_steps": "[1, 1000000000]",
    "eval.horizons": "[1, 10000]",
    "eval.context": "[1, 10000]",
}


PLUGINS = (SETTINGS, AGENTS, RANGE_POLICIES)  # the registries of the keys that name a plug-in


def _in_range(value: float, allowed: str) -> bool:
    lo, hi = (float(x) for x in allowed[1:-1].split(","))
    above = value > lo if allowed[0] == "(" else value >= lo
    below = value < hi if allowed[-1] == ")" else value <= hi
    return above and below  # False for NaN


def _values(cfg: Config, key: str) -> list[Any]:
    """The values of the dotted ``key``; a list of sections (train.curriculum) fans out."""
    values: list[Any] = [cfg]
    for part in key.split("."):
        values = [x for v in values for x in _items(getattr(v, part))]
    return values


def _check_ranges(cfg: Config) -> None:
    for key, allowed in RANGES.items():
        for v in _values(cfg, key):
            if v is not None and not _in_range(v, allowed):
                raise ConfigError(f"config key '{key}' must be in {allowed}, got {v!r}")


def _items(value: Any) -> tuple[Any, ...]:
    return value if isinstance(value, tuple) else (value,)


def _type_name(tp: Any) -> str:
    origin = typing.get_origin(tp)
    if origin is Literal:
        return "one of " + ", ".join(repr(a) for a in typing.get_args(tp))
    if origin in (typing.Union, types.UnionType):
        return " or ".join(_type_name(a) for a in typing.get_args(tp))
    if origin is tuple:
        inner = typing.get_args(tp)[0]
        if dataclasses.is_dataclass(inner):
            return f"a list of mappings with keys {', '.join(_field_types(inner))}"
        return f"a list of {_type_name(inner)}"
    if dataclasses.is_dataclass(tp):
        return f"a mapping with keys {', '.join(_field_types(tp))}"
    if tp is type(None):
        return "null"
    return getattr(tp, "__name__", str(tp))


def _coerce(value: Any, tp: Any, key: str) -> Any:
    """Check ``value`` against the annotation ``tp``; return it in canonical form."""
    origin = typing.get_origin(tp)
    if origin is Literal:
        if value in typing.get_args(tp):
            return value
    elif origin in (typing.Union, types.UnionType):
        for option in typing.get_args(tp):
            try:
                return _coerce(value, option, key)
            except ConfigError:
                continue
    elif origin is tuple:
        if isinstance(value, list | tuple):
            inner = typing.get_args(tp)[0]
            if dataclasses.is_dataclass(inner):  # items named by position: key[0], key[1]
                return tuple(_coerce(v, inner, f"{key}[{i}]") for i, v in enumerate(value))
            return tuple(_coerce(v, inner, key) for v in value)
    elif dataclasses.is_dataclass(tp):
        if isinstance(value, dict):
            item = tp()
            _merge(item, value, prefix=f"{key}.")
            return item
    elif tp is type(None):
        if value is None:
            return None
    elif tp is bool:
        if isinstance(value, bool):
            return value
    elif tp is int:
        if isinstance(value, int) and not isinstance(value, bool):
            return value
    elif tp is float:
        if isinstance(value, int | float) and not isinstance(value, bool):
            return float(value)
        if isinstance(value, str):  # YAML 1.1 reads 1e-3 (no dot) as a string
            with contextlib.suppress(ValueError):
                return float(value)
    elif tp is str:
        if isinstance(value, str):
            return value
    else:  # pragma: no cover - a new annotation kind needs a case above
        raise TypeError(f"config field {key} has unsupported type {tp!r}")
    raise ConfigError(f"config key '{key}' must be {_type_name(tp)}, got {value!r}")


def _field_types(cls: type) -> dict[str, Any]:
    hints = typing.get_type_hints(cls)
    return {f.name: hints[f.name] for f in dataclasses.fields(cls)}


def _merge(obj: Any, updates: dict[str, Any], prefix: str = "") -> None:
    """Apply a nested dict of updates to a dataclass instance, validating every key."""
    if not isinstance(updates, dict):
        raise ConfigError(
            f"config section '{prefix.rstrip('.') or '<top>'}' must be a mapping, got {updates!r}"
        )
    types_ = _field_types(type(obj))
    for name, value in updates.items():
        key = f"{prefix}{name}"
        if name not in types_:
            where = f"section '{prefix.rstrip('.')}'" if prefix else "the top level"
            raise ConfigError(
                f"unknown config key '{key}{_leaf_suffix(value)}': no '{name}' in {where}; "
                f"valid keys there: {', '.join(types_)}"
            )
        tp = types_[name]
        if dataclasses.is_dataclass(tp):
            _merge(getattr(obj, name), value, prefix=f"{key}.")
        else:
            setattr(obj, name, _coerce(value, tp, key))


def _leaf_suffix(value: Any) -> str:
    """'.b.c' for {'b': {'c': 1}}: the rest of a dotted key, for error messages."""
    suffix = ""
    while isinstance(value, dict) and len(value) == 1:
        ((name, value),) = value.items()
        suffix += f".{name}"
    return suffix


def _dotted_to_nested(key: str, value: Any) -> dict[str, Any]:
    out: dict[str, Any] = value
    for part in reversed(key.split(".")):
        if not part:
            raise ConfigError(f"malformed config key '{key}'")
        out = {part: out}
    return out


def parse_override(text: str) -> dict[str, Any]:
    """``"train.steps=1000"`` -> ``{"train": {"steps": 1000}}`` (the value is parsed as YAML)."""
    if "=" not in text:
        raise ConfigError(f"override '{text}' must look like section.key=value")
    key, raw = text.split("=", 1)
    try:
        value = yaml.safe_load(raw) if raw.strip() else ""
    except yaml.YAMLError:
        value = raw
    return _dotted_to_nested(key.strip(), value)


# ---------------------------------------------------------------- presets and loading


def preset_names() -> list[str]:
    folder = resources.files("callwm") / "presets"
    return sorted(p.name[: -len(".yaml")] for p in folder.iterdir() if p.name.endswith(".yaml"))


def _read_yaml(text: str, source: str) -> dict[str, Any]:
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        line = getattr(getattr(exc, "problem_mark", None), "line", None)
        at = f" (line {line + 1})" if line is not None else ""
        raise ConfigError(f"{source} is not valid YAML{at}") from None
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ConfigError(f"{source} must hold a mapping of config sections")
    return data


def load_preset(name: str) -> dict[str, Any]:
    if name not in preset_names():
        raise ConfigError(f"unknown preset '{name}'; choose one of: {', '.join(preset_names())}")
    text = (resources.files("callwm") / "presets" / f"{name}.yaml").read_text()
    return _read_yaml(text, f"preset '{name}'")


def load_config(
    preset: str | None = "quick",
    config_file: str | Path | None = None,
    overrides: list[str] | tuple[str, ...] = (),
) -> Config:
    """Build a validated ``Config`` from a preset, a YAML file and ``key=value`` overrides."""
    cfg = Config()
    if preset is not None:
        _merge(cfg, load_preset(preset))
        cfg.preset = preset
    if config_file is not None:
        path = Path(config_file)
        if not path.is_file():
            raise ConfigError(f"config file '{path}' not found")
        _merge(cfg, _read_yaml(path.read_text(), f"config file '{path}'"))
    for text in overrides:
        _merge(cfg, parse_override(text))
    validate(cfg)
    return cfg


def with_overrides(cfg: Config, overrides: list[str] | tuple[str, ...]) -> Config:
    """A validated copy of ``cfg`` with ``key=value`` overrides applied."""
    out = from_dict(to_dict(cfg))
    for text in overrides:
        _merge(out, parse_override(text))
    validate(out)
    return out


def validate(cfg: Config) -> None:
    """Every plug-in a key names registered (``PLUGINS``), every number within its range
    (``RANGES``), then the checks across keys."""
    for registry in PLUGINS:
        for name in _values(cfg, registry.key):
            registry.check(name)
    _check_ranges(cfg)
    if cfg.bev.ego_offset > cfg.bev.meters:
        raise ConfigError(
            f"bev.ego_offset ({cfg.bev.ego_offset}) must lie inside the window "
            f"bev.meters ({cfg.bev.meters})"
        )
    if cfg.comm.range_init > cfg.comm.range_max:
        raise ConfigError(
            f"comm.range_init ({cfg.comm.range_init}) must not exceed comm.range_max "
            f"({cfg.comm.range_max})"
        )
    t = cfg.train
    streams = cfg.sim.agents * max(t.workers, 1)
    if t.length > t.replay_capacity // streams:
        raise ConfigError(
            f"train.length ({t.length}) must fit in one replay stream: train.replay_capacity "
            f"({t.replay_capacity}) / (sim.agents x train.workers, {streams}); "
            f"raise train.replay_capacity or lower train.length"
        )
    if t.batch % t.learners:
        raise ConfigError(
            f"train.batch ({t.batch}) must split evenly over train.learners ({t.learners}): "
            f"use a multiple of {t.learners}"
        )
    _check_curriculum(t.curriculum)
    _check_groups(cfg)
    if t.mode == "world_model" and (t.workers > 0 or t.validate_every > 0):
        raise ConfigError(
            "train.mode=world_model trains no policy, in process: set train.workers=0 "
            "and train.validate_every=0"
        )


def _check_curriculum(stages: tuple[CurriculumStage, ...]) -> None:
    """Stages in order of their steps, each changing something."""
    steps = [s.step for s in stages]
    if any(b <= a for a, b in zip(steps, steps[1:], strict=False)):
        raise ConfigError(
            f"train.curriculum: the stages' steps must increase, got {', '.join(map(str, steps))}"
        )
    for i, s in enumerate(stages):
        if s.vehicles is None and s.ego_path is None and s.waypoints is None:
            raise ConfigError(
                f"train.curriculum[{i}] (step {s.step}) sets nothing; give it vehicles, "
                "ego_path or waypoints"
            )


def _check_groups(cfg: Config) -> None:
    """Groups that take every agent slot, each a replay stream long enough and an agent
    registered; several of them only in one process and where no latents are shared
    across groups (``hetero`` sends BEVs there)."""
    groups, t = cfg.model.groups, cfg.train
    slots = sum(g.agents for g in groups)
    if groups and slots != cfg.sim.agents:
        raise ConfigError(
            f"model.groups take {slots} agent slots, sim.agents is {cfg.sim.agents}: "
            "their agents must sum to sim.agents"
        )
    for i, g in enumerate(groups):
        if g.agent is not None and g.agent not in AGENTS:
            raise ConfigError(
                f"unknown {AGENTS.kind} model.groups[{i}].agent={g.agent!r}; registered: "
                f"{AGENTS.listing()}; {AGENTS.adds} adds one"
            )
        stream = t.replay_capacity * g.agents // cfg.sim.agents // (g.agents * max(t.workers, 1))
        if t.length > stream:
            raise ConfigError(
                f"train.length ({t.length}) must fit in one replay stream of model.groups[{i}] "
                f"({stream} steps); raise train.replay_capacity or lower train.length"
            )
    if t.group_actors and (t.learners > 1 or t.workers > 0):
        raise ConfigError(
            "train.group_actors learns in one actor per group beside in-process rollouts: "
            "set train.learners=1 and train.workers=0"
        )
    if len(groups) < 2:
        return
    if t.learners > 1 or t.workers > 0:
        raise ConfigError(
            "model.groups with several groups trains in one process for now: set "
            "train.learners=1 and train.workers=0"
        )
    if SETTINGS[cfg.setting].one_model:
        raise ConfigError(
            f"setting {cfg.setting!r} decodes every sender's latents with one shared model; "
            "model.groups with several groups needs 'hetero' or a setting that shares no latents"
        )


def to_dict(cfg: Any) -> dict[str, Any]:
    """A plain, YAML-safe dict (tuples become lists) that ``from_dict`` reads back."""

    def plain(v: Any) -> Any:
        if isinstance(v, tuple | list):
            return [plain(x) for x in v]
        if isinstance(v, dict):
            return {k: plain(x) for k, x in v.items()}
        return v

    return plain(dataclasses.asdict(cfg))


def from_dict(data: dict[str, Any]) -> Config:
    """Rebuild a ``Config`` from ``to_dict`` output (e.g. a run's saved config.yaml)."""
    cfg = Config()
    _merge(cfg, data)
    validate(cfg)
    return cfg


def load_run_config(path: str | Path) -> Config:
    """Read a run directory's resolved config (or the config file ``path``)."""
    path = Path(path)
    file = RunDir(path).config if path.is_dir() else path
    if not file.is_file():
        raise ConfigError(
            f"no {RunDir(path).config.name} in '{path}'; is it a callwm run directory?"
        )
    return from_dict(_read_yaml(file.read_text(), f"'{file}'"))
