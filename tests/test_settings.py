import pytest

from callwm.cli import main
from callwm.config import load_config
from callwm.errors import ConfigError
from callwm.settings import (
    SETTINGS,
    InformationSetting,
    compared_settings,
    register_setting,
    setting_names,
)


@pytest.fixture
def probe():
    """A setting registered by this test module, gone again after the test."""
    setting = register_setting(
        InformationSetting("probe", "Probe", "own", intentions=False, sends="nothing")
    )
    yield setting
    del SETTINGS[setting.name]


def test_a_registered_setting_is_listed_and_parsed_by_compare(probe):
    assert SETTINGS["probe"] is probe
    assert setting_names("lsi, probe") == ["lsi", "probe"]
    assert "probe" in compared_settings()  # not an ablation: compare runs it by default
    assert load_config("smoke", overrides=["setting=probe"]).setting == "probe"
    with pytest.raises(ConfigError) as info:
        setting_names("lsi,nosuch")
    message = str(info.value)
    assert "\n" not in message and "'nosuch'" in message
    assert all(repr(name) in message for name in SETTINGS)  # the registry, probe included


def test_ablations_run_in_compare_only_when_named():
    assert compared_settings() == ["local", "lss", "lsi", "full", "oracle"]
    assert setting_names("local_wp,full_nowp") == ["local_wp", "full_nowp"]


def test_a_name_is_registered_once(probe):
    with pytest.raises(ValueError, match="already registered"):
        register_setting(probe)


def test_a_link_setting_sends_messages():
    with pytest.raises(ValueError, match="sends messages"):
        InformationSetting("bad", "Bad", "link", intentions=True, sends="raw_bev")


def test_compare_refuses_an_unknown_setting_in_one_line(capsys, tmp_path):
    out = tmp_path / "cmp"
    assert (
        main(["compare", "--preset", "smoke", "--settings", "lsi,nosuch", "--out", str(out)]) == 2
    )
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "'nosuch'" in err[0] and "'local_wp'" in err[0]
    assert not out.exists()
