"""Matplotlib rendering of the arm, the wall and the desired circle (headless for ``rgb_array``)."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import pinocchio as pin

if TYPE_CHECKING:  # pragma: no cover
    from .env import PumaImpedanceEnv

__all__ = ["PumaRenderer"]


class PumaRenderer:
    """Draws the current state of a :class:`PumaImpedanceEnv` in 3D.

    :param env: the env to draw (read only).
    :param human: open a pyplot window (``"human"`` mode) instead of an off-screen canvas.
    :param size: image width and height (pixels).
    """

    def __init__(self, env: "PumaImpedanceEnv", human: bool = False, size: int = 480) -> None:
        import matplotlib

        self.env = env
        self.human = human
        dpi = 96
        if human:
            import matplotlib.pyplot as plt

            plt.ion()
            self.fig = plt.figure(figsize=(size / dpi, size / dpi), dpi=dpi)
        else:
            from matplotlib.backends.backend_agg import FigureCanvasAgg
            from matplotlib.figure import Figure

            self.fig = Figure(figsize=(size / dpi, size / dpi), dpi=dpi)
            FigureCanvasAgg(self.fig)
        del matplotlib
        self.ax = self.fig.add_subplot(111, projection="3d")
        self._data = env.plant.model.createData()
        self._trail: list[np.ndarray] = []
        self._last_time = -1.0

    def _skeleton(self) -> np.ndarray:
        """Points along the arm: base, then per link the DH offset point and the next joint origin."""
        env = self.env
        model, data = env.plant.model, self._data
        pin.forwardKinematics(model, data, env.plant.q)
        points = [np.zeros(3)]
        for i, link in enumerate(env.arm.links):
            frame = data.oMi[i + 1]
            points.append(frame.translation + link.d * frame.rotation[:, 2])
            points.append(frame.act(link.placement().translation))
        return np.array(points)

    def draw(self) -> np.ndarray | None:
        env = self.env
        time = env._time
        if time < self._last_time:
            self._trail.clear()
        self._last_time = time
        tip = env.plant.tip_position.copy()
        self._trail.append(tip)
        ax = self.ax
        ax.cla()
        pts = self._skeleton()
        ax.plot(pts[:, 0], pts[:, 1], pts[:, 2], "-o", color="#444444", lw=3, ms=3)
        circle, _, _ = env.trajectory.evaluate_many(np.linspace(0.0, env.trajectory.period, 100))
        ax.plot(circle[:, 0], circle[:, 1], circle[:, 2], "--", color="#1f77b4", lw=1, label="desired")
        trail = np.array(self._trail)
        ax.plot(trail[:, 0], trail[:, 1], trail[:, 2], color="#d62728", lw=1.5, label="end effector")
        xe = env.plant.wall.position
        ys, zs = np.meshgrid(np.linspace(-0.45, 0.45, 2), np.linspace(0.0, 0.8, 2))
        ax.plot_surface(np.full_like(ys, xe), ys, zs, color="#2ca02c", alpha=0.25)
        ax.set_xlim(-0.2, 0.8)
        ax.set_ylim(-0.5, 0.5)
        ax.set_zlim(-0.2, 0.8)
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        ax.set_zlabel("z (m)")
        ax.set_title(f"t = {time:.3f} s, f = {env.plant.force:.1f} N", fontsize=9)
        ax.legend(loc="upper left", fontsize=7)
        if self.human:
            import matplotlib.pyplot as plt

            self.fig.canvas.draw_idle()
            plt.pause(1e-3)
            return None
        self.fig.canvas.draw()
        rgba = np.asarray(self.fig.canvas.buffer_rgba())
        return np.ascontiguousarray(rgba[..., :3], dtype=np.uint8)

    def close(self) -> None:
        if self.human:
            import matplotlib.pyplot as plt

            plt.close(self.fig)
        self._trail.clear()
