import os

import pytest


@pytest.fixture(autouse=True, scope="session")
def _map_cache(tmp_path_factory):
    """Every sim test builds and imports maps in a throw-away cache, never the user's."""
    old = os.environ.get("CALLWM_CACHE")
    os.environ["CALLWM_CACHE"] = str(tmp_path_factory.mktemp("callwm-cache"))
    yield
    if old is None:
        os.environ.pop("CALLWM_CACHE", None)
    else:
        os.environ["CALLWM_CACHE"] = old


@pytest.fixture(scope="session")
def carla_maps():
    """CARLA's Town01/Town03 .xodr, in the shared folder beside the repository."""
    from pathlib import Path

    folder = Path(__file__).resolve().parents[2].parent / "shared" / "maps"
    assert (folder / "Town01.xodr").is_file(), f"CARLA maps not found in {folder}"
    return folder
