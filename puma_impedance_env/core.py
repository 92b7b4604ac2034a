"""What ``PumaImpedance-v0`` is, written once: observation layout, reward, termination and their texts.

The single env, the batched vector env, the controllers and the residual agents all
read these definitions; nothing here simulates.  Where a law needs a scalar kernel
(the single env's hot path, Python floats) and a batched one (NumPy over N envs),
the two stand side by side and ``tests/test_core.py`` holds them equal.

* **Observation** (:data:`OBSERVATION_LAYOUT`): 67 float32 values, the same signals in
  float64 under these names in ``info``.
* **Reward** (:func:`reward_terms`): ``-w_p ||p - p_t|| - w_o ||wrap(phi - phi_t)|| -
  w_v mean((u / v_max)^2) - w_r mean|u(k) - u(k-1)| / v_max``: how well the arm realizes
  the target impedance, plus a small voltage cost and an opt-in smoothness term (``w_r = 0``
  by default; ``u(-1) = 0``, the amplifier's output before the first step)
  (:class:`RewardWeights`).
* **Action** (:func:`check_action`): six voltages (V), real numbers only, finite.
* **Termination** (:func:`termination_code`): only real failures, each with a reason
  text (:func:`termination_reasons`): a non-finite state, a wall penetration beyond
  ``max_penetration``, a joint-speed norm beyond ``max_joint_velocity``, and a non-finite
  signal or reward, or one beyond the float32 range of the observation (:func:`signals_finite`,
  checked after every step: the observation is then the last finite one, and the reason names
  what went non-finite).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import Any, Sequence

import numpy as np
from gymnasium import spaces

from .kinematics import wrap_angle, wrap_angles
from .validation import coerce_dataclass, real_number

__all__ = [
    "OBSERVATION_LAYOUT",
    "OBS_INDEX",
    "OBS_SIZE",
    "SIGNAL_NAMES",
    "layout_index",
    "observation_space",
    "action_space",
    "RewardWeights",
    "REWARD_TERMS",
    "reward_terms",
    "reward_terms_batch",
    "TERMINATION_NONE",
    "TERMINATION_NONFINITE",
    "TERMINATION_PENETRATION",
    "TERMINATION_SPEED",
    "TERMINATION_NONFINITE_SIGNAL",
    "NONFINITE_SIGNAL_REASON",
    "termination_reasons",
    "termination_code",
    "termination_codes",
    "SIGNAL_LIMIT",
    "signal_halves",
    "signals_finite",
    "signals_finite_batch",
    "nonfinite_signal_reason",
    "RenderModes",
    "RENDER_MODES",
    "check_render_mode",
    "STEP_INFO_KEYS",
    "check_action",
]

#: Observation layout: name -> size, in order (all float32 in the observation, float64 in ``info``).
OBSERVATION_LAYOUT: tuple[tuple[str, int], ...] = (
    ("time", 1),
    ("q", 6),
    ("dq", 6),
    ("current", 6),
    ("x", 6),
    ("dx", 6),
    ("f_ext", 6),
    ("x_d", 6),
    ("dx_d", 6),
    ("ddx_d", 6),
    ("x_t", 6),
    ("dx_t", 6),
)


def layout_index(layout: Sequence[tuple[str, int]]) -> dict[str, slice]:
    """``name -> slice`` of a layout given as ``(name, size)`` pairs in order."""
    index: dict[str, slice] = {}
    start = 0
    for name, size in layout:
        index[name] = slice(start, start + size)
        start += size
    return index


#: name -> slice of the observation vector.
OBS_INDEX: dict[str, slice] = layout_index(OBSERVATION_LAYOUT)
#: length of the observation vector.
OBS_SIZE: int = sum(size for _, size in OBSERVATION_LAYOUT)
#: names of the signals, in layout order.
SIGNAL_NAMES: tuple[str, ...] = tuple(name for name, _ in OBSERVATION_LAYOUT)


def observation_space() -> spaces.Box:
    """One env's observation space: the :data:`OBS_SIZE` signals of :data:`OBSERVATION_LAYOUT`, float32, unbounded."""
    return spaces.Box(-np.inf, np.inf, shape=(OBS_SIZE,), dtype=np.float32)


def action_space(v_max: float) -> spaces.Box:
    """One env's action space: six armature voltages (V) within the amplifier's rails ``+-v_max``, float32."""
    return spaces.Box(-v_max, v_max, shape=(6,), dtype=np.float32)


assert OBSERVATION_LAYOUT[0] == ("time", 1) and all(size == 6 for _, size in OBSERVATION_LAYOUT[1:])
assert OBS_INDEX["x"].stop == OBS_INDEX["dx"].start and OBS_INDEX["q"].stop == OBS_INDEX["dq"].start


# --- reward -----------------------------------------------------------------------------------
#: upper bound of every reward weight
MAX_REWARD_WEIGHT = 1e6


@dataclass(frozen=True)
class RewardWeights:
    """Weights of the default reward (see the module doc).

    :param position: ``w_p``, on the position error ``||p - p_t||`` (1/m), >= 0.
    :param orientation: ``w_o``, on the orientation error ``||wrap(phi - phi_t)||`` (1/rad), >= 0.
    :param voltage: ``w_v``, on the mean squared normalized voltage ``mean((u / v_max)^2)``, >= 0.
    :param voltage_rate: ``w_r``, on the mean normalized voltage change per step
        ``mean|u(k) - u(k-1)| / v_max``, >= 0 (0: off, the default reward).

    Each weight is a real number in ``[0, 1e6]`` (:data:`MAX_REWARD_WEIGHT`).
    """

    position: float = 100.0
    orientation: float = 10.0
    voltage: float = 0.1
    voltage_rate: float = 0.0

    def __post_init__(self) -> None:
        for f in fields(self):
            value = real_number(getattr(self, f.name), f"reward_weights.{f.name}", minimum=0.0, maximum=MAX_REWARD_WEIGHT)
            object.__setattr__(self, f.name, value)

    @classmethod
    def coerce(cls, value: "RewardWeights | dict[str, Any] | None") -> "RewardWeights":
        """From an instance, a dict of overrides or ``None`` (the defaults)."""
        return coerce_dataclass(cls, value, "reward_weights")


#: the reward's terms, in ``info`` after every step (their sum is the reward).
REWARD_TERMS: tuple[str, ...] = ("reward_position", "reward_orientation", "reward_voltage", "reward_voltage_rate")


def reward_terms(
    error: Sequence[float], u: np.ndarray, previous_u: np.ndarray, weights: RewardWeights, v_max: float
) -> tuple[float, float, float, float, float, float]:
    """The reward of one step: the :data:`REWARD_TERMS`, then ``||p - p_t||`` (m) and ``||wrap(phi - phi_t)||`` (rad).

    The reward is the sum of the terms (``reward_voltage_rate`` is 0 unless its weight is set).

    :param error: ``x - x_t`` (6 floats: m, rad).
    :param u: the applied voltages (6,) (V).
    :param previous_u: the voltages applied at the step before (6,) (V; zeros at the first step).
    :param weights: the weights.
    :param v_max: the amplifier's rail (V).
    """
    e0, e1, e2, a, b, c = error
    pos_err = math.sqrt(e0 * e0 + e1 * e1 + e2 * e2)
    a, b, c = wrap_angle(a), wrap_angle(b), wrap_angle(c)
    ori_err = math.sqrt(a * a + b * b + c * c)
    u0, u1, u2, u3, u4, u5 = u.tolist()
    mean_square = (u0 * u0 + u1 * u1 + u2 * u2 + u3 * u3 + u4 * u4 + u5 * u5) * (1.0 / (6.0 * v_max**2))
    rate = 0.0
    if weights.voltage_rate > 0.0:
        rate = -weights.voltage_rate * float(np.abs(u - previous_u).sum()) / (6.0 * v_max)
    return -weights.position * pos_err, -weights.orientation * ori_err, -weights.voltage * mean_square, rate, pos_err, ori_err


def reward_terms_batch(
    error: np.ndarray, u: np.ndarray, previous_u: np.ndarray, weights: RewardWeights, v_max: float
) -> tuple[np.ndarray, ...]:
    """:func:`reward_terms` of N steps: ``error``, ``u`` and ``previous_u`` (N, 6); each result (N,)."""
    p = error[:, :3]
    pos_err = np.sqrt(np.einsum("ni,ni->n", p, p))
    r = wrap_angles(error[:, 3:])
    ori_err = np.sqrt(np.einsum("ni,ni->n", r, r))
    mean_square = np.einsum("ni,ni->n", u, u) * (1.0 / (6.0 * v_max**2))
    if weights.voltage_rate > 0.0:
        rate = -weights.voltage_rate * np.abs(u - previous_u).sum(axis=1) / (6.0 * v_max)
    else:
        rate = np.zeros(len(u))
    return -weights.position * pos_err, -weights.orientation * ori_err, -weights.voltage * mean_square, rate, pos_err, ori_err


# --- termination ------------------------------------------------------------------------------
TERMINATION_NONE = 0
TERMINATION_NONFINITE = 1
TERMINATION_PENETRATION = 2
TERMINATION_SPEED = 3
TERMINATION_NONFINITE_SIGNAL = 4

#: the start of the reason text of :data:`TERMINATION_NONFINITE_SIGNAL` (:func:`nonfinite_signal_reason` completes it)
NONFINITE_SIGNAL_REASON = "non-finite signal or reward (or beyond 1e38, the float32 range)"


def termination_reasons(max_penetration: float, max_joint_velocity: float) -> tuple[str, ...]:
    """``info["termination_reason"]`` of each termination code (code 0: ``""``).

    The text of :data:`TERMINATION_NONFINITE_SIGNAL` is the generic one; the kernels
    report the one of :func:`nonfinite_signal_reason`, which names what went non-finite.
    """
    return (
        "",
        "non-finite state (the last finite state is kept)",
        f"wall penetration beyond max_penetration = {max_penetration} m",
        f"joint speed norm beyond max_joint_velocity = {max_joint_velocity} rad/s",
        f"{NONFINITE_SIGNAL_REASON} (the last finite observation is kept)",
    )


def termination_code(
    finite: bool,
    penetration: float,
    speed_squared: float,
    max_penetration: float,
    max_speed_squared: float,
    signals_finite: bool = True,
) -> int:
    """The termination code of one step, by priority: non-finite state, non-finite signal, penetration, joint speed, none.

    :param finite: every state variable is finite.
    :param penetration: ``x - x_e`` (m) at the new state.
    :param speed_squared: ``||q'||^2`` ((rad/s)^2).
    :param max_penetration: bound on the penetration (m).
    :param max_speed_squared: bound on ``||q'||^2``.
    :param signals_finite: every signal and reward term is finite (:func:`signals_finite`).
    """
    if not finite:
        return TERMINATION_NONFINITE
    if not signals_finite:
        return TERMINATION_NONFINITE_SIGNAL
    if penetration > max_penetration:
        return TERMINATION_PENETRATION
    if speed_squared > max_speed_squared:
        return TERMINATION_SPEED
    return TERMINATION_NONE


def termination_codes(
    finite: np.ndarray,
    penetration: np.ndarray,
    speed_squared: np.ndarray,
    max_penetration: float,
    max_speed_squared: float,
    signals_finite: np.ndarray | None = None,
) -> np.ndarray:
    """:func:`termination_code` of N steps (each argument (N,)); int codes (N,)."""
    codes = np.where(speed_squared > max_speed_squared, TERMINATION_SPEED, TERMINATION_NONE)
    codes[penetration > max_penetration] = TERMINATION_PENETRATION
    if signals_finite is not None and not signals_finite.all():
        codes[~signals_finite] = TERMINATION_NONFINITE_SIGNAL
    if not finite.all():
        codes[~finite] = TERMINATION_NONFINITE
    return codes


# --- finite signals ----------------------------------------------------------------------------
# One check after every step covers everything the env computes: the signals (plant state,
# pose, force with its noise, x_d, x_t, ...) and the reward.  The observation is float32, so a
# signal must also stay within float32's range to be observed finite; the check is that the
# norm of the signals and the reward is at most SIGNAL_LIMIT (NaN fails the comparison, inf
# exceeds it).  For one env it is two dot products over strided halves of the signals
# (:func:`signal_halves`): a dot product over 32 or more contiguous float64 takes OpenBLAS's
# AVX-512 kernel, whose aftermath slows the rest of a step by more than a microsecond (measured
# on the project's machines), while a strided one takes its plain loop.

#: bound on the norm of the signals and the reward (float32, the observation's type, ends at 3.4e38)
SIGNAL_LIMIT = 1e38
_LIMIT_SQUARED = SIGNAL_LIMIT * SIGNAL_LIMIT


def signal_halves(signals: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The two strided views (even and odd entries) of a signal vector that :func:`signals_finite` checks."""
    return signals[0::2], signals[1::2]


def signals_finite(halves: tuple[np.ndarray, np.ndarray], terms: Sequence[float]) -> bool:
    """Whether the signals (67,) and the reward of one step are finite and within :data:`SIGNAL_LIMIT`.

    :param halves: :func:`signal_halves` of the signals (kept by the caller: views, no copy per step).
    :param terms: the reward terms (:func:`reward_terms`: the first four are summed into the reward).
    """
    even, odd = halves
    reward = terms[0] + terms[1] + terms[2] + terms[3]
    return float(even.dot(even)) + float(odd.dot(odd)) + reward * reward <= _LIMIT_SQUARED


def signals_finite_batch(signals: np.ndarray, terms: Sequence[np.ndarray]) -> np.ndarray:
    """:func:`signals_finite` of N steps: ``signals`` (N, 67), each term (N,); bool (N,)."""
    reward = terms[0] + terms[1] + terms[2] + terms[3]
    return np.einsum("ni,ni->n", signals, signals) + reward * reward <= _LIMIT_SQUARED


def nonfinite_signal_reason(signals: np.ndarray, terms: dict[str, float]) -> str:
    """The reason text of :data:`TERMINATION_NONFINITE_SIGNAL`: what went non-finite (or out of range) in one step.

    :param signals: the signals (67,) of the step (before they are replaced by the last finite ones).
    :param terms: the step's reward terms by name.
    """
    values = {name: np.asarray(signals[OBS_INDEX[name]], dtype=float) for name in SIGNAL_NAMES}
    values.update({name: np.asarray([value], dtype=float) for name, value in terms.items()})
    with np.errstate(all="ignore"):
        bad = [name for name, v in values.items() if not np.isfinite(v).all()]
        if not bad:  # finite but too large: name the largest
            largest = max(float(np.abs(v).max()) for v in values.values())
            bad = [name for name, v in values.items() if float(np.abs(v).max()) >= 0.1 * largest]
    return f"{NONFINITE_SIGNAL_REASON}: {', '.join(bad)} (the last finite observation is kept)"


# --- render modes ------------------------------------------------------------------------------
class RenderModes(list):
    """The env's ``metadata["render_modes"]``: a list that refuses a render mode that is not a string.

    ``gym.make`` tests ``render_mode in metadata["render_modes"]`` before the env is built;
    this makes a non-string (``render_mode=1``) a ``ValueError`` naming ``render_mode``
    there too, instead of an ``AttributeError`` inside Gymnasium.
    """

    def __contains__(self, mode: object) -> bool:
        if mode is not None and not isinstance(mode, str):
            raise ValueError(f"render_mode must be one of {list(self)} or None; got {mode!r} ({type(mode).__name__})")
        return list.__contains__(self, mode)


#: the render modes of both env faces
RENDER_MODES = RenderModes(["human", "rgb_array"])


def check_render_mode(mode: Any) -> str | None:
    """``mode`` if it is one of :data:`RENDER_MODES` or ``None``, else a ``ValueError`` naming ``render_mode``."""
    if mode is not None and mode not in RENDER_MODES:
        raise ValueError(f"render_mode must be one of {list(RENDER_MODES)} or None; got {mode!r}")
    return mode


#: keys a step adds to the signals in ``info`` (the single and the vector env alike).
STEP_INFO_KEYS: tuple[str, ...] = (
    "voltage",
    "saturated",
    *REWARD_TERMS,
    "position_error",
    "orientation_error",
    "termination_reason",
    "f_ext_mean",
)


# --- action -----------------------------------------------------------------------------------
def check_action(action: Any, shape: tuple[int, ...], what: str = "action", ignore: np.ndarray | None = None) -> np.ndarray:
    """The action as a float64 array of ``shape``, or a ``ValueError`` that names the problem.

    Only real numbers (bool, integer or floating dtypes) are actions; NaN and inf are refused.

    :param action: the action (anything array-like).
    :param shape: the expected shape, ``(6,)`` or ``(N, 6)``.
    :param what: the name used in the messages.
    :param ignore: bool (N,): rows of an ``(N, 6)`` action that are not used (set to 0, not checked).
    """
    try:
        a = np.asarray(action)
    except (TypeError, ValueError, OverflowError):  # ragged or exotic
        a = np.asarray(None)
    if a.dtype.kind not in "biuf":
        raise ValueError(
            f"{what} must be real numbers (volts: bool, integer or floating values), got {action!r} "
            f"(dtype {a.dtype})"
        )
    if a.shape != shape:
        raise ValueError(f"{what} must have shape {shape} (one voltage per motor), got shape {a.shape}")
    a = a.astype(np.float64, copy=False)
    if ignore is not None:
        a = np.where(ignore[:, None], 0.0, a)
    if a.size <= 12:  # (Python floats are faster than a ufunc for one action)
        values = a.ravel().tolist()
        finite = math.isfinite(sum(values)) or all(map(math.isfinite, values))
    else:
        finite = bool(np.isfinite(a).all())
    if not finite:
        bad = [tuple(ix) if len(ix) > 1 else ix[0] for ix in np.argwhere(~np.isfinite(a)).tolist()]
        where = "motor index(es)" if len(shape) == 1 else "(sub-env, motor)"
        raise ValueError(f"{what} must be finite (volts): NaN or inf at {where} {bad}")
    return a
