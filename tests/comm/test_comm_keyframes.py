import dataclasses

import numpy as np
import pytest
import torch

from callwm.bev.frame import CHANNELS, BevFrame
from callwm.comm.auth import Keyring
from callwm.comm.codec import Codec
from callwm.comm.keyframes import KeyframeSchedule
from callwm.comm.latent_view import roll
from callwm.comm.link import V2VLink
from callwm.comm.message import LatentFormat, Requests
from callwm.comm.senders import SenderStates
from callwm.config import CommConfig

FRAME = BevFrame(size=64)
FMT = LatentFormat(deter=256, max_waypoints=4)  # the XS world model's h
# results/2026-12-15-keyframe-drift.json: a float16 keyframe rolled forward in float32
# stays about as close as float16's rounding of h (2.4e-4 for |h| < 1), what today's
# format adds at every step; twice that bound
TOLERANCE = 5e-4


class Lose:
    """A channel's random draws that lose the copies of the receivers ``rows`` (agent
    rows) and no others."""

    def __init__(self, rows):
        self.rows = list(rows)

    def random(self, shape):
        out = np.ones(shape)
        out[self.rows] = 0.0
        return out


class Run:
    """A sender vehicle (id 11) driving past agent 10 (and agent 12 with ``receivers=2``),
    its h from the world model; the keyframe wire format without resync requests unless
    told otherwise."""

    def __init__(self, world_model, state_factory, receivers=1, **cfg):
        cfg = dataclasses.replace(CommConfig(h_wire="keyframe", resync=False), **cfg)
        self.link = V2VLink(cfg, FRAME, FMT, np.random.default_rng(0), True, roll=roll(world_model))
        self.senders, self.state_factory = SenderStates(world_model), state_factory
        self.receivers = receivers
        self.rng = np.random.default_rng(3)
        self.decoded: dict[int, np.ndarray] = {}  # sender seq -> the h its receiver decoded
        self.sent: list[np.ndarray] = []  # the sender's own h, by seq

    def send(self, t, extra=(), lose=()):
        """The sender's message of step ``t``; the receivers ``lose`` (agent rows) lose it."""
        s = self.state(t)
        bev = (self.rng.random((1, len(CHANNELS), 32, 32)) > 0.9).astype(np.uint8) * 255
        action = self.rng.integers(0, 15, 1)
        z, h = self.senders.step(s.ids[[1]], bev, action)
        self.sent.append(h[0])
        channel = self.link.channel
        channel.rng, channel.drop_prob = Lose(lose), 0.5
        ranges = np.full(self.receivers, 20.0)
        sent = self.link.send(s, np.array([1]), z, h, ranges, extra, action)
        return s, sent[:1]

    def state(self, t):
        pos = [[t, 0], [8 + t, 0], [t, 3]][: 1 + self.receivers]
        return self.state_factory(pos, agents=(0, 2)[: self.receivers], step=t)

    def pause(self, t):
        """Step ``t`` without the sender's message (it is out of every agent's reach)."""
        s, z, h = self.state(t), np.zeros((0, FMT.groups), np.int64), np.zeros((0, FMT.deter))
        self.link.send(s, np.zeros(0, np.int64), z, h, np.full(self.receivers, 20.0))
        self.link.receive(s)

    def fuse(self, s):
        def decode(z, h):
            seq = len(self.sent) - 1
            self.decoded[seq] = h[0]
            return np.zeros((len(z), FRAME.size, FRAME.size), np.uint8)

        bev = np.zeros((self.receivers, len(CHANNELS), FRAME.size, FRAME.size), np.uint8)
        self.link.deliver(s, bev, decode)

    def take(self, s):
        """Per receiver, the h it took in of this step's message, or None."""
        msgs, accepted = self.link.receive(s)
        return [msgs.h[row][0] if row.any() else None for row in accepted]


def test_a_delta_chain_reproduces_the_senders_h(world_model, state_factory):
    run = Run(world_model, state_factory, keyframe_every=1000)
    for t in range(40):
        run.fuse(run.send(t)[0])
    kinds = run.link.meter.kind_messages
    assert kinds == {"keyframe": 1, "delta": 39}
    assert sorted(run.decoded) == list(range(40))
    err = np.abs(np.stack([run.decoded[i] - run.sent[i] for i in range(40)]))
    assert err.max() <= TOLERANCE
    assert np.abs(run.decoded[39] - run.decoded[0]).max() > 0.01  # h moved on
    assert run.link.chains.rolled == 39


def test_a_lost_delta_stops_decoding_until_the_next_keyframe(world_model, state_factory):
    run = Run(world_model, state_factory, keyframe_every=5)
    for t in range(12):
        s, _ = run.send(t)
        if t == 2:
            run.link.channel.receive(s.step)  # the radio loses this step's delta
            continue
        run.fuse(s)
    # keyframes at 0, 5, 10; 3 and 4 follow a lost delta, so nothing decodes until 5
    assert sorted(run.decoded) == [0, 1, 5, 6, 7, 8, 9, 10, 11]
    assert run.link.rejected == {"chain": 2}
    for i in run.decoded:
        assert np.abs(run.decoded[i] - run.sent[i]).max() <= TOLERANCE


@pytest.mark.parametrize("start,lost", [(1, 1), (1, 2), (3, 1), (3, 2)])
def test_a_delta_repeats_the_steps_a_receiver_lost(world_model, state_factory, start, lost):
    whole = Run(world_model, state_factory, keyframe_every=1000, delta_history=3)
    lossy = Run(world_model, state_factory, keyframe_every=1000, delta_history=3)
    missed = range(start, start + lost)
    for t in range(8):
        for run in (whole, lossy):
            s, _ = run.send(t)
            if run is lossy and t in missed:
                run.link.channel.receive(s.step)  # the radio loses this step's delta
                continue
            run.fuse(s)
    assert sorted(lossy.decoded) == [t for t in range(8) if t not in missed]
    assert not lossy.link.rejected
    for t in lossy.decoded:  # the steps it lost rolled from the next delta's history
        assert np.abs(lossy.decoded[t] - whole.decoded[t]).max() <= TOLERANCE
        assert np.abs(lossy.decoded[t] - lossy.sent[t]).max() <= TOLERANCE
    assert lossy.link.chains.rolled == whole.link.chains.rolled == 7  # one roll per step


def test_losing_k_deltas_in_a_row_stops_decoding_until_the_next_keyframe(
    world_model, state_factory
):
    run = Run(world_model, state_factory, keyframe_every=10, delta_history=3)
    for t in range(14):
        s, _ = run.send(t)
        if t in (3, 4, 5):
            run.link.channel.receive(s.step)
            continue
        run.fuse(s)
    # 6 carries 5 and 4, not 3: nothing decodes until the keyframe at 10
    assert sorted(run.decoded) == [0, 1, 2, 10, 11, 12, 13]
    assert run.link.rejected == {"chain": 4}


@pytest.mark.parametrize("lost", [(5,), (5, 6)])
def test_a_delta_rolls_over_a_lost_periodic_keyframe(world_model, state_factory, lost):
    whole = Run(world_model, state_factory, keyframe_every=5, delta_history=3)
    lossy = Run(world_model, state_factory, keyframe_every=5, delta_history=3)
    for t in range(9):
        for run in (whole, lossy):
            s, _ = run.send(t, lose=[0] if run is lossy and t in lost else [])
            run.fuse(s)
    assert lossy.link.meter.kind_messages == {"keyframe": 2, "delta": 7}  # keyframes 0, 5
    assert sorted(lossy.decoded) == [t for t in range(9) if t not in lost]
    assert not lossy.link.rejected
    for t in lossy.decoded:  # whole took h at 5; lossy rolled its own chain over step 5
        assert np.abs(lossy.decoded[t] - whole.decoded[t]).max() <= TOLERANCE
        assert np.abs(lossy.decoded[t] - lossy.sent[t]).max() <= TOLERANCE
    assert (whole.link.chains.rolled, lossy.link.chains.rolled) == (7, 8)


@pytest.mark.parametrize("history,lost,decodes", [(3, (5,), True), (2, (5, 6), False)])
def test_a_receiver_that_lost_a_keyframe_another_took_in_decodes_only_its_own_chain(
    world_model, state_factory, history, lost, decodes
):
    """Receiver 0 loses the keyframe at 5 (and the delta at 6), receiver 1 takes them
    in: the tracked state re-syncs to the keyframe's h, but receiver 0 decodes 7 only
    when 7 carries every step since the last message it took in (4)."""
    alone = Run(world_model, state_factory, keyframe_every=5, delta_history=history)
    both = Run(world_model, state_factory, 2, keyframe_every=5, delta_history=history)
    took = {}
    for t in range(8):
        for run in (alone, both):
            s, _ = run.send(t, lose=[0] if t in lost else [])
            if run is alone:
                run.fuse(s)
            else:
                took[t] = run.take(s)
    assert all(h1 is not None for _, h1 in took.values())  # receiver 1 lost nothing
    got = [t for t in range(8) if took[t][0] is not None]
    assert got == [t for t in range(8) if t not in lost and (decodes or t < 5)]
    assert sorted(alone.decoded) == got  # as alone, where nobody took the keyframe
    for t in got:
        assert np.abs(took[t][0] - alone.decoded[t]).max() <= TOLERANCE
        assert np.abs(took[t][0] - took[t][1]).max() <= TOLERANCE
    assert both.link.rejected == ({} if decodes else {"chain": 1})


@pytest.mark.parametrize("receivers", [1, 2])
def test_a_restart_keyframe_is_never_crossed(world_model, state_factory, receivers):
    """The sender skips step 4 and restarts at 5 (seq 4); receiver 0 loses the restart
    keyframe (receiver 1, if there, takes it in), and decodes nothing after it."""
    run = Run(world_model, state_factory, receivers, keyframe_every=1000, delta_history=3)
    took, sent = {}, {}
    for t in [0, 1, 2, 3, 5, 6, 7, 8]:
        if t == 5:
            run.pause(4)
        s, (sent[t],) = run.send(t, lose=[0] if t == 5 else [])
        took[t] = run.take(s)
    kinds = {t: run.link.codec.kind(p) for t, p in sent.items()}
    assert [t for t, kind in kinds.items() if kind == "keyframe"] == [0, 5]
    msgs, _, _ = run.link.codec.decode([sent[t] for t in (6, 7, 8)])
    # the deltas after a restart carry no step before it
    assert ((msgs.past_action >= 0).sum(axis=1)).tolist() == [0, 1, 2]
    assert [t for t in took if took[t][0] is not None] == [0, 1, 2, 3]
    assert run.link.rejected == {"chain": 3}
    if receivers == 2:
        assert all(took[t][1] is not None for t in took)


@pytest.mark.parametrize("auth", ["ed25519", "hmac"])
def test_a_delta_whose_keyframe_action_was_tampered_with_is_rejected(
    world_model, state_factory, auth
):
    """The action that led to a keyframe's step travels in the next deltas' history."""
    run = Run(world_model, state_factory, keyframe_every=3, delta_history=3, auth=auth)
    for t in range(3):
        run.fuse(run.send(t)[0])
    s, (key,) = run.send(3, lose=[0])  # the periodic keyframe
    assert run.link.codec.kind(key) == "keyframe"
    run.fuse(s)
    s, (honest,) = run.send(4, lose=[0])
    run.fuse(s)
    at = 1 + 4 + 4 + 4 + 12 + 20 + 1 + 1 + 20  # the action of history slot 0 (step 3)
    forged = honest[:at] + bytes([(honest[at] + 1) % 15]) + honest[at + 1 :]
    s, _ = run.send(5, [(forged, np.array([3.0, 0.0]))])
    run.fuse(s)
    # the forgery is refused; 5 carries steps 4 and 3 itself
    assert run.link.rejected == {"tag": 1}
    assert sorted(run.decoded) == [0, 1, 2, 5]
    assert np.abs(run.decoded[5] - run.sent[5]).max() <= TOLERANCE


@pytest.mark.parametrize("auth", ["ed25519", "hmac"])
def test_forged_and_replayed_deltas_are_rejected(world_model, state_factory, auth):
    run = Run(world_model, state_factory, keyframe_every=1000, auth=auth)
    s, _ = run.send(0)
    run.fuse(s)
    s, (delta,) = run.send(1)
    assert run.link.codec.kind(delta) == "delta"
    run.fuse(s)
    near = np.array([3.0, 0.0])
    forged = delta[:45] + bytes([(delta[45] + 1) % 15]) + delta[46:]  # another action
    s, _ = run.send(2, [(delta, near), (forged, near)])
    run.fuse(s)
    assert run.link.rejected == {"replay": 1, "tag": 1}
    assert sorted(run.decoded) == [0, 1, 2]  # the honest chain goes on


@pytest.mark.parametrize("auth", ["ed25519", "hmac"])
def test_a_delta_whose_history_was_tampered_with_is_rejected(world_model, state_factory, auth):
    run = Run(world_model, state_factory, keyframe_every=1000, delta_history=3, auth=auth)
    for t in range(2):
        run.fuse(run.send(t)[0])
    s, (delta,) = run.send(2)
    run.link.channel.receive(s.step)  # lost: the next delta's history has to carry step 2
    s, (honest,) = run.send(3)
    run.link.channel.receive(s.step)
    at = 1 + 4 + 4 + 4 + 12 + 20 + 1 + 1 + 20  # the action of history slot 0 (step 2)
    forged = honest[:at] + bytes([(honest[at] + 1) % 15]) + honest[at + 1 :]
    s, _ = run.send(4, [(forged, np.array([3.0, 0.0]))])
    run.fuse(s)
    # the forgery is refused; 4 carries steps 3 and 2 itself
    assert run.link.rejected == {"tag": 1}
    assert sorted(run.decoded) == [0, 1, 4]
    assert np.abs(run.decoded[4] - run.sent[4]).max() <= TOLERANCE


@pytest.mark.parametrize("history", [1, 3])
@pytest.mark.parametrize("auth,tag", [("ed25519", 64), ("hmac", 16), ("none", 0)])
def test_bytes_per_message_are_exact(world_model, state_factory, auth, tag, history):
    run = Run(world_model, state_factory, keyframe_every=3, auth=auth, delta_history=history)
    sizes = [len(run.send(t)[1][0]) for t in range(4)]
    wp = 7  # 4 waypoints of 14 bits
    head = 1 + 4 + 4 + 4 + 12 + 20  # header, sender, seq, timestamp, pose, z (32 x 5 bits)
    # K - 1 slots of z and action after a count, filled or not: every delta is one size
    past = {1: {}, 3: {"history": 1 + 2 * (20 + 1)}}[history]
    delta = head + 1 + sum(past.values()) + 1 + wp + tag
    # a keyframe (a restart at 0, periodic at 3) is the same size whatever K
    key = head + 2 * 256 + 1 + wp + tag
    assert sizes == [key, delta, delta, key]
    assert run.link.codec.length(4, keyframe=False) == delta
    fields = run.link.codec.split(run.send(4)[1][0])
    assert {k: len(v) for k, v in fields.items()} == {
        "header": 1,
        "sender": 4,
        "seq": 4,
        "timestamp": 4,
        "pose": 12,
        "z": 20,
        "action": 1,
        **past,
        "waypoints": 1 + wp,
        "tag": tag,
    }


@pytest.mark.parametrize("resync", [True, False])
@pytest.mark.parametrize("lost", [0, 2])
def test_a_receiver_that_lost_its_chain_asks_for_a_keyframe(
    world_model, state_factory, lost, resync
):
    """The receiver loses the message of step ``lost`` (at 0 the first keyframe), hears
    the delta of the step after, cannot decode it and asks: the sender's next message is
    a keyframe, which it decodes, and so every step after. Without resync it waits for
    the next periodic keyframe (none here)."""
    run = Run(world_model, state_factory, keyframe_every=1000, resync=resync)
    sent = {}
    for t in range(7):
        s, (sent[t],) = run.send(t, lose=[0] if t == lost else [])
        run.fuse(s)
    kinds = [t for t, p in sent.items() if run.link.codec.kind(p) == "keyframe"]
    meter = run.link.meter
    if resync:
        assert kinds == [0, lost + 2]
        assert sorted(run.decoded) == [t for t in range(7) if t not in (lost, lost + 1)]
        assert run.link.rejected == {"chain": 1}
        assert meter.kind_messages["request"] == 1
        assert meter.kind_bytes["request"] == 17 + 64  # Ed25519
        for t in run.decoded:
            assert np.abs(run.decoded[t] - run.sent[t]).max() <= TOLERANCE
    else:
        assert kinds == [0] and run.link.resync is None
        assert sorted(run.decoded) == list(range(lost))
        assert run.link.rejected == {"chain": 6 - lost}
        assert "request" not in meter.kind_messages


@pytest.mark.parametrize("auth", ["ed25519", "hmac"])
def test_forged_and_replayed_requests_trigger_no_keyframe(world_model, state_factory, auth):
    run = Run(world_model, state_factory, keyframe_every=1000, resync=True, auth=auth)
    asked = []
    encode = run.link.codec.encode_requests
    run.link.codec.encode_requests = lambda r: asked.extend(encode(r)) or asked[-len(r) :]
    sent = {}
    for t in range(8):
        s, (sent[t],) = run.send(t, lose=[0] if t == 2 else [])
        run.fuse(s)
        if t == 5:  # a replay of the request of step 3, and one with another run's key
            forged = Codec(FMT, Keyring(auth)).encode_requests(
                Requests(
                    sender=np.array([10]),
                    seq=np.array([7]),
                    time_ms=np.array([run.link.clock_ms(s)]),
                    target=np.array([11]),
                )
            )
            pos = s.pos[[0, 0]], s.pos[[1, 1]]
            run.link.resync.channel.send(
                5,
                [asked[0], *forged],
                np.array([10, 10]),
                pos[0],
                np.array([11, 11]),
                pos[1],
                np.full(2, 20.0),
            )
    kinds = [t for t, p in sent.items() if run.link.codec.kind(p) == "keyframe"]
    assert len(asked) == 1  # asked once, at 3
    assert kinds == [0, 4]  # nothing at 6
    assert run.link.rejected == {"chain": 1, "request_replay": 1, "request_tag": 1}
    assert sorted(run.decoded) == [0, 1, 4, 5, 6, 7]


def test_without_loss_resync_sends_no_request_and_the_same_bytes(world_model, state_factory):
    """Two receivers, periodic keyframes and histories: the same messages either way."""
    runs = [
        Run(world_model, state_factory, 2, keyframe_every=4, delta_history=2, resync=r)
        for r in (False, True)
    ]
    payloads = [[], []]
    for t in range(10):
        for run, out in zip(runs, payloads, strict=True):
            s, sent = run.send(t)
            out.append(sent[0])
            run.fuse(s)
    # the same messages; only the tags differ, as each run draws its own keys
    assert [p[:-64] for p in payloads[0]] == [p[:-64] for p in payloads[1]]
    for run in runs:
        assert "request" not in run.link.meter.kind_messages and not run.link.rejected
    assert runs[0].link.meter.on_air == runs[1].link.meter.on_air
    assert sorted(runs[0].decoded) == sorted(runs[1].decoded) == list(range(10))


def test_keyframes_on_restart_join_and_period():
    sched = KeyframeSchedule(every=3)
    rx = np.array([1, 2])
    both, one = np.array([[True, True], [False, False]]), np.array([[True, True], [True, False]])
    due = [sched.due(np.array([7, 8]), np.array([t, t]), rx, both).tolist() for t in range(4)]
    assert due == [[True, True], [False, False], [False, False], [True, True]]
    # receiver 2 joins sender 7's range: 7 keyframes, 8 does not
    assert sched.due(np.array([7, 8]), np.array([4, 4]), rx, one).tolist() == [True, False]
    # 8 skips a step: its chain restarts
    assert sched.due(np.array([7]), np.array([5]), rx, one[:, :1]).tolist() == [False]
    assert sched.due(np.array([7, 8]), np.array([6, 6]), rx, one).tolist() == [False, True]
    # 8 was asked for a keyframe (a resync request); 7 was not
    asked = sched.due(np.array([7, 8]), np.array([5, 7]), rx, one, np.array([8]))
    assert asked.tolist() == [False, True]
    sched.reset()  # a new episode
    assert sched.due(np.array([7]), np.array([7]), rx, one[:, :1]).tolist() == [True]


def test_keyframe_wire_needs_the_rssm():
    with pytest.raises(ValueError, match="roll"):
        V2VLink(CommConfig(h_wire="keyframe"), FRAME, FMT, np.random.default_rng(0), True)


@torch.no_grad()
def test_roll_is_the_senders_recurrent_step(world_model):
    g = torch.Generator().manual_seed(0)
    obs = (torch.rand(3, 8, 32, 32, generator=g) > 0.9).to(torch.uint8) * 255
    a = torch.tensor([1, 4, 9])
    first = world_model.step(obs, world_model.initial(3), a, torch.ones(3, dtype=torch.bool), False)
    second = world_model.step(obs, first, a, torch.zeros(3, dtype=torch.bool), False)
    h = roll(world_model)(first.h.numpy(), first.z_indices.numpy(), a.numpy())
    assert np.abs(h - second.h.numpy()).max() <= 1e-6
