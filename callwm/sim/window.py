"""The on-screen window of ``render_mode="human"``: each rendered frame is shown in a
matplotlib window, paced at the env's frame rate. Where there is no display (no
``DISPLAY`` or ``WAYLAND_DISPLAY``, or only a non-interactive matplotlib backend) the
window shows nothing and says so once, with a ``UserWarning``."""

from __future__ import annotations

import os
import warnings

import numpy as np

NON_INTERACTIVE = ("agg", "cairo", "pdf", "pgf", "ps", "svg", "template")  # matplotlib backends


def has_display() -> bool:
    if not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        return False
    import matplotlib

    return matplotlib.get_backend().lower() not in NON_INTERACTIVE


class Window:
    def __init__(self, fps: float):
        self.fps = fps
        self.shows = has_display()
        self._fig = self._image = None
        if not self.shows:
            warnings.warn(
                "render_mode='human' has no display here, so render() shows nothing; "
                "use render_mode='rgb_array' for the frames",
                UserWarning,
                stacklevel=3,
            )

    def show(self, frame: np.ndarray) -> None:
        """Show (H, W, 3) uint8 RGB ``frame``; a window the user closed opens again."""
        if not self.shows:
            return
        import matplotlib.pyplot as plt

        if self._fig is None or not plt.fignum_exists(self._fig.number):
            h, w = frame.shape[:2]
            self._fig = plt.figure("callwm", figsize=(w / 100, h / 100), dpi=100)
            ax = self._fig.add_axes((0, 0, 1, 1))
            ax.set_axis_off()
            self._image = ax.imshow(frame)
        else:
            self._image.set_data(frame)
        plt.pause(1.0 / self.fps)

    def close(self) -> None:
        if self._fig is not None:
            import matplotlib.pyplot as plt

            plt.close(self._fig)
            self._fig = None
