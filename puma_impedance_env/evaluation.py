"""Running a policy on the env and the metrics of the reproduction table.

Any object with an SB3-shaped ``predict(obs, state=None, episode_start=None,
deterministic=True) -> (action, state)`` works: the classical controllers, SB3
models, or the residual agents.  The metrics are computed from what the env reports
in ``info``; the reference-model error ``||x - xr||`` uses the paper's reference
model (22) (``Kp = 8000``, ``Kd = 80``) driven by the env's target ``x_t``, the
same for every policy.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any, Protocol, Sequence

import gymnasium as gym
import numpy as np

from .core import REWARD_TERMS
from .kinematics import wrap_angles
from .task import SecondOrderReference

__all__ = [
    "EpisodeRecord",
    "run_episode",
    "run_batched_episodes",
    "episode_metrics",
    "reference_positions",
    "reference_positions_batch",
    "Policy",
    "METRIC_UNITS",
]


class Policy(Protocol):
    """What runs on the env: the call shape of a Stable-Baselines3 model (the one protocol of the project).

    The classical controllers, SB3 models, the residual policies and the residual bases
    all have it; ``reset()`` (forget the episode) is optional.
    """

    def predict(
        self, observation: np.ndarray, state: Any = None, episode_start: Any = None, deterministic: bool = True
    ) -> tuple[np.ndarray, Any]: ...


@dataclass
class EpisodeRecord:
    """Per-step signals of one episode (after each step), float64; force and current are the true values."""

    time: np.ndarray
    x: np.ndarray
    x_d: np.ndarray
    x_t: np.ndarray
    force: np.ndarray
    voltage: np.ndarray
    action: np.ndarray
    saturated: np.ndarray
    current: np.ndarray
    reward: np.ndarray
    reward_terms: dict[str, np.ndarray] = field(default_factory=dict)
    initial_target: np.ndarray = field(default_factory=lambda: np.zeros(6))
    """``x_t`` at the reset (t = 0), where the reference model starts."""
    termination_reason: str = ""
    wall_clock: float = 0.0
    dt: float = 1e-3
    wall_position: float = 0.55

    @property
    def steps(self) -> int:
        return len(self.time)


def run_episode(env: gym.Env, policy: Policy, seed: int | None = None, max_steps: int | None = None) -> EpisodeRecord:
    """One episode of ``policy`` on ``env`` (reset with ``seed``), recorded.

    The policy's wall-clock cost is included in ``wall_clock`` (env + policy).
    """
    obs, info = env.reset(seed=seed)
    initial_target = np.array(info["x_t"], dtype=float)
    if hasattr(policy, "reset"):
        policy.reset()
    keys = ("time", "x", "x_d", "x_t", "voltage", "saturated", "current")
    log: dict[str, list] = {k: [] for k in keys}
    force, actions, rewards = [], [], []
    terms: dict[str, list] = {k: [] for k in REWARD_TERMS}
    reason = ""
    start = True
    t0 = time.perf_counter()
    n = 0
    while True:
        action, _ = policy.predict(obs, episode_start=np.array([start]), deterministic=True)
        start = False
        obs, reward, terminated, truncated, info = env.step(action)
        n += 1
        for k in keys:
            log[k].append(info[k])
        if "current_true" in info:  # sensor noise on: metrics use the true signals
            log["current"][-1] = info["current_true"]
            force.append(info["f_ext_true"][0])
        else:
            force.append(info["f_ext"][0])
        actions.append(np.asarray(action, dtype=np.float64))
        rewards.append(reward)
        for k in terms:
            terms[k].append(info[k])
        if terminated or truncated or (max_steps is not None and n >= max_steps):
            reason = info.get("termination_reason", "") if terminated else ""
            break
    wall = time.perf_counter() - t0
    unwrapped = env.unwrapped
    return EpisodeRecord(
        time=np.asarray(log["time"], dtype=float),
        x=np.asarray(log["x"]),
        x_d=np.asarray(log["x_d"]),
        x_t=np.asarray(log["x_t"]),
        force=np.asarray(force, dtype=float),
        voltage=np.asarray(log["voltage"]),
        action=np.asarray(actions),
        saturated=np.asarray(log["saturated"], dtype=bool),
        current=np.asarray(log["current"]),
        reward=np.asarray(rewards, dtype=float),
        reward_terms={k: np.asarray(v, dtype=float) for k, v in terms.items()},
        initial_target=initial_target,
        termination_reason=reason,
        wall_clock=wall,
        dt=float(unwrapped.dt),
        wall_position=float(unwrapped.plant_parameters.wall.position),
    )


def run_batched_episodes(venv: Any, policy: Policy, seeds: Sequence[int]) -> list[EpisodeRecord]:
    """One episode per sub-env of a batched vector env, each reset with its seed, recorded as :func:`run_episode` does.

    The policy gets the batch of observations (N, 67) every step (with ``episode_start``
    true at the first); a sub-env whose episode ends is held (it does not advance) while
    the others go on.  Sub-env ``i``'s record equals ``run_episode(single_env, policy,
    seeds[i])``'s to rounding (the batched kernel's, about 1e-12), so the metrics do not
    depend on how episodes are grouped into batches.

    :param venv: a :class:`~puma_impedance_env.vector_env.PumaImpedanceVectorEnv` with
        ``autoreset_mode=DISABLED`` and a time limit (``max_episode_steps``).
    :param policy: a batch-capable policy (the classical controllers are).
    :param seeds: one reset seed per sub-env.
    """
    from gymnasium.vector import AutoresetMode

    n = venv.num_envs
    if len(seeds) != n:
        raise ValueError(f"seeds: one per sub-env ({n}), got {len(seeds)}")
    if venv.autoreset_mode != AutoresetMode.DISABLED or venv.max_episode_steps is None:
        raise ValueError("run_batched_episodes needs a vector env with autoreset_mode=DISABLED and max_episode_steps")
    horizon = int(venv.max_episode_steps)
    obs, info = venv.reset(seed=[int(s) for s in seeds])
    initial_target = np.array(info["x_t"], dtype=float)
    if hasattr(policy, "reset"):
        policy.reset()
    noisy = "current_true" in info
    six = {k: np.zeros((horizon, n, 6)) for k in ("x", "x_d", "x_t", "voltage", "current", "action")}
    saturated = np.zeros((horizon, n, 6), dtype=bool)
    scalars = {k: np.zeros((horizon, n)) for k in ("time", "force", "reward", *REWARD_TERMS)}
    lengths = np.zeros(n, dtype=np.int64)
    reasons = [""] * n
    done = np.zeros(n, dtype=bool)
    start = np.ones(n, dtype=bool)
    t = 0
    while not done.all() and t < horizon:
        action, _ = policy.predict(obs, episode_start=start, deterministic=True)
        start[:] = False
        hold = done.copy() if done.any() else None
        obs, reward, terminated, truncated, info = venv.step(action, hold=hold)
        for k in ("x", "x_d", "x_t", "voltage"):
            six[k][t] = info[k]
        six["current"][t] = info["current_true"] if noisy else info["current"]
        six["action"][t] = action
        saturated[t] = info["saturated"]
        scalars["time"][t] = info["time"]
        scalars["force"][t] = info["f_ext_true"][:, 0] if noisy else info["f_ext"][:, 0]
        scalars["reward"][t] = reward
        for k in REWARD_TERMS:
            scalars[k][t] = info[k]
        active = ~done
        lengths[active] += 1
        ended = active & (terminated | truncated)
        for i in np.flatnonzero(ended & terminated).tolist():
            reasons[i] = str(info["termination_reason"][i])
        done |= ended
        t += 1
    dt = float(venv.dt)
    records = []
    for i in range(n):
        m = int(lengths[i])
        records.append(
            EpisodeRecord(
                time=scalars["time"][:m, i].copy(),
                x=six["x"][:m, i].copy(),
                x_d=six["x_d"][:m, i].copy(),
                x_t=six["x_t"][:m, i].copy(),
                force=scalars["force"][:m, i].copy(),
                voltage=six["voltage"][:m, i].copy(),
                action=six["action"][:m, i].copy(),
                saturated=saturated[:m, i].copy(),
                current=six["current"][:m, i].copy(),
                reward=scalars["reward"][:m, i].copy(),
                reward_terms={k: scalars[k][:m, i].copy() for k in REWARD_TERMS},
                initial_target=initial_target[i].copy(),
                termination_reason=reasons[i],
                dt=dt,
                wall_position=float(venv.plant_parameters[i].wall.position),
            )
        )
    return records


#: unit of each scalar metric (per-joint metrics are lists in the same unit)
METRIC_UNITS: dict[str, str] = {
    "first_contact_time": "s",
    "peak_force": "N",
    "mean_force": "N",
    "rms_error_reference": "m",
    "max_error_reference": "m",
    "rms_error_target": "m",
    "max_error_target": "m",
    "rms_error_desired": "m",
    "max_error_desired": "m",
    "rms_orientation_error": "rad",
    "max_orientation_error": "rad",
    "max_voltage": "V",
    "saturation_percent": "%",
    "peak_current": "A",
    "dominant_frequency": "Hz",
    "mean_voltage_step": "V",
    "return": "-",
    "wall_clock": "s",
}


def reference_positions(record: EpisodeRecord, kp: float = 8000.0, kd: float = 80.0) -> np.ndarray:
    """``xr`` of the reference model (22) driven by the recorded ``x_t``, aligned with ``record.x``.

    Starts at rest at ``x_t(0) = x_d(0)`` (the reset), like the FS controller's own model.
    """
    ref = SecondOrderReference(kp, kd, record.dt)
    ref.resize(1)
    previous = record.initial_target
    ref.reset(previous[None, :])
    out = np.empty_like(record.x)
    for n in range(record.steps):
        ref.step(previous[None, :], record.x_t[n][None, :])
        out[n] = ref.position[0]
        previous = record.x_t[n]
    return out


def _dominant_frequency(signal: np.ndarray, dt: float) -> float:
    """The frequency (Hz) of the largest non-zero bin of the signal's spectrum; 0 for a constant signal.

    (A constant is told by its range, not by the mean removed: a mean that is not representable leaves
    rounding noise, whose largest bin would be a made-up frequency.)
    """
    if len(signal) < 4 or np.ptp(signal) == 0.0:
        return 0.0
    s = signal - signal.mean()
    spectrum = np.abs(np.fft.rfft(s))
    freqs = np.fft.rfftfreq(len(s), dt)
    spectrum[0] = 0.0
    return float(freqs[int(np.argmax(spectrum))])


def reference_positions_batch(records: Sequence[EpisodeRecord], kp: float = 8000.0, kd: float = 80.0) -> list[np.ndarray]:
    """:func:`reference_positions` of several records at once (one reference model per record, run as a batch).

    A record shorter than the longest keeps its last ``x_t`` as input past its end (unused).
    """
    if not records:
        return []
    dt = records[0].dt
    if any(r.dt != dt for r in records):
        raise ValueError("reference_positions_batch: the records have different control periods")
    horizon = max(r.steps for r in records)
    b = len(records)
    targets = np.empty((horizon, b, 6))
    for i, r in enumerate(records):
        targets[: r.steps, i] = r.x_t
        targets[r.steps :, i] = r.x_t[-1] if r.steps else r.initial_target
    ref = SecondOrderReference(kp, kd, dt)
    ref.resize(b)
    previous = np.array([r.initial_target for r in records])
    ref.reset(previous)
    out = np.empty((horizon, b, 6))
    for n in range(horizon):
        ref.step(previous, targets[n])
        out[n] = ref.position
        previous = targets[n]
    return [out[: r.steps, i].copy() for i, r in enumerate(records)]


def episode_metrics(
    record: EpisodeRecord, steady_after: float = 1.0, timing: bool = True, reference: np.ndarray | None = None
) -> dict[str, Any]:
    """The reproduction table's metrics of one episode.

    :param record: the episode.
    :param steady_after: errors are taken over ``t > steady_after`` (s).
    :param reference: ``xr`` of :func:`reference_positions` if already computed (e.g. for a batch).
    :param timing: include ``wall_clock`` (the episode's run time, which differs from run to run);
        results meant to be committed leave it out, so that regenerating them changes nothing.
    """
    t = record.time
    steady = t > steady_after
    if not np.any(steady):
        steady = np.ones_like(t, dtype=bool)
    contact = record.force > 0
    xr = reference_positions(record) if reference is None else reference

    def norms(a: np.ndarray, b: np.ndarray) -> np.ndarray:
        return np.linalg.norm(a[:, :3] - b[:, :3], axis=1)

    e_ref = norms(record.x, xr)[steady]
    e_t = norms(record.x, record.x_t)[steady]
    e_d = norms(record.x, record.x_d)[steady]
    ang = wrap_angles(record.x[:, 3:] - record.x_t[:, 3:])
    e_o = np.linalg.norm(ang, axis=1)[steady]
    vs = record.voltage[steady]
    rms = lambda e: float(np.sqrt(np.mean(e**2)))  # noqa: E731
    metrics = {
        "steps": record.steps,
        "termination_reason": record.termination_reason,
        "first_contact_time": float(t[np.argmax(contact)]) if np.any(contact) else None,
        "peak_force": float(record.force.max()) if record.steps else 0.0,
        "mean_force": float(record.force[contact].mean()) if np.any(contact) else 0.0,
        "rms_error_reference": rms(e_ref),
        "max_error_reference": float(e_ref.max()),
        "rms_error_target": rms(e_t),
        "max_error_target": float(e_t.max()),
        "rms_error_desired": rms(e_d),
        "max_error_desired": float(e_d.max()),
        "rms_orientation_error": rms(e_o),
        "max_orientation_error": float(e_o.max()),
        "max_voltage": np.abs(record.voltage).max(axis=0).tolist(),
        "saturation_percent": (100.0 * record.saturated.mean(axis=0)).tolist(),
        "peak_current": np.abs(record.current).max(axis=0).tolist(),
        "dominant_frequency": [_dominant_frequency(vs[:, j], record.dt) for j in range(vs.shape[1])],
        "mean_voltage_step": float(np.abs(np.diff(record.voltage, axis=0)).mean()) if record.steps > 1 else 0.0,
        "return": float(record.reward.sum()),
    }
    if timing:
        metrics["wall_clock"] = float(record.wall_clock)
    return metrics
