"""The ``PumaImpedance-v0`` Gymnasium environment: a face over the simulation kernel.

:class:`PumaImpedanceEnv` checks the action, asks :class:`~.simulator.Simulator` for one
control period, and reports what the kernel computed (observation, reward terms,
termination and its reason) in Gymnasium's shapes; everything physical is in the
kernel and the modules of the parts it composes.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any, Sequence

import gymnasium as gym
import numpy as np
from gymnasium.error import ResetNeeded

from .arm import PAPER_INITIAL_JOINT_POSITIONS, PUMA560_LINKS, DHLink, PumaArm
from .config import DEFAULTS, ConfigParameters, EnvConfig
from .core import OBS_INDEX, RENDER_MODES, SIGNAL_NAMES, RewardWeights, action_space, check_action, check_render_mode, observation_space
from .motors import MotorParameters
from .plant import ElectromechanicalPlant, EnergyMeter, PlantParameters
from .randomization import DomainRandomization, SensorNoise
from .rendering import PumaRenderer, check_render_every, render_fps_of
from .simulator import EnvState, Simulator, generator_from_state, generator_state, restore_space_generators, space_generator_states
from .task import CircleTrajectory, TargetImpedance

__all__ = ["PumaImpedanceEnv", "get_state", "set_state"]

_VECTOR_NAMES = SIGNAL_NAMES[1:]


def _rebuild(
    cls: type, kwargs: dict[str, Any], state: EnvState | None, spec: Any, generators: dict[str, Any] | None = None
) -> "PumaImpedanceEnv":
    """Unpickle/copy an env: build it from its arguments and continue from its snapshot.

    :param generators: the spaces' generators, and before the first reset the env's own
        (what the snapshot does not carry).
    """
    env = cls(**kwargs)
    if state is not None:
        env.set_state(state)
    env.spec = spec
    if generators is not None:
        if generators["np_random"] is not None:
            env.np_random = generator_from_state(generators["np_random"])
            env._np_random_seed = generators["np_random_seed"]
        restore_space_generators((env.action_space, env.observation_space), generators["spaces"])
    return env


class PumaImpedanceEnv(ConfigParameters, gym.Env[np.ndarray, np.ndarray]):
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
    flags them); a NaN or infinite action, one of the wrong shape, or one that is not
    made of real numbers (bool, integer or floating) raises ``ValueError`` and leaves
    the state untouched.  The voltage is held over the control period.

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

    ``info`` after a step also holds ``voltage`` (applied), ``saturated``, the reward terms,
    ``position_error``, ``orientation_error``, ``termination_reason`` and ``f_ext_mean``: the
    wall's force averaged over the period (its impulse over ``dt``, N), which differs from the
    sampled ``f_ext`` when a stiff contact rings within the period (on a step that went
    non-finite, whose last finite state is kept, it is the wall force at that state).  ``info``
    after a reset holds ``plant_parameters``, the episode's plant as a dict (randomized or nominal).

    ## Rewards

    ``reward = reward_position + reward_orientation + reward_voltage + reward_voltage_rate``,
    each in ``info``:

    * ``reward_position = -w_p ||p - p_t||`` (``w_p = 100 /m``): distance of the
      end-effector to the target impedance's position;
    * ``reward_orientation = -w_o ||wrap(phi - phi_t)||`` (``w_o = 10 /rad``);
    * ``reward_voltage = -w_v mean((u / v_max)^2)`` (``w_v = 0.1``), ``u`` the applied
      voltage;
    * ``reward_voltage_rate = -w_r mean|u(k) - u(k-1)| / v_max`` (``w_r = 0``: off by
      default; ``u(-1) = 0``), a smoothness term to opt into with
      ``reward_weights={"voltage_rate": w_r}``.

    ## Starting State

    The paper's ``q(0) = [2.3358, 1.5480, 0.1431, -1.6952, 0.7725, -0.6125]`` rad (the
    arm at ``x_d(0) = (0.4, -0.2, 0.4, pi/2, pi/4, 0)``), zero velocity, zero current,
    ``x_t(0) = x_d(0)``.  There is no random initial state; with domain randomization
    on, the plant parameters are drawn at every reset from ``np_random``.

    ## Episode End

    * truncation: after ``max_episode_steps`` (4000 by the registration: 4 s, two laps);
    * termination, only for real failures, with ``info["termination_reason"]``: a
      non-finite state, or a non-finite signal or reward (or one beyond the float32
      range of the observation; the reason names it) -- in both cases the last finite
      state is kept and observed, so no NaN or inf is ever returned --, a penetration of
      the wall beyond ``max_penetration`` (0.1 m, 500 N at the nominal stiffness), or
      a joint-speed norm ``||q'||`` beyond ``max_joint_velocity`` (50 rad/s, ten times
      what the motors can drive).

    ## Arguments

    ``gym.make("PumaImpedance-v0", **kwargs)``; every parameter is readable at run time
    (``env.unwrapped.motor``, ``.wall``, ``.trajectory``, ``.target_impedance``, ...).
    Every argument is checked when the env is made, by one rule: numbers are real numbers
    (never strings), a parameter group is its class, a mapping of overrides or ``None``, and
    each value lies in its range -- ``docs/parameters.md`` lists them all
    (:func:`puma_impedance_env.parameters.parameter_table`); anything else raises a
    ``ValueError`` naming the parameter and its range.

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
    | ``render_every`` | None | steps between two drawings; ``None``: 25 drawings a simulated second (40 at 1 ms) |

    ## Rendering

    ``render()`` is meant to be called once per step, as ``RecordVideo`` and
    ``"human"`` mode do: ``metadata["render_fps"]`` is ``1 / control_period`` (1000
    at 1 ms), so a video of one frame per step lasts as long as the episode.  The
    picture is redrawn every ``render_every`` steps; the calls in between return the
    last drawing (the same read-only array), which keeps a 4 s episode's video to a
    few seconds of work.  ``"human"`` mode draws in a pyplot window at the same
    steps and waits when the simulation runs ahead of real time.  Recording
    needs MoviePy (``pip install "puma-impedance[video]"``)::

        env = gym.make("PumaImpedance-v0", render_mode="rgb_array")
        env = gymnasium.wrappers.RecordVideo(env, "videos")  # episode 0, 1, 8, 27, ...; .close() writes the last

    ## State

    ``get_state()`` returns an :class:`~puma_impedance_env.simulator.EnvState` (a plain,
    picklable snapshot: plant and impedance state, counters, the generator and noise
    stream, the episode's plant, and the picture's trail and schedule when rendering);
    ``set_state(snapshot)`` continues from it bit for bit, on this env or on a fresh one
    made with the same arguments (the reward weights may differ: the rewards follow the
    env's own), for planning, shooting, tree search.  ``copy.deepcopy`` and ``pickle`` of the env go through the same
    snapshot, so a copy continues exactly as the original.  On a ``gym.make`` env use
    :func:`puma_impedance_env.get_state` / :func:`puma_impedance_env.set_state`, which
    also carry the ``TimeLimit``'s step count.

    ## Version History

    * v0: initial version.
    """

    metadata = {"render_modes": RENDER_MODES, "render_fps": render_fps_of(1e-3)}
    """``render_fps`` here is the default control period's; each env's ``metadata`` has its own ``1 / dt``."""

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
        render_every: int | None = None,
        **unknown: Any,
    ) -> None:
        if unknown:  # (a ValueError naming them, as every other argument error; not Python's TypeError)
            allowed = sorted([*DEFAULTS, "render_mode", "render_every"])
            raise ValueError(f"unknown env argument(s) {sorted(unknown)}; allowed: {allowed}")
        check_render_mode(render_mode)
        self.config = EnvConfig.from_kwargs(
            motor=motor, wall_position=wall_position, wall_stiffness=wall_stiffness, wall_damping=wall_damping,
            trajectory=trajectory, target_impedance=target_impedance, control_period=control_period,
            substeps=substeps, initial_joint_positions=initial_joint_positions, links=links,
            reward_weights=reward_weights, randomization=randomization, sensor_noise=sensor_noise,
            max_penetration=max_penetration, max_joint_velocity=max_joint_velocity, track_energy=track_energy,
        )  # fmt: skip
        """Every parameter of the env (:class:`~.config.EnvConfig`)."""
        self.render_mode = render_mode
        self.render_every = check_render_every(render_every, self.config.dt)
        """Steps between two drawings of ``render()``."""
        self.metadata = dict(type(self).metadata, render_fps=render_fps_of(self.config.dt))
        self.simulator = Simulator(self.config)
        """The simulation kernel (:class:`~.simulator.Simulator`): its handles are the plant, arm, ..."""
        self.action_space = action_space(self.config.motor.v_max)
        self.observation_space = observation_space()
        self.obs_index: dict[str, slice] = dict(OBS_INDEX)
        """name -> slice of the observation."""
        self.renderer = PumaRenderer(
            self.simulator.arm, self.config.trajectory, human=render_mode == "human",
            frame_interval=self.render_every * self.config.dt,
        )  # fmt: skip
        """Draws the plant (:class:`~.rendering.PumaRenderer`, built from the simulator's handles; its figure is made
        at the first ``render()``)."""

    # --- handles of the kernel ----------------------------------------------------------------------
    arm: PumaArm = property(lambda self: self.simulator.arm)  # type: ignore[assignment]
    plant: ElectromechanicalPlant = property(lambda self: self.simulator.plant)  # type: ignore[assignment]
    energy_meter: EnergyMeter | None = property(lambda self: self.simulator.energy_meter)  # type: ignore[assignment]

    @property
    def plant_parameters(self) -> PlantParameters:
        """The plant simulated in the current episode (differs from the nominal one under randomization)."""
        return self.simulator.parameters

    # --- gymnasium API ----------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        self.simulator.reset(self.np_random, self.np_random_seed)
        self.renderer.clear_trail()
        info = self._info()
        info["plant_parameters"] = self.simulator.parameters.as_dict()
        return self.simulator.signals.astype(np.float32), info

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        sim = self.simulator
        if sim.needs_reset:
            raise ResetNeeded("Cannot call PumaImpedanceEnv.step() before calling reset()")
        a = check_action(action, (6,))
        u, saturated, code = sim.step(a)
        r_pos, r_ori, r_volt, r_rate, pos_err, ori_err = sim.terms
        reward = r_pos + r_ori + r_volt
        if r_rate:
            reward += r_rate
        info = self._info()
        info["voltage"] = u.copy()
        info["saturated"] = saturated
        info["reward_position"] = r_pos
        info["reward_orientation"] = r_ori
        info["reward_voltage"] = r_volt
        info["reward_voltage_rate"] = r_rate
        info["position_error"] = pos_err
        info["orientation_error"] = ori_err
        info["termination_reason"] = sim.reasons[code]
        info["f_ext_mean"] = sim.plant.integrator.impulse / sim.config.dt
        if sim.energy_meter is not None:
            info["energy"] = sim.energy_meter.balance()
        if self.render_mode == "human":
            self.render()
        return sim.signals.astype(np.float32), reward, code > 0, False, info

    def _info(self) -> dict[str, Any]:
        sim = self.simulator
        c = sim.signals.copy()
        info: dict[str, Any] = dict(zip(_VECTOR_NAMES, c[1:].reshape(-1, 6)))
        info["time"] = float(c[0])
        if sim.noise is not None:
            info["current_true"] = sim.plant.current.copy()
            info["f_ext_true"] = np.array([sim.plant.force, 0.0, 0.0, 0.0, 0.0, 0.0])
        return info

    # --- state ------------------------------------------------------------------------------------
    def get_state(self) -> EnvState:
        """A snapshot of the episode (see "State" in the class doc).

        :raises RuntimeError: before the first reset.
        """
        state = self.simulator.get_state()
        picture = self.renderer.picture_state()
        return state if picture is None else replace(state, picture=picture)

    def set_state(self, state: EnvState) -> None:
        """Continue from ``state``, a snapshot of this env or of one made with the same arguments.

        :raises ValueError: for a snapshot of an env with other arguments.
        """
        rng = self.simulator.set_state(state)
        if rng is not None:
            self.np_random = rng
            self._np_random_seed = -1 if state.rng_seed is None else state.rng_seed
        self.renderer.set_picture_state(state.picture)

    def __reduce__(self) -> tuple[Any, ...]:
        """Copies and pickles rebuild the env from its arguments and continue from its snapshot."""
        state = None if self.simulator.needs_reset else self.get_state()
        kwargs = dict(self.config.kwargs(), render_mode=self.render_mode, render_every=self.render_every)
        generators = {
            "np_random": generator_state(self._np_random) if state is None else None,  # (the snapshot carries it)
            "np_random_seed": self._np_random_seed,
            "spaces": space_generator_states((self.action_space, self.observation_space)),
        }
        return (_rebuild, (type(self), kwargs, state, self.spec, generators))

    # --- rendering --------------------------------------------------------------------------------
    def render(self) -> np.ndarray | None:
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; pass render_mode='rgb_array' or 'human' to gym.make")
            return None
        sim = self.simulator
        plant = sim.plant
        return self.renderer.draw(plant.q, plant.tip_position, plant.wall.position, plant.force, sim.time)

    def close(self) -> None:
        self.renderer.close()
        super().close()


# --- snapshots through Gymnasium's wrappers --------------------------------------------------------
def _snapshot_layer(env: gym.Env) -> gym.Wrapper | None:
    """The outermost wrapper of ``env`` with a snapshot of its own (``get_state``/``set_state`` on its class).

    :raises ValueError: if a ``TimeLimit`` wraps it (its count of the wrapper's steps is not in that snapshot).
    """
    from gymnasium.wrappers import TimeLimit

    layer: Any = env
    outer = []
    while isinstance(layer, gym.Wrapper):
        kind = type(layer)
        if callable(getattr(kind, "get_state", None)) and callable(getattr(kind, "set_state", None)):
            if any(isinstance(w, TimeLimit) for w in outer):
                raise ValueError(
                    f"snapshots: a TimeLimit wraps the {kind.__name__}, and its count of steps is not in the "
                    f"{kind.__name__}'s snapshot; limit the episode inside it (gym.make's max_episode_steps)"
                )
            return layer
        outer.append(layer)
        layer = layer.env
    return None


def get_state(env: gym.Env) -> Any:
    """The snapshot of a (wrapped) ``PumaImpedance-v0`` env: ``env.unwrapped.get_state()``.

    If a wrapper keeps a state of its own and takes snapshots of it (the residual layer's
    ``ResidualWrapper``), the outermost such wrapper's ``get_state()`` instead (its snapshot
    holds the env's).
    """
    layer = _snapshot_layer(env)
    return layer.get_state() if layer is not None else env.unwrapped.get_state()


def set_state(env: gym.Env, state: Any) -> None:
    """Continue a (wrapped) env from ``state``, its wrappers' episode bookkeeping included.

    An env that was never reset is reset first, through its wrappers (so that
    ``OrderEnforcing`` and the passive env checker see a reset); then the simulator is
    restored (``env.unwrapped.set_state``) and a ``TimeLimit``'s step count is set to the
    snapshot's, so the episode truncates when the original would.  Other wrappers with
    episode state of their own (episode statistics, say) keep theirs.  A wrapper with a
    snapshot of its own (see :func:`get_state`) restores from it, and refuses a bare
    ``EnvState`` (which lacks its state).
    """
    own = _snapshot_layer(env)
    if own is not None:
        if isinstance(state, EnvState):
            raise ValueError(
                f"set_state: this env's {type(own).__name__} keeps a state of its own that an EnvState lacks; "
                f"restore it from get_state(env) taken through the same wrappers"
            )
        own.set_state(state)
        return
    from gymnasium.wrappers import OrderEnforcing, TimeLimit

    layers = []
    layer: Any = env
    while isinstance(layer, gym.Wrapper):
        layers.append(layer)
        layer = layer.env
    if any(isinstance(w, OrderEnforcing) and not w.has_reset for w in layers):
        env.reset()
    env.unwrapped.set_state(state)
    for w in layers:
        if isinstance(w, TimeLimit):
            w._elapsed_steps = int(state.steps)
