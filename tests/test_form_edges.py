"""Edge cases of how controllers take the env and compute with it.

* :func:`puma_impedance_env.config_of`: sub-envs in other processes (``AsyncVectorEnv``)
  accepted or refused from their recorded specs, vector and SB3 wrappers refused by name,
  vector envs and objects that are not ``PumaImpedance-v0``;
* :class:`controllers.common.ImpedancePolicy`: the single-observation path and the parts a
  subclass must implement;
* :class:`controllers.common.TaskSpaceKinematics`: a tip frame off the last joint's
  frame (the frame-based path), a tip frame on another joint, singular Jacobians;
* :class:`puma_impedance_env.batched.BlockDiagonalProduct` against the dense product.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pinocchio as pin
import pytest
from gymnasium.envs.registration import EnvSpec
from gymnasium.vector import AsyncVectorEnv
from stable_baselines3.common.vec_env import VecEnv, VecFrameStack

import controllers.common.kinematics as kinematics_module
from controllers import make_controller
from controllers.common import ImpedancePolicy, TaskSpaceKinematics
from puma_impedance_env import ENV_ID, EnvConfig, PumaImpedanceEnv, config_of
from puma_impedance_env.arm import PUMA560_LINKS, DHLink, PumaArm, build_model
from puma_impedance_env.batched import BlockDiagonalProduct
from puma_impedance_env.core import OBS_SIZE
from puma_impedance_env.sb3_vec_env import PumaSB3VecEnv

KW = dict(wall_stiffness=8000.0, motor={"v_max": 50.0})

_OBS_BOX = gym.spaces.Box(-np.inf, np.inf, (OBS_SIZE,), np.float32)


@pytest.fixture(scope="module")
def observations() -> np.ndarray:
    """A closed-loop observation sequence (300 steps) of the FS controller on the env of ``KW``."""
    env = gym.make(ENV_ID, **KW)
    controller = make_controller("fs", env)
    obs, _ = env.reset(seed=0)
    out = [obs]
    for _ in range(300):
        obs, *_ = env.step(controller.predict(obs)[0])
        out.append(obs)
    env.close()
    return np.array(out)


def _actions(controller, observations: np.ndarray) -> np.ndarray:
    return np.array([controller.predict(o)[0] for o in observations])


# --- config_of: sub-envs in other processes --------------------------------------------------------------------
@pytest.mark.parametrize("wrappers", [None, [gym.wrappers.ClipAction, gym.wrappers.RecordEpisodeStatistics]])
def test_async_vector_env_of_made_envs_gives_the_plain_envs_controller(observations, wrappers) -> None:
    """An AsyncVectorEnv of gym.make sub-envs (under importable, harmless wrappers) yields the plain env's controller."""
    venv = gym.make_vec(ENV_ID, num_envs=2, vectorization_mode="async", wrappers=wrappers, **KW)
    try:
        assert isinstance(venv, AsyncVectorEnv)
        assert config_of(venv) == EnvConfig.from_kwargs(**KW)
        for name in ("fs", "voltage"):
            expected = _actions(make_controller(name, PumaImpedanceEnv(**KW)), observations)
            assert np.abs(expected).max() > 1.0
            controller = make_controller(name, venv)
            np.testing.assert_array_equal(_actions(controller, observations), expected, err_msg=name)
            assert controller.action_space.high[0] == 50.0
    finally:
        venv.close()


def test_async_sub_envs_not_made_by_gym_make_are_refused() -> None:
    """Sub-envs without a spec (built directly) in other processes: their wrappers cannot be checked."""
    venv = AsyncVectorEnv([lambda: PumaImpedanceEnv(**KW)])
    try:
        with pytest.raises(ValueError, match="AsyncVectorEnv: the sub-envs run in other processes and were not made by gym.make"):
            config_of(venv)
        with pytest.raises(ValueError, match="not made by gym.make"):
            make_controller("fs", venv)
    finally:
        venv.close()


def test_async_sub_envs_with_a_wrapper_that_cannot_be_imported_are_refused_naming_it() -> None:
    """A sub-env wrapper whose recorded entry point does not resolve is refused, named with its entry point."""

    class _Unlisted(gym.Wrapper):  # (local: its entry point module:name does not resolve)
        pass

    venv = AsyncVectorEnv([lambda: _Unlisted(gym.make(ENV_ID, **KW))])
    try:
        (spec,) = venv.get_attr("spec")
        assert [w.name for w in spec.additional_wrappers] == ["_Unlisted"]
        with pytest.raises(ValueError, match=r"AsyncVectorEnv: cannot check the sub-envs' wrapper _Unlisted \(.*:_Unlisted\)"):
            config_of(venv)
    finally:
        venv.close()


class _WiderObservation(gym.Wrapper):
    """A plain (importable) wrapper that declares another observation space (bounds the env does not have)."""

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        self.observation_space = gym.spaces.Box(-1e3, 1e3, env.observation_space.shape, np.float32)


class _NarrowerAction(gym.Wrapper):
    """A plain (importable) wrapper that declares a narrower action space than the amplifier's rails."""

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        self.action_space = gym.spaces.Box(-10.0, 10.0, env.action_space.shape, np.float32)


@pytest.mark.parametrize("wrapper", [_WiderObservation, _NarrowerAction])
@pytest.mark.parametrize("form", ["AsyncVectorEnv", "SubprocVecEnv"])
def test_sub_envs_in_other_processes_whose_wrapper_declares_another_space_are_refused(form, wrapper) -> None:
    """A sub-env wrapper declaring another observation or action space is refused in other processes as it is
    in-process (the space as the vector env reports it, the wrapper named)."""
    make = lambda: wrapper(gym.make(ENV_ID, **KW))  # noqa: E731
    with pytest.raises(ValueError, match=wrapper.__name__):
        config_of(gym.vector.SyncVectorEnv([make]))  # (in-process: refused)
    if form == "AsyncVectorEnv":
        venv = AsyncVectorEnv([make])
    else:
        from stable_baselines3.common.vec_env import SubprocVecEnv

        venv = SubprocVecEnv([make], start_method="fork")
    try:
        with pytest.raises(ValueError, match=rf"{form}: a wrapper of the sub-envs \({wrapper.__name__}\) changes the "):
            config_of(venv)
    finally:
        venv.close()


class _NotPuma(gym.Env):
    """Another env that has a ``config`` attribute, but no EnvConfig."""

    config = {"dt": 1e-3}
    observation_space = _OBS_BOX
    action_space = gym.spaces.Box(-50.0, 50.0, (6,), np.float32)


def test_async_sub_envs_without_an_env_config_are_refused() -> None:
    """Sub-envs made by gym.make, unwrapped, whose ``config`` is not an EnvConfig are refused."""
    venv = AsyncVectorEnv([lambda: gym.make(EnvSpec("NotPuma-v0", entry_point=_NotPuma))])
    try:
        with pytest.raises(ValueError, match=r"AsyncVectorEnv: the sub-envs are not PumaImpedance-v0 envs \(no EnvConfig\)"):
            config_of(venv)
    finally:
        venv.close()


# --- config_of: vector wrappers and vector envs ------------------------------------------------------------------
class _VectorSpaces(gym.vector.VectorWrapper):
    """A plain vector wrapper that declares another single observation or action space."""

    def __init__(self, env: gym.vector.VectorEnv, which: str) -> None:
        super().__init__(env)
        if which == "observation":
            self.single_observation_space = gym.spaces.Box(-1e3, 1e3, (OBS_SIZE,), np.float32)
        else:
            self.single_action_space = gym.spaces.Box(-1.0, 1.0, (6,), np.float32)


@pytest.mark.parametrize(
    "make, message",
    [
        (lambda: gym.wrappers.vector.RescaleAction(gym.make_vec(ENV_ID, 2), np.float32(-1.0), np.float32(1.0)), "RescaleAction, which cannot be used here: it changes the actions$"),
        (lambda: _VectorSpaces(gym.make_vec(ENV_ID, 2), "observation"), "_VectorSpaces, which cannot be used here: it changes the observation or action space"),
        (lambda: _VectorSpaces(gym.make_vec(ENV_ID, 2), "action"), "_VectorSpaces, which cannot be used here: it changes the observation or action space"),
    ],
    ids=["vector RescaleAction", "vector wrapper: other observation space", "vector wrapper: other action space"],
)
def test_vector_wrappers_that_change_actions_or_spaces_are_refused_by_name(make, message: str) -> None:
    """Vector action wrappers other than ClipAction, and vector wrappers declaring other spaces, are refused by name."""
    venv = make()
    try:
        with pytest.raises(ValueError, match="the vector env is wrapped in " + message):
            config_of(venv)
        with pytest.raises(ValueError, match=message):
            make_controller("voltage", venv)
    finally:
        venv.close()


def test_a_vector_env_of_another_env_is_refused() -> None:
    """A Gymnasium vector env that is not of PumaImpedance-v0 (no EnvConfig) is refused, named."""
    venv = gym.make_vec("CartPole-v1", num_envs=2, vectorization_mode="vector_entry_point")
    try:
        with pytest.raises(ValueError, match=r"CartPoleVectorEnv is not a vector env of PumaImpedance-v0 \(no EnvConfig\)"):
            make_controller("fs", venv)
    finally:
        venv.close()


@pytest.mark.parametrize("thing", ["PumaImpedance-v0", 3, None], ids=["an env id", "a number", "None"])
def test_objects_that_are_no_env_form_are_refused_naming_their_type(thing) -> None:
    """Something neither an env, a vector env, a VecEnv nor an EnvConfig is refused, naming its type."""
    with pytest.raises(ValueError, match=f"or an EnvConfig, got {type(thing).__name__}$"):
        config_of(thing)
    with pytest.raises(ValueError, match="expected a PumaImpedance-v0 env"):
        make_controller("fs", thing)


# --- config_of: SB3 VecEnvs ---------------------------------------------------------------------------------------
class _OtherVecEnv(VecEnv):
    """An SB3 VecEnv of the env's spaces that is none of DummyVecEnv, SubprocVecEnv, PumaSB3VecEnv."""

    def __init__(self) -> None:
        super().__init__(1, _OBS_BOX, gym.spaces.Box(-50.0, 50.0, (6,), np.float32))

    def reset(self):
        return np.zeros((1, OBS_SIZE), np.float32)

    def step_async(self, actions) -> None:
        pass

    def step_wait(self):
        raise NotImplementedError

    def close(self) -> None:
        pass

    def get_attr(self, attr_name, indices=None):
        return [None]

    def set_attr(self, attr_name, value, indices=None) -> None:
        pass

    def env_method(self, method_name, *args, indices=None, **kwargs):
        return [None]

    def env_is_wrapped(self, wrapper_class, indices=None):
        return [False]


def test_vec_frame_stack_is_refused_as_changing_the_observations() -> None:
    """VecFrameStack is refused by name, as a wrapper that changes the observations (not only their space)."""
    venv = VecFrameStack(PumaSB3VecEnv(1, **KW), n_stack=2)
    with pytest.raises(ValueError, match="the VecEnv is wrapped in VecFrameStack, which cannot be used here: it changes the observations$"):
        config_of(venv)
    with pytest.raises(ValueError, match="VecFrameStack"):
        make_controller("fs", venv)


def test_sb3_vec_envs_that_do_not_present_the_env_observation_are_refused() -> None:
    """A foreign VecEnv, and a PumaSB3VecEnv declaring another observation space, are refused, named."""
    with pytest.raises(ValueError, match=r"_OtherVecEnv does not present PumaImpedance-v0's observation \(observation space Box"):
        config_of(_OtherVecEnv())
    venv = PumaSB3VecEnv(1, **KW)
    assert config_of(venv) == EnvConfig.from_kwargs(**KW)
    venv.observation_space = gym.spaces.Box(-1e3, 1e3, (OBS_SIZE,), np.float32)
    with pytest.raises(ValueError, match="PumaSB3VecEnv does not present PumaImpedance-v0's observation"):
        make_controller("fs", venv)


# --- ImpedancePolicy ----------------------------------------------------------------------------------------------
class _Toy(ImpedancePolicy):
    """A stateful law on the named observation blocks: -2 (q - q at episode start) + dq / 10 + 0.01 * steps."""

    def _allocate(self, batch: int) -> None:
        self.q0 = np.zeros((batch, 6))
        self.steps = np.zeros((batch, 1))

    def _reset_rows(self, obs: np.ndarray, rows: np.ndarray) -> None:
        self.q0[rows] = self.signal(obs, "q")[rows]
        self.steps[rows] = 0.0

    def _act(self, obs: np.ndarray) -> np.ndarray:
        self.steps += 1.0
        return -2.0 * (self.signal(obs, "q") - self.q0) + 0.1 * self.signal(obs, "dq") + 0.01 * self.steps

    def _state_arrays(self) -> dict[str, np.ndarray]:
        return {"q0": self.q0, "steps": self.steps}

    def _set_state_arrays(self, arrays: dict[str, np.ndarray]) -> None:
        self.q0[:], self.steps[:] = arrays["q0"], arrays["steps"]


@pytest.mark.parametrize("make", [lambda: _Toy(EnvConfig.from_kwargs(**KW)), lambda: make_controller("fs", EnvConfig.from_kwargs(**KW)),
                                  lambda: make_controller("voltage", EnvConfig.from_kwargs(**KW))], ids=["toy", "fs", "voltage"])  # fmt: skip
def test_a_single_observation_acts_as_row_0_of_a_batch_of_one(observations, make) -> None:
    """predict(obs) and controller(obs) equal row 0 of predict on the batch [obs], step after step."""
    single, called, batched = make(), make(), make()
    for obs in observations:
        a, state = single.predict(obs)
        assert a.shape == (6,) and a.dtype == np.float32 and state is None
        b = batched.predict(obs[None, :])[0]
        assert b.shape == (1, 6)
        np.testing.assert_array_equal(a, b[0])
        np.testing.assert_array_equal(called(obs), a)


def test_the_toy_law_reads_the_named_blocks(observations) -> None:
    """The default scalar path runs the batched law on the named blocks (q, dq) of the observation."""
    controller = _Toy(EnvConfig.from_kwargs(**KW))
    q0 = observations[0, 1:7].astype(np.float64)
    for k, obs in enumerate(observations[:50].astype(np.float64)):
        expected = -2.0 * (obs[1:7] - q0) + 0.1 * obs[7:13] + 0.01 * (k + 1)
        np.testing.assert_array_equal(controller.command(obs), expected)
    np.testing.assert_array_equal(controller.signal(observations[:3], "dq"), observations[:3, 7:13])


def _missing(*implemented: str) -> type:
    """A subclass of ImpedancePolicy with only the ``implemented`` methods of :class:`_Toy`."""
    return type("_Partial", (ImpedancePolicy,), {name: getattr(_Toy, name) for name in implemented})


@pytest.mark.parametrize(
    "implemented, call, missing",
    [
        ((), lambda c, o: c.predict(o), "_allocate"),
        (("_allocate",), lambda c, o: c.predict(o), "_reset_rows"),
        (("_allocate", "_reset_rows"), lambda c, o: c.predict(o), "_act"),
        (("_allocate", "_reset_rows"), lambda c, o: c.predict(np.stack([o, o])), "_act"),
        (("_allocate", "_reset_rows", "_act"), lambda c, o: (c.predict(o), c.get_state()), "_state_arrays"),
        (("_allocate", "_reset_rows", "_act", "_state_arrays"), lambda c, o: c._allocate(1) or c.set_state(
            {"controller": "_Partial", "parameters": {}, "batch": 1, "q0": np.zeros((1, 6)), "steps": np.zeros((1, 1))}
        ), "_set_state_arrays"),
    ],
)
def test_a_subclass_missing_an_abstract_part_raises_not_implemented_there(observations, implemented, call, missing) -> None:
    """Each part a subclass must implement raises NotImplementedError (from that very method) when missing."""
    controller = _missing(*implemented)(EnvConfig.from_kwargs(**KW))
    with pytest.raises(NotImplementedError) as excinfo:
        call(controller, observations[1])
    assert excinfo.traceback[-1].name == missing


# --- TaskSpaceKinematics ------------------------------------------------------------------------------------------
_LAST = PUMA560_LINKS[-1]
#: the PUMA 560 with a tool offset: the tip frame is not the last joint's frame
_OFFSET_LINKS = PUMA560_LINKS[:-1] + (DHLink(0.06, 0.01, 0.0, _LAST.mass, _LAST.com, _LAST.inertia),)


def test_frame_tip_kinematics_match_pinocchio_frame_kinematics() -> None:
    """With a tool offset (tip frame off the joint frame), pose, rate and Jacobian equal Pinocchio's frame results."""
    kin = TaskSpaceKinematics(_OFFSET_LINKS)
    assert not kin.arm.ee_is_joint_frame
    fallback = TaskSpaceKinematics(_OFFSET_LINKS)
    fallback._tip_views = None  # (the path for a Pinocchio that does not expose the placements by reference)
    model = build_model(_OFFSET_LINKS)
    data = model.createData()
    fid = model.getFrameId("ee")
    rng = np.random.default_rng(11)
    qs, dqs = rng.uniform(-2.5, 2.5, (6, 6)), rng.normal(size=(6, 6))
    rows = []
    for q, dq in zip(qs, dqs):
        row = np.array(kin.measure_one(q, dq))
        pin.framesForwardKinematics(model, data, q)
        tip = data.oMf[fid]
        assert np.linalg.norm(tip.translation - data.oMi[6].translation) > 0.05  # (the offset matters)
        J = pin.computeFrameJacobian(model, data, q, fid, pin.LOCAL_WORLD_ALIGNED)
        np.testing.assert_allclose(row[:3], tip.translation, rtol=0, atol=1e-14)
        np.testing.assert_allclose(pin.rpy.rpyToMatrix(*row[3:6]), tip.rotation, rtol=0, atol=1e-13)
        np.testing.assert_allclose(kin.geometric_one, J, rtol=0, atol=1e-14)
        np.testing.assert_allclose(row[6:9], J[:3] @ dq, rtol=0, atol=1e-13)
        np.testing.assert_allclose(pin.rpy.computeRpyJacobian(row[3:6], pin.WORLD) @ row[9:12], J[3:] @ dq, rtol=0, atol=1e-12)
        np.testing.assert_array_equal(np.array(fallback.measure_one(q, dq)), row)
        np.testing.assert_array_equal(fallback.geometric_one, kin.geometric_one)
        rows.append(row)
    x, dx = kin.measure(qs, dqs)
    np.testing.assert_allclose(np.hstack([x, dx]), np.array(rows), rtol=1e-13, atol=1e-13)


class _TipOnJoint5(PumaArm):
    """The PUMA 560 whose tip frame hangs on joint 5 instead of joint 6."""

    def __post_init__(self) -> None:
        super().__post_init__()
        self.model.frames[self.ee_frame_id].parentJoint = 5
        self.ee_joint_id = 5


def test_a_tip_frame_off_the_last_joint_is_refused(monkeypatch) -> None:
    """The controller's kinematics refuse a model whose tip frame is not carried by the last joint."""
    monkeypatch.setattr(kinematics_module, "PumaArm", _TipOnJoint5)
    with pytest.raises(ValueError, match="need the tip frame on the last joint"):
        TaskSpaceKinematics()
    monkeypatch.undo()
    TaskSpaceKinematics()  # (the real arm is accepted)


#: a planar arm (all joint axes along z): its Jacobian has exact zero rows (v_z, w_x, w_y) at every q
_PLANAR_LINKS = tuple(DHLink(0.0, 0.2, 0.0, 1.0) for _ in range(6))


def test_singular_jacobians_raise_lin_alg_error_with_the_modules_message() -> None:
    """At a kinematic singularity both inverse maps raise LinAlgError naming it; the transpose maps still work."""
    kin = TaskSpaceKinematics(_PLANAR_LINKS)
    rng = np.random.default_rng(3)
    q, dq, v = rng.uniform(-2, 2, (2, 6)), rng.normal(size=(2, 6)), rng.normal(size=(2, 6))
    kin.measure_one(q[0], dq[0])
    assert not kin.geometric_one[[2, 3, 4]].any()
    with pytest.raises(np.linalg.LinAlgError, match="^singular Jacobian: the arm is at a kinematic singularity$"):
        kin.inverse_map_one(v[0])
    assert np.isfinite(kin.transpose_map_one(v[0])).all()
    kin.measure(q, dq)
    with pytest.raises(np.linalg.LinAlgError, match="^singular Jacobian: the arm is at a kinematic singularity$"):
        kin.inverse_map(v)
    assert np.isfinite(kin.transpose_map(v)).all()
    regular = TaskSpaceKinematics()  # (the PUMA 560 away from its singularities inverts)
    regular.measure_one(np.array([0.3, 0.8, -0.4, 0.5, 0.9, 0.2]), dq[0])
    assert np.isfinite(regular.inverse_map_one(v[0])).all()


# --- BlockDiagonalProduct -----------------------------------------------------------------------------------------
_N, _M = 3, 6  # envs, blocks


def _matrices(diagonals: np.ndarray) -> np.ndarray:
    """The (N, 6 m, 48) block-diagonal matrices of diagonals [env, block, slot, j]."""
    n, m, s, _ = diagonals.shape
    M = np.zeros((n, m, 6, s, 6))
    for j in range(6):
        M[:, :, j, :, j] = diagonals[..., j]
    return M.reshape(n, 6 * m, 6 * s)


def _check_dense(out: np.ndarray, M: np.ndarray, work: np.ndarray) -> None:
    """``out`` equals ``M @ w`` per env to 1e-15 relative to the sum of the terms' magnitudes."""
    for n in range(_N):
        w = work[:, n, :].reshape(-1)  # [slot, j]
        dense = (M[n] @ w).reshape(_M, 6)
        scale = (np.abs(M[n]) @ np.abs(w)).reshape(_M, 6)
        assert np.all(np.abs(out[:, n, :] - dense) <= 1e-15 * scale), (n, out[:, n, :] - dense)
        assert np.all(np.isfinite(out[:, n, :]))


def _diagonals(rng: np.random.Generator) -> np.ndarray:
    D = np.zeros((_N, _M, 8, 6))
    # block 0: zero
    D[:, 1, 0], D[:, 1, 2], D[:, 1, 3] = 1.0, -1.0, 1.0  # block 1: +1 first, then -1 and +1 terms
    D[:, 2, 1] = -1.0  # block 2: a single -1 term
    D[:, 3, 4] = 1.0  # block 3: a single +1 term
    D[:, 4, 0] = rng.normal(size=(_N, 6))  # block 4: multiplied terms, +1/-1 terms, and the equal slots 5 and 7
    D[:, 4, 1] = 1.0
    D[:, 4, 5] = D[:, 4, 7] = rng.normal(size=(_N, 6))
    D[:, 4, 6] = -1.0
    D[:, 5, 2] = -1.0  # block 5: a -1 term in slot order before the multiplied ones, the first of them paired
    D[:, 5, 5] = D[:, 5, 7] = rng.normal(size=(_N, 6))
    D[:, 5, 6] = rng.normal(size=(_N, 6))
    return D


def test_block_diagonal_product_equals_the_dense_product_in_every_branch() -> None:
    """Zero, +1/-1-only, single-term, multiplied and paired blocks, per-env and broadcast updates, all equal M @ w."""
    rng = np.random.default_rng(7)
    work = rng.normal(size=(8, _N, 6))
    out = np.full((_M, _N, 6), np.nan)
    product = BlockDiagonalProduct(work, out, np.empty((_N, 6)))
    D = _diagonals(rng)
    M = _matrices(D)
    product.set_rows(np.arange(_N), M)
    product()
    assert not out[0].any()
    np.testing.assert_array_equal(out[2], -work[1])
    np.testing.assert_array_equal(out[3], work[4])
    _check_dense(out, M, work)

    # env 1 alone: a +1 term kept, a -1 term now partly other values (per-env from then on), a multiplied term changed
    D[1, 1, 2] = [-1.0, 0.5, -1.0, 2.0, -1.0, -1.0]
    D[1, 4, 0] = rng.normal(size=6)
    D[1, 0, 3] = 0.25  # (a term in the zero block, for one env)
    M = _matrices(D)
    product.set_rows([1], M[1])
    work[:] = rng.normal(size=work.shape)  # (in place: the product reads the same arrays)
    out[:] = np.nan
    product()
    _check_dense(out, M, work)
    np.testing.assert_array_equal(out[0, [0, 2]], 0.0)

    # one matrix for every env (broadcast): slots 5 and 7 now differ, a term becomes +1 everywhere
    D = np.broadcast_to(D[2], D.shape).copy()
    D[:, 4, 7] = 3.0
    D[:, 5, 6] = 1.0
    M = _matrices(D)
    product.set_rows(np.arange(_N), M[0])
    work[:] = rng.normal(size=work.shape)
    out[:] = np.nan
    product()
    _check_dense(out, M, work)


def test_block_diagonal_product_refuses_a_block_that_is_not_diagonal() -> None:
    """A coefficient matrix with an off-diagonal entry in a 6 x 6 block is refused."""
    rng = np.random.default_rng(8)
    work = rng.normal(size=(8, _N, 6))
    out = np.zeros((_M, _N, 6))
    product = BlockDiagonalProduct(work, out, np.empty((_N, 6)))
    M = _matrices(_diagonals(rng))
    M[2, 6 * 4 + 1, 6 * 5 + 3] = 1e-300  # (block 4, slot 5, row 1, column 3)
    with pytest.raises(ValueError, match="BlockDiagonalProduct: a 6 x 6 block of the coefficient matrix is not diagonal"):
        product.set_rows(np.arange(_N), M)
