"""Drawing a pass for the environments' ``render()``: matplotlib, imported only when first used.

``"rgb_array"`` draws on a bare ``matplotlib.figure.Figure`` with the Agg canvas (no pyplot, no
screen, no global state, safe in worker processes) and returns an (H, W, 3) uint8 frame.
``"human"`` draws on a pyplot window and lets the GUI event loop run; with a non-interactive
backend (a headless machine, ``MPLBACKEND=Agg``) it still draws but shows nothing, silently.

A frame has a path panel (reference, the vehicle's track so far, and the vehicle: its six wheel
contact points on the chassis outline, each with a short stroke along its steering angle) and,
optionally, a learning-curve panel (σ per axis against iteration, log scale).
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

RENDER_MODES = ["human", "rgb_array"]
_FIG_SIZE_IN = {1: (4.8, 4.8), 2: (9.6, 4.8)}
_DPI = 100
_WHEEL_STROKE_M = 0.25  # length of a wheel's steering stroke in the drawing


def _interactive_backend() -> bool:
    import matplotlib

    backend = matplotlib.get_backend().lower()
    try:
        from matplotlib.backends import BackendFilter, backend_registry
    except ImportError:  # matplotlib < 3.9
        from matplotlib import rcsetup

        return backend in {b.lower() for b in rcsetup.interactive_bk}
    return backend in backend_registry.list_builtin(BackendFilter.INTERACTIVE)


class PassRenderer:
    """Keeps one figure per environment and redraws it on demand (``frame``)."""

    def __init__(self, render_mode: str, learning_curve: bool = False) -> None:
        if render_mode not in RENDER_MODES:
            raise ValueError(f"render_mode must be one of {RENDER_MODES} or None, got {render_mode!r}")
        self.render_mode = render_mode
        self.learning_curve = learning_curve
        self._fig = None

    def _figure(self):
        if self._fig is None:
            panels = 2 if self.learning_curve else 1
            if self.render_mode == "human":
                import matplotlib.pyplot as plt

                self._fig = plt.figure(figsize=_FIG_SIZE_IN[panels], dpi=_DPI)
            else:
                from matplotlib.backends.backend_agg import FigureCanvasAgg
                from matplotlib.figure import Figure

                self._fig = Figure(figsize=_FIG_SIZE_IN[panels], dpi=_DPI)
                FigureCanvasAgg(self._fig)
        return self._fig

    def frame(self, reference: np.ndarray, track: np.ndarray, pose: Sequence[float] | None = None,
              wheel_positions: np.ndarray | None = None, wheel_angles: np.ndarray | None = None,
              title: str = "", sigma: np.ndarray | None = None,
              first_track: np.ndarray | None = None) -> np.ndarray | None:
        """Draw and return the frame (rgb_array) or show it (human, returns None).

        reference, track, first_track: (n, >=2) x, y columns in m; pose: the vehicle (x, y, theta
        rad); wheel_positions (n_wheels, 2) body frame, wheel_angles (n_wheels,) rad body frame;
        sigma: (iterations, 3) per-axis σ for the learning-curve panel (x, y in m, theta in deg).
        """
        fig = self._figure()
        fig.clear()
        ax = fig.add_subplot(1, 2 if self.learning_curve else 1, 1)
        ax.plot(reference[:, 0], reference[:, 1], color="0.6", lw=1.0, ls="--", label="reference")
        if first_track is not None and len(first_track):
            ax.plot(first_track[:, 0], first_track[:, 1], color="tab:red", lw=0.8, alpha=0.5, label="iteration 0")
        if len(track):
            ax.plot(track[:, 0], track[:, 1], color="tab:blue", lw=1.2, label="vehicle")
        if pose is not None and wheel_positions is not None:
            self._vehicle(ax, pose, wheel_positions, wheel_angles)
        ax.set_aspect("equal", adjustable="datalim")
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
        ax.legend(loc="best", fontsize="small")
        ax.set_title(title, fontsize="small")
        if self.learning_curve:
            lc = fig.add_subplot(1, 2, 2)
            if sigma is not None and len(sigma):
                for j, label in enumerate(("x [m]", "y [m]", "theta [deg]")):
                    lc.semilogy(np.arange(len(sigma)), sigma[:, j], marker="o", label=f"σ {label}")
            lc.set_xlabel("iteration")
            lc.set_ylabel("σ of the error")
            lc.legend(loc="best", fontsize="small")
            lc.grid(True, which="both", alpha=0.3)
        fig.tight_layout()
        if self.render_mode == "rgb_array":
            fig.canvas.draw()
            return np.asarray(fig.canvas.buffer_rgba())[..., :3].copy()
        fig.canvas.draw_idle()
        if _interactive_backend():
            import matplotlib.pyplot as plt

            plt.pause(1e-3)  # let the GUI event loop draw the window
        return None

    @staticmethod
    def _vehicle(ax, pose: Sequence[float], wheel_positions: np.ndarray, wheel_angles: np.ndarray | None) -> None:
        x, y, theta = (float(v) for v in pose)
        c, s = np.cos(theta), np.sin(theta)
        rot = np.array([[c, -s], [s, c]])
        wheels = wheel_positions @ rot.T + (x, y)
        ax.fill(wheels[:, 0], wheels[:, 1], color="tab:blue", alpha=0.2)
        ax.plot([x, x + 0.5 * c], [y, y + 0.5 * s], color="tab:blue", lw=1.5)  # heading
        if wheel_angles is not None:
            for (wx, wy), a in zip(wheels, np.asarray(wheel_angles) + theta):
                dx, dy = 0.5 * _WHEEL_STROKE_M * np.cos(a), 0.5 * _WHEEL_STROKE_M * np.sin(a)
                ax.plot([wx - dx, wx + dx], [wy - dy, wy + dy], color="k", lw=2.0)

    def close(self) -> None:
        if self._fig is not None and self.render_mode == "human":
            import matplotlib.pyplot as plt

            plt.close(self._fig)
        self._fig = None
