import os

import pytest


@pytest.fixture(autouse=True, scope="session")
def _map_cache(tmp_path_factory):
    """Every test builds and imports maps in a throw-away cache, never the user's."""
    old = os.environ.get("CALLWM_CACHE")
    os.environ["CALLWM_CACHE"] = str(tmp_path_factory.mktemp("callwm-cache"))
    yield
    if old is None:
        os.environ.pop("CALLWM_CACHE", None)
    else:
        os.environ["CALLWM_CACHE"] = old
