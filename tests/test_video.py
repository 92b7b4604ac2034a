"""Rendering for videos: ``render_fps`` of one frame per step, drawings every ``render_every`` steps, ``RecordVideo``."""

from __future__ import annotations

import copy
import pickle

import gymnasium as gym
import numpy as np
import pytest

from puma_impedance_env import PumaImpedanceVectorEnv
from puma_impedance_env.rendering import PumaRenderer, default_render_every, render_fps_of

ENV_ID = "PumaImpedance-v0"


def test_render_fps_is_one_frame_per_step():
    env = gym.make(ENV_ID, render_mode="rgb_array")
    assert env.metadata["render_fps"] == 1000 and env.unwrapped.render_every == 40
    slow = gym.make(ENV_ID, render_mode="rgb_array", control_period=2e-3)
    assert slow.metadata["render_fps"] == 500 and slow.unwrapped.render_every == 20
    odd = gym.make(ENV_ID, control_period=3e-3)
    assert odd.metadata["render_fps"] == pytest.approx(1 / 3e-3)
    assert render_fps_of(1e-3) == 1000 and isinstance(render_fps_of(1e-3), int)
    assert default_render_every(0.1) == 1  # never less than one step
    venv = PumaImpedanceVectorEnv(2, render_mode="rgb_array", control_period=2e-3, render_every=5)
    assert venv.metadata["render_fps"] == 500 and venv.render_every == 5
    # the class's own metadata is left alone
    assert type(slow.unwrapped).metadata["render_fps"] == 1000


@pytest.mark.parametrize("bad", [0, -3, 2.5, True, "4"])
def test_render_every_is_validated(bad):
    with pytest.raises(ValueError, match="render_every"):
        gym.make(ENV_ID, render_mode="rgb_array", render_every=bad)
    with pytest.raises(ValueError, match="render_every"):
        PumaImpedanceVectorEnv(1, render_every=bad)


def test_frames_are_redrawn_every_render_every_steps():
    env = gym.make(ENV_ID, render_mode="rgb_array", render_every=10)
    env.reset(seed=0)
    first = env.render()
    assert first.dtype == np.uint8 and first.shape == (480, 480, 3) and not first.flags.writeable
    frames = [first]
    for _ in range(25):
        env.step(np.full(6, 30.0))
        frames.append(env.render())
    drawn = [k for k in range(1, len(frames)) if frames[k] is not frames[k - 1]]
    assert drawn == [10, 20]  # steps 1-9 show step 0's drawing, ...
    assert not np.array_equal(frames[0], frames[10]) and not np.array_equal(frames[10], frames[20])
    # a reset goes back to t = 0: a fresh drawing at once
    env.reset(seed=0)
    again = env.render()
    assert again is not frames[-1] and np.array_equal(again, first)
    env.close()


def test_every_step_drawn_with_render_every_one():
    env = gym.make(ENV_ID, render_mode="rgb_array", render_every=1)
    env.reset(seed=0)
    a = env.render()
    assert env.render() is a  # same step: same drawing
    env.step(np.full(6, 30.0))
    assert env.render() is not a
    env.close()


def test_set_state_and_copies_keep_the_pictures_schedule_and_render_every():
    env = gym.make(ENV_ID, render_mode="rgb_array", render_every=50).unwrapped
    env.reset(seed=0)
    start = env.render()
    for _ in range(10):
        env.step(np.full(6, 30.0))
    ten = env.get_state()
    env.reset(seed=0)
    assert np.array_equal(env.render(), start)
    env.set_state(ten)  # 10 steps after the drawing at t = 0, less than render_every: the original's frame, that drawing
    restored = env.render()
    assert np.array_equal(restored, start)
    for clone in (copy.deepcopy(env), pickle.loads(pickle.dumps(env))):
        assert clone.render_every == 50 and clone.metadata["render_fps"] == 1000
        assert np.array_equal(clone.render(), restored)
    for _ in range(40):  # the next drawing is due 50 steps after the last one, as in the original
        env.step(np.full(6, 30.0))
    assert not np.array_equal(env.render(), start)
    env.close()


def test_the_renderer_makes_its_figure_at_the_first_drawing_and_again_after_close():
    """The env's renderer exists from construction (a snapshot's picture lands in it) but builds no figure until
    it draws; ``close`` drops the figure, and a later ``render`` draws a fresh trail in a new one."""
    env = gym.make(ENV_ID, render_mode="rgb_array").unwrapped
    venv = PumaImpedanceVectorEnv(3, render_mode="rgb_array")
    assert env.renderer.fig is None and all(r.fig is None for r in venv.renderers)
    env.reset(seed=0)
    first = env.render()
    assert env.renderer.fig is not None
    venv.reset(seed=0)
    venv.set_state(env.get_state(), 1)  # a picture restored into a renderer that has not drawn yet
    assert all(r.fig is None for r in venv.renderers)
    assert np.array_equal(venv.render()[1], first)
    for _ in range(100):
        env.step(np.full(6, 30.0))
    env.close()
    assert env.renderer.fig is None and env.renderer.picture_state() is None
    env.reset(seed=0)
    assert np.array_equal(env.render(), first)
    env.close()
    venv.close()


def test_vector_env_draws_each_sub_env_every_render_every_steps():
    env = PumaImpedanceVectorEnv(2, render_mode="rgb_array", render_every=4)
    env.reset(seed=0)
    history = [env.render()]
    for _ in range(4):
        env.step(np.full((2, 6), 30.0))
        history.append(env.render())
    assert all(len(frames) == 2 for frames in history)
    for i in range(2):
        assert all(history[k][i] is history[0][i] for k in range(1, 4))
        assert history[4][i] is not history[0][i]
    env.close()


def test_renderer_draws_the_trail_of_every_call_and_rejects_bad_intervals(small_arm_and_trajectory):
    arm, trajectory = small_arm_and_trajectory
    with pytest.raises(ValueError, match="frame_interval"):
        PumaRenderer(arm, trajectory, frame_interval=-1.0)
    renderer = PumaRenderer(arm, trajectory, size=160, frame_interval=0.5)
    q = np.zeros(6)
    blank = renderer.draw(q, (0.4, 0.0, 0.4), 0.55, 0.0, 0.0)
    for k in range(1, 5):  # between drawings: the same frame, the tip still joins the trail
        assert renderer.draw(q, (0.4, 0.05 * k, 0.4), 0.55, 0.0, 0.1 * k) is blank
    drawn = renderer.draw(q, (0.4, 0.25, 0.4), 0.55, 0.0, 0.5)
    assert drawn.shape == (160, 160, 3) and not np.array_equal(drawn, blank)
    # a new wall position is drawn at once
    moved = renderer.draw(q, (0.4, 0.25, 0.4), 0.45, 0.0, 0.6)
    assert moved is not drawn and not np.array_equal(moved, drawn)
    renderer.close()


@pytest.fixture
def small_arm_and_trajectory():
    env = gym.make(ENV_ID).unwrapped
    yield env.simulator.arm, env.config.trajectory
    env.close()


def test_record_video_plays_in_real_time(tmp_path):
    pytest.importorskip("moviepy")
    from gymnasium.wrappers import RecordVideo
    from moviepy import VideoFileClip

    steps = 500
    env = gym.make(ENV_ID, render_mode="rgb_array", max_episode_steps=steps)
    env = RecordVideo(env, str(tmp_path / "videos"), episode_trigger=lambda episode: episode == 0, disable_logger=True)
    env.reset(seed=0)
    done = False
    while not done:
        _, _, terminated, truncated, info = env.step(np.full(6, 30.0))
        done = terminated or truncated
    env.close()
    simulated = info["time"]
    assert simulated == pytest.approx(steps * 1e-3)
    (video,) = (tmp_path / "videos").glob("*.mp4")
    with VideoFileClip(str(video)) as clip:
        assert abs(clip.duration - simulated) <= 0.05 * simulated
        first, last = clip.get_frame(0.0), clip.get_frame(clip.duration - 2 / clip.fps)
    assert first.shape == (480, 480, 3)
    assert np.abs(first.astype(int) - last.astype(int)).mean() > 0.5  # the arm moved in the video


@pytest.mark.parametrize("form", ["sb3", "residual_vec", "residual_wrapper"])
def test_videos_of_the_adaptors_play_in_real_time(tmp_path, form):
    """``render_fps`` of the SB3 adaptors and the residual faces is one frame per (agent) step.

    ``VecVideoRecorder`` and ``RecordVideo`` play the frames they take, one per step, at
    ``metadata["render_fps"]``; a residual step lasts ``action_repeat`` env steps.
    """
    pytest.importorskip("moviepy")
    from moviepy import VideoFileClip

    from agents.residual import ResidualWrapper
    from agents.residual_vec import ResidualVecEnv
    from puma_impedance_env.sb3_vec_env import PumaSB3VecEnv

    steps, repeat = 200, 5  # env steps of the recording; action_repeat of the residual faces
    folder = tmp_path / "videos"
    if form == "residual_wrapper":
        from gymnasium.wrappers import RecordVideo

        inner = gym.make(ENV_ID, render_mode="rgb_array", max_episode_steps=steps)
        env = ResidualWrapper(inner, action_repeat=repeat)
        assert env.metadata["render_fps"] == 200 and inner.metadata["render_fps"] == 1000
        env = RecordVideo(env, str(folder), episode_trigger=lambda episode: episode == 0, disable_logger=True)
        env.reset(seed=0)
        done = False
        while not done:
            _, _, terminated, truncated, _ = env.step(np.zeros(6, np.float32))
            done = terminated or truncated
        env.close()
    else:
        from stable_baselines3.common.vec_env import VecVideoRecorder

        if form == "sb3":
            venv, agent_steps, fps = PumaSB3VecEnv(1, seed=0, render_mode="rgb_array"), steps, 1000
        else:
            venv, agent_steps, fps = ResidualVecEnv(1, seed=0, action_repeat=repeat, render_mode="rgb_array"), steps // repeat, 200
        assert venv.metadata["render_fps"] == fps
        env = VecVideoRecorder(venv, str(folder), record_video_trigger=lambda step: step == 0, video_length=agent_steps)
        env.reset()
        for _ in range(agent_steps + 1):
            env.step(np.zeros((1, 6), np.float32))
        env.close()
    (video,) = folder.glob("*.mp4")
    with VideoFileClip(str(video)) as clip:
        assert abs(clip.duration - steps * 1e-3) <= 0.05 * steps * 1e-3, clip.duration
