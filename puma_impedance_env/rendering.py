"""Matplotlib rendering of the arm, the wall and the desired circle (headless for ``rgb_array``).

The renderer is built from the simulator's handles (the arm and the desired trajectory),
never from an env, and draws what it is given: joint positions, tip position, wall
position, contact force and time.  The single env holds one, made with the env; the
vector env one per sub-env.  A renderer costs nothing until it draws: its figure is made
at the first drawing, while its picture's state (the trail and the drawing schedule, which
snapshots carry) lives from the start, so a restored env needs no pending copy of it.

Speed: the 3D axes, the wall and the desired circle are drawn once and kept as a
background image; each frame restores it and draws only the moving artists (the arm,
the trail, the caption) over it (blitting), a few milliseconds instead of a full
redraw.  With ``frame_interval`` the picture is redrawn only once that much simulated
time has passed; calls in between return the last frame (the same read-only array),
so a caller that takes one frame per 1 ms step (``RecordVideo``) pays for a drawing
only every ``frame_interval``.
"""

from __future__ import annotations

import time as _time
from typing import TYPE_CHECKING, Any

import numpy as np
import pinocchio as pin

from .validation import integer, real_array, real_number

if TYPE_CHECKING:  # pragma: no cover
    from .arm import PumaArm
    from .task import CircleTrajectory

__all__ = ["PumaRenderer", "PICTURE_RATE", "render_fps_of", "default_render_every", "check_render_every", "check_picture_state"]

#: the rate (per second of simulated time) at which the picture changes by default
PICTURE_RATE = 25.0

# a frame is due once this much less than frame_interval has passed (times are steps * dt)
_TIME_TOLERANCE = 1e-9


def render_fps_of(dt: float) -> int | float:
    """``render_fps`` of an env stepping every ``dt`` seconds: one frame per step, ``1 / dt``.

    Gymnasium's ``RecordVideo`` takes one frame per step and plays them at
    ``metadata["render_fps"]``; with ``1 / dt`` the video lasts as long as the episode.
    An integer when ``1 / dt`` is one (1000 for 1 ms).
    """
    rate = 1.0 / float(dt)
    nearest = round(rate)
    return int(nearest) if abs(rate - nearest) < 1e-6 * rate else rate


def default_render_every(dt: float) -> int:
    """Steps between two drawings by default: the picture changes :data:`PICTURE_RATE` times a simulated second."""
    return max(1, round(1.0 / (PICTURE_RATE * float(dt))))


def check_render_every(render_every: Any, dt: float) -> int:
    """``render_every`` (``None`` for :func:`default_render_every`) as a validated integer >= 1."""
    if render_every is None:
        return default_render_every(dt)
    return integer(render_every, "render_every (or None)", minimum=1)


def check_picture_state(picture: Any, name: str) -> None:
    """Refuse (``ValueError`` naming ``name``) what is not a :meth:`PumaRenderer.picture_state` or ``None``: a mapping
    of the trail (n, 3) (m), the last drawing's time and the frame schedule (s), and the last drawing's inputs
    ``(q (6,), wall position, force, time, trail length <= n)`` or ``None``."""
    if picture is None:
        return
    expected = f"{name} must be None or a renderer's picture_state() (trail, last_time, frame_time, drawn)"
    if not isinstance(picture, dict) or set(picture) != {"trail", "last_time", "frame_time", "drawn"}:
        raise ValueError(f"{expected}; got {picture!r:.120}")
    trail = np.asarray(picture["trail"])
    if trail.dtype.kind != "f" or trail.ndim != 2 or trail.shape[1] != 3 or not np.isfinite(trail).all():
        raise ValueError(f"{expected}; its trail is not finite points (n, 3)")
    real_number(picture["last_time"], f"{name} last_time", minimum=0.0)
    frame_time = picture["frame_time"]
    if not isinstance(frame_time, (float, np.floating)) or np.isnan(frame_time):
        raise ValueError(f"{name} frame_time must be a time (s) or -inf; got {frame_time!r}")
    drawn = picture["drawn"]
    if drawn is None:
        return
    if not isinstance(drawn, tuple) or len(drawn) != 5:
        raise ValueError(f"{expected}; its drawn must be None or (q, wall position, force, time, trail length)")
    real_array(drawn[0], f"{name} drawn q", 6, scalar=False)
    for label, value in zip(("wall position", "force", "time"), drawn[1:4]):
        real_number(value, f"{name} drawn {label}")
    integer(drawn[4], f"{name} drawn trail length", minimum=0, maximum=len(trail))


class PumaRenderer:
    """Draws one arm in 3D: its links, the wall, the desired circle and the end effector's trail.

    :param arm: the arm (its Pinocchio model and DH links).
    :param trajectory: the desired trajectory (its circle is drawn).
    :param human: open a pyplot window (``"human"`` mode) instead of an off-screen canvas;
        the window is paced to real time (it waits while the simulation runs ahead of the clock).
    :param size: image width and height (pixels).
    :param frame_interval: simulated time (s) between two drawings; ``0`` draws on every call.
    """

    def __init__(
        self,
        arm: "PumaArm",
        trajectory: "CircleTrajectory",
        human: bool = False,
        size: int = 480,
        frame_interval: float = 0.0,
    ) -> None:
        if not (np.isfinite(frame_interval) and frame_interval >= 0):
            raise ValueError(f"frame_interval must be finite and >= 0 s, got {frame_interval!r}")
        self.arm = arm
        self.trajectory = trajectory
        self.human = human
        self.size = int(size)
        self.frame_interval = float(frame_interval)
        self.fig: Any = None
        """The Matplotlib figure, built at the first drawing (``None`` before it and after :meth:`close`)."""
        self._data: Any = None
        self._trail: list[np.ndarray] = []
        self._last_time = -1.0
        self._frame: np.ndarray | None = None
        self._frame_time = -np.inf
        self._drawn: tuple[Any, ...] | None = None  # the last drawing's inputs (a restored picture's frame is redrawn from them)
        self._clock_offset: float | None = None

    # --- figure -------------------------------------------------------------------------------------
    def _build_figure(self) -> None:
        """The figure, off screen or in a window: built at the first drawing, so a renderer costs nothing until then."""
        dpi = 96
        if self.human:
            import matplotlib.pyplot as plt

            self.fig = plt.figure(figsize=(self.size / dpi, self.size / dpi), dpi=dpi)
        else:
            from matplotlib.backends.backend_agg import FigureCanvasAgg
            from matplotlib.figure import Figure

            self.fig = Figure(figsize=(self.size / dpi, self.size / dpi), dpi=dpi)
            FigureCanvasAgg(self.fig)
        self._data = self.arm.model.createData()
        self._wall: Any = None
        self._wall_position: float | None = None
        self._background: Any = None
        self._shown = False
        self._build_axes(self.trajectory)
        self.fig.canvas.mpl_connect("draw_event", self._on_draw)

    def _build_axes(self, trajectory: "CircleTrajectory") -> None:
        """The static scene (axes, desired circle, legend) and the moving artists, drawn later."""
        ax = self.ax = self.fig.add_subplot(111, projection="3d")
        circle, _, _ = trajectory.evaluate_many(np.linspace(0.0, trajectory.period, 100))
        ax.plot(circle[:, 0], circle[:, 1], circle[:, 2], "--", color="#1f77b4", lw=1, label="desired")
        (self._trail_line,) = ax.plot([], [], [], color="#d62728", lw=1.5, label="end effector")
        (self._arm_line,) = ax.plot([], [], [], "-o", color="#444444", lw=3, ms=3)
        ax.set_xlim(-0.2, 0.8)
        ax.set_ylim(-0.5, 0.5)
        ax.set_zlim(-0.2, 0.8)
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        ax.set_zlabel("z (m)")
        ax.legend(loc="upper left", fontsize=7)
        self._caption = ax.set_title(" ", fontsize=9)
        self._moving = (self._trail_line, self._arm_line, self._caption)
        for artist in self._moving:
            artist.set_animated(True)

    def _set_wall(self, position: float) -> None:
        """Place the wall plane ``x = position``; the background is redrawn."""
        if self._wall is not None:
            self._wall.remove()
        ys, zs = np.meshgrid(np.linspace(-0.45, 0.45, 2), np.linspace(0.0, 0.8, 2))
        self._wall = self.ax.plot_surface(np.full_like(ys, position), ys, zs, color="#2ca02c", alpha=0.25)
        self._wall_position = position
        self._background = None

    def _on_draw(self, event: Any) -> None:
        """After a full drawing (the first one, a new wall, a resized window): keep it as the background."""
        canvas = self.fig.canvas
        self._background = canvas.copy_from_bbox(self.fig.bbox)
        for artist in self._moving:
            self.ax.draw_artist(artist)

    # --- drawing ------------------------------------------------------------------------------------
    def clear_trail(self) -> None:
        """Forget the end effector's trail and the last frame (a new episode)."""
        self._trail.clear()
        self._last_time = -1.0
        self._frame = None
        self._frame_time = -np.inf
        self._drawn = None
        self._clock_offset = None

    def picture_state(self) -> dict[str, Any] | None:
        """What the next frames depend on besides the arm: the trail, the drawing schedule and the last drawing's
        inputs (plain values; ``None`` before the first drawing of the episode).  An env's snapshot carries it, so a
        restored env or a copy renders the frames the original would."""
        if self._last_time < 0:
            return None
        return {"trail": np.array(self._trail), "last_time": self._last_time, "frame_time": self._frame_time,
                "drawn": self._drawn}  # fmt: skip

    def set_picture_state(self, picture: dict[str, Any] | None) -> None:
        """Continue from a :meth:`picture_state` (``None``: a new trail)."""
        self.clear_trail()
        if picture is None:
            return
        self._trail = [np.array(point, dtype=float) for point in picture["trail"]]
        self._last_time = float(picture["last_time"])
        self._frame_time = float(picture["frame_time"])
        self._drawn = picture["drawn"]

    def _skeleton(self, q: np.ndarray) -> np.ndarray:
        """Points along the arm: base, then per link the DH offset point and the next joint origin."""
        model, data = self.arm.model, self._data
        pin.forwardKinematics(model, data, np.asarray(q, dtype=float))
        points = [np.zeros(3)]
        for i, link in enumerate(self.arm.links):
            frame = data.oMi[i + 1]
            points.append(frame.translation + link.d * frame.rotation[:, 2])
            points.append(frame.act(link.placement().translation))
        return np.array(points)

    def draw(self, q: np.ndarray, tip: np.ndarray, wall_position: float, force: float, time: float) -> np.ndarray | None:
        """Draw the arm at joint positions ``q`` (rad).

        :param tip: end-effector position (m), appended to the trail on every call.
        :param wall_position: the wall plane ``x_e`` (m).
        :param force: the contact force (N), in the caption.
        :param time: time since the reset (s); a time earlier than the last one starts a new trail.
        :returns: the frame (H, W, 3) uint8, read-only, or ``None`` in ``human`` mode.  Less than
            ``frame_interval`` after the last drawing (same wall) it is that drawing's frame.
        """
        if time < self._last_time:
            self.clear_trail()
        self._last_time = time
        self._trail.append(np.array(tip, dtype=float))
        wall_position = float(wall_position)
        due = time >= self._frame_time + self.frame_interval - _TIME_TOLERANCE
        if not due and self._frame is None and self._drawn is not None and not self.human:
            self._render(*self._drawn)  # (a restored picture: the frame the original holds, from its inputs)
        drawn_here = self.fig is not None and wall_position == self._wall_position
        if not due and drawn_here and (self._frame is not None or self.human):
            return None if self.human else self._frame
        self._frame_time = time
        self._drawn = (np.array(q, dtype=float), wall_position, float(force), float(time), len(self._trail))
        return self._render(*self._drawn)

    def _render(self, q: np.ndarray, wall_position: float, force: float, time: float, trail_length: int) -> np.ndarray | None:
        """Draw the arm at ``q`` with the first ``trail_length`` points of the trail; the frame, or ``None`` in ``human``."""
        if self.fig is None:
            self._build_figure()
        if wall_position != self._wall_position:
            self._set_wall(wall_position)
        pts = self._skeleton(q)
        trail = np.array(self._trail[:trail_length])
        self._arm_line.set_data_3d(pts[:, 0], pts[:, 1], pts[:, 2])
        self._trail_line.set_data_3d(trail[:, 0], trail[:, 1], trail[:, 2])
        self._caption.set_text(f"t = {time:.3f} s, f = {force:.1f} N")
        canvas = self.fig.canvas
        if self._background is None:
            canvas.draw()  # the static scene; _on_draw keeps it and draws the moving artists
        else:
            canvas.restore_region(self._background)
            for artist in self._moving:
                self.ax.draw_artist(artist)
        if self.human:
            self._show(time)
            return None
        rgba = np.asarray(canvas.buffer_rgba())
        frame = np.ascontiguousarray(rgba[..., :3], dtype=np.uint8)
        frame.setflags(write=False)
        self._frame = frame
        return frame

    def _show(self, time: float) -> None:
        """Put the drawing on the screen, waiting while the simulation is ahead of the wall clock."""
        import matplotlib.pyplot as plt

        canvas = self.fig.canvas
        if not self._shown:
            plt.pause(1e-3)  # opens the window (a full drawing, then the moving artists)
            self._shown = True
        canvas.blit(self.fig.bbox)
        canvas.flush_events()
        now = _time.perf_counter()
        if self._clock_offset is None or now - (self._clock_offset + time) > 0.1:
            self._clock_offset = now - time  # first frame, or too far behind to catch up: restart the clock
        wait = self._clock_offset + time - now
        if wait > 0:
            canvas.start_event_loop(wait)

    def close(self) -> None:
        """Drop the figure (and its window) and the trail; a later drawing builds a new figure."""
        if self.fig is not None and self.human:
            import matplotlib.pyplot as plt

            plt.close(self.fig)
        self.fig = None
        self._data = None
        self.clear_trail()
