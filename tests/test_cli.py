"""The command line: user errors are one line with status 2, nothing is written before the options are checked,
train never loses or mixes up work (non-empty --out, run.json first, Ctrl-C), model files get clear messages."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
import zipfile

import pytest

from agents.cli import main

#: a SAC run that learns from its 10th agent step (each run in these tests is a few seconds)
SAC_FAST = ["--algo", "sac", "--no-progress-bar", "--eval-freq", "100000", "--set", "learning_starts=10",
            "--set", "buffer_size=1000", "--set", "batch_size=16"]  # fmt: skip


def _error_line(capsys, argv: list[str], command: str) -> str:
    """Run ``puma-impedance argv``; it must fail with status 2 and one line ``puma-impedance <command>: error: ...``."""
    with pytest.raises(SystemExit) as exit_info:
        status = main(argv)
        raise SystemExit(status)
    assert exit_info.value.code == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "Traceback" not in err, err
    assert err.startswith(f"puma-impedance {command}: error: "), err
    return err


@pytest.mark.parametrize(
    "argv, command, named",
    [
        (["train", "--timesteps", "-5"], "train", "--timesteps"),
        (["train", "--scale", "-5"], "train", "--scale"),
        (["train", "--n-envs", "0"], "train", "--n-envs"),
        (["train", "--set", "bogus=1"], "train", "bogus"),
        (["train", "--set", "learning_rate"], "train", "KEY=VALUE"),
        (["train", "--set", "gamma=[1"], "train", "gamma"),
        (["train", "--hyperparams", "missing.yml"], "train", "missing.yml"),
        (["train", "--set", "learning_rate=abc"], "train", "learning_rate"),
        (["train", "--set", "gamma=2"], "train", "gamma"),
        (["train", "--set", "batch_size=-1"], "train", "batch_size"),
        (["train", "--set", "train_freq=0"], "train", "train_freq"),
        (["train", "--set", "use_sde=maybe"], "train", "use_sde"),
        (["compare", "--set", "sac:train_freq=0", "--quick"], "compare", "train_freq"),
        (["evaluate", "--policy", "fs", "--episodes", "1000000000"], "evaluate", "--episodes"),
        (["compare", "--set", "bogus:lr=1", "--quick"], "compare", "bogus"),
        (["compare", "--set", "sac:gamma=3", "--quick"], "compare", "gamma"),
        (["compare", "--set", "lr=1", "--quick"], "compare", "lr"),
        (["evaluate", "--policy", "fs", "--episodes", "0"], "evaluate", "--episodes"),
        (["evaluate", "--policy", "pid"], "evaluate", "policy"),
        (["bench", "--num-envs", "0"], "bench", "--num-envs"),
        (["robustness", "--episodes", "0"], "robustness", "--episodes"),
        (["robustness", "--episodes", "1", "--wall-stiffness", "2", "1"], "robustness", "wall_stiffness"),
        (["robustness", "--episodes", "1", "--controllers", "fs,fs"], "robustness", "distinct"),
        (["robustness", "--episodes", "1", "--controllers", ","], "robustness", "controllers"),
        (["train", "--seed", "4294967296"], "train", "--seed"),
        (["train", "--seed", "100000"], "train", "99,999"),
        (["compare", "--seeds", "0,100000", "--quick"], "compare", "99,999"),
        (["train", "--timesteps", "100000000000000"], "train", "--timesteps"),
        (["train", "--set", "action_noise=1"], "train", "action_noise"),
        (["train", "--set", "train_freq=[1, episode]", "--n-envs", "2"], "train", "train_freq"),
        (["train", "--out", ""], "train", "--out"),
        (["compare", "--seeds", "0,-1", "--quick"], "compare", "seeds"),
        (["compare", "--quick", "--executor", "serial", "--address", "127.0.0.1:1"], "compare", "address"),
        (["robustness", "--episodes", "1", "--workers", "2", "--address", "127.0.0.1:1"], "robustness", "--workers"),
        (["robustness", "--episodes", "1", "--executor", "serial", "--workers", "2"], "robustness", "--executor"),
        (["robustness", "--episodes", "1", "--address", "127.0.0.1:1"], "robustness", "--address 127.0.0.1:1"),
        (["robustness", "--episodes", "1", "--address", "no-port"], "robustness", "host:port"),
        (["evaluate", "--policy", "fs", "--algo", "sac"], "evaluate", "--algo"),
        (["evaluate", "--policy", "fs", "--only-randomized", "--conditions", "stiff_wall"], "evaluate", "--only-randomized"),
        (["evaluate", "--policy", "fs", "--conditions", "nominal,nominal"], "evaluate", "distinct"),
        (["evaluate", "--policy", "fs", "--out", ""], "evaluate", "--out"),
        (["demo", "--out", ""], "demo", "--out"),
        (["bench", "--quick", "--json", ""], "bench", "--json"),
        (["train", "--action-repeat", "21"], "train", "[1, 20]"),
        (["compare", "--seeds", "a", "--quick"], "compare", "comma-separated integers"),
        (["compare", "--seeds", "1,1", "--quick"], "compare", "distinct"),
        (["compare", "--quick", "--algos", "sac", "--set", "ppo:n_steps=100"], "compare", "--algos"),
        (["compare", "--quick", "--executor", "serial", "--num-cpus", "2"], "compare", "--num-cpus"),
        (["bench", "--quick", "--plot", "bench.txt"], "bench", "--plot"),
    ],
)
def test_user_errors_are_one_line_with_status_2_and_write_nothing(tmp_path, capsys, argv, command, named) -> None:
    out = tmp_path / "run"
    if command in ("train", "robustness", "compare"):
        argv = argv + ["--out", str(out)]
    err = _error_line(capsys, argv, command)
    assert named in err
    assert not out.exists()


def test_no_folder_is_created_for_a_refused_command_and_no_file_replaced_unasked(tmp_path, capsys) -> None:
    nested = tmp_path / "a" / "b" / "c"
    _error_line(capsys, ["robustness", "--episodes", "1", "--controllers", "bogus", "--out", str(nested)], "robustness")
    assert not (tmp_path / "a").exists() and sorted(tmp_path.iterdir()) == []
    (tmp_path / "demo").mkdir()
    (tmp_path / "demo" / "demo.png").write_text("my plot")
    err = _error_line(capsys, ["demo", "--out", str(tmp_path / "demo")], "demo")
    assert "--overwrite" in err and (tmp_path / "demo" / "demo.png").read_text() == "my plot"
    (tmp_path / "res.json").write_text("mine")
    err = _error_line(capsys, ["bench", "--quick", "--json", str(tmp_path / "res.json")], "bench")
    assert "--json" in err and "--overwrite" in err and (tmp_path / "res.json").read_text() == "mine"
    blocker = tmp_path / "file"
    blocker.write_text("x")
    err = _error_line(capsys, ["evaluate", "--policy", "fs", "--out", str(blocker / "sub")], "evaluate")
    assert "--out" in err and "is a file" in err


def test_train_overwrite_keeps_the_previous_run_when_the_new_one_is_refused(tmp_path, capsys) -> None:
    out = tmp_path / "run"
    out.mkdir()
    (out / "eval").mkdir()
    (out / "eval" / "mine.txt").write_text("mine")
    err = _error_line(capsys, ["train", "--out", str(out), "--overwrite", *SAC_FAST], "train")
    assert "no run.json" in err and (out / "eval" / "mine.txt").read_text() == "mine"  # not a run: nothing removed
    (out / "run.json").write_text(json.dumps({"base": "voltage"}))
    (out / "model.zip").write_bytes(b"the old model")
    before = {p.relative_to(out): p.read_bytes() for p in out.rglob("*") if p.is_file()}
    argv = ["train", "--out", str(out), "--overwrite", "--timesteps", "20", *SAC_FAST, "--set", "policy_kwargs={net_arch: [-4]}"]
    err = _error_line(capsys, argv, "train")
    assert "SAC" in err
    assert {p.relative_to(out): p.read_bytes() for p in out.rglob("*") if p.is_file()} == before
    assert sorted(p.name for p in out.iterdir()) == ["eval", "model.zip", "run.json"]  # (no set-aside folder left)


def test_train_overwrite_interrupted_before_training_keeps_the_previous_run(tmp_path, monkeypatch, capsys) -> None:
    """One Ctrl-C while the new run is being set up (before its first step): the previous run is put back as it was,
    and the command exits 130 (a Ctrl-C after training started saves the new run instead)."""
    import agents.training

    out = tmp_path / "run"
    assert main(["train", "--out", str(out), "--timesteps", "20", *SAC_FAST]) == 0
    before = {p.relative_to(out): p.read_bytes() for p in out.rglob("*") if p.is_file()}
    enter = agents.training._Interrupt.__enter__

    def interrupted_at_once(self):  # (the first Ctrl-C arrives while the run is set up)
        interrupt = enter(self)
        os.kill(os.getpid(), signal.SIGINT)
        return interrupt

    monkeypatch.setattr(agents.training._Interrupt, "__enter__", interrupted_at_once)
    assert main(["train", "--out", str(out), "--overwrite", "--timesteps", "20", *SAC_FAST]) == 130
    assert "interrupted" in capsys.readouterr().err
    assert {p.relative_to(out): p.read_bytes() for p in out.rglob("*") if p.is_file()} == before


def test_an_interrupted_training_job_of_a_serial_study_is_not_a_finished_job(monkeypatch) -> None:
    """Ctrl-C in a serial compare stops the training of its job: the job must end the study, not count as done."""
    from types import SimpleNamespace

    import agents.training
    from agents import compare
    from agents.compare import QUICK, CompareConfig

    config = CompareConfig(out="x", executor="serial", **{k: v for k, v in QUICK.items() if k != "overrides"})
    job = next(j for j in config.jobs() if j.kind == "residual")
    monkeypatch.setattr(agents.training, "train", lambda cfg: SimpleNamespace(info=SimpleNamespace(status="interrupted")))
    with pytest.raises(KeyboardInterrupt):
        compare.run_job(job)


def test_hyperparameter_files_are_range_checked() -> None:
    from agents.hyperparams import ZooHyperparams

    base = {"n_timesteps": 2e5, "policy": "MlpPolicy"}
    assert ZooHyperparams.from_dict("sac", base).n_timesteps == 200_000
    for entry, named in (({"n_timesteps": 0}, "n_timesteps"), ({"n_timesteps": -5}, "n_timesteps"),
                         ({"n_timesteps": 10.5}, "n_timesteps"), ({"n_envs": 0}, "n_envs"), ({"n_envs": -3}, "n_envs"),
                         ({"noise_type": "normal", "noise_std": -1}, "noise_std"), ({"action_noise": 0.1}, "action_noise")):  # fmt: skip
        with pytest.raises(ValueError, match=named):
            ZooHyperparams.from_dict("td3", {**base, **entry})


def test_evaluate_algo_must_agree_with_the_run_record(tmp_path) -> None:
    from agents.training import load_run

    model = tmp_path / "model.zip"
    with zipfile.ZipFile(model, "w") as archive:
        archive.writestr("data", "{}")
        archive.writestr("policy.pth", b"")
    (tmp_path / "run.json").write_text(json.dumps({"algo": "ppo", "base": "fs", "scale": None, "action_repeat": 10,
                                                   "env_kwargs": {}, "seed": 0, "timesteps": 1}))  # fmt: skip
    with pytest.raises(ValueError, match="--algo sac: .*records a PPO run"):
        load_run(model, "sac")


def test_missing_corrupt_and_foreign_model_files_have_their_own_messages(tmp_path, capsys) -> None:
    err = _error_line(capsys, ["evaluate", "--policy", str(tmp_path / "missing.zip")], "evaluate")
    assert "not found" in err
    corrupt = tmp_path / "corrupt.zip"
    corrupt.write_bytes(b"PK\x03\x04 not really a zip")
    (tmp_path / "run.json").write_text("{}")  # (a record beside it must not hide the problem)
    err = _error_line(capsys, ["evaluate", "--policy", str(corrupt)], "evaluate")
    assert "not a Stable-Baselines3 model" in err and "zip" in err and "run.json" not in err
    foreign = tmp_path / "foreign.zip"
    with zipfile.ZipFile(foreign, "w") as archive:
        archive.writestr("readme.txt", "hello")
    err = _error_line(capsys, ["evaluate", "--policy", str(foreign)], "evaluate")
    assert "not a Stable-Baselines3 model" in err and "readme.txt" in err
    folder = tmp_path / "dir.zip"
    folder.mkdir()
    assert "is a folder" in _error_line(capsys, ["evaluate", "--policy", str(folder)], "evaluate")
    # a model of another env (SB3's own, on Pendulum-v1), whole and cut in half
    from stable_baselines3 import SAC

    pendulum = tmp_path / "models" / "elsewhere" / "pendulum.zip"  # (no run.json beside it or in its parent)
    SAC("MlpPolicy", "Pendulum-v1", device="cpu", learning_starts=0).save(pendulum)
    err = _error_line(capsys, ["evaluate", "--policy", str(pendulum), "--algo", "sac"], "evaluate")
    assert "another env" in err and "(3,)" in err and "(42,)" in err
    data = pendulum.read_bytes()
    cut = pendulum.parent / "cut.zip"
    cut.write_bytes(data[: len(data) // 2])
    err = _error_line(capsys, ["evaluate", "--policy", str(cut), "--algo", "sac"], "evaluate")
    assert "truncated or corrupt" in err


def test_debug_shows_the_traceback(tmp_path) -> None:
    with pytest.raises(ValueError, match="not found"):
        main(["evaluate", "--policy", str(tmp_path / "missing.zip"), "--debug"])
    with pytest.raises(ValueError, match="not found"):
        main(["--debug", "evaluate", "--policy", str(tmp_path / "missing.zip")])
    done = subprocess.run([sys.executable, "-m", "agents.cli", "evaluate", "--policy", str(tmp_path / "m.zip")],
                          capture_output=True, text=True)  # fmt: skip
    assert done.returncode == 2 and done.stderr.count("\n") == 1 and "Traceback" not in done.stderr


def test_train_refuses_a_non_empty_out_and_overwrite_replaces_the_whole_run(tmp_path, capsys) -> None:
    out = tmp_path / "run"
    out.mkdir()
    (out / "notes.txt").write_text("mine")
    err = _error_line(capsys, ["train", "--out", str(out), "--timesteps", "20", *SAC_FAST], "train")
    assert "not empty" in err and "--overwrite" in err
    assert sorted(p.name for p in out.iterdir()) == ["notes.txt"]
    # an old run's outputs: a stale checkpoint and run.json of another base
    (out / "checkpoints").mkdir()
    (out / "checkpoints" / "model_99999_steps.zip").write_bytes(b"old")
    (out / "run.json").write_text(json.dumps({"base": "voltage"}))
    argv = ["train", "--out", str(out), "--timesteps", "20", "--checkpoint-freq", "10", "--overwrite", *SAC_FAST]
    assert main(argv) == 0
    record = json.loads((out / "run.json").read_text())
    assert record["status"] == "complete" and record["base"] == "fs" and record["timesteps"] == 20
    assert sorted(p.name for p in (out / "checkpoints").iterdir()) == ["model_10_steps.zip", "model_20_steps.zip"]
    assert (out / "notes.txt").read_text() == "mine"  # (not one of train's outputs: kept)


@pytest.mark.parametrize("setting, named", [("policy_kwargs=5", "policy_kwargs"), ("policy_kwargs={net_arch: [-4]}", "SAC")])
def test_a_hyperparameter_value_refused_by_sb3_or_torch_leaves_no_run_directory(tmp_path, capsys, setting, named) -> None:
    out = tmp_path / "run"
    err = _error_line(capsys, ["train", "--out", str(out), "--timesteps", "20", *SAC_FAST, "--set", setting], "train")
    assert named in err
    assert not out.exists()


def test_a_hyperparameter_file_that_is_not_yaml_is_one_line(tmp_path, capsys) -> None:
    bad = tmp_path / "bad.yml"
    bad.write_text("a: [1,\n")
    out = tmp_path / "run"
    err = _error_line(capsys, ["train", "--out", str(out), "--hyperparams", str(bad)], "train")
    assert "bad.yml" in err and "YAML" in err
    assert not out.exists()


def test_ctrl_c_saves_a_consistent_model_and_run_json_and_exits_130(tmp_path) -> None:
    out = tmp_path / "run"
    argv = [sys.executable, "-m", "agents.cli", "train", "--out", str(out), "--timesteps", "1000000",
            "--checkpoint-freq", "20", *SAC_FAST]  # fmt: skip
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    try:
        record = out / "run.json"
        checkpoint = out / "checkpoints" / "model_20_steps.zip"
        while not checkpoint.exists() and proc.poll() is None:  # (training is running: past the first checkpoint)
            time.sleep(0.05)
        assert proc.poll() is None, proc.communicate()
        running = json.loads(record.read_text())
        assert running["status"] == "running" and running["budget"] == 1000000 and running["base"] == "fs"
        proc.send_signal(signal.SIGINT)
        stdout, stderr = proc.communicate()
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130, stderr
    assert "Traceback" not in stderr
    final = json.loads(record.read_text())
    assert final["status"] == "interrupted" and 20 <= final["timesteps"] < 1000000
    from agents.training import load_run

    model, info = load_run(out / "model.zip")
    assert model.num_timesteps == final["timesteps"] == info.timesteps
    assert "status interrupted" in stdout
    # a checkpoint of the run finds the run's settings in its parent folder
    label_out = tmp_path / "eval"
    assert main(["evaluate", "--policy", str(checkpoint), "--episodes", "1", "--out", str(label_out)]) == 0
    assert json.loads((label_out / "evaluation.json").read_text())["policy"].startswith("sac on fs")
    assert main(["evaluate", "--policy", str(checkpoint), "--episodes", "1", "--out", str(label_out)]) == 2
    assert main(["evaluate", "--policy", "fs", "--episodes", "1", "--out", str(label_out), "--overwrite"]) == 0


def test_sigterm_stops_a_command_as_ctrl_c_does_and_leaves_no_staging_folder(tmp_path) -> None:
    """``kill``/``timeout`` (SIGTERM) during a robustness run: the staging folder beside --out is removed, nothing is
    written, stderr ends with one line saying so (after the progress bar, if it had started), exit status 143."""
    out = tmp_path / "study"
    argv = [sys.executable, "-m", "agents.cli", "robustness", "--episodes", "400", "--executor", "serial",
            "--out", str(out)]  # fmt: skip
    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 120
        while not any(p.name.startswith(".study-") for p in tmp_path.iterdir()) and proc.poll() is None:
            assert time.monotonic() < deadline
            time.sleep(0.05)
        assert proc.poll() is None, proc.communicate()
        proc.send_signal(signal.SIGTERM)
        _, stderr = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 143, stderr
    assert "Traceback" not in stderr and stderr.rstrip().endswith("puma-impedance robustness: terminated"), stderr
    assert sorted(tmp_path.iterdir()) == []


def test_train_before_anything_is_trained_still_records_the_run(tmp_path, monkeypatch) -> None:
    """A Ctrl-C during the setup (before learning starts) stops the run at 0 steps: model and record saved."""
    import agents.training as training

    original = training.make_training_env

    def interrupted_setup(*args, **kwargs):
        os.kill(os.getpid(), signal.SIGINT)  # (the handler only records it)
        return original(*args, **kwargs)

    monkeypatch.setattr(training, "make_training_env", interrupted_setup)
    before = signal.getsignal(signal.SIGINT)
    assert main(["train", "--out", str(tmp_path / "run"), "--timesteps", "50", *SAC_FAST]) == 130
    record = json.loads((tmp_path / "run" / "run.json").read_text())
    assert record["status"] == "interrupted" and record["timesteps"] == 0
    assert (tmp_path / "run" / "model.zip").is_file()
    assert signal.getsignal(signal.SIGINT) == before  # (the handler is restored)


def test_a_path_that_is_not_a_folder_is_refused(tmp_path, capsys) -> None:
    target = tmp_path / "file"
    target.write_text("x")
    err = _error_line(capsys, ["train", "--out", str(target), "--timesteps", "20", *SAC_FAST], "train")
    assert "is a file" in err
    err = _error_line(capsys, ["bench", "--quick", "--json", str(tmp_path / "no" / "such" / "b.json")], "bench")
    assert "--json" in err and "does not exist" in err


def test_run_json_readers_refuse_what_is_not_a_run_record(tmp_path) -> None:
    from agents.training import RunInfo

    (tmp_path / "run.json").write_text("[1, 2")
    with pytest.raises(ValueError, match="not a run record"):
        RunInfo.read(tmp_path / "run.json")
    old = {"algo": "sac", "base": "fs", "scale": None, "action_repeat": 10, "env_kwargs": {}, "seed": 0,
           "timesteps": 5, "unknown_future_key": 1}  # fmt: skip
    (tmp_path / "run.json").write_text(json.dumps(old))
    info = RunInfo.read(tmp_path / "run.json")
    assert info.status == "complete" and info.timesteps == 5


def test_write_file_keeps_a_different_file_unless_asked(tmp_path) -> None:
    from controllers.experiments.options import CommandError, write_file

    path = tmp_path / "out.json"
    write_file(path, "one\n", "--json")
    (tmp_path / "plain.json").write_text("one\n")
    assert path.stat().st_mode & 0o777 == (tmp_path / "plain.json").stat().st_mode & 0o777  # (not a private temp file's)
    (tmp_path / "plain.json").unlink()
    write_file(path, "one\n", "--json")  # (the same content is regenerated freely)
    with pytest.raises(CommandError, match="--json.*different content"):
        write_file(path, "two\n", "--json")
    assert path.read_text() == "one\n"
    write_file(path, "two\n", "--json", overwrite=True)
    assert path.read_text() == "two\n" and [p.name for p in tmp_path.iterdir()] == ["out.json"]  # (no staging file left)
    with pytest.raises(CommandError, match="does not exist"):
        write_file(tmp_path / "missing" / "x.json", "x", "--json")


@pytest.mark.parametrize("script, option", [("bench_step.py", "--json"), ("compiled_kinematics.py", "--json"), ("python_versions.py", "--json")])
def test_timing_benchmarks_refuse_to_replace_a_result_before_they_run(tmp_path, script, option) -> None:
    """A benchmark whose output differs on every run refuses an existing file at once (not after the run), in one line."""
    from pathlib import Path

    existing = tmp_path / "result.json"
    existing.write_text("{}\n")
    root = Path(__file__).resolve().parents[1]
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(filter(None, [str(root), os.environ.get("PYTHONPATH")]))}
    done = subprocess.run([sys.executable, str(root / "benchmarks" / script), option, str(existing)], capture_output=True,
                          text=True, timeout=300, env=env)  # fmt: skip
    assert done.returncode == 2, done.stderr
    assert done.stderr.strip().count("\n") == 0 and "exists" in done.stderr and "--overwrite" in done.stderr, done.stderr
    assert existing.read_text() == "{}\n"


def test_run_jobs_reports_each_result_as_it_arrives_and_keeps_the_jobs_order() -> None:
    from controllers.experiments.jobs import run_jobs

    seen: list[tuple[int, int]] = []
    lines: list[str] = []
    out = run_jobs(abs, [-3, 1, -2], on_result=lambda i, r: seen.append((i, r)), describe=str, log=lines.append)
    assert out == [3, 1, 2] and seen == [(0, 3), (1, 1), (2, 2)]
    assert lines == ["[1/3] -3 done", "[2/3] 1 done", "[3/3] -2 done"]
    assert run_jobs(abs, [], executor="ray") == []  # (nothing to run: no cluster is started)


@pytest.fixture(scope="module")
def ray_cluster():
    """One local Ray cluster of 2 CPUs for the tests of the Ray path (``run_jobs`` uses a running one and leaves it up)."""
    ray = pytest.importorskip("ray")
    ray.init(address="local", num_cpus=2, include_dashboard=False, logging_level="warning", log_to_driver=False)
    yield
    ray.shutdown()


def test_a_ray_jobs_error_reaches_the_caller_as_the_jobs_own_exception(ray_cluster) -> None:
    """Through Ray a job's ValueError comes back as that ValueError (its one-line message), not as Ray's report of
    it (the remote traceback with process ids and colour codes), so the command prints one line."""
    from controllers.experiments.jobs import run_jobs

    from ipaddress import ip_address

    with pytest.raises(ValueError) as info:
        run_jobs(ip_address, ["127.0.0.1", "abc"], executor="ray", num_cpus=1)
    assert type(info.value) is ValueError and str(info.value) == "'abc' does not appear to be an IPv4 or IPv6 address"


def test_jobs_through_ray_come_back_in_their_order_whatever_order_they_finish(ray_cluster) -> None:
    """Three Ray tasks on two CPUs that finish in any order (the first sleeps): the results in the jobs' order, each
    reported once to ``on_result`` with its own index, and each log line naming the job that just finished."""
    import subprocess

    from controllers.experiments.jobs import run_jobs

    jobs = ["sleep 2; echo first", "echo second", "echo third"]
    events: list[tuple] = []
    out = run_jobs(subprocess.getoutput, jobs, executor="ray", num_cpus=2, describe=lambda job: job.split("echo ")[1],
                   log=lambda line: events.append(("log", line)), on_result=lambda i, r: events.append((i, r)))  # fmt: skip
    assert out == ["first", "second", "third"]
    results = events[0::2]
    assert sorted(results) == [(0, "first"), (1, "second"), (2, "third")]
    assert events[1::2] == [("log", f"[{n + 1}/3] {name} done") for n, (_, name) in enumerate(results)]


def test_compare_algo_budgets_merge_into_the_preset(monkeypatch, tmp_path) -> None:
    """``--timesteps sac=100`` changes SAC's budget only; the other algorithms keep the preset's."""
    import agents.compare
    from agents.compare import QUICK

    seen = {}
    monkeypatch.setattr(agents.compare, "run_compare", lambda config, overwrite: seen.setdefault("config", config))
    assert main(["compare", "--quick", "--timesteps", "sac=100", "--eval-freq", "ppo=50", "--out", str(tmp_path / "c")]) == 0
    config = seen["config"]
    assert config.algos == tuple(QUICK["algos"]) and "ppo" in config.algos and "sac" in config.algos
    assert config.timesteps == {**{a: QUICK["timesteps"][a] for a in config.algos}, "sac": 100}
    assert config.eval_freq == {**{a: QUICK["eval_freq"][a] for a in config.algos}, "ppo": 50}
    seen.clear()
    assert main(["compare", "--quick", "--timesteps", "300", "--out", str(tmp_path / "c")]) == 0
    assert set(seen["config"].timesteps.values()) == {300}
    stray = [a for a in ("sac", "td3", "ppo") if a not in QUICK["algos"]]
    if stray:  # an algorithm the study does not train is refused, not ignored
        assert main(["compare", "--quick", "--timesteps", f"{stray[0]}=100", "--out", str(tmp_path / "c")]) == 2


# --- option types at their bounds, what robustness/train/compare pass on -------------


def _parse_error(capsys, argv: list[str]) -> str:
    """Parse ``puma-impedance argv`` (nothing runs): it must be refused with status 2; the error line."""
    from agents.cli import build_parser

    with pytest.raises(SystemExit) as exit_info:
        build_parser().parse_args(argv)
    assert exit_info.value.code == 2
    return capsys.readouterr().err.strip()


def test_option_types_accept_their_bounds_and_refuse_one_past(capsys) -> None:
    """Each documented bound is inclusive: the bound itself parses, one past it is refused naming the option."""
    from agents.cli import build_parser
    from controllers.experiments.options import MAX_COUNT, MAX_EPISODES, MAX_SEED

    parse = build_parser().parse_args
    assert MAX_SEED == 2**32 - 1 and MAX_EPISODES == 1_000_000 and MAX_COUNT == 10**10
    args = parse(["robustness", "--episodes", "1000000", "--seed", "4294967295", "--chunk-size", str(10**10)])
    assert (args.episodes, args.seed, args.chunk_size) == (1_000_000, 2**32 - 1, 10**10)
    assert parse(["robustness", "--seed", "0", "--episodes", "1", "--chunk-size", "1"]).seed == 0
    for argv, named in ((["robustness", "--episodes", "1000001"], "--episodes"),
                        (["robustness", "--seed", "4294967296"], "--seed"), (["robustness", "--seed", "-1"], "--seed"),
                        (["robustness", "--chunk-size", str(10**10 + 1)], "--chunk-size"),
                        (["train", "--out", "x", "--action-repeat", "21"], "--action-repeat"),
                        (["train", "--out", "x", "--action-repeat", "0"], "--action-repeat"),
                        (["train", "--out", "x", "--voltage-rate", "-0.1"], "--voltage-rate"),
                        (["train", "--out", "x", "--checkpoint-freq", "-1"], "--checkpoint-freq")):  # fmt: skip
        assert named in _parse_error(capsys, argv), argv
    args = parse(["train", "--out", "x", "--action-repeat", "20", "--voltage-rate", "0", "--checkpoint-freq", "0",
                  "--seed", "99999"])  # fmt: skip
    assert (args.action_repeat, args.voltage_rate, args.checkpoint_freq, args.seed) == (20, 0.0, 0, 99_999)
    args = parse(["train", "--out", "x", "--action-repeat", "1"])
    assert args.action_repeat == 1
    from agents.cli._common import parse_seeds

    assert parse_seeds("0,99999") == (0, 99_999)


def test_check_ray_address_refuses_a_port_out_of_range_before_connecting() -> None:
    from controllers.experiments.jobs import check_ray_address

    for address in ("127.0.0.1:0", "127.0.0.1:65536", "ray://127.0.0.1:70000", ":6379", "127.0.0.1:"):
        with pytest.raises(ValueError, match="host:port"):
            check_ray_address(address)
    with pytest.raises(ValueError, match="no Ray cluster answers"):  # (a valid port where nothing listens)
        check_ray_address("127.0.0.1:65535")
    check_ray_address("auto")  # (Ray's own: left to it)


def test_robustness_passes_every_option_on_in_its_units(tmp_path, monkeypatch) -> None:
    """The command line's values reach the study: the error bound given in mm is in m, the ranges as given."""
    from controllers.experiments import robustness

    seen = {}

    def fake(folder, *args, **kwargs):
        seen["args"], seen["kwargs"] = args, kwargs
        (folder / "robustness.md").write_text("# table\n")
        return {"episodes": args[0]}

    monkeypatch.setattr(robustness, "run_robustness", fake)
    argv = ["robustness", "--episodes", "7", "--seed", "3", "--noise", "off", "--controllers", "fs, voltage",
            "--chunk-size", "5", "--force-bound", "120", "--error-bound", "2.5", "--range-bins", "3", "--no-progress",
            "--wall-stiffness", "0.5", "2", "--resistance", "0.9", "1.1", "--out", str(tmp_path / "r")]  # fmt: skip
    assert main(argv) == 0
    episodes, seed, noise, ranges, controllers, chunk_size, executor, address, workers, force, error = seen["args"]
    assert (episodes, seed, noise, controllers, chunk_size, executor, address, workers) == (
        7, 3, "off", ("fs", "voltage"), 5, "serial", None, None)
    assert ranges == {"wall_stiffness": (0.5, 2.0), "resistance": (0.9, 1.1)}
    assert force == 120.0 and error == pytest.approx(2.5e-3, rel=1e-15)
    assert seen["kwargs"] == {"progress": False, "range_bins": 3, "store": tmp_path / "r" / ".partial"}
    assert (tmp_path / "r" / "robustness.md").read_text() == "# table\n"
    seen.clear()
    assert main(["robustness", "--out", str(tmp_path / "d")]) == 0  # the defaults
    episodes, seed, noise, ranges, controllers, chunk_size, executor, *_, force, error = seen["args"]
    assert (episodes, seed, noise, ranges, controllers, chunk_size, executor) == (
        robustness.DEFAULT_EPISODES, robustness.DEFAULT_SEED, "both", {}, robustness.STUDY, robustness.DEFAULT_CHUNK,
        "serial")  # fmt: skip
    assert force == robustness.DEFAULT_FORCE_BOUND and error == pytest.approx(robustness.DEFAULT_ERROR_BOUND, rel=1e-15)
    assert seen["kwargs"] == {"progress": True, "range_bins": robustness.RANGE_BINS, "store": tmp_path / "d" / ".partial"}


def test_train_passes_every_option_on_to_its_config(tmp_path, monkeypatch) -> None:
    """Each ``train`` option reaches ``TrainConfig`` (nothing silently left at its default)."""
    from pathlib import Path
    from types import SimpleNamespace

    import agents.training
    from agents.training import RunInfo

    seen = {}

    def fake(config):
        seen["config"] = config
        info = RunInfo(algo=config.algo, base=config.base, scale=None, action_repeat=10, env_kwargs={}, seed=config.seed,
                       timesteps=1, wall_clock=1.0)  # fmt: skip
        return SimpleNamespace(info=info, eval_timesteps=[], eval_returns=[], model_path=config.out / "model.zip",
                               run_dir=config.out)  # fmt: skip

    monkeypatch.setattr(agents.training, "train", fake)
    hyper = tmp_path / "hp.yml"
    argv = ["train", "--out", str(tmp_path / "run"), "--algo", "td3", "--base", "voltage", "--timesteps", "123",
            "--seed", "7", "--n-envs", "3", "--vec-env", "dummy", "--randomize", "--scale", "4.5", "--action-repeat", "5",
            "--voltage-rate", "0.25", "--hyperparams", str(hyper), "--set", "gamma=0.9", "--set", "batch_size=8",
            "--eval-freq", "11", "--eval-episodes", "2", "--checkpoint-freq", "13", "--tensorboard", "--no-progress-bar",
            "--torch-threads", "2", "--verbose", "1", "--overwrite"]  # fmt: skip
    assert main(argv) == 0
    c = seen["config"]
    assert (c.out, c.algo, c.base, c.timesteps, c.seed, c.n_envs, c.vec_env, c.randomize) == (
        tmp_path / "run", "td3", "voltage", 123, 7, 3, "dummy", True)
    assert (c.scale, c.action_repeat, c.voltage_rate, Path(c.hyperparams), c.overrides) == (
        4.5, 5, 0.25, hyper, {"gamma": 0.9, "batch_size": 8})
    assert (c.eval_freq, c.eval_episodes, c.checkpoint_freq, c.tensorboard, c.progress_bar, c.torch_threads, c.verbose,
            c.overwrite) == (11, 2, 13, True, False, 2, 1, True)  # fmt: skip
    seen.clear()
    assert main(["train", "--out", str(tmp_path / "run2")]) == 0  # the defaults are TrainConfig's
    c, d = seen["config"], agents.training.TrainConfig(out=tmp_path / "run2")
    assert c == d


def test_compare_set_without_an_algorithm_reaches_every_algorithm_of_the_study(monkeypatch, tmp_path) -> None:
    import agents.compare
    from agents.compare import QUICK

    seen = {}
    monkeypatch.setattr(agents.compare, "run_compare", lambda config, overwrite: seen.setdefault("config", config))
    assert main(["compare", "--quick", "--algos", "sac,td3,ppo", "--set", "gamma=0.9", "--set", "ppo:n_epochs=3",
                 "--out", str(tmp_path / "c")]) == 0  # fmt: skip
    overrides = seen["config"].overrides
    for algo in ("sac", "td3", "ppo"):
        assert overrides[algo]["gamma"] == 0.9, algo
        for key, value in QUICK["overrides"].get(algo, {}).items():  # (the preset's own overrides stay)
            if key != "gamma" and not (algo == "ppo" and key == "n_epochs"):
                assert overrides[algo][key] == value
    assert overrides["ppo"]["n_epochs"] == 3 and "n_epochs" not in overrides["sac"]


def test_train_without_overwrite_refuses_the_folder_of_a_previous_run_and_touches_nothing(tmp_path, capsys) -> None:
    """A folder holding a previous run (its run.json) is refused without --overwrite, before anything is written."""
    out = tmp_path / "run"
    (out / "checkpoints").mkdir(parents=True)
    (out / "checkpoints" / "model_20_steps.zip").write_bytes(b"old checkpoint")
    (out / "run.json").write_text(json.dumps({"base": "voltage", "status": "complete"}))
    (out / "model.zip").write_bytes(b"the old model")
    before = {p.relative_to(out): p.read_bytes() for p in out.rglob("*") if p.is_file()}
    err = _error_line(capsys, ["train", "--out", str(out), "--timesteps", "20", *SAC_FAST], "train")
    assert "not empty" in err and "--overwrite" in err and "no run.json" not in err
    assert {p.relative_to(out): p.read_bytes() for p in out.rglob("*") if p.is_file()} == before
    assert sorted(p.name for p in out.iterdir()) == ["checkpoints", "model.zip", "run.json"]


def test_a_second_ctrl_c_while_a_new_run_is_set_up_leaves_it_recorded_as_interrupted(tmp_path, monkeypatch, capsys) -> None:
    """Ctrl-C twice during the setup (the second raises at once): the command exits 130 and the run's record does not
    stay "running" (nothing was trained, so no model)."""
    from agents import training

    def second_ctrl_c(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(training, "make_training_env", second_ctrl_c)
    out = tmp_path / "run"
    assert main(["train", "--out", str(out), "--timesteps", "50", *SAC_FAST]) == 130
    assert "interrupted" in capsys.readouterr().err
    record = json.loads((out / "run.json").read_text())
    assert record["status"] == "interrupted" and record["timesteps"] == 0
    assert not (out / "model.zip").exists()
