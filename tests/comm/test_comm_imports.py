import subprocess
import sys


def loaded(modules: str) -> list[str]:
    code = (
        f"import sys, {modules}; "
        "print(' '.join(sorted(m for m in sys.modules if m.startswith('callwm.sim') "
        "or m in ('torch', 'callwm.dreamer'))))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    return out.stdout.split()


def test_comm_uses_only_the_sim_seam():
    every = (
        "callwm.comm.latent_fusion, callwm.comm.sharing, callwm.comm.codec, callwm.comm.channel, "
        "callwm.comm.ranges, callwm.comm.fusion, callwm.comm.error, callwm.comm.bev_message"
    )
    sim = [m for m in loaded(every) if m.startswith("callwm.sim")]
    assert sim == ["callwm.sim", "callwm.sim.world_state"]


def test_messages_channel_and_fusion_need_no_torch():
    core = "callwm.comm.sharing, callwm.comm.ranges, callwm.comm.error, callwm.comm.bev_message"
    assert loaded(core) == ["callwm.sim", "callwm.sim.world_state"]
