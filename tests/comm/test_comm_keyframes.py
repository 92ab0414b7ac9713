import dataclasses

import numpy as np
import pytest
import torch

from callwm.bev.frame import CHANNELS, BevFrame
from callwm.comm.keyframes import KeyframeSchedule
from callwm.comm.latent_view import roll
from callwm.comm.link import V2VLink
from callwm.comm.message import LatentFormat
from callwm.comm.senders import SenderStates
from callwm.config import CommConfig

FRAME = BevFrame(size=64)
FMT = LatentFormat(deter=256, max_waypoints=4)  # the XS world model's h
# results/2026-12-15-keyframe-drift.json: a float16 keyframe rolled forward in float32
# stays about as close as float16's rounding of h (2.4e-4 for |h| < 1), what today's
# format adds at every step; twice that bound
TOLERANCE = 5e-4


class Run:
    """A sender vehicle (id 11) driving past agent 10, its h from the world model; the
    keyframe wire format unless told otherwise."""

    def __init__(self, world_model, state_factory, **cfg):
        cfg = dataclasses.replace(CommConfig(h_wire="keyframe"), **cfg)
        self.link = V2VLink(cfg, FRAME, FMT, np.random.default_rng(0), True, roll=roll(world_model))
        self.senders, self.state_factory = SenderStates(world_model), state_factory
        self.rng = np.random.default_rng(3)
        self.decoded: dict[int, np.ndarray] = {}  # sender seq -> the h its receiver decoded
        self.sent: list[np.ndarray] = []  # the sender's own h, by seq

    def send(self, t, extra=()):
        s = self.state_factory([[t, 0], [8 + t, 0]], agents=(0,), step=t)
        bev = (self.rng.random((1, len(CHANNELS), 32, 32)) > 0.9).astype(np.uint8) * 255
        action = self.rng.integers(0, 15, 1)
        z, h = self.senders.step(s.ids[[1]], bev, action)
        self.sent.append(h[0])
        sent = self.link.send(s, np.array([1]), z, h, np.array([20.0]), extra, action)
        return s, sent[:1]

    def fuse(self, s):
        def decode(z, h):
            seq = len(self.sent) - 1
            self.decoded[seq] = h[0]
            return np.zeros((len(z), FRAME.size, FRAME.size), np.uint8)

        bev = np.zeros((1, len(CHANNELS), FRAME.size, FRAME.size), np.uint8)
        self.link.deliver(s, bev, decode)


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
    run = Run(world_model, state_factory, keyframe_every=1000, auth=auth, delta_history=history)
    sizes = [len(run.send(t)[1][0]) for t in range(4)]
    wp = 7  # 4 waypoints of 14 bits
    head = 1 + 4 + 4 + 4 + 12 + 20  # header, sender, seq, timestamp, pose, z (32 x 5 bits)
    # K - 1 slots of z and action after a count, filled or not: every delta is one size
    past = {1: {}, 3: {"history": 1 + 2 * (20 + 1)}}[history]
    delta = head + 1 + sum(past.values()) + 1 + wp + tag
    assert sizes == [head + 2 * 256 + 1 + wp + tag] + [delta] * 3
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
