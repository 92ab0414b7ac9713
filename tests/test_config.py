import dataclasses

import pytest
import yaml

from callwm.config import (
    Config,
    from_dict,
    load_config,
    load_run_config,
    parse_override,
    preset_names,
    to_dict,
)
from callwm.errors import ConfigError
from callwm.runs import create_run_dir


def test_presets_ship_and_load():
    assert {"smoke", "quick", "drive", "paper"} <= set(preset_names())
    smoke = load_config("smoke")
    paper = load_config("paper")
    assert smoke.preset == "smoke"
    assert smoke.train.steps < paper.train.steps
    assert paper.bev.size == 128 and paper.model.size == "L"


def test_drive_is_quick_trained_longer_with_the_route_weighted_and_selected():
    quick, drive = load_config("quick"), load_config("drive")
    assert drive.sim == quick.sim and drive.bev == quick.bev and drive.comm == quick.comm
    assert drive.model == dataclasses.replace(quick.model, route_weight=5.0)
    assert quick.model.route_weight == 1.0
    assert quick.train.pretrain > 0 and quick.train.prefill_hold > 1  # the levers that pay
    longer = dataclasses.replace(
        quick.train, steps=drive.train.steps, validate_every=500, train_ratio=14.0
    )  # drive keeps the train ratio its figures were measured with
    assert drive.train == longer and quick.train.train_ratio > drive.train.train_ratio
    assert drive.train.steps > quick.train.steps and quick.train.validate_every == 0


def test_override_parses_yaml_values():
    cfg = load_config("smoke", overrides=["train.steps=123", "comm.narrow_below=2.5"])
    assert cfg.train.steps == 123
    assert cfg.comm.narrow_below == 2.5
    cfg = load_config("smoke", overrides=["eval.horizons=[1,2]", "bev.occlusion=false"])
    assert cfg.eval.horizons == (1, 2)
    assert cfg.bev.occlusion is False


def test_int_widens_to_float_but_not_back():
    cfg = load_config("smoke", overrides=["comm.c=30"])
    assert isinstance(cfg.comm.c, float) and cfg.comm.c == 30.0
    with pytest.raises(ConfigError, match="train.steps"):
        load_config("smoke", overrides=["train.steps=1.5"])


def test_exponent_without_dot_is_a_float():
    # YAML 1.1 reads 1e-3 as a string; a float key still takes it, a string key keeps it
    cfg = load_config("smoke", overrides=["model.wm_lr=1e-3", "sim.map=1e3"])
    assert cfg.model.wm_lr == 0.001
    assert cfg.sim.map == "1e3"
    with pytest.raises(ConfigError, match="model.wm_lr"):
        load_config("smoke", overrides=["model.wm_lr=fast"])


@pytest.mark.parametrize(
    "override, words",
    [
        ("nosuch.key=1", ["nosuch.key", "valid keys", "sim"]),
        ("sim.mapp=x", ["sim.mapp", "map", "vehicles"]),
        ("train.steps=abc", ["train.steps", "int"]),
        ("setting=foo", ["setting", "'lsi'", "'oracle'"]),
        ("bev.occlusion=3", ["bev.occlusion", "bool"]),
        ("sim=3", ["sim", "mapping"]),
        ("novalue", ["section.key=value"]),
    ],
)
def test_bad_overrides_name_the_key(override, words):
    with pytest.raises(ConfigError) as info:
        load_config("smoke", overrides=[override])
    message = str(info.value)
    assert "\n" not in message
    for word in words:
        assert word in message


def test_cross_field_checks():
    with pytest.raises(ConfigError, match="sim.agents"):
        load_config("smoke", overrides=["sim.agents=40"])
    with pytest.raises(ConfigError, match="drop_prob"):
        load_config("smoke", overrides=["comm.drop_prob=1.5"])


def test_unknown_preset_lists_choices():
    with pytest.raises(ConfigError, match="smoke"):
        load_config("nope")


def test_yaml_file_layer_between_preset_and_set(tmp_path):
    f = tmp_path / "c.yaml"
    f.write_text("sim:\n  vehicles: 77\n  agents: 3\n")
    cfg = load_config("smoke", f, ["sim.agents=5"])
    assert cfg.sim.vehicles == 77 and cfg.sim.agents == 5
    bad = tmp_path / "bad.yaml"
    bad.write_text("sim: [unclosed\n")
    with pytest.raises(ConfigError, match="not valid YAML"):
        load_config("smoke", bad)
    with pytest.raises(ConfigError, match="not found"):
        load_config("smoke", tmp_path / "missing.yaml")


def test_round_trip_through_run_dir(tmp_path):
    cfg = load_config("smoke", overrides=["seed=7", "eval.horizons=[3,4]"])
    run = create_run_dir(cfg, "train", out=tmp_path / "run")
    saved = yaml.safe_load((run / "config.yaml").read_text())
    assert saved["seed"] == 7
    assert load_run_config(run) == cfg
    assert from_dict(to_dict(cfg)) == cfg
    assert (run / "versions.json").is_file()


def test_default_dataclass_is_valid():
    assert from_dict(to_dict(Config())) == Config()
    assert parse_override("a.b.c=1") == {"a": {"b": {"c": 1}}}
