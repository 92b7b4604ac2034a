"""Every command's ``--help`` runs and states the defaults the code uses (from the same constants)."""

from __future__ import annotations

import re
import subprocess
import sys

import pytest

from agents.cli import COMMANDS, main


@pytest.fixture
def help_of(capsys, monkeypatch):
    """``puma-impedance <command> --help`` as one line of text (wide terminal: no wrapping)."""
    monkeypatch.setenv("COLUMNS", "2000")

    def run(*argv: str) -> str:
        with pytest.raises(SystemExit) as exit_info:
            main([*argv, "--help"])
        assert exit_info.value.code == 0
        out = capsys.readouterr().out
        return " ".join(out.split())

    return run


@pytest.mark.parametrize("command", list(COMMANDS))
def test_every_help_runs_and_is_clean(help_of, command):
    text = help_of(command)
    assert text.startswith(f"usage: puma-impedance {command}")
    assert "%%" not in text and "%(" not in text  # every % went through argparse's formatting
    assert not re.search(r"\b(hours?|minutes?)\b", text)  # no wall-clock claims


def test_top_level_help_lists_every_command(help_of):
    text = help_of()
    for command in COMMANDS:
        assert f" {command} " in text
    assert "95 % CI" in text and "%%" not in text


def test_compare_help_states_the_presets(help_of):
    from agents.compare import DEFAULT, QUICK, VARIANTS

    text = help_of("compare")
    for preset in (DEFAULT, QUICK):
        budget = ",".join(f"{a}={v}" for a, v in preset["timesteps"].items())
        assert f"agent steps per run {budget}" in text
        assert f"seeds {','.join(str(s) for s in preset['seeds'])}" in text
        assert f"{preset['n_envs']} batched training envs" in text
    assert f"(default: {DEFAULT['episodes']}; --quick: {QUICK['episodes']})" in text
    assert f"(default: {','.join(DEFAULT['algos'])}; --quick: {','.join(QUICK['algos'])})" in text
    assert f"learning_starts={QUICK['overrides']['sac']['learning_starts']}" in text
    assert f"action_repeat {VARIANTS['smooth'].action_repeat}" in text
    for condition in ("stiff_wall", "soft_wall", "beyond_ranges"):
        assert condition in text


def test_bench_help_states_its_presets_and_where_targets_are_defined(help_of):
    from agents import bench

    text = help_of("bench")
    assert f"(default: {bench.DEFAULT_REPEATS}; --quick: {bench.QUICK_REPEATS})" in text
    assert f"(default: {bench.DEFAULT_BLOCK_SECONDS:g}; --quick: {bench.QUICK_BLOCK_SECONDS:g})" in text
    assert "(default: " + " ".join(map(str, bench.DEFAULT_NUM_ENVS)) in text
    assert f"defined at N = {bench.DEFAULT_NUM_ENVS[-1]}" in text
    for name, (op, bound, _) in bench.TARGETS.items():
        assert f"{name} {op} {bound:g}" in text


def test_train_and_evaluate_help_state_their_defaults(help_of):
    from agents.envs import HELD_OUT_SEED
    from agents.hyperparams import ALGORITHMS
    from agents.residual import BASE_NAMES
    from agents.training import TrainConfig
    from controllers import CONTROLLERS

    train = help_of("train")
    assert "Train one of " + ", ".join(a.upper() for a in ALGORITHMS) in train
    assert f"agent steps between evaluations (default: {TrainConfig.eval_freq})" in train
    assert f"(default: {TrainConfig.eval_episodes})" in train
    assert f"(default: {TrainConfig.checkpoint_freq})" in train
    assert "{" + ",".join(BASE_NAMES) + "}" in train
    evaluate = help_of("evaluate")
    assert f"seed {HELD_OUT_SEED:,} + SEED + j" in evaluate and "95 % CI" in evaluate
    for name in CONTROLLERS:
        assert repr(name) in evaluate


def test_classical_commands_help_state_their_defaults(help_of):
    from controllers import CONTROLLERS
    from controllers.experiments import demo, reproduce, robustness
    from puma_impedance_env.randomization import DomainRandomization

    text = help_of("demo")
    assert f"OUT/{demo.PLOT_NAME}" in text and CONTROLLERS[demo.CONTROLLER].label in text
    text = help_of("reproduce")
    for name in reproduce.RUNS:
        assert f"{name} ({CONTROLLERS[name].label})" in text
    text = help_of("robustness")
    assert f"(default: {robustness.DEFAULT_EPISODES})" in text and f"(default: {robustness.DEFAULT_SEED})" in text
    ranges = DomainRandomization()
    for name, _ in robustness.RANGE_OPTIONS:
        lo, hi = getattr(ranges, name)
        assert re.search(rf"--{name.replace('_', '-')} LO HI [^-]*\(default: {lo:g} {hi:g}\)", text)


def test_console_help_of_a_subcommand_in_a_fresh_interpreter():
    out = subprocess.run([sys.executable, "-m", "agents.cli", "evaluate", "--help"], capture_output=True, text=True)
    assert out.returncode == 0 and "95 % CI" in out.stdout and "%%" not in out.stdout
