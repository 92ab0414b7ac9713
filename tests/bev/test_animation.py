import cv2
import imageio.v3 as iio
import numpy as np
import pytest
from scenes import world

from callwm.bev.animation import film, stack, views_row, write_animation
from callwm.bev.frame import BevFrame
from callwm.bev.observer import BevObserver
from callwm.bev.overview import overview
from callwm.bev.rgb import PALETTE, to_rgb
from callwm.errors import UserError


def _frames(n=3):
    rng = np.random.default_rng(0)
    return [rng.integers(0, 256, (64, 96, 3), dtype=np.uint8) // 128 * 255 for _ in range(n)]


def test_gif_and_mp4_hold_every_frame(tmp_path):
    frames = _frames()
    gif = write_animation(tmp_path / "a.gif", frames)
    back = iio.imread(gif, index=None)
    assert back.shape[:3] == (3, 64, 96)
    assert np.abs(back[..., :3].astype(int) - np.stack(frames)).mean() < 8
    mp4 = write_animation(tmp_path / "a.mp4", frames)
    cap = cv2.VideoCapture(str(mp4))
    count = 0
    while cap.read()[0]:
        count += 1
    assert count == 3
    png = write_animation(tmp_path / "a.png", frames)
    assert np.array_equal(iio.imread(png)[..., :3], frames[-1])  # the last frame, lossless
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        "a.gif",
        "a.mp4",
        "a.png",
    ]  # no temp files


def test_unknown_suffix_is_refused_before_writing(tmp_path):
    with pytest.raises(UserError, match=r"\.gif, \.mp4 or \.png"):
        write_animation(tmp_path / "a.avi", _frames())
    assert not any(tmp_path.iterdir())


def test_frame_has_views_side_by_side_over_the_overview():
    # two agents 20 m apart, a car agent 0 sees and one behind both
    state = world([[50.0, 0.0], [70.0, 3.5], [58.0, 0.0], [30.0, 7.0]], agents=(0, 1))
    obs = BevObserver(BevFrame(size=64), "local")
    b = obs.batch(state)
    row = views_row(to_rgb(b.rasters, obs.unobserved(state, b)), ["a", "b"], slots=3)
    assert row.shape == (128, 384, 3)  # 64 px views enlarged to 128, side by side
    assert not row[:, 257:].any()  # the third slot is empty
    ranges = np.array([10.0, 5.0])
    top = overview(
        state, b, ranges, obs.rasteriser.canvas, np.array([75.0, 3.5]), (100.0, 50.0), 256, 128
    )
    assert top.shape == (128, 256, 3)
    scale = 2.56  # px per metre: min(256 / 100, 128 / 50)

    def px(x, y):
        return int(128 + (x - 75.0) * scale), int(64 - (y - 3.5) * scale)

    def colour(x, y):
        c, r = px(x, y)
        return tuple(top[r, c])

    assert colour(50, 0) == PALETTE["ego"] and colour(70, 3.5) == PALETTE["ego"]
    assert colour(58, 0) == PALETTE["seen"]
    assert colour(30, 7) == PALETTE["unobserved"]  # behind both agents
    c, r = px(50, 0)
    ring = top[r, c + round(10 * scale) - 1 : c + round(10 * scale) + 2]
    assert (ring[:, 0] > ring[:, 1] + 50).any()  # agent 0's 10 m range circle, in red
    frame = stack(row[:, :256], top)
    assert frame.shape == (256, 256, 3)


def test_film_keeps_one_frame_size_while_agents_leave():
    two = world([[50.0, 0.0], [70.0, 3.5], [58.0, 0.0]], agents=(0, 1))
    one = world([[52.0, 0.0], [70.0, 3.5], [60.0, 0.0]], agents=(0,))
    none = world([[54.0, 0.0], [72.0, 3.5]], agents=())
    frames = film(BevObserver(BevFrame(size=64), "oracle"), [two, one, none])
    assert len(frames) == 3 and len({f.shape for f in frames}) == 1
    assert frames[0].shape[1] == 256  # two slots of 128 px
    views = frames[1][:128]
    assert views[:, :128].any() and not views[:, 129:].any()  # the second slot emptied
