"""docs/rl-libraries.md: every Python example on the page runs as written, each in its own
process (SUMO's in-process library holds one simulation per process)."""

import importlib.util
import re
import subprocess
import sys
from pathlib import Path

import pytest

PAGE = Path(__file__).resolve().parents[1] / "docs" / "rl-libraries.md"
BLOCKS = re.findall(r"```python\n(.*?)```", PAGE.read_text(), flags=re.S)
# what each example's last printed line must show
PRINTS = [
    r"[1-9]\d* agent episodes, mean return -?\d+\.\d+",  # SuperSuit + SB3
    r"\{'r': -?\d.*'l': \d+, 't': [\d.]+\}",  # make_vec_env: SB3's last episode record
    r"Box\(0, 255, \(\d+, 64, 64\), uint8\)",  # the BEV space CnnPolicy trains on
    r"return -?\d+\.\d+, end: (none|collision|offroad|destination)",  # one ego, Gymnasium
    r"[1-9]\d* agent episodes, mean return -?\d+\.\d+",  # TorchRL: MAPPO's third batch
    r"[4-9]\d\d|\d{4,}",  # RLlib: env steps sampled in one iteration (400 asked)
]
CLIENTS = {
    "supersuit": "supersuit",
    "stable_baselines3": "stable-baselines3",
    "torchrl": "torchrl",
    "ray.rllib": "RLlib",
}


def _importable(module: str) -> bool:
    """``module`` imports (RLlib ships inside ray but needs the ``ray[rllib]`` extras)."""
    if importlib.util.find_spec(module.split(".")[0]) is None:
        return False
    proc = subprocess.run([sys.executable, "-c", f"import {module}"], capture_output=True)
    return proc.returncode == 0


def _missing(code: str) -> list[str]:
    """The RL clients an example imports that are not installed."""
    return [
        name
        for module, name in CLIENTS.items()
        if re.search(rf"^(from|import) {re.escape(module)}\b", code, flags=re.M)
        and not _importable(module)
    ]


def test_the_page_has_its_examples():
    assert len(BLOCKS) == 6
    assert sum("ray.rllib" in b for b in BLOCKS) == 1


@pytest.mark.slow
@pytest.mark.parametrize(
    ("code", "prints"),
    list(zip(BLOCKS, PRINTS, strict=True)),
    ids=[f"example{i + 1}" for i in range(6)],
)
def test_example_runs(code, prints, tmp_path):
    missing = _missing(code)
    if missing:
        pytest.skip(
            f"{', '.join(missing)} not installed (pip install -e '.[rl]'; RLlib: 'ray[rllib]')"
        )
    proc = subprocess.run(
        [sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True, timeout=600
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    lines = proc.stdout.strip().splitlines()
    assert lines and re.fullmatch(prints, lines[-1]), proc.stdout[-2000:]
