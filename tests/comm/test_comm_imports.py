import subprocess
import sys


def loaded(modules: str) -> list[str]:
    code = (
        f"import sys, {modules}; "
        "print(' '.join(sorted(m for m in sys.modules if m.startswith('callwm.sim') "
        "or m in ('torch', 'callwm.dreamer', 'libsumo', 'traci', 'sumolib'))))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    return out.stdout.split()


# what comm may see of sim: the world snapshots, and the pure-numpy definitions they are
# written in (the action table and bicycle model, polylines); never SUMO or its session
SEAM = ["callwm.sim", "callwm.sim.dynamics", "callwm.sim.polyline", "callwm.sim.world_state"]


def test_comm_uses_only_the_sim_seam():
    every = (
        "callwm.comm.latent_fusion, callwm.comm.sharing, callwm.comm.codec, callwm.comm.channel, "
        "callwm.comm.ranges, callwm.comm.fusion, callwm.comm.error, callwm.comm.bev_message"
    )
    sim = [m for m in loaded(every) if m not in ("torch", "callwm.dreamer")]
    assert set(sim) <= set(SEAM)


def test_messages_channel_and_fusion_need_no_torch():
    core = "callwm.comm.sharing, callwm.comm.ranges, callwm.comm.error, callwm.comm.bev_message"
    assert set(loaded(core)) <= set(SEAM)  # no torch, no dreamer, no SUMO
