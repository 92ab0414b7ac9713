import pytest

from callwm.config import load_config


@pytest.fixture
def smoke_cfg(tmp_path):
    """The smoke preset with the local setting, runs written under tmp_path."""
    return load_config("smoke", overrides=["setting=local", f"run_root={tmp_path / 'runs'}"])
