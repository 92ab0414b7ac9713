"""docs/extending.md's example of an information setting runs as written, in its own
process (SUMO's in-process library holds one simulation per process)."""

import re
import subprocess
import sys
from pathlib import Path

PAGE = Path(__file__).resolve().parents[1] / "docs" / "extending.md"


def _example() -> str:
    section = PAGE.read_text().split("## An information setting", 1)[1].split("\n## ", 1)[0]
    (code,) = re.findall(r"```python\n(.*?)```", section, flags=re.S)
    return code


def test_a_setting_registered_in_a_script_runs_in_the_multi_agent_loop():
    out = subprocess.run(
        [sys.executable, "-c", _example()], capture_output=True, text=True, timeout=600
    )
    assert out.returncode == 0, out.stderr
    last = out.stdout.strip().splitlines()[-1]
    # its senders' raw BEVs were metered, their views shared, and no intention was drawn
    pattern = r"[1-9]\d* bytes sent, [1-9]\d* vehicles shared, intentions drawn in 0 steps"
    assert re.fullmatch(pattern, last)
