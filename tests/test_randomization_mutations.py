"""Laws of ``randomization.py`` held by independent checks (written against a mutation run).

Domain randomization: every factor is drawn independently and uniformly in its range and
applied relative to the nominal plant (``Km = Kb`` one factor, link mass and rotational
inertia together, the wall stiffness a factor, the wall position an offset), and the
plant actually simulated (its Pinocchio model, its continuous model) is that drawn plant.
Sensor noise: zero-mean Gaussian of the documented standard deviation on the currents
and the six force components only, each env drawing from its own generator the normals a
step-by-step draw would give (6 for the currents if ``current_std > 0``, then 6 for the
force if ``force_std > 0``), whether one env or N share a :class:`NoiseStreams`.

The statistical checks use fixed seeds and 5-sigma bands; the stream checks compare with
twin generators drawn step by step, never with the library's own block logic.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pinocchio as pin
import pytest
from gymnasium.utils import seeding

import puma_impedance_env  # noqa: F401  (registers the env)
from puma_impedance_env import MotorParameters, OBS_INDEX, PumaImpedanceEnv, PumaImpedanceVectorEnv
from puma_impedance_env.arm import PUMA560_LINKS, PumaArm
from puma_impedance_env.contact import WallParameters
from puma_impedance_env.plant import PlantParameters
from puma_impedance_env.randomization import DomainRandomization, NoiseStreams, SensorNoise

MOTOR_FIELDS = ("motor_constant", "resistance", "inductance", "link_mass")
#: distinct ranges per field, so that a factor drawn from the wrong range or applied to the wrong parameter shows
RANGES = {"motor_constant": (0.6, 1.5), "resistance": (0.75, 1.1), "inductance": (1.2, 2.0), "link_mass": (0.5, 0.9),
          "wall_stiffness": (0.2, 3.0), "wall_position": (-0.04, 0.01)}  # fmt: skip
#: a nominal plant away from the defaults (link masses already scaled), so "relative to the nominal" is visible
NOMINAL = PlantParameters(
    motor=MotorParameters(R=2.0 * MotorParameters().R, L=0.5 * MotorParameters().L, Km=1.7 * MotorParameters().Km,
                          Kb=0.6 * MotorParameters().Kb),  # fmt: skip
    wall=WallParameters(position=0.42, stiffness=8000.0, damping=3.0),
    link_mass_scale=(1.5, 0.7, 1.2, 2.0, 0.9, 1.1),
)
NUM_PLANTS = 2000


def _uniform_law(values: np.ndarray, low: float, high: float, name: str) -> None:
    """``values`` (any shape) are draws of U(low, high): in range, mean, variance and CDF within 5 sigma."""
    x = np.ravel(values)
    n = x.size
    width = high - low
    assert x.min() >= low - 1e-12 * max(1.0, abs(low)) and x.max() <= high + 1e-12 * max(1.0, abs(high)), name
    assert abs(x.mean() - 0.5 * (low + high)) < 5.0 * width / np.sqrt(12.0 * n), (name, x.mean())
    var_sd = width**2 * np.sqrt(1.0 / 80.0 - 1.0 / 144.0) / np.sqrt(n)  # sd of the sample variance of a uniform
    assert abs(x.var() - width**2 / 12.0) < 5.0 * var_sd, (name, x.var())
    grid = np.linspace(low, high, 41)
    cdf = np.searchsorted(np.sort(x), grid, side="right") / n
    assert np.max(np.abs(cdf - (grid - low) / width)) < 2.0 / np.sqrt(n), name  # (KS, p ~ 1e-3)


@pytest.fixture(scope="module")
def sampled() -> dict[str, np.ndarray]:
    """Factors read off 2,000 plants drawn around :data:`NOMINAL` from one generator."""
    randomization = DomainRandomization(**RANGES)
    rng = np.random.default_rng(20240607)
    m = NOMINAL.motor
    out: dict[str, list] = {k: [] for k in ("Km", "Kb", "R", "L", "link", "stiffness", "offset", "plants")}
    for _ in range(NUM_PLANTS):
        p = randomization.sample(rng, NOMINAL)
        out["Km"].append(p.motor.Km / m.Km)
        out["Kb"].append(p.motor.Kb / m.Kb)
        out["R"].append(p.motor.R / m.R)
        out["L"].append(p.motor.L / m.L)
        out["link"].append(p.link_mass_scale / NOMINAL.link_mass_scale)
        out["stiffness"].append(p.wall.stiffness / NOMINAL.wall.stiffness)
        out["offset"].append(p.wall.position - NOMINAL.wall.position)
        out["plants"].append(p)
    return {k: (v if k == "plants" else np.asarray(v)) for k, v in out.items()}


def test_each_factor_is_uniform_in_its_own_range_relative_to_the_nominal(sampled) -> None:
    """Over 2,000 plants every factor (on R, L, Km, Kb, link masses, wall stiffness) and the wall offset is U(range)."""
    for key, field in (("Km", "motor_constant"), ("Kb", "motor_constant"), ("R", "resistance"), ("L", "inductance"),
                       ("link", "link_mass"), ("stiffness", "wall_stiffness"), ("offset", "wall_position")):  # fmt: skip
        _uniform_law(sampled[key], *RANGES[field], name=key)
    for key in ("Km", "R", "L", "link"):  # each of the six motors / links, too
        for j in range(6):
            low, high = RANGES[{"Km": "motor_constant", "R": "resistance", "L": "inductance", "link": "link_mass"}[key]]
            col = sampled[key][:, j]
            assert low <= col.min() and col.max() <= high
            assert abs(col.mean() - 0.5 * (low + high)) < 5.0 * (high - low) / np.sqrt(12.0 * NUM_PLANTS), (key, j)


def test_km_and_kb_take_one_factor_per_motor(sampled) -> None:
    """``Km = Kb`` as one magnet: the same factor on both, motor by motor."""
    np.testing.assert_allclose(sampled["Km"], sampled["Kb"], rtol=1e-14)


def test_factors_are_independent_across_motors_and_fields(sampled) -> None:
    """No two of the 24 per-motor factors (Km, R, L, link mass) nor the wall draws are correlated."""
    columns = np.column_stack([sampled[k] for k in ("Km", "R", "L", "link")] + [sampled["stiffness"], sampled["offset"]])
    corr = np.corrcoef(columns, rowvar=False)
    off = corr[~np.eye(len(corr), dtype=bool)]
    assert np.max(np.abs(off)) < 5.0 / np.sqrt(NUM_PLANTS), np.max(np.abs(off))


def test_draws_leave_the_unrandomized_parameters_at_their_nominal_values(sampled) -> None:
    """Rotor inertia and friction, gear ratio, voltage limit and wall damping are never randomized."""
    for p in sampled["plants"][:50]:
        for name in ("Jm", "Bm", "r", "v_max"):
            np.testing.assert_array_equal(getattr(p.motor, name), getattr(NOMINAL.motor, name))
        assert p.wall.damping == NOMINAL.wall.damping


@pytest.mark.parametrize("field", list(RANGES))
def test_a_field_set_to_none_stays_nominal_and_the_others_still_vary(field) -> None:
    """``None`` leaves exactly its own parameter at the nominal value; a one-point range gives exactly that factor."""
    randomization = DomainRandomization(**{**RANGES, field: None})
    rng = np.random.default_rng(1)
    plants = [randomization.sample(rng, NOMINAL) for _ in range(20)]
    m = NOMINAL.motor
    read = {
        "motor_constant": lambda p: np.concatenate([p.motor.Km / m.Km, p.motor.Kb / m.Kb]),
        "resistance": lambda p: p.motor.R / m.R,
        "inductance": lambda p: p.motor.L / m.L,
        "link_mass": lambda p: p.link_mass_scale / NOMINAL.link_mass_scale,
        "wall_stiffness": lambda p: np.array([p.wall.stiffness / NOMINAL.wall.stiffness]),
        "wall_position": lambda p: np.array([p.wall.position - NOMINAL.wall.position + 1.0]),
    }
    for name, f in read.items():
        values = np.array([f(p) for p in plants])
        if name == field:
            np.testing.assert_allclose(values, 1.0, rtol=1e-14)
        else:
            assert np.ptp(values) > 0.0, name
    point = DomainRandomization(**{**{k: None for k in RANGES}, field: (0.8, 0.8) if field != "wall_position" else (0.03, 0.03)})
    p = point.sample(np.random.default_rng(2), NOMINAL)
    expected = 1.03 if field == "wall_position" else 0.8
    np.testing.assert_allclose(read[field](p), expected, rtol=1e-14)


def test_the_default_ranges_and_noise_levels_are_the_documented_ones() -> None:
    """Motor +-30 %, links +-20 %, wall 0.4-4 x and +-2 cm (docs/parameters.md); noise 0.02 A and 1 N."""
    d = DomainRandomization()
    assert (d.resistance, d.inductance, d.motor_constant) == ((0.7, 1.3),) * 3
    assert d.link_mass == (0.8, 1.2) and d.wall_stiffness == (0.4, 4.0) and d.wall_position == (-0.02, 0.02)
    assert DomainRandomization.coerce(True) == d and DomainRandomization.coerce(None) is None
    s = SensorNoise()
    assert (s.current_std, s.force_std) == (0.02, 1.0)
    assert SensorNoise.coerce(True) == s and SensorNoise.coerce(False) is None


def test_the_randomized_pinocchio_model_scales_each_link_mass_and_inertia_by_its_factor() -> None:
    """The simulated model's link ``j`` has mass ``s_j m_j`` and rotational inertia ``s_j I_j``, its centre of mass
    unchanged (single env and each sub-env of a vector env)."""
    reference = PumaArm().model
    randomization = {"link_mass": (0.5, 2.0), "motor_constant": None, "resistance": None, "inductance": None}
    env = PumaImpedanceEnv(randomization=randomization)
    venv = PumaImpedanceVectorEnv(2, randomization=randomization)
    venv.reset(seed=[11, 12])
    def models():  # (the single env's model is reconfigured in place at every reset: checked right after it)
        for seed in (3, 4):
            env.reset(seed=seed)
            yield env.plant_parameters.link_mass_scale, env.plant.model
        for i in range(2):
            yield venv.plant_parameters[i].link_mass_scale, venv.plant._pools[i].getModel(0)

    for scale, model in models():
        assert np.all((scale >= 0.5) & (scale <= 2.0)) and np.ptp(scale) > 0.1
        for j in range(1, 7):
            got, base, s = model.inertias[j], reference.inertias[j], float(scale[j - 1])
            assert got.mass == pytest.approx(s * PUMA560_LINKS[j - 1].mass, rel=1e-12, abs=1e-12)
            np.testing.assert_allclose(got.inertia, s * base.inertia, rtol=1e-12, atol=1e-15)
            np.testing.assert_allclose(np.sort(np.linalg.eigvalsh(got.inertia)),
                                       s * np.sort(PUMA560_LINKS[j - 1].inertia), rtol=1e-9, atol=1e-12)  # fmt: skip
            np.testing.assert_allclose(got.lever, base.lever, atol=1e-15)
    venv.close()


def test_the_simulated_motors_have_the_drawn_resistance_inductance_and_constants() -> None:
    """The plant's continuous model at designed states gives back ``R``, ``L``, ``Kb/r`` and ``Km/r`` of the drawn
    plant, each nominal x a factor in its range (mass matrix from the unrandomized arm)."""
    ranges = {"resistance": (0.5, 0.6), "inductance": (1.6, 1.8), "motor_constant": (1.3, 1.4)}
    env = PumaImpedanceEnv(randomization={**ranges, "link_mass": None, "wall_stiffness": None, "wall_position": None})
    _, info = env.reset(seed=7)
    nominal = MotorParameters()
    drawn = env.plant_parameters.motor
    np.testing.assert_allclose(info["plant_parameters"]["motor"]["R"], drawn.R)
    plant = env.plant
    q = np.array(env.initial_joint_positions)
    model = PumaArm().model
    data = model.createData()
    mass = pin.crba(model, data, q)
    mass = np.triu(mass) + np.triu(mass, 1).T + np.diag(nominal.Jm / nominal.r**2)

    def rhs(v=np.zeros(6), current=np.zeros(6), u=np.zeros(6)):
        return plant.derivative(np.concatenate([q, v, current]), u)

    base = rhs()
    L = 1.0 / rhs(u=np.ones(6))[12:]
    R = -L * (rhs(current=np.ones(6))[12:] - base[12:])
    ke = np.array([-L[j] * (rhs(v=np.eye(6)[j])[12 + j] - base[12 + j]) for j in range(6)])
    kt = np.array([(mass @ (rhs(current=np.eye(6)[j])[6:12] - base[6:12]))[j] for j in range(6)])
    for name, got, nom, field in (("L", L, nominal.L, "inductance"), ("R", R, nominal.R, "resistance"),
                                  ("Kb/r", ke, nominal.Kb / nominal.r, "motor_constant"),
                                  ("Km/r", kt, nominal.Km / nominal.r, "motor_constant")):  # fmt: skip
        factor = got / nom
        low, high = ranges[field]
        assert np.all((factor > low - 1e-9) & (factor < high + 1e-9)), (name, factor)
    np.testing.assert_allclose(L, drawn.L, rtol=1e-9)
    np.testing.assert_allclose(R, drawn.R, rtol=1e-9)
    np.testing.assert_allclose(ke, drawn.Kb / drawn.r, rtol=1e-9)
    np.testing.assert_allclose(kt, drawn.Km / drawn.r, rtol=1e-6)
    np.testing.assert_allclose(ke / (nominal.Kb / nominal.r), kt / (nominal.Km / nominal.r), rtol=1e-6)  # one magnet


def _twin_rows(twin: np.random.Generator, noise: SensorNoise) -> tuple[np.ndarray, np.ndarray]:
    """One step's noise drawn step by step, as documented: 6 normals for the currents, then 6 for the force."""
    current = noise.current_std * twin.standard_normal(6) if noise.current_std > 0 else np.zeros(6)
    force = noise.force_std * twin.standard_normal(6) if noise.force_std > 0 else np.zeros(6)
    return current, force


@pytest.mark.parametrize("levels", [(0.3, 5.0), (0.0, 5.0), (0.3, 0.0)], ids=["both", "force-only", "current-only"])
@pytest.mark.parametrize("block", [4, 256])
def test_batched_noise_streams_are_each_envs_step_by_step_draws(levels, block) -> None:
    """N = 3 envs stepped in irregular subsets over 600 steps: env ``i``'s noise is ``std x`` its own generator's next
    normals (a std of 0 takes none); a rewind leaves each generator after exactly the normals used."""
    noise = SensorNoise(*levels)
    stream = NoiseStreams(noise, 3, block=block)
    rngs = [np.random.default_rng(100 + i) for i in range(3)]
    twins = [np.random.default_rng(100 + i) for i in range(3)]
    for i in range(3):
        stream.begin(i, rngs[i])
    pick = np.random.default_rng(0)
    for _ in range(600):
        rows = np.flatnonzero(pick.random(3) < 0.7)
        current, force = np.zeros((3, 6)), np.zeros((3, 6))
        stream.add(current, force, rows)
        for i in range(3):
            if i in rows:
                c, f = _twin_rows(twins[i], noise)
                np.testing.assert_array_equal(current[i], c)
                np.testing.assert_array_equal(force[i], f)
            else:
                assert not current[i].any() and not force[i].any()
    for i in range(3):
        stream.rewind(i, rngs[i])
        assert rngs[i].uniform() == twins[i].uniform()


@pytest.mark.parametrize("levels", [(0.3, 5.0), (0.0, 5.0)], ids=["both", "force-only"])
def test_single_noise_stream_is_the_step_by_step_draws_across_blocks(levels) -> None:
    """N = 1 over 700 steps (across the default 256-step blocks): each step's noise is the twin's next normals."""
    noise = SensorNoise(*levels)
    stream = NoiseStreams(noise, 1)
    rng, twin = np.random.default_rng(9), np.random.default_rng(9)
    stream.begin(0, rng)
    for _ in range(700):
        current, force = np.zeros(6), np.zeros(6)
        stream.add_one(current, force)
        c, f = _twin_rows(twin, noise)
        np.testing.assert_array_equal(current, c)
        np.testing.assert_array_equal(force, f)
    stream.rewind(0, rng)
    assert rng.uniform() == twin.uniform()


def test_env_reset_draws_the_plant_then_the_noise_from_np_random_in_the_documented_order() -> None:
    """Seed ``s``: the plant is the first draws of ``np_random`` (Km = Kb, R, L, links, wall stiffness, offset), the
    reset's and every step's noise the next normals; a reset without seed draws the next plant after the normals used."""
    randomization = DomainRandomization()
    noise = SensorNoise()
    env = PumaImpedanceEnv(randomization=True, sensor_noise=True)
    nominal = env.nominal_parameters
    twin = seeding.np_random(5)[0]
    for episode, steps in enumerate((30, 300)):
        obs_info = env.reset(seed=5) if episode == 0 else env.reset()
        k, R, L, links = (twin.uniform(*getattr(randomization, f), 6) for f in MOTOR_FIELDS)
        stiffness, offset = twin.uniform(*randomization.wall_stiffness), twin.uniform(*randomization.wall_position)
        p = env.plant_parameters
        np.testing.assert_allclose(p.motor.Km, nominal.motor.Km * k, rtol=1e-15)
        np.testing.assert_allclose(p.motor.Kb, nominal.motor.Kb * k, rtol=1e-15)
        np.testing.assert_allclose(p.motor.R, nominal.motor.R * R, rtol=1e-15)
        np.testing.assert_allclose(p.motor.L, nominal.motor.L * L, rtol=1e-15)
        np.testing.assert_allclose(p.link_mass_scale, links, rtol=1e-15)
        assert p.wall.stiffness == pytest.approx(nominal.wall.stiffness * stiffness, rel=1e-15)
        assert p.wall.position == pytest.approx(nominal.wall.position + offset, rel=1e-15)
        infos = [obs_info[1]] + [env.step(np.full(6, 2.0))[4] for _ in range(steps)]
        for info in infos:
            c, f = _twin_rows(twin, noise)
            np.testing.assert_allclose(info["current"] - info["current_true"], c, atol=1e-12)
            np.testing.assert_allclose(info["f_ext"] - info["f_ext_true"], f, atol=1e-12)


def test_vector_sub_envs_draw_the_plants_and_noise_of_their_own_seeds() -> None:
    """Sub-env ``i`` reset with seed ``s_i`` draws its plant and noise from its own generator, exactly as the
    documented order gives for that seed (no two sub-envs share a draw)."""
    seeds = [21, 22, 23]
    randomization = DomainRandomization()
    noise = SensorNoise()
    venv = PumaImpedanceVectorEnv(3, randomization=True, sensor_noise=True)
    _, info = venv.reset(seed=seeds)
    twins = [seeding.np_random(s)[0] for s in seeds]
    nominal = venv.nominal_parameters
    for i, twin in enumerate(twins):
        k, R, _, links = (twin.uniform(*getattr(randomization, f), 6) for f in MOTOR_FIELDS)
        stiffness, _ = twin.uniform(*randomization.wall_stiffness), twin.uniform(*randomization.wall_position)
        p = venv.plant_parameters[i]
        np.testing.assert_allclose(p.motor.Kb, nominal.motor.Kb * k, rtol=1e-15)
        np.testing.assert_allclose(p.motor.R, nominal.motor.R * R, rtol=1e-15)
        np.testing.assert_allclose(p.link_mass_scale, links, rtol=1e-15)
        assert p.wall.stiffness == pytest.approx(nominal.wall.stiffness * stiffness, rel=1e-15)
    infos = [info] + [venv.step(np.full((3, 6), 2.0))[4] for _ in range(300)]
    for info in infos:
        for i, twin in enumerate(twins):
            c, f = _twin_rows(twin, noise)
            np.testing.assert_allclose(info["current"][i] - info["current_true"][i], c, atol=1e-12)
            np.testing.assert_allclose(info["f_ext"][i] - info["f_ext_true"][i], f, atol=1e-12)
    venv.close()


def _noise_of_run(env, steps: int, vector: bool) -> tuple[np.ndarray, np.ndarray]:
    """The observed minus the true currents and forces over ``steps`` steps (the env reset when an episode ends)."""
    current, force = [], []
    action = np.full((env.num_envs, 6) if vector else 6, 3.0)
    for _ in range(steps):
        _, _, terminated, truncated, info = env.step(action)
        current.append(info["current"] - info["current_true"])
        force.append(info["f_ext"] - info["f_ext_true"])
        if not vector and (terminated or truncated):
            env.reset()
    return np.asarray(current).reshape(-1, 6), np.asarray(force).reshape(-1, 6)


@pytest.mark.parametrize("vector", [False, True])
def test_noise_has_the_documented_standard_deviation_and_zero_mean_per_signal(vector) -> None:
    """Default levels: every current and force component has noise of std 0.02 A / 1 N (each within 6 %, pooled
    within 2.5 %) and mean zero (5 sigma), and the six currents' noise is uncorrelated with the force's."""
    if vector:
        env = PumaImpedanceVectorEnv(4, sensor_noise=True)
        env.reset(seed=[1, 2, 3, 4])
        steps = 1500
    else:
        env = PumaImpedanceEnv(sensor_noise=True)
        env.reset(seed=1)
        steps = 6000
    current, force = _noise_of_run(env, steps, vector)
    n = len(current)
    for values, std in ((current, 0.02), (force, 1.0)):
        np.testing.assert_allclose(values.std(axis=0), std, rtol=6.0 / np.sqrt(2.0 * n))
        assert values.std() == pytest.approx(std, rel=0.025)
        assert np.all(np.abs(values.mean(axis=0)) < 5.0 * std / np.sqrt(n))
    corr = np.corrcoef(np.hstack([current, force]), rowvar=False)
    assert np.max(np.abs(corr[~np.eye(12, dtype=bool)])) < 5.0 / np.sqrt(n)
    if vector:  # the sub-envs' streams are distinct, uncorrelated
        per_env = current.reshape(steps, 4, 6)
        corr = np.corrcoef(per_env[:, :, 0].T)
        assert np.max(np.abs(corr[~np.eye(4, dtype=bool)])) < 5.0 / np.sqrt(steps)
    env.close()


@pytest.mark.parametrize("vector", [False, True])
def test_noise_is_only_on_the_measured_currents_and_force_and_info_keeps_the_true_values(vector, recorded_voltages):
    """Under the same voltages (the recorded run's, through the touch-down), the noisy env's observation equals the
    noise-free one's bit for bit outside ``current`` and ``f_ext``, every component of which differs, and its
    ``current_true``/``f_ext_true`` are the noise-free env's signals."""
    kwargs = dict(randomization={"motor_constant": None, "resistance": None, "inductance": None, "link_mass": None})

    def make(noise):
        extra = {"sensor_noise": {"current_std": 0.5, "force_std": 20.0}} if noise else {}
        if vector:
            env = PumaImpedanceVectorEnv(2, **kwargs, **extra)
            return env, env.reset(seed=[4, 5])
        env = PumaImpedanceEnv(**kwargs, **extra)
        return env, env.reset(seed=4)

    (clean, first_clean), (noisy, first_noisy) = make(False), make(True)
    noisy_slices = (OBS_INDEX["current"], OBS_INDEX["f_ext"])
    keep = np.ones(first_clean[0].shape[-1], dtype=bool)
    for sl in noisy_slices:
        keep[sl] = False
    actions = [np.stack([u, u]) if vector else u for u in recorded_voltages[:700]]
    pairs = [(first_clean, first_noisy)] + [(clean.step(a)[::4], noisy.step(a)[::4]) for a in actions]
    touched = False
    for (obs_c, info_c), (obs_n, info_n) in pairs:
        np.testing.assert_array_equal(obs_c[..., keep], obs_n[..., keep])
        np.testing.assert_array_equal(info_n["current_true"], info_c["current"])
        np.testing.assert_array_equal(info_n["f_ext_true"], info_c["f_ext"])
        for sl in noisy_slices:
            assert np.all(obs_c[..., sl] != obs_n[..., sl])
        touched = touched or bool(np.any(info_c["f_ext"][..., 0] > 1.0))
    assert touched  # (the wall was reached: the force compared was not only zeros)
    clean.close()
    noisy.close()


def test_noise_free_env_reports_no_true_signals_and_draws_the_same_first_plant() -> None:
    """Without sensor noise ``info`` has no ``*_true`` entries, and a seed's first plant is the noisy env's (the plant
    is drawn before the noise)."""
    quiet = PumaImpedanceEnv(randomization=True)
    noisy = PumaImpedanceEnv(randomization=True, sensor_noise=True)
    _, info = quiet.reset(seed=8)
    noisy.reset(seed=8)
    assert "current_true" not in info and "f_ext_true" not in info
    assert quiet.plant_parameters.as_dict() == noisy.plant_parameters.as_dict()
    assert quiet.simulator.noise is None


def test_registered_env_accepts_the_randomization_and_noise_arguments() -> None:
    """``gym.make`` passes ``randomization`` and ``sensor_noise`` through (a dict overrides the defaults)."""
    env = gym.make("PumaImpedance-v0", randomization={"wall_stiffness": (1.0, 1.0)}, sensor_noise={"force_std": 0.0})
    env.reset(seed=0)
    u = env.unwrapped
    assert u.plant_parameters.wall.stiffness == u.wall.stiffness
    assert u.simulator.noise.noise == SensorNoise(current_std=0.02, force_std=0.0)
    env.close()


def test_check_refuses_a_range_by_either_end_and_accepts_one_within_the_limits() -> None:
    """The extreme draws are the ends of each range: a bad high end or a bad low end alone is refused, by name."""
    near_top = PlantParameters(wall=WallParameters(position=1.9, stiffness=1e6))
    with pytest.raises(ValueError, match=r"randomization\.wall_stiffness.*at 1000"):
        DomainRandomization(wall_stiffness=(0.5, 1000.0), wall_position=None).check(near_top)
    with pytest.raises(ValueError, match=r"randomization\.wall_position.*at 0\.2"):
        DomainRandomization(wall_stiffness=None, wall_position=(-0.1, 0.2)).check(near_top)
    near_bottom = PlantParameters(wall=WallParameters(position=-1.9))
    with pytest.raises(ValueError, match=r"randomization\.wall_position.*at -0\.2"):
        DomainRandomization(wall_position=(-0.2, 0.05)).check(near_bottom)
    DomainRandomization(wall_stiffness=(0.0, 100.0), wall_position=(-0.1, 0.1)).check(near_top)  # 1e8 N/m, 2 m: fine


def test_a_rewind_with_another_generator_takes_nothing_back_from_it() -> None:
    """After a reseed (a new generator) the unused normals of the old one are not 'taken back' from the new one."""
    stream = NoiseStreams(SensorNoise(), 1, block=8)
    old, new, twin = np.random.default_rng(1), np.random.default_rng(2), np.random.default_rng(2)
    stream.begin(0, old)
    for _ in range(3):
        stream.add_one(np.zeros(6), np.zeros(6))
    stream.rewind(0, new)
    assert new.uniform() == twin.uniform()


@pytest.mark.parametrize("steps", [0, 5, 13])
def test_a_restored_noise_state_continues_the_stream_where_it_stood(steps) -> None:
    """``state``/``restore`` on a fresh stream and generator: the following noise is the twin's next normals."""
    noise = SensorNoise(0.1, 2.0)
    stream, rng, twin = NoiseStreams(noise, 2, block=6), np.random.default_rng(3), np.random.default_rng(3)
    stream.begin(1, rng)
    for _ in range(steps):
        stream.add(np.zeros((2, 6)), np.zeros((2, 6)), np.array([1]))
        _twin_rows(twin, noise)
    copy = NoiseStreams(noise, 2, block=6)
    copy.restore(1, np.random.default_rng(99), stream.state(1))
    for _ in range(10):
        current, force = np.zeros((2, 6)), np.zeros((2, 6))
        copy.add(current, force, np.array([1]))
        c, f = _twin_rows(twin, noise)
        np.testing.assert_array_equal(current[1], c)
        np.testing.assert_array_equal(force[1], f)


def test_check_refuses_link_factors_that_take_a_rotational_inertia_out_of_range() -> None:
    """``link_mass`` scales the principal moments with the mass: a light link of large inertia is refused."""
    from dataclasses import replace

    links = list(PUMA560_LINKS)
    links[2] = replace(links[2], mass=1.0, inertia=(200.0, 1.0, 1.0))
    with pytest.raises(ValueError, match=r"randomization\.link_mass.*DHLink\.inertia"):
        DomainRandomization(link_mass=(0.5, 6.0)).check(PlantParameters(), links)
    DomainRandomization(link_mass=(0.5, 4.0)).check(PlantParameters(), links)  # 800 kg m^2 at most: fine
