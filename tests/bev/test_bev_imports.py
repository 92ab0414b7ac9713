import subprocess
import sys


def test_bev_imports_neither_torch_nor_comm_nor_dreamer():
    code = (
        "import sys, callwm.bev.observer, callwm.bev.animation, callwm.bev.overview, "
        "callwm.commands.render, callwm.bench.bev; "
        "print(sorted(m for m in sys.modules if m in ('torch', 'callwm.comm', 'callwm.dreamer')))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"
