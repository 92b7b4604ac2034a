"""The package metadata agrees with itself: version, license and Python versions in pyproject, CITATION.cff, LICENSE."""

from __future__ import annotations

import re
import tomllib
from pathlib import Path

import pytest
import yaml

ROOT = Path(__file__).resolve().parent.parent
PYPROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]


def test_citation_matches_pyproject():
    citation = yaml.safe_load((ROOT / "CITATION.cff").read_text())
    assert citation["cff-version"] == "1.2.0" and citation["type"] == "software"
    assert citation["version"] == PYPROJECT["version"]
    assert citation["license"] == PYPROJECT["license"]["text"] == "MIT"
    assert [a["name"] for a in citation["authors"]] == [a["name"] for a in PYPROJECT["authors"]]
    titles = [ref["title"] for ref in citation["references"]]
    assert "Impedance Control of Robots Using Revisited Voltage Control Strategy" in titles


def test_license_is_the_declared_mit_text():
    text = (ROOT / "LICENSE").read_text()
    assert text.startswith("MIT License")
    assert re.search(r"Copyright \(c\) \d{4} puma-impedance developers", text)
    assert "Permission is hereby granted, free of charge" in text
    assert "License :: OSI Approved :: MIT License" in PYPROJECT["classifiers"]


def test_python_classifiers_start_at_requires_python():
    versions = sorted(
        (int(m.group(1)), int(m.group(2)))
        for c in PYPROJECT["classifiers"]
        if (m := re.fullmatch(r"Programming Language :: Python :: (\d+)\.(\d+)", c))
    )
    assert versions == [(3, 11), (3, 12), (3, 13)]
    assert PYPROJECT["requires-python"] == f">={versions[0][0]}.{versions[0][1]}"


# --- agents.envs: the conditions' kwargs, the SeedCycle's order, the seed ranges; the env's registration
def _plant(env, seed=None):  # noqa: ANN001, ANN202
    return env.reset(seed=seed)[1]["plant_parameters"]


def test_seed_cycle_takes_the_listed_seeds_in_order_and_leaves_explicit_seeds_alone():
    import gymnasium as gym

    from agents.envs import SeedCycle

    reference = gym.make("PumaImpedance-v0", randomization=True)
    seeds = [11, 12, 13]
    expected = {s: _plant(reference, s) for s in (*seeds, 5)}
    assert len({str(p) for p in expected.values()}) == 4  # (the seeds give different plants)
    env = SeedCycle(gym.make("PumaImpedance-v0", randomization=True), seeds)
    assert env.seeds == seeds
    got = [_plant(env) for _ in range(2)]
    assert _plant(env, 5) == expected[5]  # an explicit seed is used as given ...
    got += [_plant(env) for _ in range(4)]  # ... and does not advance the cycle
    assert got == [expected[s] for s in (11, 12, 13, 11, 12, 13)]


def test_condition_kwargs_are_fresh_copies_and_an_unknown_condition_is_refused():
    import pytest

    from agents.envs import CONDITIONS, condition_kwargs

    kwargs = condition_kwargs("beyond_ranges")
    kwargs["randomization"]["resistance"] = (9.0, 9.0)
    kwargs["extra"] = 1
    assert condition_kwargs("beyond_ranges")["randomization"]["resistance"] == (1.4, 1.4)
    assert "extra" not in condition_kwargs("beyond_ranges")
    assert CONDITIONS == ("nominal", "randomized", "stiff_wall", "soft_wall", "beyond_ranges")
    with pytest.raises(ValueError, match="condition must be one of nominal, randomized"):
        condition_kwargs("windy")


def test_only_the_stochastic_conditions_differ_from_seed_to_seed():
    """``compare`` runs one episode of a deterministic condition: its plant and first observation must not depend on the seed."""
    import gymnasium as gym
    import numpy as np

    from agents.envs import CONDITIONS, STOCHASTIC_CONDITIONS, condition_kwargs

    for condition in CONDITIONS:
        env = gym.make("PumaImpedance-v0", **condition_kwargs(condition))
        (obs1, info1), (obs2, info2) = env.reset(seed=1), env.reset(seed=2)
        same = info1["plant_parameters"] == info2["plant_parameters"] and np.array_equal(obs1, obs2)
        assert same is (condition not in STOCHASTIC_CONDITIONS), condition
    assert STOCHASTIC_CONDITIONS == ("randomized",)


def test_the_training_seed_range_stays_below_the_evaluation_seeds():
    """Training env i of seed S is seeded S + i (S <= MAX_TRAINING_SEED, i < MAX_ENVS): below both evaluation ranges."""
    from agents.envs import EVAL_CALLBACK_SEED, HELD_OUT_SEED, MAX_TRAINING_SEED
    from agents.training import MAX_ENVS

    largest_training_seed = MAX_TRAINING_SEED + MAX_ENVS - 1
    assert largest_training_seed < EVAL_CALLBACK_SEED < HELD_OUT_SEED
    assert (MAX_TRAINING_SEED, EVAL_CALLBACK_SEED, HELD_OUT_SEED) == (99_999, 900_000, 1_000_000)  # (as documented)


def test_the_evalcallback_seeds_stay_below_the_held_out_seeds_at_every_accepted_episode_count(tmp_path):
    """An EvalCallback evaluation of E episodes resets with 900,000 + j, j < E: every accepted E keeps them below the
    held-out 1,000,000 + S; train, its CLI and compare refuse one episode more, by name, before anything is written."""
    import subprocess
    import sys

    from agents.compare import CompareConfig
    from agents.envs import EVAL_CALLBACK_SEED, HELD_OUT_SEED, MAX_EVAL_CALLBACK_EPISODES
    from agents.training import TrainConfig

    assert EVAL_CALLBACK_SEED + MAX_EVAL_CALLBACK_EPISODES - 1 < HELD_OUT_SEED
    assert TrainConfig(out=tmp_path / "a", eval_episodes=MAX_EVAL_CALLBACK_EPISODES).eval_episodes == MAX_EVAL_CALLBACK_EPISODES
    assert CompareConfig(out=tmp_path / "b", eval_episodes=MAX_EVAL_CALLBACK_EPISODES).eval_episodes == MAX_EVAL_CALLBACK_EPISODES
    for make in (TrainConfig, CompareConfig):
        with pytest.raises(ValueError, match=r"eval_episodes must be an integer in \[1, 100,000\]"):
            make(out=tmp_path / "c", eval_episodes=MAX_EVAL_CALLBACK_EPISODES + 1)
    done = subprocess.run([sys.executable, "-m", "agents.cli", "train", "--eval-episodes", "100001", "--out", str(tmp_path / "d")],
                          capture_output=True, text=True)  # fmt: skip
    assert done.returncode == 2 and "--eval-episodes" in done.stderr and "100,000" in done.stderr
    assert not any(tmp_path.iterdir())


def test_the_registration_is_the_documented_one_and_idempotent():
    import warnings

    import gymnasium as gym

    from puma_impedance_env import registration

    assert registration.ENV_ID == "PumaImpedance-v0"
    spec = gym.spec("PumaImpedance-v0")
    assert spec.entry_point == "puma_impedance_env.env:PumaImpedanceEnv"
    assert spec.vector_entry_point == "puma_impedance_env.vector_env:PumaImpedanceVectorEnv"
    assert spec.max_episode_steps == 4000
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # (registering again would warn that it overrides the env)
        registration.register_envs()
    assert gym.spec("PumaImpedance-v0") is spec


def test_make_env_and_make_residual_env_apply_the_conditions_documented_plants():
    import gymnasium as gym

    from agents.envs import condition_kwargs, make_env, make_residual_env

    nominal = _plant(gym.make("PumaImpedance-v0"), 0)["wall"]
    for condition, (stiffness, position) in {"stiff_wall": (2.0e4, 0.53), "soft_wall": (2.0e3, 0.56)}.items():
        documented = _plant(gym.make("PumaImpedance-v0", wall_stiffness=stiffness, wall_position=position), 0)
        assert documented["wall"] != nominal
        for env in (make_env(condition_kwargs(condition)),
                    make_residual_env({"base": "voltage"}, condition_kwargs(condition))):  # fmt: skip
            assert _plant(env, 0) == documented, condition
            assert env.spec.max_episode_steps == 4000 or env.unwrapped.spec.max_episode_steps == 4000
    assert _plant(make_residual_env({"base": "fs"}), 0)["wall"] == nominal
