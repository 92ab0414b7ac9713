"""The layers and seams of docs/architecture.md: the import contracts in pyproject.toml.

``.ci/run`` checks them with ``lint-imports`` beside ruff; this runs the same contracts in
the test suite, so that ``pytest`` alone catches an import across a layer.
"""

import pkgutil
import tomllib
from pathlib import Path

from importlinter.cli import lint_imports

import callwm

PYPROJECT = Path(__file__).resolve().parents[1] / "pyproject.toml"


def _contracts() -> list[dict]:
    return tomllib.loads(PYPROJECT.read_text())["tool"]["importlinter"]["contracts"]


def test_the_import_contracts_hold():
    assert lint_imports(config_filename=str(PYPROJECT), no_cache=True, no_logo=True) == 0


def test_every_package_of_callwm_sits_in_a_layer():
    (layers,) = [c["layers"] for c in _contracts() if c["type"] == "layers"]
    named = {module.strip() for layer in layers for module in layer.split("|")}
    packages = {f"callwm.{m.name}" for m in pkgutil.iter_modules(callwm.__path__) if m.ispkg}
    assert packages <= named, f"no layer for {sorted(packages - named)}"
