"""The ``hetero`` setting (callwm.comm.hetero_fusion): latents within a model group, local
BEVs across groups, over the same checked link; one group is ``lsi`` exactly."""

import numpy as np
import pytest

from callwm.bev.frame import CHANNEL_INDEX, CHANNELS
from callwm.bev.visibility import visible
from callwm.comm.bev_fusion import FUSED_CHANNELS, fuse_bevs
from callwm.comm.hetero_fusion import HeteroFusion
from callwm.config import load_config
from callwm.errors import ConfigError, UserError
from callwm.layout import RunDir
from callwm.marl.runtime import build_runtime
from callwm.marl.train import train

TWO = "model.groups=[{agents: 1}, {agents: 1, seed: 5}]"
NEAR = ["sim.vehicles=30", "comm.policy=fixed", "comm.fixed_range=60"]
SHARED, INTENT = CHANNEL_INDEX["shared"], CHANNEL_INDEX["intentions"]
SENT = [CHANNEL_INDEX[c] for c in FUSED_CHANNELS]


def _runtime(*overrides, seed=0):
    return build_runtime(load_config("smoke", overrides=list(overrides)), seed)


def _local(rt, state):
    """The agents' own rasters (their sensors only) at ``state``, and their rows."""
    observer, rows = rt.env.observer, state.agent_rows
    seen = visible(state, rows, observer.sensor)
    none = np.zeros_like(seen)
    return rows, observer.rasteriser.render(state, rows, seen, none, none)


def _near_pair(rt, steps=40):
    """Step the rollout (random actions) until both agents live within 30 m; the state."""
    for _ in range(steps):
        rt.rollout.step(random=True)
        state = rt.env.world_state
        rows = state.agent_rows
        if len(rows) == 2 and np.linalg.norm(np.subtract(*state.pos[rows])) < 30:
            return state
    pytest.skip("the two agents never came within 30 m")


def test_hetero_takes_groups_lsi_does_not():
    load_config("smoke", overrides=["setting=hetero", TWO])
    with pytest.raises(ConfigError, match="hetero"):
        load_config("smoke", overrides=["setting=lsi", TWO])


def test_one_group_trains_as_lsi(tmp_path):
    def curves(name, *overrides):
        over = ["train.checkpoint_every=30", *overrides]
        run_dir = RunDir(train(load_config("smoke", overrides=over), out=tmp_path / name))
        return run_dir.curves.read_text()

    het = curves("hetero", "setting=hetero", "model.groups=[{agents: 2}]")
    assert het == curves("lsi", "setting=lsi")


def test_one_group_is_lsi_step_for_step():
    lsi = _runtime("setting=lsi", *NEAR)
    het = _runtime("setting=hetero", "model.groups=[{agents: 2}]", *NEAR)
    try:
        assert isinstance(het.env.observer.fusion, HeteroFusion)
        assert het.env.observer.fusion.bev is None  # no BEV link with one group
        for _ in range(12):
            a, b = lsi.rollout.step(random=True), het.rollout.step(random=True)
            assert np.array_equal(lsi.rollout.obs, het.rollout.obs)
            assert a.sent_bytes == b.sent_bytes
            assert a.comm["comm/rejected"] == b.comm["comm/rejected"]
        assert lsi.env.observer.fusion.link.accepted == het.env.observer.fusion.link.accepted > 0
    finally:
        lsi.close()
        het.close()


@pytest.fixture
def two_groups():
    """Two agents of two groups, no connected background vehicle: each hears the other
    only, and only through its BEV."""
    rt = _runtime("setting=hetero", TWO, "sim.connected_rate=0", "comm.auth=hmac", *NEAR)
    yield rt
    rt.close()


def test_a_cross_group_message_carries_a_bev_fused_where_its_sender_stands(two_groups):
    rt = two_groups
    fusion = rt.env.observer.fusion
    state = _near_pair(rt)
    assert sorted(fusion.group_of(state, state.agent_rows).tolist()) == [0, 1]
    rows, rasters = _local(rt, state)
    local = rasters.copy()
    fused_before, bev_before = fusion.bev.fused, fusion.bev.meter.on_air
    fusion(state, rows, rasters, np.full(2, 60.0))
    assert fusion.bev.fused == fused_before + 2 and not fusion.bev.rejected
    assert fusion.bev.meter.on_air > bev_before
    assert fusion.parts[0].link.accepted == fusion.parts[1].link.accepted == 0  # no latents
    pose = np.column_stack([state.pos[rows], state.yaw[rows]])
    wire = pose.astype(np.float32).astype(np.float64)  # a sender's pose as it travels
    masks = np.zeros_like(local)
    masks[:, SENT] = local[:, SENT]  # what the wire carries
    for a, b in ((0, 1), (1, 0)):  # each the other's only sender, through its BEV alone
        expected = fuse_bevs(
            rt.env.observer.frame,
            local[a : a + 1],
            pose[a : a + 1],
            wire[b : b + 1],
            masks[b : b + 1],
        )
        assert np.array_equal(rasters[a], expected[0])
        # the sender's own box lands where it stands in the receiver's frame
        frame = rt.env.observer.frame
        u, v = frame.world_to_pixel(
            state.pos[rows[b]][None], state.pos[rows[a]], state.yaw[rows[a]]
        )[0]
        known = np.maximum(rasters[a, SHARED], rasters[a, CHANNEL_INDEX["seen"]])
        size = known.shape[-1]
        if 0 <= u < size and 0 <= v < size:
            assert known[int(v), int(u)] > 0
    assert (rasters[:, SHARED] > local[:, SHARED]).any() or (rasters[:, INTENT] > 0).any()


def test_a_damaged_or_replayed_bev_message_is_refused_and_changes_nothing(two_groups):
    rt = two_groups
    fusion = rt.env.observer.fusion
    state = _near_pair(rt)
    rows, rasters = _local(rt, state)
    local = rasters.copy()
    encode = fusion.bev.codec.encode
    sent = []

    def damaged(*args):
        payloads = encode(*args)
        sent.extend(payloads)
        out = []
        for p in payloads:
            p = bytearray(p)
            p[40] ^= 0x01  # a bit of the masks
            out.append(bytes(p))
        return out

    fusion.bev.codec.encode = damaged
    fusion(state, rows, rasters, np.full(2, 60.0))
    assert fusion.bev.rejected["tag"] == 2
    assert np.array_equal(rasters, local)
    # an authentic message gets through; the same bytes again are replays
    captured = []

    def keep(*args):
        captured[:] = encode(*args)
        return list(captured)

    fusion.bev.codec.encode = keep
    fusion(state, rows, local.copy(), np.full(2, 60.0))
    assert set(fusion.bev.rejected) == {"tag"}
    fusion.bev.codec.encode = lambda *args: list(captured)
    rasters = local.copy()
    fusion(state, rows, rasters, np.full(2, 60.0))
    assert fusion.bev.rejected["replay"] == 2
    assert np.array_equal(rasters, local)


def test_bandwidth_counts_both_kinds_from_their_bytes():
    rt = _runtime("setting=hetero", TWO, *NEAR)
    try:
        fusion = rt.env.observer.fusion
        totals = {"latent": 0.0, "bev": 0.0}
        for _ in range(15):
            log = rt.rollout.step(random=True)
            kinds = {k: log.comm[f"comm/bytes_{k}"] for k in totals}
            assert log.sent_bytes == sum(kinds.values())
            for k in totals:
                totals[k] += kinds[k]
        assert totals["latent"] > 0 and totals["bev"] > 0
        assert totals == {k: float(v) for k, v in fusion.on_air().items()}
        assert fusion.bev.meter.messages > 0
        raw = len(CHANNELS) * rt.env.observer.frame.size**2
        assert fusion.bev.meter.on_air / fusion.bev.meter.messages < raw  # compressed
    finally:
        rt.close()


def test_a_resumed_fusion_goes_on_from_every_link(two_groups):
    rt = two_groups
    fusion = rt.env.observer.fusion
    for _ in range(3):
        rt.rollout.step(random=True)
    state = fusion.clock_state()
    assert len(state["groups"]) == 1 and state["bev"]["seq"]
    fresh = HeteroFusion(*fusion._args[:2], np.random.default_rng(1))
    fresh.load_clock_state(state)
    assert fresh.bev.seq_state() == state["bev"]
    assert fresh.parts[1].link.clock_state()["seq"] == state["groups"][0]["seq"]
    with pytest.raises(UserError, match="groups"):
        fresh.load_clock_state({**state, "groups": []})
