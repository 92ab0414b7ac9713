import dataclasses
import subprocess
import sys
import typing

import pytest

from callwm.config import RANGES, Config, load_config
from callwm.errors import ConfigError


def _leaves(cls, prefix=""):
    hints = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
        tp = hints[f.name]
        item = typing.get_args(tp)[0] if typing.get_origin(tp) is tuple else None
        if dataclasses.is_dataclass(tp):
            yield from _leaves(tp, f"{prefix}{f.name}.")
        elif dataclasses.is_dataclass(item):  # a list of sections: train.curriculum, model.groups
            yield from _leaves(item, f"{prefix}{f.name}.")
        else:
            yield f"{prefix}{f.name}", tp


STAGE = "train.curriculum."  # a stage's keys are set through the list
GROUP = "model.groups."  # so are a group's: one group of the smoke preset's 2 agents


def _override(key, text):
    """``--set`` text giving ``key`` the value ``text`` (one stage for a stage's key, one
    group for a group's)."""
    if key.startswith(STAGE):
        return f"train.curriculum=[{{vehicles: 1, {key[len(STAGE) :]}: {text}}}]"
    if key.startswith(GROUP):
        name = key[len(GROUP) :]
        slots = "" if name == "agents" else "agents: 2, "
        return f"model.groups=[{{{slots}{name}: {text}}}]"
    if key in ("seeds", "eval.horizons"):
        text = f"[{text}]"
    return f"{key}={text}"


def _number_kind(tp):
    """int or float for a numeric key (also inside tuple[...] and ... | None), else None."""
    for t in (tp, *typing.get_args(tp)):
        if t in (int, float):
            return t
    return None


NUMERIC = {k: _number_kind(tp) for k, tp in _leaves(Config) if _number_kind(tp) is not None}


def _bad_values(key):
    allowed = RANGES[key]
    lo, hi = (float(x) for x in allowed[1:-1].split(","))
    if NUMERIC[key] is int:
        out = [int(lo) - (allowed[0] == "["), int(hi) + (allowed[-1] == "]")]
    else:
        out = [lo - 1.0 if allowed[0] == "[" else lo, hi + 1.0 if allowed[-1] == "]" else hi]
        out.append(float("nan"))
    return out


def test_every_numeric_key_has_a_range():
    assert set(NUMERIC) == set(RANGES)


CASES = [(key, v) for key in sorted(NUMERIC) for v in _bad_values(key)]


@pytest.mark.parametrize("key, value", CASES, ids=[f"{k}={v}" for k, v in CASES])
def test_each_value_outside_its_range_is_one_line_naming_key_and_range(key, value):
    text = ".nan" if value != value else repr(value)  # YAML's NaN
    with pytest.raises(ConfigError) as info:
        load_config("smoke", overrides=[_override(key, text)])
    message = str(info.value)
    assert "\n" not in message
    assert f"'{key}'" in message and RANGES[key] in message


# bound by other keys too (a group's agents sum to sim.agents)
CROSS = ("bev.meters", "comm.range_max", "train.replay_capacity", "model.groups.agents")


def test_the_closed_lower_edge_of_each_range_is_accepted():
    for key, allowed in RANGES.items():
        if key in ("seeds", "eval.horizons"):
            continue
        lo = float(allowed[1:-1].split(",")[0])
        if allowed[0] == "[" and key not in CROSS:
            value = int(lo) if NUMERIC[key] is int else lo
            cfg = load_config("smoke", overrides=[_override(key, value)])
            assert cfg is not None


@pytest.mark.parametrize(
    "override, words",
    [
        ("bev.ego_offset=40", ["bev.ego_offset", "bev.meters"]),
        ("comm.range_init=80", ["comm.range_init", "comm.range_max"]),
        ("train.replay_capacity=10", ["train.length", "train.replay_capacity"]),
    ],
)
def test_checks_across_keys(override, words):
    with pytest.raises(ConfigError) as info:
        load_config("smoke", overrides=[override])
    assert all(w in str(info.value) for w in words)


@pytest.mark.parametrize(
    "override",
    ["train.batch=0", "sim.waypoints=300", "bev.size=100000", "model.groups=[{agents: 3}]"],
)
def test_cli_refuses_before_the_run_directory_exists(tmp_path, override):
    out = tmp_path / "run"
    proc = subprocess.run(
        [sys.executable, "-m", "callwm.cli", "train", "--preset", "smoke"]
        + ["--set", override, "--out", str(out)],
        capture_output=True,
        text=True,
        timeout=300,
        stdin=subprocess.DEVNULL,
    )
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and override.split("=")[0] in lines[0]
    assert not out.exists()
