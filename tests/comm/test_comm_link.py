import dataclasses

import numpy as np
import pytest
import torch

from callwm.bev.frame import CHANNEL_INDEX, CHANNELS, BevFrame
from callwm.comm.latent_view import layer_decoder
from callwm.comm.link import V2VLink, within_reach
from callwm.comm.message import LatentFormat
from callwm.config import CommConfig
from callwm.errors import UserError

FRAME = BevFrame(size=64)
FMT = LatentFormat(deter=256, max_waypoints=4)
SHARED, INTENT = CHANNEL_INDEX["shared"], CHANNEL_INDEX["intentions"]


_LATENTS: dict = {}


@torch.no_grad()
def latents(wm, n, seed):
    """Real (z, h) of the world model after one posterior step on random BEVs."""
    if (id(wm), n, seed) in _LATENTS:
        return _LATENTS[id(wm), n, seed]
    g = torch.Generator().manual_seed(seed)
    obs = (torch.rand(n, 8, 32, 32, generator=g) > 0.9).to(torch.uint8) * 255
    s = wm.step(
        obs, wm.initial(n), torch.zeros(n, dtype=torch.long), torch.ones(n, dtype=torch.bool)
    )
    _LATENTS[id(wm), n, seed] = s.z_indices.numpy(), s.h.numpy()
    return _LATENTS[id(wm), n, seed]


def make_link(intentions=True, **cfg):
    """Today's wire format, h in every message (keyframes: test_comm_keyframes.py)."""
    cfg = dataclasses.replace(CommConfig(h_wire="full"), **cfg)
    return V2VLink(cfg, FRAME, FMT, np.random.default_rng(0), intentions)


def step(link, state, wm, ranges, extra=(), seed=0):
    rows = np.flatnonzero(within_reach(state, 60.0))
    z, h = latents(wm, len(rows), seed)
    link.send(state, rows, z, h, np.asarray(ranges, float), list(extra))
    bev = np.zeros((len(state.agent_rows), len(CHANNELS), 64, 64), np.uint8)
    return link.deliver(state, bev, layer_decoder(wm, FRAME))


def test_within_reach_selects_connected_vehicles_near_agents(state_factory):
    s = state_factory([[0, 0], [10, 0], [50, 0], [12, 3]], agents=(0,), connected=[1, 1, 1, 0])
    assert within_reach(s, 20.0).tolist() == [True, True, False, False]


def test_lss_and_lsi_fuse_only_neighbours_in_range(state_factory, world_model):
    s = state_factory([[0, 0], [8, 0], [40, 0], [100, 0]], agents=(0, 3))
    for intentions in (False, True):
        link = make_link(intentions)
        out = step(link, s, world_model, [20.0, 20.0])
        assert out[0, SHARED].any()  # agent 0 hears vehicle 1 (8 m)
        assert not out[1].any()  # agent at x=100 hears no one within 20 m
        assert out[0, INTENT].any() == intentions
        # bytes on air: only vehicle 1 is heard by anyone; lsi carries its waypoints
        n_wp = 4 if intentions else 0  # all 4 waypoints (3-12 m ahead) fit the 20 m ahead
        assert link.meter.on_air == link.codec.length(n_wp)


def test_bytes_on_air_match_the_codec_sizes(state_factory, world_model):
    s = state_factory([[0, 0], [8, 0], [5, 3], [40, 0]], agents=(0,))
    link = make_link(True)
    step(link, s, world_model, [20.0])
    # vehicles 1 and 2 are heard; each carries its waypoints inside its 20 m forward window
    assert link.meter.messages == 2
    assert link.meter.on_air == 2 * link.codec.length(4)


def phantom(sender_id, ghost, wm, auth):
    """A forged message: a vehicle that is not there, 6 m ahead of agent 0, tagged by a
    forger with credentials of its own making (its own run authority)."""
    z, h = latents(wm, 1, seed=99)
    fake = V2VLink(CommConfig(auth=auth, h_wire="full"), FRAME, FMT, np.random.default_rng(1), True)
    m = fake.messages(ghost, np.array([0]), z, h)
    m = dataclasses.replace(m, sender=np.array([sender_id]), seq=np.array([10**6]))
    return fake.codec.encode(m)[0]


@pytest.mark.parametrize("auth", ["none", "hmac", "ed25519", "ecdsa-p256"])
def test_forged_phantom_vehicle_changes_nothing_when_authenticated(
    state_factory, world_model, auth
):
    s = state_factory([[0, 0], [30, 10]], agents=(0,))  # vehicle 11 is out of range
    ghost_pose = state_factory([[6, -2]])  # where the phantom claims to be
    clean = step(make_link(auth=auth), s, world_model, [15.0])
    assert not clean[0, SHARED].any()
    for claimed in (11, 99):  # a certified vehicle's id, and an id nobody holds
        attacked = make_link(auth=auth)
        forged = phantom(claimed, ghost_pose, world_model, auth)
        out = step(attacked, s, world_model, [15.0], extra=[(forged, np.array([6.0, -2.0]))])
        if auth != "none":
            assert np.array_equal(out, clean)
            assert attacked.rejected == {"tag": 1}
            assert attacked.keyring.cached == (claimed == 11)  # only certified senders' keys
        else:
            assert out[0, SHARED].any() and out[0, INTENT].any()
            assert attacked.accepted == 1


def test_replayed_and_far_claims_are_dropped(state_factory, world_model):
    link = make_link(True)
    none = np.zeros(0, int), np.zeros((0, FMT.groups), int), np.zeros((0, FMT.deter), np.float32)
    s0 = state_factory([[0, 0], [8, 0]], agents=(0,), step=0)
    (sent,) = link.send(s0, np.array([1]), *latents(world_model, 1, 0), np.array([15.0]))
    assert link.receive(s0)[1].sum() == 1
    # one step later an attacker near the agent re-broadcasts the captured bytes
    s1 = state_factory([[1, 0], [9, 0]], agents=(0,), step=1)
    link.send(s1, *none, np.array([15.0]), [(sent, np.array([3.0, 0.0]))])
    assert not link.receive(s1)[1].any()
    assert link.rejected == {"replay": 1}
    # an authentic sender whose message claims a pose 40 m away over a 15 m link
    liar = state_factory([[0, 0], [40, 0]], agents=(0,), step=2)
    (lie,) = link.codec.encode(link.messages(liar, np.array([1]), *latents(world_model, 1, 0)))
    link.send(liar, *none, np.array([15.0]), [(lie, np.array([8.0, 0.0]))])
    assert not link.receive(liar)[1].any()
    assert link.rejected == {"replay": 1, "range": 1}


def test_thirty_percent_loss_keeps_running_and_degrades_in_proportion(state_factory, world_model):
    rng = np.random.default_rng(5)
    pos = np.column_stack([rng.uniform(-15, 15, 30), rng.uniform(-6, 6, 30)])
    agents = tuple(range(5))

    def run(drop):
        link = make_link(True, drop_prob=drop, max_age_steps=100)
        fused = []
        for t in range(10):
            s = state_factory(pos + [t * 1.0, 0.0], agents=agents, step=t)
            fused.append(step(link, s, world_model, np.full(5, 12.0)))
        links = link.meter.delivered / link.codec.length(4)
        return link, np.array(fused), links

    lossless, clean, _ = run(0.0)
    lossy, degraded, _ = run(0.3)
    ratio = lossy.accepted / lossless.accepted
    assert 0.6 < ratio < 0.8  # about 70% of the links survive
    assert not lossy.rejected  # lost messages are simply absent, nothing malformed
    # the shared picture shrinks less than the link count: neighbours overlap
    cover = (degraded[:, :, SHARED] > 0).sum() / (clean[:, :, SHARED] > 0).sum()
    assert ratio <= cover <= 1.0


def test_states_with_fewer_or_more_waypoints_than_the_format(state_factory, world_model):
    for planned in (2, 7):  # the format carries at most 4
        s = state_factory([[0, 0], [8, 0]], agents=(0,), waypoints=planned)
        link = make_link(True)
        step(link, s, world_model, [20.0])
        assert link.meter.on_air == link.codec.length(min(planned, FMT.max_waypoints))


@pytest.mark.parametrize("max_age", [2, 3])
def test_latency_delays_fusion(state_factory, world_model, max_age):
    link = make_link(True, latency_steps=2, max_age_steps=max_age)
    got = []
    for t in range(4):
        s = state_factory([[t, 0], [8 + t, 0]], agents=(0,), step=t)
        got.append(bool(step(link, s, world_model, [20.0])[0, SHARED].any()))
    assert got == [False, False, True, True]
    assert link.rejected == {}


def test_a_max_age_below_the_latency_is_refused():
    # every message would arrive stale
    with pytest.raises(UserError, match="comm.max_age_steps"):
        make_link(True, latency_steps=2, max_age_steps=1)


def test_each_message_is_decoded_once_for_all_its_receivers(state_factory, world_model):
    # three agents around one sender: one decode, three fused copies
    s = state_factory([[0, 0], [10, 0], [5, 3.5], [5, -3.5]], agents=(0, 2, 3))
    link = make_link(False)
    rows = np.array([1])
    link.send(s, rows, *latents(world_model, 1, 0), np.full(3, 20.0))
    calls = []
    decode = layer_decoder(world_model, FRAME)

    def counting(z, h):
        calls.append(len(z))
        return decode(z, h)

    bev = np.zeros((3, len(CHANNELS), 64, 64), np.uint8)
    out = link.deliver(s, bev, counting)
    assert calls == [1] and link.accepted == link.fused == 3
    assert out[:, SHARED].any(axis=(1, 2)).all()


def test_senders_out_of_window_reach_are_not_decoded(state_factory, world_model):
    # a 100 m range hears a sender 80 m ahead, whose window cannot meet the agent's
    s = state_factory([[0, 0], [8, 0], [80, 0]], agents=(0,))
    link = make_link(True)
    link.send(s, np.array([1, 2]), *latents(world_model, 2, 0), np.array([100.0]))
    calls = []
    decode = layer_decoder(world_model, FRAME)
    bev = np.zeros((1, len(CHANNELS), 64, 64), np.uint8)
    link.deliver(s, bev, lambda z, h: calls.append(len(z)) or decode(z, h))
    assert calls == [1] and link.accepted == 2 and link.fused == 1


def test_a_recorded_message_is_stale_after_an_episode_reset(state_factory, world_model):
    link = make_link(True, max_age_steps=5)
    none = np.zeros(0, int), np.zeros((0, FMT.groups), int), np.zeros((0, FMT.deter), np.float32)
    s0 = state_factory([[0, 0], [8, 0]], agents=(0,), step=3)
    (recorded,) = link.send(s0, np.array([1]), *latents(world_model, 1, 0), np.array([15.0]))
    assert link.receive(s0)[1].sum() == 1
    # the episode's clock and steps restart; the run's clock goes on past max_age
    link.reset()
    attacker = np.array([3.0, 0.0])
    s1 = state_factory([[0, 0], [8, 0]], agents=(0,), step=0)
    link.send(s1, *none, np.array([15.0]), [(recorded, attacker)])
    assert not link.receive(s1)[1].any()
    assert link.rejected == {"stale": 1}
    # the sender's own next message goes on from its last number and is accepted
    (nxt,) = link.send(s1, np.array([1]), *latents(world_model, 1, 0), np.array([15.0]))
    assert link.codec.decode([nxt])[0].seq.tolist() == [1]
    assert link.receive(s1)[1].sum() == 1
    # within the episode a copy of it is a replay; once older than max_age, the table
    # forgets the pair, and a copy is stale
    s2 = state_factory([[0, 0], [8, 0]], agents=(0,), step=1)
    link.send(s2, *none, np.array([15.0]), [(nxt, attacker)])
    assert not link.receive(s2)[1].any()
    assert link.rejected == {"stale": 1, "replay": 1}
    s9 = state_factory([[0, 0], [8, 0]], agents=(0,), step=9)
    link.send(s9, *none, np.array([15.0]), [(nxt, attacker)])
    assert not link.receive(s9)[1].any()
    assert link.rejected == {"replay": 1, "stale": 2}
    assert len(link.admission) == 0


def test_a_recorded_message_is_refused_after_a_resume(state_factory, world_model):
    # a resumed run builds its sharing anew: a new run authority and new credentials
    s0 = state_factory([[0, 0], [8, 0]], agents=(0,), step=3)
    (recorded,) = make_link(True).send(
        s0, np.array([1]), *latents(world_model, 1, 0), np.array([15.0])
    )
    resumed = make_link(True)
    none = np.zeros(0, int), np.zeros((0, FMT.groups), int), np.zeros((0, FMT.deter), np.float32)
    resumed.send(s0, np.array([1]), *latents(world_model, 1, 0), np.array([15.0]))  # certified
    resumed.send(s0, *none, np.array([15.0]), [(recorded, np.array([3.0, 0.0]))])
    assert resumed.receive(s0)[1].sum() == 1  # the live message only
    assert resumed.rejected == {"tag": 1}
