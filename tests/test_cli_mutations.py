"""Mutation-driven checks of the ``puma-impedance`` dispatcher, its command modules (train, evaluate, compare, demo),
the option helpers and the Gymnasium registration hook: what a user relies on that the other tests leave open."""

from __future__ import annotations

import os
import signal
import subprocess
import sys

import pytest

from agents.cli import build_parser, main
from controllers.experiments.options import CommandError


def _fake_command(monkeypatch, body):
    """Make ``puma-impedance train`` run ``body(args)`` instead of training (the parser is built per call)."""
    import agents.cli.train

    monkeypatch.setattr(agents.cli.train, "run", body)


def _one_error_line(capsys) -> str:
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err, err
    return err.strip()


def _parse_error(capsys, argv: list[str]) -> str:
    with pytest.raises(SystemExit) as exit_info:
        build_parser().parse_args(argv)
    assert exit_info.value.code == 2
    return _one_error_line(capsys)


# --- agents/cli/__init__.py: the dispatcher -----------------------------------------------------------------------
def test_a_multi_line_user_error_is_printed_as_one_line(tmp_path, monkeypatch, capsys) -> None:
    def body(args):
        raise CommandError("first line\n   second\tline  ")

    _fake_command(monkeypatch, body)
    assert main(["train", "--out", str(tmp_path / "r")]) == 2
    assert _one_error_line(capsys) == "puma-impedance train: error: first line second line"


def test_a_missing_file_is_its_reason_and_name_with_status_2(tmp_path, monkeypatch, capsys) -> None:
    missing = str(tmp_path / "hp.yml")

    def body(args):
        raise FileNotFoundError(2, "No such file or directory", missing)

    _fake_command(monkeypatch, body)
    assert main(["train", "--out", str(tmp_path / "r")]) == 2
    assert _one_error_line(capsys) == f"puma-impedance train: error: No such file or directory: {missing}"


def test_an_os_error_without_a_file_name_is_one_line_too(tmp_path, monkeypatch, capsys) -> None:
    def body(args):
        raise PermissionError("the disk said no")

    _fake_command(monkeypatch, body)
    assert main(["train", "--out", str(tmp_path / "r")]) == 2
    assert _one_error_line(capsys) == "puma-impedance train: error: the disk said no"


def test_ctrl_c_exits_130_and_sigterm_143_and_the_sigterm_handler_is_restored(tmp_path, monkeypatch, capsys) -> None:
    before = signal.getsignal(signal.SIGTERM)

    def ctrl_c(args):
        raise KeyboardInterrupt

    _fake_command(monkeypatch, ctrl_c)
    assert main(["train", "--out", str(tmp_path / "r")]) == 130
    assert capsys.readouterr().err.strip() == "puma-impedance train: interrupted"
    assert signal.getsignal(signal.SIGTERM) is before

    def killed(args):
        os.kill(os.getpid(), signal.SIGTERM)
        return 0  # (not reached: the handler raises first)

    _fake_command(monkeypatch, killed)
    assert main(["train", "--out", str(tmp_path / "r")]) == 143
    assert capsys.readouterr().err.strip() == "puma-impedance train: terminated"
    assert signal.getsignal(signal.SIGTERM) is before


def test_the_commands_own_exit_status_is_returned(tmp_path, monkeypatch) -> None:
    _fake_command(monkeypatch, lambda args: 7)
    assert main(["train", "--out", str(tmp_path / "r")]) == 7
    _fake_command(monkeypatch, lambda args: None)
    assert main(["train", "--out", str(tmp_path / "r")]) == 0


def test_debug_before_or_after_the_command_raises_the_user_error(tmp_path, monkeypatch) -> None:
    def body(args):
        raise CommandError("boom")

    _fake_command(monkeypatch, body)
    for argv in (["--debug", "train", "--out", str(tmp_path / "r")], ["train", "--out", str(tmp_path / "r"), "--debug"]):
        with pytest.raises(CommandError, match="boom"):
            main(argv)


# --- agents/cli/_common.py ------------------------------------------------------------------------------------------
def test_set_with_an_empty_key_is_refused(tmp_path, capsys) -> None:
    from agents.cli._common import parse_overrides

    with pytest.raises(ValueError, match="KEY=VALUE"):
        parse_overrides(["=1"])
    assert main(["train", "--set", "=1", "--out", str(tmp_path / "r")]) == 2
    assert "KEY=VALUE" in _one_error_line(capsys)
    assert not (tmp_path / "r").exists()


def test_seeds_that_name_no_seed_or_repeat_one_are_refused_while_parsing(capsys) -> None:
    """Refused by the option's type (before the study is set up), not later by the study's config."""
    for text in (",", " , "):
        assert "at least one seed" in _parse_error(capsys, ["compare", "--seeds", text])
    assert "distinct" in _parse_error(capsys, ["compare", "--seeds", "2,1,2"])


# --- agents/cli/compare.py ------------------------------------------------------------------------------------------
@pytest.fixture
def compare_seen(monkeypatch):
    import agents.compare

    seen = {}

    def fake(config, overwrite):
        seen["config"], seen["overwrite"] = config, overwrite

    monkeypatch.setattr(agents.compare, "run_compare", fake)
    return seen


def test_compare_passes_overwrite_on_only_when_asked(tmp_path, compare_seen) -> None:
    assert main(["compare", "--quick", "--out", str(tmp_path / "c")]) == 0
    assert compare_seen["overwrite"] is False
    assert main(["compare", "--quick", "--overwrite", "--out", str(tmp_path / "c")]) == 0
    assert compare_seen["overwrite"] is True


def test_compare_names_are_checked_while_parsing_and_empty_means_none(tmp_path, capsys, compare_seen) -> None:
    for option in ("--algos", "--bases", "--trainings", "--smooth-bases"):
        assert option in _parse_error(capsys, ["compare", option, "bogus"]), option
    assert main(["compare", "--quick", "--smooth-bases", "", "--bases", "fs", "--out", str(tmp_path / "c")]) == 0
    assert tuple(compare_seen["config"].smooth_bases) == () and tuple(compare_seen["config"].bases) == ("fs",)


def test_compare_algo_budget_of_an_algorithm_outside_the_study_is_refused(tmp_path, capsys, compare_seen) -> None:
    from agents.compare import QUICK

    assert "td3" not in QUICK["algos"]
    assert main(["compare", "--quick", "--eval-freq", "td3=10", "--out", str(tmp_path / "c")]) == 2
    assert "--eval-freq td3" in _one_error_line(capsys) and "config" not in compare_seen


def test_compare_num_cpus_with_the_serial_executor_is_refused_before_the_study(tmp_path, capsys, compare_seen) -> None:
    """(The existing refusal test would run the whole quick study if this check went missing.)"""
    assert main(["compare", "--quick", "--executor", "serial", "--num-cpus", "2", "--out", str(tmp_path / "c")]) == 2
    assert "--num-cpus" in _one_error_line(capsys) and compare_seen == {}
    assert main(["compare", "--quick", "--executor", "serial", "--out", str(tmp_path / "c")]) == 0


# --- agents/cli/train.py -------------------------------------------------------------------------------------------
def test_train_exits_130_when_its_run_was_interrupted_and_0_when_complete(tmp_path, monkeypatch, capsys) -> None:
    from types import SimpleNamespace

    import agents.training
    from agents.training import RunInfo

    status = {}

    def fake(config):
        info = RunInfo(algo=config.algo, base=config.base, scale=None, action_repeat=10, env_kwargs={}, seed=0,
                       timesteps=5, wall_clock=1.0, status=status["value"])  # fmt: skip
        return SimpleNamespace(info=info, eval_timesteps=[], eval_returns=[], model_path=config.out / "model.zip",
                               run_dir=config.out)  # fmt: skip

    monkeypatch.setattr(agents.training, "train", fake)
    for value, code in (("interrupted", 130), ("complete", 0)):
        status["value"] = value
        assert main(["train", "--out", str(tmp_path / "r")]) == code
        assert f"(status {value})" in capsys.readouterr().out


# --- agents/cli/evaluate.py -----------------------------------------------------------------------------------------
@pytest.fixture
def evaluate_calls(monkeypatch):
    import agents.evaluation

    calls = []

    def fake(*args):
        calls.append(args)
        return {}, "| table |"

    monkeypatch.setattr(agents.evaluation, "evaluate_to_files", fake)
    return calls


def test_evaluate_refuses_to_replace_a_previous_evaluation_unless_overwrite(tmp_path, capsys, evaluate_calls) -> None:
    out = tmp_path / "eval"
    out.mkdir()
    (out / "evaluation.md").write_text("my results")
    assert main(["evaluate", "--policy", "fs", "--out", str(out)]) == 2
    err = _one_error_line(capsys)
    assert "evaluation.md" in err and "--overwrite" in err
    assert evaluate_calls == [] and (out / "evaluation.md").read_text() == "my results"
    assert main(["evaluate", "--policy", "fs", "--out", str(out), "--overwrite"]) == 0
    assert len(evaluate_calls) == 1 and evaluate_calls[0][4] == out


def test_evaluate_passes_every_option_on(tmp_path, capsys, evaluate_calls) -> None:
    model = str(tmp_path / "model.zip")
    argv = ["evaluate", "--policy", model, "--episodes", "3", "--seed", "11", "--base", "voltage", "--algo", "td3",
            "--conditions", "soft_wall"]  # fmt: skip
    assert main(argv) == 0
    assert evaluate_calls == [(model, 3, 11, ["soft_wall"], None, "voltage", "td3")]
    assert "| table |" in capsys.readouterr().out


# --- controllers/experiments/demo.py --------------------------------------------------------------------------------
@pytest.fixture
def short_demo(monkeypatch):
    """``gym.make`` of a 30-step episode, recording the seeds the demo resets with."""
    import gymnasium

    make, seeds = gymnasium.make, []

    def short(env_id, **kwargs):
        env = make(env_id, max_episode_steps=30, **kwargs)
        reset = env.reset

        def recorded(**kw):
            seeds.append(kw.get("seed"))
            return reset(**kw)

        env.reset = recorded
        return env

    monkeypatch.setattr(gymnasium, "make", short)
    return seeds


@pytest.mark.filterwarnings("ignore::RuntimeWarning")  # (30 steps: no error after the first second to average)
def test_demo_overwrite_replaces_a_different_plot_and_the_seed_reaches_the_reset(tmp_path, capsys, short_demo) -> None:
    out = tmp_path / "demo"
    out.mkdir()
    (out / "demo.png").write_bytes(b"my plot")
    assert main(["demo", "--out", str(out), "--seed", "5", "--overwrite"]) == 0
    assert (out / "demo.png").read_bytes().startswith(b"\x89PNG")
    assert short_demo == [5]
    assert "episode of 30 steps" in capsys.readouterr().out


def test_demo_refuses_a_file_as_out_before_making_the_env(tmp_path, capsys, monkeypatch) -> None:
    import gymnasium

    def no_env(*args, **kwargs):
        raise AssertionError("the episode ran before --out was checked")

    monkeypatch.setattr(gymnasium, "make", no_env)
    blocker = tmp_path / "file"
    blocker.write_text("x")
    assert main(["demo", "--out", str(blocker)]) == 2
    assert "is a file" in _one_error_line(capsys) and blocker.read_text() == "x"


# --- puma_impedance_hook.py -----------------------------------------------------------------------------------------
def test_install_after_gymnasium_is_imported_registers_at_once(monkeypatch) -> None:
    import gymnasium  # noqa: F401  (gymnasium.envs is imported)
    from gymnasium.envs.registration import registry

    import puma_impedance_hook

    monkeypatch.delitem(registry, puma_impedance_hook.ENV_ID)
    puma_impedance_hook.install()
    spec = registry[puma_impedance_hook.ENV_ID]
    assert spec.entry_point == "puma_impedance_env.env:PumaImpedanceEnv" and spec.max_episode_steps == 4000


def test_the_import_hook_is_installed_once_and_leaves_after_registering() -> None:
    code = (
        "import sys, puma_impedance_hook as h\n"
        "def hooks(): return sum(isinstance(f, h._RegisterAfterGymnasium) for f in sys.meta_path)\n"
        "h.install(); h.install()\n"
        "print(hooks())\n"
        "import gymnasium\n"
        "from gymnasium.envs.registration import registry\n"
        "print(hooks(), h.ENV_ID in registry)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.split() == ["1", "0", "True"]


# --- found on unmodified code (mended) ------------------------------------------------------------------------------
def test_input_paths_with_a_tilde_the_shell_left_alone_are_the_home_folder(tmp_path, monkeypatch) -> None:
    """``--hyperparams=~/hp.yml`` and ``evaluate --policy=~/model.zip`` read from HOME, as ``--out=~/...`` writes
    there; a controller's name stays a name, and an empty path is refused by the parser."""
    from pathlib import Path

    from agents.hyperparams import HYPERPARAMS_DIR, load_hyperparams

    monkeypatch.setenv("HOME", str(tmp_path))
    (tmp_path / "hp.yml").write_text((Path(HYPERPARAMS_DIR) / "sac.yml").read_text())
    args = build_parser().parse_args(["train", "--out", str(tmp_path / "r"), "--hyperparams=~/hp.yml"])
    assert args.hyperparams == tmp_path / "hp.yml"
    load_hyperparams("sac", args.hyperparams)  # (the file exists: ~ is HOME)
    assert build_parser().parse_args(["evaluate", "--policy=~/run/model.zip"]).policy == str(tmp_path / "run" / "model.zip")
    assert build_parser().parse_args(["evaluate", "--policy", "fs"]).policy == "fs"
    with pytest.raises(SystemExit) as exc:
        build_parser().parse_args(["train", "--out", str(tmp_path / "r"), "--hyperparams", " "])
    assert exc.value.code == 2
