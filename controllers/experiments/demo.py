"""``puma-impedance demo``: one episode of the paper's scenario under the FS controller, saved as a plot."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

import numpy as np

from .options import check_writable_folder, output_path, seed_int, write_outputs


#: the controller of the demo episode (a name of :data:`controllers.CONTROLLERS`)
CONTROLLER = "fs"
#: the plot's file name in the output directory
PLOT_NAME = "demo.png"


def add_parser(sub: argparse._SubParsersAction) -> None:
    from ..registry import CONTROLLERS

    label = CONTROLLERS[CONTROLLER].label
    p = sub.add_parser(
        "demo",
        help=f"run one episode under the {label} and save a plot",
        description=f"One episode of PumaImpedance-v0 under the {label}; plots the path, the contact force and the "
        f"six motor voltages into OUT/{PLOT_NAME} and prints the peak force and the tracking error.",
    )
    p.add_argument("--out", type=output_path, default="demo", help="output directory (default: %(default)s)")
    p.add_argument("--seed", type=seed_int, default=0, help="reset seed (default: %(default)s)")
    p.add_argument("--overwrite", action="store_true", help=f"replace a different {PLOT_NAME} already in --out")
    p.set_defaults(func=run)


def episode_figure(data: dict[str, np.ndarray], wall_position: float) -> Any:
    """The demo's figure of one episode's log (``time``, ``x``, ``x_d``, ``x_t``, ``f_ext``, ``voltage``).

    Three panels: the path in the horizontal plane with the wall, the contact force, and
    the six motor voltages (one labelled line per joint).
    """
    from matplotlib.figure import Figure

    fig = Figure(figsize=(13, 4))
    axes = fig.subplots(1, 3)
    axes[0].plot(data["x_d"][:, 0], data["x_d"][:, 1], "--", label="desired $x_d$")
    axes[0].plot(data["x_t"][:, 0], data["x_t"][:, 1], label="target $x_t$")
    axes[0].plot(data["x"][:, 0], data["x"][:, 1], label="end effector $x$")
    axes[0].axvline(wall_position, color="k", lw=0.8)
    axes[0].set(xlabel="x (m)", ylabel="y (m)", title="path", aspect="equal")
    axes[0].legend(fontsize=8)
    axes[1].plot(data["time"], data["f_ext"][:, 0])
    axes[1].set(xlabel="t (s)", ylabel="f (N)", title="contact force")
    for j in range(data["voltage"].shape[1]):
        axes[2].plot(data["time"], data["voltage"][:, j], lw=1, label=f"joint {j + 1}")
    axes[2].set(xlabel="t (s)", ylabel="u (V)", title="motor voltages")
    axes[2].legend(fontsize=7, ncol=2)
    fig.tight_layout()
    return fig


def run(args: argparse.Namespace) -> int:
    import gymnasium as gym

    from ..registry import make_controller

    out = Path(args.out)
    check_writable_folder(out)
    env = gym.make("PumaImpedance-v0")
    controller = make_controller(CONTROLLER, env)
    obs, info = env.reset(seed=args.seed)
    log = {k: [] for k in ("time", "x", "x_d", "x_t", "f_ext", "voltage")}
    done = False
    while not done:
        action, _ = controller.predict(obs)
        obs, _, terminated, truncated, info = env.step(action)
        done = terminated or truncated
        for k in log:
            log[k].append(info[k])
    data = {k: np.array(v) for k, v in log.items()}
    figure = episode_figure(data, env.unwrapped.wall.position)
    write_outputs(out, lambda folder: figure.savefig(folder / PLOT_NAME, dpi=110, metadata={"Software": None}),
                  overwrite=args.overwrite)  # (the same picture again is rewritten; a different one only with --overwrite)
    path = out / PLOT_NAME
    err = np.linalg.norm(data["x"][:, :3] - data["x_t"][:, :3], axis=1)
    print(f"episode of {len(data['time'])} steps; peak force {data['f_ext'][:, 0].max():.1f} N; "
          f"RMS |x - x_t| over t > 1 s: {1e3 * np.sqrt(np.mean(err[data['time'] > 1] ** 2)):.2f} mm")
    print(f"wrote {path}")
    return 0
