"""Cost of recording one episode of ``PumaImpedance-v0`` with Gymnasium's ``RecordVideo``.

Records one episode (4 s by default, the registration's length) under the FS controller
with ``render_mode="rgb_array"``, then reads the written video back; prints the seconds
the recording took (stepping, drawing and encoding, until the file is written), their
ratio to the simulated time, and the video's duration against the simulated time.
Needs MoviePy (``pip install "puma-impedance[video]"``).

    python benchmarks/bench_video.py [--steps 4000] [--render-every N] [--out DIR] [--json out.json] [--overwrite]
"""

from __future__ import annotations

import argparse
import json
import platform
import tempfile
import time
from pathlib import Path

import gymnasium as gym
from gymnasium.wrappers import RecordVideo

from controllers import make_controller
from controllers.experiments.options import CommandError, check_writable_file, check_writable_folder, run_script, write_file


#: the file-name prefix of the recorded video (Gymnasium's own default)
VIDEO_PREFIX = "rl-video"


def record(out: Path, steps: int, render_every: int | None, seed: int = 0) -> dict:
    """Record one episode of ``steps`` steps into ``out``; the measured figures."""
    t0 = time.perf_counter()
    env = gym.make("PumaImpedance-v0", render_mode="rgb_array", render_every=render_every, max_episode_steps=steps)
    env = RecordVideo(env, str(out), episode_trigger=lambda episode: episode == 0, name_prefix=VIDEO_PREFIX,
                      disable_logger=True)
    controller = make_controller("fs", env)
    obs, info = env.reset(seed=seed)
    done = False
    n = 0
    while not done:
        action, _ = controller.predict(obs)
        obs, _, terminated, truncated, info = env.step(action)
        n += 1
        done = terminated or truncated
    simulated = float(info["time"])
    fps = env.metadata["render_fps"]
    every = env.unwrapped.render_every
    env.close()  # writes the video
    elapsed = time.perf_counter() - t0

    from moviepy import VideoFileClip

    path = out / f"{VIDEO_PREFIX}-episode-0.mp4"  # (RecordVideo's name of episode 0: other files in out stay theirs)
    with VideoFileClip(str(path)) as clip:
        duration = float(clip.duration)
    return {
        "steps": n,
        "simulated_s": simulated,
        "render_every": every,
        "render_fps": fps,
        "elapsed_s": elapsed,
        "ratio_to_real_time": elapsed / simulated,
        "video_duration_s": duration,
        "video_vs_simulated": duration / simulated,
        "video": str(path),
        "python": platform.python_version(),
        "machine": platform.machine(),
    }


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=4000, help="episode length in steps (default: %(default)s)")
    parser.add_argument(
        "--render-every", type=int, default=None, help="steps between two drawings (default: the env's)"
    )
    parser.add_argument("--out", default=None, help="keep the video in this directory (default: a temporary one)")
    parser.add_argument("--json", default=None, help="also write the results to this JSON file")
    parser.add_argument("--overwrite", action="store_true", help="replace an existing JSON file or video")
    args = parser.parse_args(argv)
    check_writable_file(args.json, "--json", args.overwrite)
    if args.out is not None:
        check_writable_folder(args.out)
        if Path(args.out).is_dir() and any(Path(args.out).iterdir()) and not args.overwrite:
            raise CommandError(f"--out {args.out} is not empty: choose another folder, or --overwrite")

    if args.out is None:
        with tempfile.TemporaryDirectory() as tmp:
            result = record(Path(tmp) / "videos", args.steps, args.render_every)
    else:
        result = record(Path(args.out), args.steps, args.render_every)
    print(
        f"recorded {result['simulated_s']:.3f} s of simulation ({result['steps']} steps, a drawing every "
        f"{result['render_every']} steps, render_fps {result['render_fps']}) in {result['elapsed_s']:.1f} s: "
        f"{result['ratio_to_real_time']:.1f}x real time; video {result['video_duration_s']:.3f} s "
        f"({100 * (result['video_vs_simulated'] - 1):+.2f} % of the simulated time)"
    )
    if args.json:
        write_file(args.json, json.dumps(result, indent=2) + "\n", "--json", overwrite=True)
    return result


if __name__ == "__main__":
    run_script(main)
