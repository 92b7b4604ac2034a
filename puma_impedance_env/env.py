"""The ``PumaImpedance-v0`` Gymnasium environment: composes arm, motors, wall, task and integrator."""

from __future__ import annotations

import math
from typing import Any, Sequence

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from .arm import PAPER_INITIAL_JOINT_POSITIONS, DHLink, PumaArm, PUMA560_LINKS
from .contact import WallParameters
from .motors import MotorParameters
from .plant import ElectromechanicalPlant, EnergyMeter, PlantParameters
from .randomization import DomainRandomization, SensorNoise
from .task import CircleTrajectory, ImpedanceIntegrator, TargetImpedance

__all__ = ["PumaImpedanceEnv", "OBSERVATION_LAYOUT", "OBS_INDEX", "RewardWeights"]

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


def _layout_index(layout: Sequence[tuple[str, int]]) -> dict[str, slice]:
    index: dict[str, slice] = {}
    start = 0
    for name, size in layout:
        index[name] = slice(start, start + size)
        start += size
    return index


#: name -> slice of the observation vector.
OBS_INDEX: dict[str, slice] = _layout_index(OBSERVATION_LAYOUT)
OBS_SIZE = sum(size for _, size in OBSERVATION_LAYOUT)
_TAU = 2.0 * math.pi
# the clip ufunc itself (np.clip adds about 1.4 us of Python wrapping per call)
_clip = getattr(getattr(np, "_core", getattr(np, "core", None)), "umath", None)
_clip = getattr(_clip, "clip", None) or np.clip
_INFO_VECTOR_NAMES = tuple(name for name, _ in OBSERVATION_LAYOUT[1:])
assert OBSERVATION_LAYOUT[0] == ("time", 1) and all(size == 6 for _, size in OBSERVATION_LAYOUT[1:])
_DESIRED_BLOCK = 4096


class RewardWeights:
    """Weights of the default reward (see the env's Rewards section).

    :param position: weight on the position error ``||p - p_t||`` (1/m).
    :param orientation: weight on the orientation error ``||phi - phi_t||`` (1/rad).
    :param voltage: weight on the mean squared normalized voltage ``mean((u / v_max)^2)``.
    """

    __slots__ = ("position", "orientation", "voltage")

    def __init__(self, position: float = 100.0, orientation: float = 10.0, voltage: float = 0.1) -> None:
        for name, value in (("position", position), ("orientation", orientation), ("voltage", voltage)):
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"reward weight {name} must be finite and >= 0, got {value!r}")
        self.position = float(position)
        self.orientation = float(orientation)
        self.voltage = float(voltage)

    def __repr__(self) -> str:
        return f"RewardWeights(position={self.position}, orientation={self.orientation}, voltage={self.voltage})"


class PumaImpedanceEnv(gym.Env[np.ndarray, np.ndarray]):
    r"""PUMA 560 arm driven by six permanent-magnet DC motors, tracing a circle against a stiff wall.

    ## Description

    The simulation of the paper "Impedance Control of Robots Using Revisited Voltage
    Control Strategy" (section 4).  A PUMA 560 (standard DH, Corke's Robotics
    Toolbox, rigid-body dynamics from Pinocchio, eq. (1)) is driven through gearboxes
    by six permanent-magnet DC motors (eqs. (2)-(3)); the agent commands the motor
    voltages, which the amplifiers saturate at ``+-v_max`` (eq. (4)).  The desired
    end-effector pose ``x_d(t)`` runs on a 0.2 m circle (2 s per lap) that cuts into a
    vertical wall at ``x_e = 0.55 m`` of stiffness ``k_e = 5000 N/m``.  The task is
    to realize the target impedance (17) ``M_R (x_t'' - x_d'') + B_R (x_t' - x_d') +
    K_R (x_t - x_d) = -F_ext``: the env integrates ``x_t`` from the contact force and
    rewards the arm for following it.  The pose is ``x = [p; roll, pitch, yaw]`` with
    ``R = Rz(yaw) Ry(pitch) Rx(roll)``.  SI units throughout.

    ## Action Space

    ``Box(-v_max, v_max, (6,), float32)`` with ``v_max = 60``: one voltage per motor.

    | Num | Action                      | Min | Max | Unit |
    |-----|-----------------------------|-----|-----|------|
    | 0-5 | voltage ``v`` of motors 1-6 | -60 | 60  | V    |

    Values beyond the limit are saturated as the amplifier would (``info["saturated"]``
    flags them); a NaN or infinite action, or one of the wrong shape, raises
    ``ValueError`` and leaves the state untouched.  The voltage is held over the
    control period.

    ## Observation Space

    ``Box(-inf, inf, (67,), float32)``; the layout is ``env.unwrapped.obs_index``
    (name -> slice).  The same signals are in ``info`` in float64 under these names.

    | Slice | Name      | Observation                                                  | Unit        |
    |-------|-----------|--------------------------------------------------------------|-------------|
    | 0     | ``time``  | time since reset                                             | s           |
    | 1-6   | ``q``     | joint positions                                              | rad         |
    | 7-12  | ``dq``    | joint velocities                                             | rad/s       |
    | 13-18 | ``current`` | armature currents (measured: with sensor noise if enabled) | A           |
    | 19-24 | ``x``     | end-effector pose ``[x, y, z, roll, pitch, yaw]``            | m, rad      |
    | 25-30 | ``dx``    | pose rate ``J(q) q'``                                        | m/s, rad/s  |
    | 31-36 | ``f_ext`` | generalized contact force ``[f, 0, 0, 0, 0, 0]`` (measured)  | N, N m      |
    | 37-42 | ``x_d``   | desired pose                                                 | m, rad      |
    | 43-48 | ``dx_d``  | desired pose rate                                            | m/s, rad/s  |
    | 49-54 | ``ddx_d`` | desired pose acceleration                                    | m/s^2, ...  |
    | 55-60 | ``x_t``   | target pose of the impedance (17)                            | m, rad      |
    | 61-66 | ``dx_t``  | target pose rate                                             | m/s, rad/s  |

    ## Rewards

    ``reward = reward_position + reward_orientation + reward_voltage``, each in ``info``:

    * ``reward_position = -w_p ||p - p_t||`` (``w_p = 100 /m``): distance of the
      end-effector to the target impedance's position;
    * ``reward_orientation = -w_o ||wrap(phi - phi_t)||`` (``w_o = 10 /rad``);
    * ``reward_voltage = -w_v mean((u / v_max)^2)`` (``w_v = 0.1``), ``u`` the applied
      voltage.

    ## Starting State

    The paper's ``q(0) = [2.3358, 1.5480, 0.1431, -1.6952, 0.7725, -0.6125]`` rad (the
    arm at ``x_d(0) = (0.4, -0.2, 0.4, pi/2, pi/4, 0)``), zero velocity, zero current,
    ``x_t(0) = x_d(0)``.  There is no random initial state; with domain randomization
    on, the plant parameters are drawn at every reset from ``np_random``.

    ## Episode End

    * truncation: after ``max_episode_steps`` (4000 by the registration: 4 s, two laps);
    * termination, only for real failures, with ``info["termination_reason"]``: a
      non-finite state (the last finite state is kept and observed), a penetration of
      the wall beyond ``max_penetration`` (0.1 m, 500 N at the nominal stiffness), or
      a joint-speed norm ``||q'||`` beyond ``max_joint_velocity`` (50 rad/s, ten times
      what the motors can drive).

    ## Arguments

    ``gym.make("PumaImpedance-v0", **kwargs)``; every parameter is readable at run time
    (``env.unwrapped.motor``, ``.wall``, ``.trajectory``, ``.target_impedance``, ...).

    | Argument | Default | Meaning |
    |---|---|---|
    | ``motor`` | ``MotorParameters()`` | motor parameters or a dict of overrides (R, L, Kb, Km, Jm, Bm, r, v_max) |
    | ``wall_position`` | 0.55 | wall plane ``x_e`` (m) |
    | ``wall_stiffness`` | 5000 | ``k_e`` (N/m) |
    | ``wall_damping`` | 0 | contact damping (N s/m) |
    | ``trajectory`` | paper's circle | ``CircleTrajectory`` or dict (center, radius, period, plane, orientation, phase) |
    | ``target_impedance`` | M=0.5, B=100, K=1500 | ``TargetImpedance`` or dict (mass, damping, stiffness) |
    | ``control_period`` | 1e-3 | period over which a voltage is held (s) |
    | ``substeps`` | 1 | integrator sub-steps per period |
    | ``initial_joint_positions`` | paper's q(0) | rad |
    | ``links`` | PUMA 560 table | DH links with inertial data |
    | ``reward_weights`` | (100, 10, 0.1) | ``RewardWeights`` or dict |
    | ``randomization`` | None | ``DomainRandomization``, dict, or True for the default ranges |
    | ``sensor_noise`` | None | ``SensorNoise``, dict, or True for the default levels |
    | ``max_penetration`` | 0.1 | termination bound (m) |
    | ``max_joint_velocity`` | 50 | termination bound (rad/s) |
    | ``track_energy`` | False | keep an energy account (``info["energy"]``) |
    | ``render_mode`` | None | ``"rgb_array"`` or ``"human"`` |

    ## Version History

    * v0: initial version.
    """

    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": 25}

    def __init__(
        self,
        motor: MotorParameters | dict[str, Any] | None = None,
        wall_position: float = 0.55,
        wall_stiffness: float = 5000.0,
        wall_damping: float = 0.0,
        trajectory: CircleTrajectory | dict[str, Any] | None = None,
        target_impedance: TargetImpedance | dict[str, Any] | None = None,
        control_period: float = 1e-3,
        substeps: int = 1,
        initial_joint_positions: Sequence[float] = PAPER_INITIAL_JOINT_POSITIONS,
        links: Sequence[DHLink] = PUMA560_LINKS,
        reward_weights: RewardWeights | dict[str, float] | None = None,
        randomization: DomainRandomization | dict[str, Any] | bool | None = None,
        sensor_noise: SensorNoise | dict[str, Any] | bool | None = None,
        max_penetration: float = 0.1,
        max_joint_velocity: float = 50.0,
        track_energy: bool = False,
        render_mode: str | None = None,
    ) -> None:
        self.motor = MotorParameters.coerce(motor)
        self.wall = WallParameters(position=wall_position, stiffness=wall_stiffness, damping=wall_damping)
        self.trajectory = CircleTrajectory.coerce(trajectory)
        self.target_impedance = TargetImpedance.coerce(target_impedance)
        if isinstance(reward_weights, dict):
            reward_weights = RewardWeights(**reward_weights)
        self.reward_weights = reward_weights or RewardWeights()
        self.randomization = DomainRandomization.coerce(randomization)
        self.sensor_noise = SensorNoise.coerce(sensor_noise)
        if not (math.isfinite(control_period) and control_period > 0):
            raise ValueError(f"control_period must be finite and > 0 s, got {control_period!r}")
        if not (math.isfinite(max_penetration) and max_penetration > 0):
            raise ValueError(f"max_penetration must be finite and > 0 m, got {max_penetration!r}")
        if not (math.isfinite(max_joint_velocity) and max_joint_velocity > 0):
            raise ValueError(f"max_joint_velocity must be finite and > 0 rad/s, got {max_joint_velocity!r}")
        q0 = np.array(initial_joint_positions, dtype=float)
        if q0.shape != (6,) or not np.all(np.isfinite(q0)):
            raise ValueError(f"initial_joint_positions must be 6 finite angles (rad), got {initial_joint_positions!r}")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be one of {self.metadata['render_modes']} or None, got {render_mode!r}")
        self.dt = float(control_period)
        self.max_penetration = float(max_penetration)
        self.max_joint_velocity = float(max_joint_velocity)
        self.initial_joint_positions = q0
        self.initial_joint_positions.setflags(write=False)
        self.render_mode = render_mode

        self.arm = PumaArm(links=tuple(links))
        self.nominal_parameters = PlantParameters(motor=self.motor, wall=self.wall)
        self.plant = ElectromechanicalPlant(self.arm, self.nominal_parameters, self.dt, substeps)
        self.plant_parameters = self.nominal_parameters
        """Parameters of the plant simulated in the current episode (differ from the nominal ones under randomization)."""
        self.impedance = ImpedanceIntegrator(self.target_impedance, self.dt)
        self.energy_meter = EnergyMeter(self.plant) if track_energy else None
        self.plant.integrator.meter = self.energy_meter

        v = self.motor.v_max
        self.action_space = spaces.Box(-v, v, shape=(6,), dtype=np.float32)
        self.observation_space = spaces.Box(-np.inf, np.inf, shape=(OBS_SIZE,), dtype=np.float32)
        self.obs_index = dict(OBS_INDEX)

        self._signals = np.zeros(OBS_SIZE)
        s = self._signals
        self._v_force = s[OBS_INDEX["f_ext"]]
        self._v_desired_flat = s[OBS_INDEX["x_d"].start : OBS_INDEX["ddx_d"].stop]
        self._v_target = s[OBS_INDEX["x_t"].start : OBS_INDEX["dx_t"].stop]
        self._v_pose6 = s[OBS_INDEX["x"]]
        assert OBS_INDEX["x"].stop == OBS_INDEX["dx"].start
        self._v_pose_and_rate = s[OBS_INDEX["x"].start : OBS_INDEX["dx"].stop]
        self._v_target6 = s[OBS_INDEX["x_t"]]
        self._err = np.zeros(6)
        self._twist = np.zeros(6)
        self._desired_table = np.zeros((0, 18))
        self._desired_block_start = 0
        self._max_dq2 = self.max_joint_velocity**2
        self._v_current = s[OBS_INDEX["current"]]
        self._state_slice = slice(OBS_INDEX["q"].start, OBS_INDEX["current"].stop)
        self._force6 = np.zeros(6)
        self._u = np.zeros(6)
        self._saved = np.zeros(18)
        self._time = 0.0
        self._steps = 0
        self._inv_6vmax2 = 1.0 / (6.0 * v**2)
        self._renderer: Any = None

    # --- gymnasium API ----------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        if self.randomization is not None:
            self.plant_parameters = self.randomization.sample(self.np_random, self.nominal_parameters)
        else:
            self.plant_parameters = self.nominal_parameters
        self.plant.set_parameters(self.plant_parameters)
        self.plant.reset(self.initial_joint_positions)
        self.impedance.reset()
        self._time = 0.0
        self._steps = 0
        self._desired_table = np.zeros((0, 18))
        self._force6[:] = 0.0
        if self.energy_meter is not None:
            self.energy_meter.reset()
        self._update_signals()
        info = self._info()
        info["plant_parameters"] = self.plant_parameters.as_dict()
        return self._signals.astype(np.float32), info

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        a = np.asarray(action, dtype=np.float64)
        if a.shape != (6,):
            raise ValueError(f"action must have shape (6,) (one voltage per motor), got shape {a.shape}")
        values = a.tolist()
        if not math.isfinite(sum(values)) and not all(map(math.isfinite, values)):
            bad = [i for i, x in enumerate(values) if not math.isfinite(x)]
            raise ValueError(f"action must be finite (volts), got {values}: NaN or inf for motor index(es) {bad}")
        plant = self.plant
        v_max = self.motor.v_max
        u = _clip(a, -v_max, v_max, out=self._u)
        saturated = u != a

        force_held = plant.force
        state = plant.state
        self._saved[:] = state
        plant.step(u)
        self._steps += 1
        self._time = self._steps * self.dt

        terminated = False
        reason = ""
        if not math.isfinite(float(np.dot(state, state))):
            state[:] = self._saved
            plant.update_contact(plant.q, plant.dq)
            terminated, reason = True, "non-finite state (the last finite state is kept)"
        elif plant.tip_position[0] - plant.wall.position > self.max_penetration:
            terminated, reason = True, f"wall penetration beyond max_penetration = {self.max_penetration} m"
        elif float(np.dot(plant.dq, plant.dq)) > self._max_dq2:
            terminated, reason = True, f"joint speed norm beyond max_joint_velocity = {self.max_joint_velocity} rad/s"

        self._force6[0] = force_held
        self.impedance.step(self._force6)
        self._update_signals()

        err = np.subtract(self._v_pose6, self._v_target6, out=self._err).tolist()
        e0, e1, e2 = err[0], err[1], err[2]
        pos_err = math.sqrt(e0 * e0 + e1 * e1 + e2 * e2)
        r0, r1, r2 = (math.remainder(err[3], _TAU), math.remainder(err[4], _TAU), math.remainder(err[5], _TAU))
        ori_err = math.sqrt(r0 * r0 + r1 * r1 + r2 * r2)
        w = self.reward_weights
        r_pos = -w.position * pos_err
        r_ori = -w.orientation * ori_err
        r_volt = -w.voltage * float(np.dot(u, u)) * self._inv_6vmax2
        info = self._info()
        info["voltage"] = u.copy()
        info["saturated"] = saturated
        info["reward_position"] = r_pos
        info["reward_orientation"] = r_ori
        info["reward_voltage"] = r_volt
        info["position_error"] = pos_err
        info["orientation_error"] = ori_err
        info["termination_reason"] = reason
        if self.energy_meter is not None:
            info["energy"] = self.energy_meter.balance()
        if self.render_mode == "human":
            self.render()
        return self._signals.astype(np.float32), r_pos + r_ori + r_volt, terminated, False, info

    # --- internals --------------------------------------------------------------------
    def _update_signals(self) -> None:
        """Fill the signal vector (observation layout, float64) from the plant's state."""
        plant = self.plant
        s = self._signals
        s[0] = self._time
        s[self._state_slice] = plant.state
        px, py, pz = plant.tip_position.tolist()
        (r00, _, _), (r10, _, _), (r20, r21, r22) = plant.tip_rotation.tolist()
        roll = math.atan2(r21, r22)
        pitch = math.atan2(-r20, math.sqrt(r21 * r21 + r22 * r22))
        yaw = math.atan2(r10, r00)
        vx, vy, vz, wx, wy, wz = np.dot(plant.tip_jacobian(), plant.dq, out=self._twist).tolist()
        cy, sy = math.cos(yaw), math.sin(yaw)
        roll_rate = (cy * wx + sy * wy) / math.cos(pitch)
        # x and dx are adjacent in the layout: one write of the pose and its rate (E^-1 omega)
        self._v_pose_and_rate[:] = (
            px, py, pz, roll, pitch, yaw,
            vx, vy, vz, roll_rate, cy * wy - sy * wx, wz + math.sin(pitch) * roll_rate,
        )  # fmt: skip
        self._v_force[0] = plant.force
        row = self._steps - self._desired_block_start
        if 0 <= row < len(self._desired_table):
            self._v_desired_flat[:] = self._desired_table[row]
        else:
            self._v_desired_flat[:] = self._desired_row(self._steps)
        np.add(self._v_desired_flat[:12], self.impedance.state, out=self._v_target)
        noise = self.sensor_noise
        if noise is not None:
            self._v_force[1:] = 0.0
            rng = self.np_random
            if noise.current_std > 0:
                self._v_current += rng.normal(0.0, noise.current_std, 6)
            if noise.force_std > 0:
                self._v_force += rng.normal(0.0, noise.force_std, 6)

    def _desired_row(self, step: int) -> np.ndarray:
        """``[x_d, x_d', x_d'']`` (18,) at ``t = step * dt``, from a table computed in blocks."""
        row = step - self._desired_block_start
        table = self._desired_table
        if row < 0 or row >= len(table):
            self._desired_block_start = step
            t = (step + np.arange(_DESIRED_BLOCK)) * self.dt
            x, dx, ddx = self.trajectory.evaluate_many(t)
            self._desired_table = table = np.concatenate([x, dx, ddx], axis=1)
            row = 0
        return table[row]

    def _info(self) -> dict[str, Any]:
        c = self._signals.copy()
        info: dict[str, Any] = dict(zip(_INFO_VECTOR_NAMES, c[1:].reshape(-1, 6)))
        info["time"] = float(c[0])
        if self.sensor_noise is not None:
            info["current_true"] = self.plant.current.copy()
            info["f_ext_true"] = np.array([self.plant.force, 0.0, 0.0, 0.0, 0.0, 0.0])
        return info

    # --- rendering --------------------------------------------------------------------
    def render(self) -> np.ndarray | None:
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; pass render_mode='rgb_array' or 'human' to gym.make")
            return None
        if self._renderer is None:
            from .rendering import PumaRenderer

            self._renderer = PumaRenderer(self, human=self.render_mode == "human")
        return self._renderer.draw()

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        super().close()
