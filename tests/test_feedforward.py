"""The FS controller with the target's velocity fed forward (``fs_ff``, docs/feedforward.md) against closed forms.

* the reference model (22) driven by ``wp^d = x_t`` lags a sinusoid by ``|1 - G(iw)|`` times
  its amplitude, ``G(s) = Kp / (s^2 + Kd s + Kp)`` (about ``(Kd/Kp)`` times the speed);
  driven by ``wp^d = x_t + (Kd/Kp) x_t'`` it lags by ``|x_t''| / |Kp - w^2 + i Kd w|``;
* in closed loop on the simulator the feedforward removes ``(Kd/Kp)`` times the speed
  from ``||x - x_t||``, for any gains, and what remains hardly depends on ``Kd``;
* the acceptance figures of the issue on three walls.
"""

from __future__ import annotations

import numpy as np
import pytest

import gymnasium as gym

from controllers import FourierSeriesImpedanceController, make_controller
from controllers.experiments.reproduce import RUNS
from controllers.registry import CONTROLLERS
from puma_impedance_env.evaluation import episode_metrics, run_episode
from puma_impedance_env.task import CircleTrajectory


def _free_space_references(controller, trajectory: CircleTrajectory, steps: int) -> tuple[np.ndarray, np.ndarray]:
    """The controller's own reference ``xr`` along ``x_d(t)`` with no contact force (so ``x_t = x_d``)."""
    dt = controller.dt
    obs = np.zeros(67)
    obs[1:7] = [2.3358, 1.5480, 0.1431, -1.6952, 0.7725, -0.6125]  # the arm at rest (not used by (17), (22))
    times, xr = [], []
    for k in range(steps):
        t = k * dt
        obs[0] = t
        obs[37:55] = trajectory.evaluate(t).ravel()
        controller.command(obs)
        times.append(t + dt)
        xr.append(controller.get_state()["reference_position"][0].copy())
    return np.array(times), np.array(xr)


@pytest.mark.parametrize("kp, kd, period", [(8000.0, 80.0, 2.0), (8000.0, 160.0, 2.0), (4000.0, 80.0, 1.0)])
@pytest.mark.parametrize("feedforward", [False, True])
def test_reference_model_lag_matches_its_transfer_function(kp, kd, period, feedforward):
    env = gym.make("PumaImpedance-v0")
    trajectory = CircleTrajectory(period=period)
    controller = FourierSeriesImpedanceController(env, kp=kp, kd=kd, feedforward=feedforward)
    t, xr = _free_space_references(controller, trajectory, int(1.5 * period / controller.dt))
    x_d = trajectory.evaluate_many(t)[0]
    w, radius = trajectory.angular_frequency, trajectory.radius
    s = 1j * w
    # xr = H(s) x_d with H = G (1 + (Kd/Kp) s) under feedforward, G without
    H = kp / (s * s + kd * s + kp) * ((1 + kd / kp * s) if feedforward else 1.0)
    # x_d - center = radius (sin(wt), -cos(wt)): the phasor of sin(wt) is -i, of -cos(wt) is -1
    steady = t > 0.5 * period
    tolerance = 0.5 * radius * (w * controller.dt) ** 2  # the first-order hold of the input, ~ (w dt)^2
    for axis, phasor in ((0, -1j), (1, -1.0 + 0j)):
        expected = trajectory.center[axis] + radius * np.real(H * phasor * np.exp(1j * w * t))
        np.testing.assert_allclose(xr[steady, axis], expected[steady], rtol=0, atol=tolerance)
    lag = np.linalg.norm((x_d - xr)[steady, :3], axis=1)
    if feedforward:  # eps'' + Kd eps' + Kp eps = -x_t'': |eps| = |x_t''| / |Kp - w^2 + i Kd w|
        expected_lag = radius * w * w / abs(kp - w * w + 1j * kd * w)
    else:  # |1 - G(iw)| radius, about (Kd / Kp) times the speed radius w
        expected_lag = radius * abs(1 - kp / (s * s + kd * s + kp))
        assert expected_lag == pytest.approx(kd / kp * radius * w, rel=0.02)
    np.testing.assert_allclose(lag, expected_lag, rtol=0, atol=tolerance)
    np.testing.assert_allclose(xr[steady, 2:], x_d[steady, 2:], atol=1e-12)  # z and the angles: constant


@pytest.mark.parametrize("kp, kd", [(8000.0, 40.0), (8000.0, 160.0), (4000.0, 80.0)])
def test_feedforward_removes_the_kd_over_kp_lag_in_closed_loop(kp, kd):
    """RMS ||x - x_t|| falls by (Kd/Kp) RMS ||x_t'|| (to 15 %), and what remains is small whatever Kd."""
    errors, lags = [], []
    for feedforward in (False, True):
        env = gym.make("PumaImpedance-v0")
        record = run_episode(env, FourierSeriesImpedanceController(env, kp=kp, kd=kd, feedforward=feedforward), seed=0)
        m = episode_metrics(record)
        assert m["termination_reason"] == ""
        errors.append(m["rms_error_target"])
        speed = np.linalg.norm(np.diff(record.x_t[:, :3], axis=0), axis=1) / record.dt
        lags.append(kd / kp * np.sqrt(np.mean(speed[record.time[1:] > 1.0] ** 2)))
    lag = lags[0]
    assert 0.85 * lag < errors[0] - errors[1] < 1.02 * lag
    assert errors[1] < errors[0] / 3 and errors[1] < 3e-3  # (the page: under 3 mm and a third of it)


#: wall -> (env arguments, bound on RMS ||x - x_t|| (m), on its max (m), on mean |du| (V))
WALLS = {
    "nominal": ({}, 1.7e-3, 2.3e-3, 0.08),
    "stiff and close": ({"wall_stiffness": 20000.0, "wall_position": 0.53}, 1.7e-3, 2.3e-3, 0.15),
    "soft": ({"wall_stiffness": 2000.0, "wall_position": 0.56}, 1.7e-3, 2.3e-3, 0.08),
}


@pytest.mark.parametrize("wall", list(WALLS))
def test_fs_ff_tracks_the_target_impedance(wall):
    kwargs, rms, largest, step = WALLS[wall]
    env = gym.make("PumaImpedance-v0", **kwargs)
    record = run_episode(env, make_controller("fs_ff", env), seed=0)
    m = episode_metrics(record)
    assert m["steps"] == 4000 and m["termination_reason"] == ""
    assert m["rms_error_target"] < rms and m["max_error_target"] < largest
    assert m["mean_voltage_step"] < step
    # the only saturation: the first periods, the arm starting from rest under x_t'(0) = 0.63 m/s
    assert not record.saturated[record.time > 0.02].any()
    unwrapped = env.unwrapped
    equilibrium = unwrapped.target_impedance.equilibrium_force(0.6, unwrapped.wall.position, unwrapped.wall.stiffness)
    assert m["peak_force"] < 1.1 * equilibrium  # an impedance, no impact overshoot


def test_fs_ff_is_registered_and_reproduced():
    entry = CONTROLLERS["fs_ff"]
    assert entry.cls is FourierSeriesImpedanceController and entry.defaults == {"feedforward": True}
    assert "fs_ff" in RUNS
    env = gym.make("PumaImpedance-v0")
    assert make_controller("fs_ff", env).feedforward and not make_controller("fs", env).feedforward
