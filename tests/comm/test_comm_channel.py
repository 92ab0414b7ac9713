from collections import Counter

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from callwm.comm.admission import Admission
from callwm.comm.channel import Channel
from callwm.comm.message import LatentFormat, Messages
from callwm.comm.meter import BandwidthMeter


def line_of_senders(n=5, spacing=10.0):
    ids = np.arange(100, 100 + n)
    pos = np.stack([np.arange(n) * spacing, np.zeros(n)], axis=1)
    return ids, pos


def send(ch, step, ranges, n=5):
    ids, pos = line_of_senders(n)
    payloads = [bytes(10 + i) for i in range(n)]
    receivers = np.array([100, 1])  # the first sender listens too; vehicle 1 sits at x=-5
    rpos = np.array([[0.0, 0.0], [-5.0, 0.0]])
    ch.send(step, payloads, ids, pos, receivers, rpos, np.asarray(ranges, float))
    return payloads


def test_range_limits_delivery_and_excludes_self():
    ch = Channel(np.random.default_rng(0))
    send(ch, 0, [25.0, 15.0])
    (d,) = ch.receive(0)
    # receiver 100 at x=0 hears 10 m and 20 m, not itself; receiver 1 at x=-5 hears 0 and 10
    assert d.mask.tolist() == [[False, True, True, False, False], [True, True, False, False, False]]


def test_latency_in_whole_steps():
    ch = Channel(np.random.default_rng(0), latency_steps=2)
    send(ch, 0, [100.0, 100.0])
    send(ch, 1, [100.0, 100.0])
    assert ch.receive(0) == [] and ch.receive(1) == []
    (d,) = ch.receive(2)
    assert d.sent_step == 0
    assert [x.sent_step for x in ch.receive(3)] == [1]


def test_loss_rate_matches_drop_prob_and_is_seeded():
    def run(seed):
        ch = Channel(np.random.default_rng(seed), drop_prob=0.3)
        got = 0
        for t in range(400):
            send(ch, t, [np.inf, np.inf])
            got += int(ch.receive(t)[0].mask.sum())
        return got

    heard = 400 * 9  # 4 + 5 links per step
    got = run(1)
    assert abs(1 - got / heard - 0.3) < 0.03
    assert run(1) == got and run(2) != got


def test_meter_counts_broadcast_once_and_each_delivered_copy():
    meter = BandwidthMeter(dt=0.1)
    ch = Channel(np.random.default_rng(0), meter=meter)
    payloads = send(ch, 0, [25.0, 15.0])
    sizes = [len(p) for p in payloads]
    s = meter.summary()
    # senders 0, 1, 2 are heard by someone; sender 1 by both receivers
    assert s["bytes_per_step"] == sizes[0] + sizes[1] + sizes[2]
    assert s["delivered_bytes_per_step"] == sizes[1] + sizes[2] + sizes[0] + sizes[1]
    assert meter.per_agent == {100: sizes[1] + sizes[2], 1: sizes[0] + sizes[1]}
    assert s["received_bytes_per_agent_step"] == s["delivered_bytes_per_step"] / 2
    assert s["max_received_bytes_per_agent_step"] == sizes[1] + sizes[2]
    assert s["mb_per_step"] == s["bytes_per_step"] / 1e6
    assert s["message_bytes"] == (sizes[0] + sizes[1] + sizes[2]) / 3
    assert np.isclose(s["mb_per_second"], s["mb_per_step"] * 10)


def msgs(sender, seq, time_ms, x):
    fmt = LatentFormat(deter=4, max_waypoints=0)
    m = len(sender)
    return Messages(
        sender=np.array(sender),
        seq=np.array(seq),
        time_ms=np.array(time_ms),
        pose=np.stack(
            [np.array(x, np.float32), np.zeros(m, np.float32), np.zeros(m, np.float32)], 1
        ),
        z=np.zeros((m, fmt.groups), int),
        h=np.zeros((m, 4), np.float32),
        waypoints=np.zeros((m, 0, 2), int),
        n_waypoints=np.zeros(m, int),
        action=np.zeros(m, int),
        keyframe=np.ones(m, bool),
    )


def test_admission_refuses_far_stale_future_and_replayed():
    adm = Admission(max_age_ms=500)
    rx = np.array([1]), np.zeros((1, 2)), np.array([30.0])
    m = msgs([7, 8, 9, 10], [1, 1, 1, 1], [1000, 1000, 400, 1200], [10.0, 45.0, 5.0, 5.0])
    ok, refused = adm.admit(1000, *rx, m, np.ones((1, 4), bool))
    # 8 claims 45 m over a 30 m link; 9 is 600 ms old; 10 is from the future
    assert ok.tolist() == [[True, False, False, False]]
    assert refused == Counter(range=1, stale=2)
    again = msgs([7, 7], [1, 2], [1000, 1100], [10.0, 11.0])
    ok, refused = adm.admit(1100, *rx, again, np.ones((1, 2), bool))
    assert ok.tolist() == [[False, True]] and refused == Counter(replay=1)


def test_replay_state_is_per_receiver():
    adm = Admission(max_age_ms=500)
    m = msgs([7], [3], [0], [1.0])
    both = np.array([1, 2]), np.zeros((2, 2)), np.array([10.0, 10.0])
    ok, _ = adm.admit(0, *both, m, np.array([[True], [False]]))
    ok, refused = adm.admit(0, *both, m, np.array([[True], [True]]))
    assert ok.tolist() == [[False], [True]] and refused == Counter(replay=1)


def test_meter_splits_transmitted_payloads_by_field():
    meter = BandwidthMeter(split=lambda p: {"head": p[:2], "rest": p[2:]})
    ch = Channel(np.random.default_rng(0), meter=meter)
    payloads = send(ch, 0, [25.0, 15.0])
    fields = meter.summary()["bytes_by_field"]
    assert fields["head"] == 2
    assert fields["rest"] == np.mean([len(p) - 2 for p in payloads[:3]])


step_batches = st.lists(
    st.tuples(
        st.lists(st.tuples(st.integers(0, 3), st.integers(0, 6)), min_size=0, max_size=8),
        st.integers(0, 2**24 - 1),
    ),
    max_size=6,
)


@settings(max_examples=80, deadline=None)
@given(step_batches)
def test_replay_check_matches_a_sequential_reference(batches):
    """Pairs are taken receiver by receiver, in message order, across calls; a receiver's
    own id as sender is refused as ``self``."""
    adm, last = Admission(max_age_ms=10**6), {}
    receivers = np.array([1, 2, 3])
    for items, bits in batches:
        m = msgs([s for s, _ in items], [q for _, q in items], [0] * len(items), [0.0] * len(items))
        mask = (bits >> np.arange(3 * len(items)) & 1).reshape(3, len(items)).astype(bool)
        ok, refused = adm.admit(0, receivers, np.zeros((3, 2)), np.full(3, 10.0), m, mask)
        want = np.zeros_like(mask)
        own = receivers[:, None] == m.sender[None, :]
        for a, j in zip(*np.nonzero(mask & ~own), strict=True):
            key = (receivers[a], items[j][0])
            if items[j][1] > last.get(key, -1):
                want[a, j], last[key] = True, items[j][1]
        assert np.array_equal(ok, want)
        assert refused.get("self", 0) == int((mask & own).sum())
        assert refused.get("replay", 0) == int((mask & ~own & ~want).sum())


def test_per_agent_figures_count_only_the_steps_an_agent_listened():
    meter = BandwidthMeter()
    ch = Channel(np.random.default_rng(0), meter=meter)
    ids, pos = line_of_senders(3)
    payloads = [bytes(100)] * 3
    ch.send(0, payloads, ids, pos, np.array([1, 2]), np.zeros((2, 2)), np.array([15.0, 15.0]))
    ch.send(1, payloads, ids, pos, np.array([1]), np.zeros((1, 2)), np.array([15.0]))
    s = meter.summary()
    # each listening agent-step hears senders at 0 and 10 m: 200 B
    assert s["received_bytes_per_agent_step"] == 200
    assert meter.agent_steps == {1: 2, 2: 1}
