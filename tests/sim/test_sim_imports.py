import subprocess
import sys

CODE = """
import sys
import callwm.sim.env, callwm.sim.world, callwm.sim.draw, callwm.bench.sim, callwm.commands.maps
bad = [m for m in sys.modules if m == 'torch' or m.split('.')[:2] in
       (['callwm', 'bev'], ['callwm', 'comm'], ['callwm', 'dreamer'])]
print(','.join(bad))
"""


def test_sim_imports_no_torch_bev_comm_or_dreamer():
    out = subprocess.run([sys.executable, "-c", CODE], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == ""
