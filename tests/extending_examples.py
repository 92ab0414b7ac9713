"""docs/extending.md's examples, run as written, each in its own process (SUMO's
in-process library holds one simulation per process)."""

import re
import subprocess
import sys
from pathlib import Path

PAGE = Path(__file__).resolve().parents[1] / "docs" / "extending.md"


def run_example(heading: str) -> str:
    """The last line that the first Python example of section ``heading`` prints (a
    section's later Python blocks are fragments)."""
    section = PAGE.read_text().split(f"## {heading}\n", 1)[1].split("\n## ", 1)[0]
    code = re.findall(r"```python\n(.*?)```", section, flags=re.S)[0]
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr
    return out.stdout.strip().splitlines()[-1]
