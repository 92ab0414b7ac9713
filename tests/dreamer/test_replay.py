import numpy as np
import pytest

from callwm.dreamer.replay import Replay
from callwm.errors import UserError

SHAPE = (2, 4, 4)


def fill(replay, steps, episode=5):
    """Write ``steps`` steps to every stream; the image holds (stream, step) as pixels."""
    s = replay.streams
    for t in range(steps):
        img = np.zeros((s, *SHAPE), np.uint8)
        img[:, 0, 0, 0] = np.arange(s)
        img[:, 0, 0, 1] = t % 256
        replay.add(
            img,
            np.full(s, t),
            np.full(s, float(t)),
            np.full(s, t % episode == 0),
            np.full(s, t % episode == episode - 1),
        )


def test_slices_are_contiguous_runs_of_one_stream():
    replay = Replay(streams=3, capacity=3 * 50, image_shape=SHAPE)
    fill(replay, 30)
    assert len(replay) == 90
    batch = replay.sample(64, 8, np.random.default_rng(0))
    assert batch["image"].shape == (64, 8, *SHAPE) and batch["image"].dtype == np.uint8
    stream = batch["image"][:, :, 0, 0, 0]
    step = batch["image"][:, :, 0, 0, 1].astype(int)
    assert (stream == stream[:, :1]).all()  # one stream per slice
    assert (np.diff(step, axis=1) == 1).all()  # consecutive steps
    assert (batch["action"] == step).all() and (batch["reward"] == step).all()
    assert batch["is_first"][:, 0].all()  # slices start from the initial state
    inner = batch["is_first"][:, 1:]
    assert (inner == (step[:, 1:] % 5 == 0)).all()  # episode starts kept inside a slice
    assert len(np.unique(stream)) == 3


def test_fifo_keeps_the_newest_steps_and_samples_across_the_wrap():
    replay = Replay(streams=2, capacity=2 * 10, image_shape=SHAPE)
    fill(replay, 25)
    assert len(replay) == 20
    batch = replay.sample(200, 10, np.random.default_rng(1))
    step = batch["image"][:, :, 0, 0, 1].astype(int)
    assert (step[:, 0] == 15).all() and (step[:, -1] == 24).all()


def test_streams_fill_independently():
    replay = Replay(streams=3, capacity=30, image_shape=SHAPE)
    for t in range(6):
        img = np.zeros((1, *SHAPE), np.uint8)
        img[0, 0, 0, 1] = t
        replay.add(img, [t], [0.0], [t == 0], [False], streams=[2])
    assert replay.count.tolist() == [0, 0, 6]
    batch = replay.sample(16, 4, np.random.default_rng(2))
    assert batch["image"][:, :, 0, 0, 1].max() <= 5
    with pytest.raises(UserError, match="no slice of 7 steps"):
        replay.sample(2, 7, np.random.default_rng(2))


def test_memory_bound_and_bad_input_are_user_errors():
    with pytest.raises(UserError, match="GiB"):
        Replay(streams=4, capacity=10**9, image_shape=(7, 128, 128), max_bytes=2**30)
    replay = Replay(streams=2, capacity=20, image_shape=SHAPE)
    with pytest.raises(UserError, match="uint8"):
        replay.add(np.zeros((2, *SHAPE), np.float32), [0, 0], [0, 0], [1, 1], [0, 0])


def test_save_and_restore(tmp_path):
    replay = Replay(streams=2, capacity=20, image_shape=SHAPE)
    fill(replay, 13)
    path = replay.save(tmp_path / "replay.npz")
    back = Replay.load(path)
    assert back.streams == 2 and back.length == 10
    for k in replay.data:
        np.testing.assert_array_equal(back.data[k], replay.data[k])
    a = replay.sample(8, 4, np.random.default_rng(3))
    b = back.sample(8, 4, np.random.default_rng(3))
    for k in a:
        np.testing.assert_array_equal(a[k], b[k])
    (tmp_path / "bad.npz").write_bytes(path.read_bytes()[:100])
    with pytest.raises(UserError, match="corrupt"):
        Replay.load(tmp_path / "bad.npz")
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []


def test_save_stores_only_the_filled_part(tmp_path):
    big = Replay(streams=2, capacity=2000, image_shape=SHAPE)
    fill(big, 7)
    back = Replay.load(big.save(tmp_path / "partial.npz"))
    assert back.length == 1000 and list(back.count) == [7, 7]
    for k in big.data:
        np.testing.assert_array_equal(back.data[k], big.data[k])
    full = Replay(streams=2, capacity=2000, image_shape=SHAPE)
    fill(full, 1000)
    full_size = full.save(tmp_path / "full.npz").stat().st_size
    assert (tmp_path / "partial.npz").stat().st_size * 20 < full_size
