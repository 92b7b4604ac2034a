"""Regenerate ``recorded_voltages.npy``: the applied voltages of the FS controller on the paper's scenario.

    python tests/data/make_recorded_voltages.py

The integration and energy tests replay this fixed sequence open loop (a recorded
sequence, not a closed loop, so that the fast integrator and the reference solver
see exactly the same inputs).
"""

from pathlib import Path

import gymnasium as gym
import numpy as np

from controllers import FourierSeriesImpedanceController


def record(steps: int = 4000) -> np.ndarray:
    env = gym.make("PumaImpedance-v0")
    controller = FourierSeriesImpedanceController(env)
    obs, _ = env.reset(seed=0)
    voltages = np.empty((steps, 6))
    for n in range(steps):
        action, _ = controller.predict(obs)
        obs, _, terminated, truncated, info = env.step(action)
        voltages[n] = info["voltage"]
        if terminated:
            raise RuntimeError(info["termination_reason"])
    return voltages


if __name__ == "__main__":
    np.save(Path(__file__).with_name("recorded_voltages.npy"), record())
