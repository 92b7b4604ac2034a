"""Mutation-driven checks of ``puma_impedance_env.rendering``: where the arm, the trail and the wall land in the
image, the drawing schedule, ``render_fps`` / ``render_every`` and the picture state of snapshots.

Positions are predicted independently of the renderer: the arm's points from Pinocchio's own forward kinematics
and the DH definition, mapped to pixels through the Matplotlib 3D axes' projection (the renderer's image is that
figure's canvas, origin at the top left).
"""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pinocchio as pin
import pytest
from matplotlib.path import Path
from mpl_toolkits.mplot3d import proj3d

from puma_impedance_env import PumaImpedanceVectorEnv
from puma_impedance_env.rendering import PICTURE_RATE, PumaRenderer, default_render_every, render_fps_of

ENV_ID = "PumaImpedance-v0"
SIZE = 240
ARM = np.array([68, 68, 68])  # "#444444"
TRAIL = np.array([214, 39, 40])  # "#d62728"
Q = np.array([0.4, -0.7, 0.5, 0.3, 0.8, 0.2])


@pytest.fixture(scope="module")
def handles():
    """The arm and the desired trajectory of a default env."""
    env = gym.make(ENV_ID).unwrapped
    yield env.simulator.arm, env.config.trajectory
    env.close()


def _pixel(renderer: PumaRenderer, point) -> tuple[float, float]:
    """(row, column) of a 3D point in the renderer's image, from the axes' own projection."""
    ax = renderer.ax
    x, y, _ = proj3d.proj_transform(*np.asarray(point, float), ax.get_proj())
    px, py = ax.transData.transform((x, y))
    return renderer.size - py, px


def _near(frame: np.ndarray, rc, colour: np.ndarray, radius: int = 2, tol: int = 14) -> bool:
    """Whether a pixel of ``colour`` lies within ``radius`` pixels of ``rc``."""
    r, c = int(round(rc[0])), int(round(rc[1]))
    patch = frame[max(r - radius, 0): r + radius + 1, max(c - radius, 0): c + radius + 1].astype(int)
    return bool((np.abs(patch - colour).max(axis=-1) <= tol).any())


def _dh_points(arm, q) -> list[np.ndarray]:
    """Base, then per link the point ``d`` along the previous DH frame's z and the next DH frame's origin."""
    model, data = arm.model, arm.model.createData()
    pin.forwardKinematics(model, data, q)
    pin.updateFramePlacements(model, data)
    # DH frame k-1 is where joint k sits; DH frame n is the "ee" frame
    # (a joint turns about its z axis, so the point d along z does not depend on its angle)
    frames = [data.oMi[j] for j in range(1, model.njoints)] + [data.oMf[arm.ee_frame_id]]
    points = [np.zeros(3)]
    for k, link in enumerate(arm.links):
        points.append(frames[k].act(np.array([0.0, 0.0, link.d])))
        points.append(frames[k + 1].translation)
    return points


def test_every_joint_and_the_tip_are_drawn_where_pinocchio_places_them(handles):
    """Each skeleton point (incl. the tip from ``oMf["ee"]``) has an arm-coloured pixel at its projection."""
    arm, trajectory = handles
    renderer = PumaRenderer(arm, trajectory, size=SIZE)
    points = _dh_points(arm, Q)
    frame = renderer.draw(Q, points[-1], 0.55, 0.0, 0.0)
    missing = [k for k, p in enumerate(points) if not _near(frame, _pixel(renderer, p), ARM)]
    assert missing == []
    renderer.close()


@pytest.mark.parametrize("q", [Q, np.array([-0.6, 0.5, -0.4, -0.9, 1.1, 0.0])])
def test_the_links_are_drawn_along_the_dh_polyline(handles, q):
    """Points a quarter, half and three quarters along each DH segment (base, d along z, then a along x) are arm-coloured."""
    arm, trajectory = handles
    renderer = PumaRenderer(arm, trajectory, size=SIZE)
    points = _dh_points(arm, q)
    frame = renderer.draw(q, points[-1], 0.55, 0.0, 0.0)
    samples = [(k, s, a + s * (b - a)) for k, (a, b) in enumerate(zip(points, points[1:]))
               if np.linalg.norm(b - a) > 0.05 for s in (0.25, 0.5, 0.75)]  # fmt: skip
    missing = [(k, s) for k, s, p in samples if not _near(frame, _pixel(renderer, p), ARM, radius=1)]
    assert len(samples) >= 9 and missing == []
    renderer.close()


def test_the_tip_pixel_moves_with_the_arm_and_the_image_is_not_flipped_or_transposed(handles):
    """At two poses the tip's pixel is arm-coloured, and the mirrored/transposed pixel is not (asymmetric pose)."""
    arm, trajectory = handles
    renderer = PumaRenderer(arm, trajectory, size=SIZE)
    for q in (Q, np.array([-0.5, -0.3, 0.9, 0.0, 0.4, 0.0])):
        tip = _dh_points(arm, q)[-1]
        frame = renderer.draw(q, tip, 0.55, 0.0, 0.0)
        r, c = _pixel(renderer, tip)
        assert _near(frame, (r, c), ARM)
        assert abs(r - c) > 8 and abs(r - (SIZE - r)) > 8  # so the checks below test something
        assert not _near(frame, (c, r), ARM, radius=1) or not _near(frame, (SIZE - 1 - r, c), ARM, radius=1)
        renderer.clear_trail()
    renderer.close()


def _trail_frame(handles, tips, times, interval=0.0, q=np.zeros(6)):
    """A renderer that drew ``tips`` at ``times``, and its last frame."""
    arm, trajectory = handles
    renderer = PumaRenderer(arm, trajectory, size=SIZE, frame_interval=interval)
    for tip, t in zip(tips, times):
        frame = renderer.draw(q, tip, 0.55, 0.0, t)
    return renderer, frame


TIPS = [np.array([0.6, y, 0.05]) for y in (-0.4, -0.1, 0.2, 0.45)]


def test_every_segment_of_the_trail_is_drawn_including_the_first_and_the_last(handles):
    """The trail's segments (from the first tip to the latest) have trail-coloured pixels at their midpoints."""
    renderer, frame = _trail_frame(handles, TIPS, [0.0, 0.1, 0.2, 0.3])
    mids = [(a + b) / 2 for a, b in zip(TIPS, TIPS[1:])]
    assert [_near(frame, _pixel(renderer, m), TRAIL) for m in mids] == [True] * 3
    renderer.close()


def test_tips_given_between_drawings_join_the_trail_of_the_next_drawing(handles):
    """With ``frame_interval`` the calls in between still add their tip: the next drawing shows those segments."""
    renderer, frame = _trail_frame(handles, TIPS, [0.0, 0.1, 0.2, 0.5], interval=0.5)
    mids = [(a + b) / 2 for a, b in zip(TIPS, TIPS[1:])]
    assert all(_near(frame, _pixel(renderer, m), TRAIL) for m in mids)
    renderer.close()


def test_an_earlier_time_or_clear_trail_starts_a_new_trail(handles):
    """Going back in time (or ``clear_trail``) forgets the trail: the frame is a fresh renderer's."""
    fresh, expected = _trail_frame(handles, TIPS[:1], [0.0])
    for restart in ("time", "clear"):
        renderer, _ = _trail_frame(handles, TIPS, [0.0, 0.1, 0.2, 0.3])
        if restart == "clear":
            renderer.clear_trail()
            assert renderer.picture_state() is None
        again = renderer.draw(np.zeros(6), TIPS[0], 0.55, 0.0, 0.0)
        assert np.array_equal(again, expected), restart
        assert len(renderer.picture_state()["trail"]) == 1
        renderer.close()
    fresh.close()


def _green(frame: np.ndarray) -> np.ndarray:
    """Pixels tinted by the (translucent green) wall."""
    f = frame.astype(int)
    return (f[..., 1] - f[..., 0] > 6) & (f[..., 1] - f[..., 2] > 6)


@pytest.mark.parametrize("positions", [(0.55, 0.3), (0.3, 0.7)])
def test_the_wall_is_drawn_at_its_plane_and_moves_with_it(handles, positions):
    """The green area is the projection of the plane ``x = wall_position`` (|y| <= 0.45, 0 <= z <= 0.8)."""
    arm, trajectory = handles
    renderer = PumaRenderer(arm, trajectory, size=SIZE, frame_interval=1.0)
    rows, cols = np.mgrid[0:SIZE, 0:SIZE]
    centres = np.column_stack([cols.ravel() + 0.5, rows.ravel() + 0.5])
    for k, x in enumerate(positions):
        frame = renderer.draw(np.zeros(6), (0.0, 0.0, 0.0), x, 0.0, 0.1 * k)  # a new wall: drawn at once
        corners = [_pixel(renderer, (x, y, z)) for y, z in ((-0.45, 0.0), (0.45, 0.0), (0.45, 0.8), (-0.45, 0.8))]
        inside = Path([(c, r) for r, c in corners]).contains_points(centres).reshape(SIZE, SIZE)
        green = _green(frame)
        iou = (green & inside).sum() / (green | inside).sum()
        assert iou > 0.8, (x, iou)
    renderer.close()


def test_force_and_time_show_in_the_picture(handles):
    """The caption changes with the contact force and with the time (same arm, same trail)."""
    arm, trajectory = handles
    frames = []
    for force, t in ((0.0, 0.0), (50.0, 0.0), (0.0, 0.5)):
        renderer = PumaRenderer(arm, trajectory, size=SIZE)
        frames.append(renderer.draw(np.zeros(6), TIPS[0], 0.55, force, t))
        renderer.close()
    assert not np.array_equal(frames[0], frames[1]) and not np.array_equal(frames[0], frames[2])


def test_a_zero_frame_interval_draws_on_every_call(handles):
    """``frame_interval=0`` is allowed and redraws at every call, even at the same time."""
    arm, trajectory = handles
    renderer = PumaRenderer(arm, trajectory, size=SIZE, frame_interval=0.0)
    a = renderer.draw(np.zeros(6), TIPS[0], 0.55, 0.0, 0.0)
    b = renderer.draw(Q, TIPS[0], 0.55, 0.0, 0.0)
    assert b is not a and not np.array_equal(a, b)
    assert not a.flags.writeable and not b.flags.writeable  # read-only, as documented
    renderer.close()


def _drawing_steps(frames) -> list[int]:
    """Indices of the frames that are new drawings."""
    return [0] + [k for k in range(1, len(frames)) if frames[k] is not frames[k - 1]]


@pytest.mark.parametrize("every", [3, 7])
def test_drawings_fall_exactly_on_multiples_of_render_every(handles, every):
    """Over many drawings at times ``k * dt``, the k of the drawings are the multiples of ``every`` (no drift)."""
    arm, trajectory = handles
    dt, steps = 1e-3, 60
    renderer = PumaRenderer(arm, trajectory, size=64, frame_interval=every * dt)
    frames = [renderer.draw(np.full(6, 0.01 * k), TIPS[0], 0.55, 0.0, k * dt) for k in range(steps)]
    assert _drawing_steps(frames) == list(range(0, steps, every))
    assert len(set(map(id, frames))) == math.ceil(steps / every)
    renderer.close()


def test_the_env_draws_ceil_steps_over_render_every_pictures():
    """An episode rendered once per step (as ``RecordVideo`` does) holds ``ceil(frames / render_every)`` drawings."""
    env = gym.make(ENV_ID, render_mode="rgb_array", render_every=6, control_period=2e-3)
    env.reset(seed=0)
    frames = [env.render()]
    for _ in range(20):
        env.step(np.full(6, 30.0))
        frames.append(env.render())
    assert _drawing_steps(frames) == list(range(0, 21, 6))
    env.close()


@pytest.mark.parametrize("dt", [1e-3, 2e-3, 2.5e-3, 3e-3, 7e-3, 0.013])
def test_render_fps_is_one_frame_per_step_whatever_render_every(dt):
    """``render_fps * dt == 1`` (the video lasts the episode) for the env and the vector env, any ``render_every``."""
    assert render_fps_of(dt) * dt == pytest.approx(1.0, rel=1e-12)
    env = gym.make(ENV_ID, render_mode="rgb_array", control_period=dt, render_every=3)
    venv = PumaImpedanceVectorEnv(1, render_mode="rgb_array", control_period=dt, render_every=3)
    assert env.metadata["render_fps"] * dt == pytest.approx(1.0) and venv.metadata["render_fps"] * dt == pytest.approx(1.0)
    env.close()
    venv.close()


def test_render_fps_is_an_integer_exactly_when_one_over_dt_is():
    """``render_fps_of`` is an ``int`` for 1 / dt whole (1000, 500, 40) and the exact float otherwise."""
    for dt, fps in ((1e-3, 1000), (2e-3, 500), (0.025, 40)):
        assert render_fps_of(dt) == fps and isinstance(render_fps_of(dt), int)
    for dt in (3e-3, 7e-3):
        assert isinstance(render_fps_of(dt), float) and render_fps_of(dt) == pytest.approx(1 / dt, rel=1e-12)


@pytest.mark.parametrize("dt", [1e-3, 2e-3, 3e-3, 7e-3, 0.009, 0.015, 0.03, 0.1])
def test_default_render_every_is_the_nearest_whole_number_of_steps_to_the_picture_rate(dt):
    """``default_render_every(dt) * dt`` is the closest a whole number >= 1 of steps gets to ``1 / PICTURE_RATE``."""
    n = default_render_every(dt)
    assert isinstance(n, int) and n >= 1
    best = min(range(1, 200), key=lambda m: abs(m * dt - 1 / PICTURE_RATE))
    assert n == best
    assert PICTURE_RATE == 25.0  # documented in the env's table: 25 drawings a simulated second (40 at 1 ms)
    assert default_render_every(1e-3) == 40


def test_a_reset_forgets_the_last_episodes_picture():
    """After a reset, before any drawing, the snapshot carries no picture (env and vector env)."""
    env = gym.make(ENV_ID, render_mode="rgb_array", render_every=4).unwrapped
    venv = PumaImpedanceVectorEnv(2, render_mode="rgb_array", render_every=4)
    env.reset(seed=0)
    venv.reset(seed=0)
    env.render()
    venv.render()
    for _ in range(3):
        env.step(np.full(6, 30.0))
        venv.step(np.full((2, 6), 30.0))
    assert env.get_state().picture is not None and venv.get_state(1).picture is not None
    env.reset(seed=0)
    venv.reset(seed=0)
    assert env.get_state().picture is None
    assert venv.get_state(0).picture is None and venv.get_state(1).picture is None
    env.close()
    venv.close()


def test_a_restored_picture_continues_the_trail_and_the_schedule(handles):
    """``set_picture_state`` into a new renderer: same held frame, same next drawing, same trail as the original."""
    arm, trajectory = handles
    original, _ = _trail_frame(handles, TIPS[:3], [0.0, 0.1, 0.2], interval=0.25)
    state = original.picture_state()
    assert state["last_time"] == 0.2 and state["frame_time"] == 0.0 and len(state["trail"]) == 3
    copy = PumaRenderer(arm, trajectory, size=SIZE, frame_interval=0.25)
    copy.set_picture_state(state)
    assert copy.picture_state()["last_time"] == 0.2
    for tip, t in ((TIPS[2], 0.22), (TIPS[3], 0.3)):  # 0.22: held frame; 0.3: the next drawing
        a = original.draw(np.zeros(6), tip, 0.55, 0.0, t)
        b = copy.draw(np.zeros(6), tip, 0.55, 0.0, t)
        assert np.array_equal(a, b), t
    assert _near(b, _pixel(copy, (TIPS[0] + TIPS[1]) / 2), TRAIL)
    # going back to a time before the restored last call starts a new trail, as the original does
    assert len(copy.picture_state()["trail"]) == 5
    copy.draw(np.zeros(6), TIPS[0], 0.55, 0.0, 0.21)
    assert len(copy.picture_state()["trail"]) == 1
    original.close()
    copy.close()


def test_a_drawing_is_due_exactly_frame_interval_after_the_last(handles):
    """At exactly ``frame_time + frame_interval`` (representable times) the picture is redrawn, not held."""
    arm, trajectory = handles
    renderer = PumaRenderer(arm, trajectory, size=64, frame_interval=0.25)
    first = renderer.draw(np.zeros(6), TIPS[0], 0.55, 0.0, 0.0)
    assert renderer.draw(Q, TIPS[1], 0.55, 0.0, 0.125) is first
    second = renderer.draw(Q, TIPS[1], 0.55, 0.0, 0.25)
    assert second is not first and not np.array_equal(second, first)
    renderer.close()


def test_the_offset_d_along_z_is_drawn_before_the_offset_a(handles):
    """The shoulder offset ``d3`` runs along z of DH frame 2 (not straight towards frame 3 through ``a3``)."""
    arm, trajectory = handles
    assert arm.links[2].d > 0.1 and 0 < arm.links[2].a < 0.05  # the PUMA table: the offsets this test tells apart
    renderer = PumaRenderer(arm, trajectory, size=480)
    points = _dh_points(arm, Q)
    frame = renderer.draw(Q, points[-1], 0.55, 0.0, 0.0)
    start, corner = points[4], points[5]  # DH frame 2's origin, and d3 along its z
    assert all(_near(frame, _pixel(renderer, start + s * (corner - start)), ARM, radius=1) for s in (0.8, 0.9, 1.0))
    renderer.close()
