"""Attacks on the V2V link that must stay refused: reflection, replays through the env
API across resets, id-swapped certificates, forced keyframes, refused keyframes that
would steer a chain, non-finite rolled h, chain flooding under ``none``, and damaged run
files (docs/reliability.md)."""

import dataclasses
import json
import pickle

import numpy as np
import pytest
import torch

from callwm.bev.frame import CHANNEL_INDEX, CHANNELS, BevFrame
from callwm.bev.observer import make_observer
from callwm.cli import main
from callwm.comm import keyframes
from callwm.comm.auth import P256_ORDER, Keyring
from callwm.comm.codec import Codec
from callwm.comm.keyframes import Chains
from callwm.comm.latent_fusion import LatentFusion
from callwm.comm.latent_view import roll
from callwm.comm.link import V2VLink
from callwm.comm.message import LatentFormat, Messages, Requests
from callwm.config import CommConfig, load_config
from callwm.errors import UserError
from callwm.marl.checkpoints import RANGES, load_ranges, ranges_state
from callwm.runs import save_run_config
from callwm.sim.env import make_env

FRAME = BevFrame(size=64)
FMT = LatentFormat(deter=256, max_waypoints=4)  # the XS world model's h
SCHEMES = ["none", "hmac", "ed25519", "ecdsa-p256"]
SIGNED = ["ed25519", "ecdsa-p256"]
NONE = np.zeros(0, int), np.zeros((0, FMT.groups), int), np.zeros((0, FMT.deter), np.float32)


@torch.no_grad()
def latents(wm, n, seed=0):
    """Real (z, h) of the world model after one posterior step on random BEVs."""
    if not n:
        return NONE[1], NONE[2]
    g = torch.Generator().manual_seed(seed)
    obs = (torch.rand(n, len(CHANNELS), 32, 32, generator=g) > 0.9).to(torch.uint8) * 255
    s = wm.step(
        obs, wm.initial(n), torch.zeros(n, dtype=torch.long), torch.ones(n, dtype=torch.bool)
    )
    return s.z_indices.numpy(), s.h.numpy()


def make_link(wm, **cfg):
    cfg = dataclasses.replace(CommConfig(h_wire="full"), **cfg)
    keyed = cfg.h_wire == "keyframe"
    return V2VLink(
        cfg, FRAME, FMT, np.random.default_rng(0), True, roll=roll(wm) if keyed else None
    )


def blank_layers(z, h):
    """Decoded vehicle layers, empty: what is drawn from them does not matter here."""
    return np.zeros((len(z), FRAME.size, FRAME.size), np.uint8)


def fuse(link, state, wm, rows, ranges, extra=()):
    """One step: the vehicles at ``rows`` send, the agents receive and draw."""
    z, h = latents(wm, len(rows))
    sent = link.send(state, np.asarray(rows, int), z, h, np.asarray(ranges, float), list(extra))
    bev = np.zeros((len(state.agent_rows), len(CHANNELS), 64, 64), np.uint8)
    return sent, link.deliver(state, bev, blank_layers)


def _keyframe(sender, seq, time_ms, h, keyframe=True, action=0):
    m = len(sender)
    return Messages(
        sender=np.asarray(sender, np.int64),
        seq=np.asarray(seq, np.int64),
        time_ms=np.full(m, time_ms, np.int64),
        pose=np.zeros((m, 3), np.float32),
        z=np.zeros((m, FMT.groups), np.int64),
        h=np.asarray(h, np.float32).reshape(m, FMT.deter),
        waypoints=np.zeros((m, FMT.max_waypoints, 2), np.int64),
        n_waypoints=np.zeros(m, np.int64),
        action=np.full(m, action, np.int64),
        keyframe=np.full(m, keyframe),
    )


# ---------------------------------------------------------------- 1. reflection


@pytest.mark.parametrize("auth", SCHEMES)
def test_an_agents_own_message_reflected_back_is_refused(state_factory, world_model, auth):
    link = make_link(world_model, auth=auth)
    s0 = state_factory([[0, 0], [60, 0]], agents=(0,), step=0)
    (own,), _ = fuse(link, s0, world_model, [0], [15.0])  # the agent's own message
    s1 = state_factory([[1, 0], [61, 0]], agents=(0,), step=4)  # 0.4 s later
    radio = (own, np.array([5.0, 0.0]))  # an outsider re-broadcasts it next to the agent
    _, out = fuse(link, s1, world_model, [], [15.0], [radio])
    assert link.rejected == {"self": 1} and link.accepted == 0
    assert not out[0, CHANNEL_INDEX["intentions"]].any()
    assert not out[0, CHANNEL_INDEX["shared"]].any()


# ---------------------------------------------------------------- 2. clocks across resets


def test_a_world_reset_behind_the_links_back_restarts_no_clock(state_factory, world_model):
    link = make_link(world_model, max_age_steps=5, latency_steps=1)
    clocks, recorded = [], []
    for t in range(5):  # episode 1
        s = state_factory([[0, 0], [8, 0]], agents=(0,), step=t)
        sent, _ = fuse(link, s, world_model, [1], [15.0])
        clocks.append(link.clock_ms(s))
        recorded += sent
    for t in range(3):  # episode 2: the world restarted at step 0, nobody told the link
        s = state_factory([[0, 0], [8, 0]], agents=(0,), step=t)
        radio = [(p, np.array([4.0, 0.0])) for p in recorded]
        fuse(link, s, world_model, [], [15.0], radio if t == 0 else ())
        clocks.append(link.clock_ms(s))
    assert np.all(np.diff(clocks) > 0)  # on across the reset
    # an episode starts more than max_age after the last: every recording is stale; the
    # message of step 4, in flight at the reset, went with its episode
    assert clocks[5] - clocks[4] > 500
    assert link.accepted == 4 and link.rejected == {"stale": 5}


def test_an_env_reset_through_its_api_keeps_the_run_clock_and_refuses_recordings(world_model):
    cfg = load_config(
        "smoke",
        overrides=[
            "setting=lsi",
            "sim.vehicles=20",
            "comm.policy=fixed",
            "comm.fixed_range=40",
            "comm.auth=hmac",
        ],
    )
    fusion = LatentFusion(cfg, world_model, np.random.default_rng(0))
    link = fusion.link
    recorded, clocks, radio, taken = [], [], [], []
    send, receive = link.send, link.receive

    def tapped(state, rows, *args, **kwargs):  # an attacker's radio beside the agents
        clocks.append(link.clock_ms(state))
        agent = state.pos[state.agent_rows[0]]
        extra = [(p, agent + 2.0) for p in radio]
        sent = send(state, rows, *args, extra=extra, **kwargs)
        recorded.extend(sent[: len(sent) - len(extra)])
        return sent

    def accepted(state):  # the (sender, seq) of every message some agent accepted
        msgs, ok = receive(state)
        taken.extend(zip(msgs.sender.tolist(), msgs.seq.tolist(), strict=True))
        return msgs, ok

    link.send, link.receive = tapped, accepted
    env = make_env(cfg, observer=make_observer(cfg, fusion=fusion))
    try:
        env.reset(seed=0)
        for _ in range(5):
            env.step({})
        assert taken
        env.reset()  # the PettingZoo API: the rollout's reset of the link is not called
        radio, taken = list(recorded), []
        for _ in range(2):
            env.step({})
    finally:
        env.close()
    assert np.all(np.diff(clocks) > 0)
    replayed, _, _ = link.codec.decode(radio)
    assert len(replayed) > 10
    assert not set(zip(replayed.sender.tolist(), replayed.seq.tolist(), strict=True)) & set(taken)
    assert link.rejected["stale"] >= len(replayed)


def test_a_resumed_link_goes_on_from_the_saved_clock_and_numbers(state_factory, world_model):
    before = make_link(world_model, auth="none", max_age_steps=5)
    recorded = []
    for t in range(4):
        s = state_factory([[0, 0], [8, 0]], agents=(0,), step=t)
        recorded += fuse(before, s, world_model, [1], [15.0])[0]
    saved = json.loads(json.dumps(before.clock_state()))  # as progress.json holds it
    resumed = make_link(world_model, auth="none", max_age_steps=5)  # a new process
    resumed.load_clock_state(saved)
    s = state_factory([[0, 0], [8, 0]], agents=(0,), step=4)
    radio = [(p, np.array([4.0, 0.0])) for p in recorded]
    (nxt, *_), _ = fuse(resumed, s, world_model, [1], [15.0], radio)
    assert resumed.clock_ms(s) > before.clock_ms(s) + 500
    assert resumed.codec.decode([nxt])[0].seq.tolist() == [4]  # vehicle 11 numbers on
    assert resumed.accepted == 1 and resumed.rejected == {"stale": 4}  # under none too
    for damaged in ([], {"clock_ms": "x"}, {**saved, "seq": [1.5]}):
        with pytest.raises(UserError, match="clock state"):
            resumed.load_clock_state(damaged)


# ---------------------------------------------------------------- 3. certificates


@pytest.mark.parametrize("scheme", SIGNED)
def test_a_certificate_counts_only_for_the_id_it_names(scheme):
    ring = Keyring(scheme)
    codec = Codec(FMT, ring)
    ring.tag(7, b"enrol")  # vehicle 7 is certified
    certs = ring.authority.certificates
    certs[8] = certs[7]  # 7's genuine certificate, offered under id 8
    body = Codec(FMT).encode(_keyframe([8], [1], 0, np.zeros(FMT.deter)))[0]  # untagged
    forged = body + ring.tag(7, body)  # 7 signs the message that claims to be 8's
    assert not ring.verify(8, body, forged[-codec.tag_bytes :])
    decoded, _, rejected = codec.decode([forged])
    assert len(decoded) == 0 and rejected == {"tag": 1}
    assert ring.cached == 0  # 8's key was never trusted


# ---------------------------------------------------------------- 4. forced keyframes


def _forcing_run(wm, make_state, requester_x, steps=15, attack=True, every=5):
    """Agent 10 at x = 0 hears senders 11 and 12; agent 13 at ``requester_x`` (certified:
    it signs with its own credential) asks both for a keyframe every step through a radio
    beside them. Returns the link and the keyframes each step."""
    link = make_link(wm, h_wire="keyframe", keyframe_every=every, resync=True)
    z, h = latents(wm, 2)  # what the senders say does not change a keyframe's size
    keys = []
    for t in range(steps):
        pos = [[t, 0], [8 + t, 0], [12 + t, 0], [requester_x + t, 0]]
        s = make_state(pos, agents=(0, 3), step=t)
        if attack and t:
            ask = Requests(
                sender=np.array([13, 13]),
                seq=np.array([t, t]),
                time_ms=np.full(2, link.clock_ms(s)),
                target=np.array([11, 12]),
            )
            radio = s.pos[[1, 2]] + 1.0
            link.resync.channel.send(
                t - 1,
                link.codec.encode_requests(ask),
                np.array([13, 13]),
                radio,
                np.array([11, 12]),
                s.pos[[1, 2]],
                np.full(2, 20.0),
            )
        sent = link.send(s, np.array([1, 2]), z, h, np.full(2, 20.0), actions=np.full(2, t % 15))
        keys.append(sum(link.codec.kind(p) == "keyframe" for p in sent))
        bev = np.zeros((2, len(CHANNELS), 64, 64), np.uint8)
        link.deliver(s, bev, lambda z, h: np.zeros((len(z), 64, 64), np.uint8))
    return link, keys


def test_a_far_requester_forces_no_keyframe(world_model, state_factory):
    quiet, base = _forcing_run(world_model, state_factory, 500.0, attack=False)
    link, keys = _forcing_run(world_model, state_factory, 500.0)
    assert keys == base  # 500 m away: every request refused
    assert link.rejected["request_range"] == 2 * 14
    assert link.meter.on_air == quiet.meter.on_air  # not a byte more from the senders


def test_a_near_requester_forces_at_most_one_keyframe_per_period(world_model, state_factory):
    _, base = _forcing_run(world_model, state_factory, 5.0, attack=False)
    link, keys = _forcing_run(world_model, state_factory, 5.0)
    # senders 11 and 12 keyframe at 0, 5, 10 on their own; the requester adds at most
    # one per sender and period (3 periods in 15 steps)
    assert sum(base) == 6
    assert sum(keys) <= sum(base) + 2 * 3
    assert link.rejected["request_often"] > 0


# ---------------------------------------------------------------- 5. refused keyframes


def test_a_keyframe_no_receiver_accepted_moves_no_chain(world_model):
    chains = Chains(roll(world_model), max_age_ms=500, h_bound=FMT.h_bound)
    rx = np.array([10])
    honest = np.full(FMT.deter, 0.1)
    chains.follow(0, rx, _keyframe([11], [0], 0, honest), np.ones((1, 1), bool))
    # a keyframe with another h, refused (e.g. stale) by every receiver
    stale = _keyframe([11], [1], -900, np.full(FMT.deter, 0.9))
    chains.follow(100, rx, stale, np.zeros((1, 1), bool))
    delta = _keyframe([11], [1], 100, np.zeros(FMT.deter), keyframe=False, action=3)
    msgs, ok = chains.follow(100, rx, delta, np.ones((1, 1), bool))
    z0 = np.zeros((1, FMT.groups), np.int64)
    want = roll(world_model)(honest[None].astype(np.float32), z0, np.array([3]))
    assert ok.all() and np.allclose(msgs.h, want, atol=1e-6)


def test_chains_under_none_stay_bounded_in_count_and_age(state_factory, world_model, monkeypatch):
    monkeypatch.setattr(keyframes, "MAX_CHAINS", 16)
    link = make_link(world_model, auth="none", h_wire="keyframe", max_age_steps=5)
    forger = Codec(FMT)
    h = np.zeros((40, FMT.deter))
    for t in range(12):
        s = state_factory([[0, 0]], agents=(0,), step=t)
        now = link.clock_ms(s)
        fake = np.arange(40) + 1000 * (t + 1)  # 40 new forged senders a step
        future = forger.encode(_keyframe(fake, [0] * 40, now + 10_000, h))
        timely = forger.encode(_keyframe(fake + 500, [0] * 40, now, h)) if t < 6 else []
        radio = [(p, np.array([1.0, 0.0])) for p in future + timely]
        link.send(s, *NONE, np.array([15.0]), radio)
        link.receive(s)
        assert len(link.chains) <= 16
    assert link.rejected["stale"] == 12 * 40  # the future-stamped: refused, never tracked
    assert len(link.chains) == 0  # the timely ones aged out after max_age


# ---------------------------------------------------------------- 6. h on the wire and rolled


@pytest.mark.parametrize("h_dtype", ["float16", "float32", "int8"])
def test_a_huge_finite_h_is_refused_on_the_wire(h_dtype):
    fmt = dataclasses.replace(FMT, h_dtype=h_dtype)
    codec = Codec(fmt, Keyring("hmac"))
    big = 1e30 if h_dtype != "float16" else 6e4  # finite in its precision
    m = _keyframe([3, 4], [0, 0], 0, np.zeros((2, FMT.deter)))
    h = m.h.copy()
    h[0, 5] = big
    decoded, idx, rejected = codec.decode(codec.encode(dataclasses.replace(m, h=h)))
    assert idx.tolist() == [1] and rejected == {"value": 1}


def test_a_rolled_h_that_turns_non_finite_is_decoded_nowhere(world_model):
    # past the wire's bound (here none), the check after each roll still holds
    chains = Chains(roll(world_model), max_age_ms=500, h_bound=FMT.h_bound)
    rx, yes = np.array([10]), np.ones((1, 1), bool)
    chains.follow(0, rx, _keyframe([11], [0], 0, np.full(FMT.deter, 1e30)), yes)
    delta = _keyframe([11], [1], 100, np.zeros(FMT.deter), keyframe=False)
    msgs, ok = chains.follow(100, rx, delta, yes)
    assert not ok.any() and chains.broken == 1 and len(chains) == 0
    assert np.isfinite(msgs.h).all()


# ---------------------------------------------------------------- 7. damaged run files


DAMAGE = {
    "torn": '{"policy": "call", "ran',
    "a list": "[]",
    "no policy": '{"ranges": [10.0]}',
    "ranges a string": '{"policy": "fixed", "ranges": "x"}',
    "an unknown policy": '{"policy": "wide", "ranges": [1.0]}',
    "call without its counts": '{"policy": "call", "ranges": [5.0], "step": 3}',
}


@pytest.mark.parametrize("damage", list(DAMAGE))
def test_a_damaged_ranges_json_is_one_line_naming_the_file(tmp_path, damage):
    (tmp_path / RANGES).write_text(DAMAGE[damage])
    with pytest.raises(UserError) as err:
        load_ranges(tmp_path)
    msg = str(err.value)
    assert str(tmp_path / RANGES) in msg and "\n" not in msg


def test_evaluate_with_a_damaged_ranges_json_exits_2_with_one_line(tmp_path, capsys):
    run = tmp_path / "run"
    run.mkdir()
    save_run_config(run, load_config("smoke", overrides=["setting=lsi"]))
    (run / RANGES).write_text(DAMAGE["ranges a string"])
    assert main(["evaluate", str(run)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("callwm: error:") and RANGES in err and "\n" not in err


@pytest.mark.parametrize("ranges", [{"ranges": [10.0]}, {"policy": "call"}, []])
def test_a_progress_json_whose_ranges_are_damaged_is_one_line_naming_it(tmp_path, ranges):
    with pytest.raises(UserError, match="progress.json' is damaged"):
        ranges_state(ranges, tmp_path / "progress.json")


# ---------------------------------------------------------------- 8. smaller ones


def test_the_high_s_twin_of_an_ecdsa_signature_is_refused():
    ring = Keyring("ecdsa-p256")
    codec = Codec(FMT, ring)
    data = codec.encode(_keyframe([5], [0], 0, np.zeros((1, FMT.deter))))[0]
    s = int.from_bytes(data[-32:], "big")
    assert s <= P256_ORDER // 2  # sent in low-s form
    twin = data[:-32] + (P256_ORDER - s).to_bytes(32, "big")  # (r, n - s) verifies too
    assert len(codec.decode([data])[0]) == 1
    assert codec.decode([twin])[2] == {"tag": 1}


@pytest.mark.parametrize("tag_bytes", [4, 7])
def test_hmac_tags_below_8_bytes_are_refused(tag_bytes):
    with pytest.raises(UserError, match="between 8 and 32"):
        Keyring("hmac", tag_bytes)
    with pytest.raises(UserError, match="comm.tag_bytes"):
        load_config("smoke", overrides=["comm.auth=hmac", f"comm.tag_bytes={tag_bytes}"])


@pytest.mark.parametrize("auth", ["hmac", "ed25519"])
def test_an_lsi_env_pickles_without_its_credentials(world_model, auth):
    cfg = load_config("smoke", overrides=["setting=lsi", f"comm.auth={auth}"])
    fusion = LatentFusion(cfg, world_model, np.random.default_rng(0))
    fusion.link.keyring.tag(7, b"enrol")
    authority = fusion.link.keyring.authority
    env = make_env(cfg, observer=make_observer(cfg, fusion=fusion))
    data = pickle.dumps(env)
    if auth == "hmac":
        assert authority._secret not in data
    else:
        private = fusion.link.keyring._own[7].private_bytes_raw()
        assert private not in data
    copy = pickle.loads(data).observer.fusion
    assert copy.link.keyring.authority is not authority and not copy.link.keyring._own
    for holder in (fusion.link.keyring, authority, fusion.link):
        with pytest.raises(TypeError, match="credentials"):
            pickle.dumps(holder)


def test_with_max_age_equal_to_latency_a_resync_request_is_answered(world_model, state_factory):
    link = make_link(
        world_model, h_wire="keyframe", resync=True, latency_steps=1, max_age_steps=1,
        keyframe_every=1000,
    )  # fmt: skip
    (z, h), kinds = latents(world_model, 1), []
    for t in range(8):
        s = state_factory([[t, 0], [8 + t, 0]], agents=(0,), step=t)
        link.channel.drop_prob = 1.0 if t == 0 else 0.0  # the first keyframe is lost
        (sent,) = link.send(s, np.array([1]), z, h, np.array([20.0]), actions=np.array([t]))
        kinds.append(link.codec.kind(sent))
        link.receive(s)
    assert kinds.count("keyframe") == 2  # the first, and the one the request asked for
    assert "request_stale" not in link.rejected
