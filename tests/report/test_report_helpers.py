import numpy as np
import pytest

from callwm.report.plots import curves_with_spread
from callwm.report.smoothing import ema
from callwm.tables import markdown_table


def test_ema_is_debiased_and_skips_nan():
    out = ema(np.array([4.0, np.nan, 4.0, 4.0]), 0.72)
    assert out[0] == pytest.approx(4.0)  # no pull towards zero
    assert np.isnan(out[1])
    assert np.allclose(out[2:], 4.0)
    step = ema(np.array([0.0, 1.0]), 0.5)
    assert step[1] == pytest.approx((0.5 * 0.5 * 0 + 0.5 * 1) / (1 - 0.25))
    with pytest.raises(ValueError):
        ema(np.ones(3), 1.0)


def test_markdown_table_shape():
    text = markdown_table(["a", "b"], [[1, 2.34567], ["x", 0.5]], digits=2)
    lines = text.strip().splitlines()
    assert lines[0] == "| a | b |"
    assert lines[2] == "| 1 | 2.35 |"
    with pytest.raises(ValueError):
        markdown_table(["a"], [[1, 2]])


def test_curves_png_written(tmp_path):
    x = np.arange(10)
    path = curves_with_spread(
        {"lsi": [(x, x * 1.0), (x, x + 1.0)], "local": [(x, -x * 1.0)]},
        tmp_path / "c.png",
        xlabel="step",
        ylabel="return",
    )
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    assert len(data) > 2000
