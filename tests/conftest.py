import os
import tempfile
from pathlib import Path

import pytest
from open_guard import sitecustomize as open_guard

_GUARD_DIR = Path(open_guard.__file__).parent
_guard = {"log": None, "offset": 0, "between": []}


def pytest_configure(config):
    """Watch what the tests open: nothing outside the repository and the machine's install.

    Child processes inherit the watch through PYTHONPATH (see tests/open_guard). Libraries'
    own caches go to a throw-away folder, so the tests leave the user's home alone.
    """
    state = Path(tempfile.mkdtemp(prefix="callwm-tests-"))
    log = state / "opens.log"
    log.touch()
    extra = [str(state)]
    if config.option.basetemp:
        extra.append(str(Path(config.option.basetemp).resolve()))
    os.environ[open_guard.EXTRA_ENV] = os.pathsep.join(extra)
    os.environ[open_guard.LOG_ENV] = str(log)
    os.environ["PYTHONPATH"] = os.pathsep.join(
        p for p in (str(_GUARD_DIR), os.environ.get("PYTHONPATH")) if p
    )
    os.environ["MPLCONFIGDIR"] = str(state / "matplotlib")
    open_guard.install(str(log))
    _guard["log"] = log


def _new_opens() -> list[str]:
    with open(_guard["log"], encoding="utf-8", errors="replace") as f:
        f.seek(_guard["offset"])
        text = f.read()
        _guard["offset"] = f.tell()
    return text.splitlines()


@pytest.fixture(autouse=True)
def _nothing_opened_outside_the_repository():
    """A test fails if it (or a process it starts) opens a file outside the repository."""
    _guard["between"] += _new_opens()  # reported at the end of the session
    yield
    opened = _new_opens()
    if opened:
        pytest.fail(
            "opened outside the repository (pid, mode, path):\n  " + "\n  ".join(opened),
            pytrace=False,
        )


def pytest_sessionfinish(session, exitstatus):
    if _guard["log"] is None:
        return
    opened = _guard["between"] + _new_opens()
    if opened and exitstatus == 0:
        session.exitstatus = 1
        print("\nfiles opened outside the repository (pid, mode, path):\n  " + "\n  ".join(opened))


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


@pytest.fixture
def smoke_cfg(tmp_path):
    """The smoke preset with the local setting, runs written under tmp_path."""
    from callwm.config import load_config

    return load_config("smoke", overrides=["setting=local", f"run_root={tmp_path / 'runs'}"])
