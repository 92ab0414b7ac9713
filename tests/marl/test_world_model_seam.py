"""The world-model seam: docs/extending.md's example of another world model runs as written,
in its own process (SUMO's in-process library holds one simulation per process)."""

import re
import subprocess
import sys
from pathlib import Path

PAGE = Path(__file__).resolve().parents[2] / "docs" / "extending.md"


def _example() -> str:
    section = PAGE.read_text().split("## A world model", 1)[1]
    return re.findall(r"```python\n(.*?)```", section, flags=re.S)[0]  # the runnable one


def test_a_subclass_of_the_world_model_runs_in_the_multi_agent_loop():
    out = subprocess.run(
        [sys.executable, "-c", _example()], capture_output=True, text=True, timeout=600
    )
    assert out.returncode == 0, out.stderr
    last = out.stdout.strip().splitlines()[-1]
    # the fused BEVs were decoded through the subclass, and the link carried messages
    assert re.fullmatch(r"[1-9]\d* latents decoded, [1-9]\d* bytes sent in the last step", last)
