"""Edges of what every command shares, found by mutation testing: the option types' ranges and messages, the output
checks that refuse to replace a user's results, ``run_script``'s one-line errors and exit status, ``run_jobs``
(serially, and through a stand-in ``ray`` module so that no cluster starts), the Ray address parser, and the
sentences of the reproduction's verdicts computed from constructed metrics."""

from __future__ import annotations

import argparse
import errno
import os
import re
import socket
import sys
import tempfile
import types
from pathlib import Path

import pytest

from controllers.experiments import jobs as jobs_module
from controllers.experiments.jobs import check_ray_address, run_jobs
from controllers.experiments.options import (
    CommandError,
    OneLineParser,
    check_image_file,
    check_writable_file,
    check_writable_folder,
    episode_count,
    integer_in,
    nonnegative_float,
    nonnegative_int,
    output_path,
    positive_float,
    positive_int,
    run_script,
    seed_int,
    write_outputs,
)
from controllers.experiments.reproduce import CLAIMS, _verdict_table, verdicts

# --- option types -------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("parse", [positive_int, nonnegative_int, seed_int, episode_count, integer_in(0, 9)])
@pytest.mark.parametrize("text", ["abc", "1.5", "1e3", "", "0x10", "2.0"])
def test_integer_types_refuse_text_that_is_not_an_integer(parse, text) -> None:
    """Every integer type refuses a non-integer text (a float, an exponent, hex, empty) with 'must be an integer'."""
    with pytest.raises(argparse.ArgumentTypeError, match=rf"^must be an integer, got {text!r}$"):
        parse(text)


@pytest.mark.parametrize(
    "parse, low, high, shown",
    [
        (positive_int, 1, 10**10, "[1, 10,000,000,000]"),
        (nonnegative_int, 0, 10**10, "[0, 10,000,000,000]"),
        (seed_int, 0, 2**32 - 1, "[0, 4,294,967,295]"),
        (episode_count, 1, 1_000_000, "[1, 1,000,000]"),
        (integer_in(3, 7), 3, 7, "[3, 7]"),
    ],
)
def test_integer_types_take_both_bounds_and_name_the_range_one_past_either(parse, low, high, shown) -> None:
    """Each documented range is inclusive at both ends; one below or above is refused with the range in the message."""
    assert parse(str(low)) == low and parse(str(high)) == high
    assert parse(f" {low} ") == low  # (argparse passes the text as typed; int() takes surrounding blanks)
    for text in (str(low - 1), str(high + 1)):
        with pytest.raises(argparse.ArgumentTypeError, match=rf"^must be an integer in {re.escape(shown)}, got '{text}'$"):
            parse(text)


def test_integer_in_is_named_by_its_range() -> None:
    """``integer_in``'s parser is named after its range (argparse shows the name in its 'invalid ... value' error)."""
    assert integer_in(1, 20).__name__ == "integer in [1, 20]"
    assert integer_in(0, 99_999).__name__ == "integer in [0, 99,999]"


def test_output_path_refuses_an_empty_or_blank_path() -> None:
    """An empty or blank ``--out`` is refused (it would mean the current folder); any other text is a ``Path``."""
    for text in ("", "   ", "\t"):
        with pytest.raises(argparse.ArgumentTypeError, match="must be a path"):
            output_path(text)
    assert output_path("results/run") == Path("results/run")
    assert output_path(" x") == Path(" x")  # (not stripped: the path is the user's)


@pytest.mark.parametrize("parse, sign", [(positive_float, ">"), (nonnegative_float, ">=")])
def test_float_types_refuse_text_and_non_finite_numbers(parse, sign) -> None:
    """Both float types refuse text ('must be a number') and inf, -inf, nan, negatives ('finite number > 0' / '>= 0')."""
    for text in ("abc", "", "1,5"):
        with pytest.raises(argparse.ArgumentTypeError, match=rf"^must be a number, got {text!r}$"):
            parse(text)
    for text in ("inf", "-inf", "nan", "1e400", "-1", "-1e-9"):
        with pytest.raises(argparse.ArgumentTypeError, match=rf"^must be a finite number {sign} 0, got '{text}'$"):
            parse(text)
    assert parse("1e-300") == 1e-300 and parse("2.5") == 2.5 and parse("1e308") == 1e308


def test_zero_is_positive_for_neither_type_but_nonnegative() -> None:
    """0 is refused by ``positive_float`` and accepted (as 0.0) by ``nonnegative_float``."""
    for text in ("0", "0.0", "-0"):
        with pytest.raises(argparse.ArgumentTypeError, match="> 0"):
            positive_float(text)
        assert nonnegative_float(text) == 0.0


def test_one_line_parser_errors_are_one_line_with_status_2(capsys) -> None:
    """A parser error is one line on stderr, naming the program and pointing to --help, with exit status 2."""
    parser = OneLineParser(prog="puma-impedance demo")
    parser.add_argument("--n", type=positive_int)
    with pytest.raises(SystemExit) as info:
        parser.parse_args(["--n", "0"])
    assert info.value.code == 2
    captured = capsys.readouterr()
    assert captured.out == ""
    assert captured.err.startswith("puma-impedance demo: error: argument --n: must be an integer in [1, ")
    assert captured.err.endswith(" (see puma-impedance demo --help)\n") and captured.err.count("\n") == 1
    assert "usage" not in captured.err


# --- output checks ------------------------------------------------------------------------------------------------


def test_check_writable_file_refuses_a_missing_folder_a_folder_and_an_existing_file(tmp_path) -> None:
    """An output file is refused if its folder is missing, if it is a folder, or if it exists (unless overwrite)."""
    check_writable_file(None, "--json")  # (no file asked for)
    check_writable_file(tmp_path / "new.json", "--json")
    with pytest.raises(CommandError, match=r"^--json: the folder .*missing does not exist$"):
        check_writable_file(tmp_path / "missing" / "x.json", "--json")
    (tmp_path / "sub").mkdir()
    for overwrite in (False, True):
        with pytest.raises(CommandError, match=r"^--plot: .*sub is a folder, not a file$"):
            check_writable_file(tmp_path / "sub", "--plot", overwrite=overwrite)
    existing = tmp_path / "old.json"
    existing.write_text("mine")
    with pytest.raises(CommandError, match=r"^--json: .*old.json exists: choose another path, or --overwrite$"):
        check_writable_file(existing, "--json")
    check_writable_file(existing, "--json", overwrite=True)
    assert existing.read_text() == "mine" and sorted(p.name for p in tmp_path.iterdir()) == ["old.json", "sub"]


def _unwritable(monkeypatch) -> None:
    """Make every temporary file fail as in a read-only folder (root could write in a chmod-ed one)."""

    def refuse(*args, **kwargs):
        raise PermissionError(errno.EACCES, "Permission denied")

    monkeypatch.setattr(tempfile, "TemporaryFile", refuse)


def test_a_folder_where_no_file_can_be_made_is_refused_naming_the_option(tmp_path, monkeypatch) -> None:
    """``check_writable_file`` and ``check_writable_folder`` try to make a file, and refuse a folder that takes none."""
    _unwritable(monkeypatch)
    with pytest.raises(CommandError, match=r"^--json: cannot write in .* \(Permission denied\)$"):
        check_writable_file(tmp_path / "x.json", "--json")
    with pytest.raises(CommandError, match=r"^--out: cannot write in .* \(Permission denied\)$"):
        check_writable_folder(tmp_path / "new" / "deeper")
    assert list(tmp_path.iterdir()) == []


def test_check_writable_folder_refuses_a_file_in_place_of_the_folder_or_of_an_ancestor(tmp_path) -> None:
    """A file where the folder should be, or where one of its ancestors should be, is refused; a new path is fine."""
    (tmp_path / "f").write_text("x")
    with pytest.raises(CommandError) as info:
        check_writable_folder(tmp_path / "f", "--dir")
    assert str(info.value) == f"--dir {tmp_path / 'f'} is a file, not a folder"
    with pytest.raises(CommandError, match=r"^--out .*f[/\\]a[/\\]b: .*f is a file, not a folder$"):
        check_writable_folder(tmp_path / "f" / "a" / "b")
    check_writable_folder(tmp_path / "a" / "b")
    check_writable_folder(tmp_path)
    assert not (tmp_path / "a").exists()  # (checked, not created)


def test_check_image_file_takes_matplotlib_extensions_in_any_case() -> None:
    """An image name must end in a format Matplotlib writes (in any case); none or another extension is refused."""
    check_image_file(None, "--plot")
    for name in ("bench.png", "bench.PNG", "a/b.svg", "x.Pdf"):
        check_image_file(name, "--plot")
    for name in ("bench.txt", "bench", "bench.png.bak"):
        with pytest.raises(CommandError, match=rf"^--plot {name}: the file name must end in .*\.png"):
            check_image_file(name, "--plot")


def test_write_outputs_lists_at_most_five_changed_files_and_writes_none(tmp_path) -> None:
    """More than five files that would change: five are named, then '...', and no file of ``out`` is touched."""
    out = tmp_path / "out"
    out.mkdir()
    for i in range(7):
        (out / f"f{i}.txt").write_text("old")

    def produce(folder):
        for i in range(7):
            (folder / f"f{i}.txt").write_text("new")
        (folder / "extra.txt").write_text("new")

    with pytest.raises(CommandError, match=r"\(f0.txt, f1.txt, f2.txt, f3.txt, f4.txt \.\.\.\): nothing written"):
        write_outputs(out, produce)
    assert sorted(p.name for p in out.iterdir()) == [f"f{i}.txt" for i in range(7)]
    assert all((out / f"f{i}.txt").read_text() == "old" for i in range(7))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out", "out-new"]  # (no staging folder; the new results kept)
    assert sorted(p.name for p in (tmp_path / "out-new").iterdir()) == ["extra.txt"] + [f"f{i}.txt" for i in range(7)]
    (out / "f5.txt").write_text("new")
    (out / "f6.txt").write_text("new")
    with pytest.raises(CommandError, match=r"\(f0.txt, f1.txt, f2.txt, f3.txt, f4.txt\): nothing written"):  # (exactly five)
        write_outputs(out, produce)


def test_write_outputs_creates_a_nested_out_and_refuses_an_unwritable_one_before_producing(tmp_path, monkeypatch) -> None:
    """A missing nested ``out`` is created with the files; where nothing can be written, ``produce`` never runs."""
    calls = []

    def produce(folder):
        calls.append(folder)
        (folder / "a.txt").write_text("x")
        return 7

    assert write_outputs(tmp_path / "x" / "y", produce) == 7
    assert (tmp_path / "x" / "y" / "a.txt").read_text() == "x"
    _unwritable(monkeypatch)
    with pytest.raises(CommandError, match="cannot write"):
        write_outputs(tmp_path / "z", produce)
    assert len(calls) == 1 and not (tmp_path / "z").exists()


# --- run_script ---------------------------------------------------------------------------------------------------


def test_run_script_exits_with_mains_integer_status_or_0(monkeypatch) -> None:
    """``run_script`` exits with ``main``'s integer status, and 0 for any other return."""
    for returned, status in ((None, 0), (0, 0), (3, 3), ("done", 0), (1.0, 0)):
        with pytest.raises(SystemExit) as info:
            run_script(lambda returned=returned: returned)
        assert info.value.code == status, returned


def test_run_script_prints_a_command_error_as_one_line_on_stderr_with_status_2(monkeypatch, capsys) -> None:
    """A ``CommandError`` of ``main``: '<script>: error: <message>' on stderr only, status 2, no traceback context."""
    monkeypatch.setattr(sys, "argv", ["/some/where/bench_step.py", "--json", "x.json"])

    def main():
        raise CommandError("--json: x.json exists: choose another path, or --overwrite")

    with pytest.raises(SystemExit) as info:
        run_script(main)
    assert info.value.code == 2 and info.value.__cause__ is None and info.value.__suppress_context__
    captured = capsys.readouterr()
    assert captured.out == ""
    assert captured.err == "bench_step.py: error: --json: x.json exists: choose another path, or --overwrite\n"


def test_run_script_lets_a_programming_error_through(capsys) -> None:
    """An error that is not a user's (here a ``KeyError``) keeps its traceback: ``run_script`` does not swallow it."""

    def main():
        raise KeyError("bug")

    with pytest.raises(KeyError, match="bug"):
        run_script(main)
    assert capsys.readouterr().err == ""


# --- the Ray address parser ---------------------------------------------------------------------------------------


@pytest.mark.parametrize("address", ["no-port", "host:", ":6379", "ray://:6379", "host:abc", "host:-1", "host:0", "host:65536",
                                     "ray://host", "", "host:6379x"])  # fmt: skip
def test_check_ray_address_refuses_what_is_not_host_port(address) -> None:
    """An address without a host, or with a port that is not an integer in [1, 65535], is refused as 'host:port'."""
    with pytest.raises(ValueError, match=r"^--address must be host:port, ray://host:port, 'auto' or 'local', got "):
        check_ray_address(address)


def test_check_ray_address_leaves_auto_and_local_to_ray(monkeypatch) -> None:
    """'auto' and 'local' are Ray's own: nothing is connected to."""

    def no_connection(*args, **kwargs):
        raise AssertionError("connected")

    monkeypatch.setattr(socket, "create_connection", no_connection)
    check_ray_address("auto")
    check_ray_address("local")


@pytest.fixture
def listening():
    """A TCP server socket on the loopback (IPv4), listening on a free port; yields the port."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as server:
        server.bind(("127.0.0.1", 0))
        server.listen(8)
        yield server.getsockname()[1]


def test_check_ray_address_takes_a_host_port_where_something_answers(listening) -> None:
    """Where a server listens, ``host:port`` and ``ray://host:port`` are taken (with a port up to 65535)."""
    check_ray_address(f"127.0.0.1:{listening}")
    check_ray_address(f"ray://127.0.0.1:{listening}")
    check_ray_address(f"localhost:{listening}")


def test_check_ray_address_takes_a_bracketed_ipv6_host() -> None:
    """``[::1]:port`` connects to the IPv6 loopback (the brackets are not part of the host)."""
    try:
        server = socket.socket(socket.AF_INET6, socket.SOCK_STREAM)
        server.bind(("::1", 0))
    except OSError:
        pytest.skip("no IPv6 loopback here")
    with server:
        server.listen(8)
        port = server.getsockname()[1]
        check_ray_address(f"[::1]:{port}")
        check_ray_address(f"ray://[::1]:{port}")


def test_check_ray_address_names_the_address_where_nothing_answers() -> None:
    """A valid port where nothing listens is refused at once, naming the address as given."""
    with socket.socket() as probe:  # (a port just freed: nothing listens there)
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    with pytest.raises(ValueError, match=rf"^--address ray://127.0.0.1:{port}: no Ray cluster answers there \("):
        check_ray_address(f"ray://127.0.0.1:{port}")


# --- run_jobs: serial ---------------------------------------------------------------------------------------------


def test_run_jobs_refuses_an_unknown_executor() -> None:
    """An executor other than 'serial' or 'ray' is refused, naming both, before any job runs."""
    ran = []
    with pytest.raises(ValueError, match=r"executor must be one of \('serial', 'ray'\), got 'threads'"):
        run_jobs(ran.append, [1, 2], executor="threads")
    assert ran == []


def test_a_serial_jobs_exception_reaches_the_caller_and_later_jobs_do_not_run() -> None:
    """A job that raises stops a serial run: the caller gets the job's own exception; results so far were reported."""
    seen = []

    def fn(job):
        if job == "bad":
            raise ZeroDivisionError(f"job {job}")
        return job.upper()

    with pytest.raises(ZeroDivisionError, match="job bad"):
        run_jobs(fn, ["a", "bad", "c"], on_result=lambda i, r: seen.append((i, r)))
    assert seen == [(0, "A")]


def test_run_jobs_logs_only_when_jobs_can_be_described() -> None:
    """``log`` gets a line per job only with ``describe``; the count is of finished jobs out of all."""
    lines: list[str] = []
    assert run_jobs(str, [1, 2], log=lines.append) == ["1", "2"]
    assert lines == []
    assert run_jobs(str, [5], log=lines.append, describe=lambda j: f"job {j}") == ["5"]
    assert lines == ["[1/1] job 5 done"]


class _Bar:
    """A stand-in for tqdm: records its total, updates and closing."""

    made: list["_Bar"] = []

    def __init__(self, total, **kwargs):
        self.total, self.kwargs, self.n, self.closed = total, kwargs, 0, False
        _Bar.made.append(self)

    def update(self, n):
        self.n += n

    def close(self):
        self.closed = True


@pytest.fixture
def bars(monkeypatch):
    """Replace ``tqdm.auto.tqdm`` with :class:`_Bar`; yields the bars made."""
    import tqdm.auto

    _Bar.made = []
    monkeypatch.setattr(tqdm.auto, "tqdm", _Bar)
    return _Bar.made


def test_the_progress_bar_counts_every_job_and_is_closed(bars) -> None:
    """With ``progress``, one bar over all the jobs advances once per job and is closed; without, none is made."""
    assert run_jobs(abs, [-1, -2, -3], progress=True) == [1, 2, 3]
    (bar,) = bars
    assert bar.total == 3 and bar.n == 3 and bar.closed and bar.kwargs.get("unit") == "job"
    run_jobs(abs, [1])
    assert len(bars) == 1


def test_the_progress_bar_is_closed_when_a_job_fails(bars) -> None:
    """A failing job still closes the bar (which counted the jobs finished before it)."""
    with pytest.raises(TypeError):
        run_jobs(abs, [1, "x", 3], progress=True)
    (bar,) = bars
    assert bar.closed and bar.n == 1 and bar.total == 3


# --- run_jobs through a stand-in ray module (no cluster) ----------------------------------------------------------


class _RayTaskError(Exception):
    """Ray's wrapper of a task's exception (its ``cause``)."""

    def __init__(self, cause):
        super().__init__(f"task failed: {cause!r}")
        self.cause = cause


def _fake_ray(initialized: bool = False) -> types.ModuleType:
    """A ``ray`` module enough for ``run_jobs``: tasks run when submitted, and finish in the reverse order."""
    ray = types.ModuleType("ray")
    ray.calls = []
    ray.state = {"initialized": initialized}
    ray.exceptions = types.SimpleNamespace(RayTaskError=_RayTaskError)

    class Ref:
        def __init__(self, fn, job):
            try:
                self.value, self.error = fn(job), None
            except Exception as exc:  # (Ray wraps a task's exception)
                self.value, self.error = None, exc

    def remote(num_cpus):
        ray.calls.append(("remote", num_cpus))
        return lambda fn: types.SimpleNamespace(remote=lambda job: Ref(fn, job))

    def wait(refs, num_returns):
        assert num_returns == 1
        return [refs[-1]], refs[:-1]

    def get(ref):
        if ref.error is not None:
            raise ref.error if isinstance(ref.error, _RayTaskError) else _RayTaskError(ref.error)
        return ref.value

    def init(**kwargs):
        ray.calls.append(("init", kwargs))
        ray.state["initialized"] = True

    def shutdown():
        ray.calls.append(("shutdown",))
        ray.state["initialized"] = False

    ray.is_initialized = lambda: ray.state["initialized"]
    ray.remote, ray.wait, ray.get, ray.init, ray.shutdown = remote, wait, get, init, shutdown
    return ray


@pytest.fixture
def fake_ray(monkeypatch):
    """Install :func:`_fake_ray` as ``ray`` (and restore ``PYTHONPATH``, which a started cluster extends)."""
    monkeypatch.setenv("PYTHONPATH", "/elsewhere")
    ray = _fake_ray()
    monkeypatch.setitem(sys.modules, "ray", ray)
    return ray


def test_ray_results_come_back_in_the_jobs_order_though_they_finish_reversed(fake_ray, bars) -> None:
    """Through Ray, results are in the jobs' order; ``on_result``, ``log`` and the bar follow the finishing order."""
    ray = fake_ray
    seen, lines = [], []
    out = run_jobs(abs, [-1, -2, -3], executor="ray", num_cpus=3, progress=True, on_result=lambda i, r: seen.append((i, r)),
                   describe=str, log=lines.append)  # fmt: skip
    assert out == [1, 2, 3]
    assert seen == [(2, 3), (1, 2), (0, 1)]
    assert lines == ["[1/3] -3 done", "[2/3] -2 done", "[3/3] -1 done"]
    assert bars[0].n == 3 and bars[0].closed
    (init,) = [c for c in ray.calls if c[0] == "init"]
    assert init[1]["address"] == "local" and init[1]["num_cpus"] == 3
    assert ("remote", 1) in ray.calls and ray.calls[-1] == ("shutdown",)
    root = str(Path(jobs_module.__file__).resolve().parents[2])
    assert os.environ["PYTHONPATH"].split(os.pathsep) == [root, "/elsewhere"]  # (the workers import this checkout)


def test_ray_joins_a_running_cluster_at_an_address_and_leaves_it_up(monkeypatch, fake_ray, listening) -> None:
    """``address`` implies Ray (even with executor 'serial'): ``ray.init`` gets it, without ``num_cpus``."""
    ray = fake_ray
    address = f"127.0.0.1:{listening}"
    assert run_jobs(abs, [-4], executor="serial", address=address, num_cpus=8) == [4]
    (init,) = [c for c in ray.calls if c[0] == "init"]
    assert init[1]["address"] == address and init[1]["num_cpus"] is None
    running = _fake_ray(initialized=True)
    monkeypatch.setitem(sys.modules, "ray", running)
    assert run_jobs(abs, [-5, 6], executor="ray") == [5, 6]
    assert [c[0] for c in running.calls] == ["remote"]  # (neither started nor shut down: it was running)


def test_an_address_is_checked_before_any_job_or_ray(monkeypatch, fake_ray) -> None:
    """An ``address`` where nothing answers is refused before Ray is imported, whatever the executor."""
    ray = fake_ray
    with pytest.raises(ValueError, match="^--address must be host:port"):
        run_jobs(abs, [1], executor="serial", address="no-port")
    assert ray.calls == []


def test_a_ray_jobs_exception_reaches_the_caller_as_its_own_and_ray_is_shut_down(monkeypatch, fake_ray) -> None:
    """A task's error comes back as the job's own exception (chained to Ray's), and the cluster started is shut down."""
    ray = fake_ray
    with pytest.raises(ZeroDivisionError) as info:
        run_jobs(lambda x: 1 / x, [1, 0, 2], executor="ray")
    assert isinstance(info.value.__cause__, _RayTaskError)
    assert ray.calls[-1] == ("shutdown",)


def test_a_ray_error_without_a_cause_is_raised_as_it_is(monkeypatch, fake_ray) -> None:
    """Ray's report of a failure that carries no exception of the job is raised unchanged."""
    ray = fake_ray

    def fail(job):
        raise _RayTaskError(None)

    with pytest.raises(_RayTaskError):
        run_jobs(fail, [1], executor="ray")
    assert ray.calls[-1] == ("shutdown",)


def test_running_through_ray_without_ray_is_a_one_line_user_error(monkeypatch) -> None:
    """Without ray installed the Ray executor is a ``ValueError`` that says how to install it; no job has run."""
    monkeypatch.setitem(sys.modules, "ray", None)  # (import ray raises ImportError)
    ran = []
    with pytest.raises(ValueError, match=r"running through Ray needs ray: pip install 'puma-impedance\[rl\]'"):
        run_jobs(ran.append, [1], executor="ray")
    assert ran == []
    assert run_jobs(ran.append, [], executor="ray") == [] and ran == []  # (nothing to run: ray is not needed)


# --- the reproduction's verdicts ----------------------------------------------------------------------------------


from test_commands import _run_metrics as _run  # noqa: E402  (an FS-like run's metrics, ``kw`` changed)


def _verdicts(**runs) -> dict[str, dict[str, str]]:
    """The verdicts by claim of metrics that reproduce every claim, with ``runs`` replaced."""
    m = {"voltage": _run(saturation_percent=[0.0, 30.0, 0, 0, 0, 0], dominant_frequency=[45.0] + [2.0] * 5,
                         peak_current=[80.0] * 6, rms_error_target=3e-3),
         "fs": _run(), "fs_no_corrective": _run(rms_error_reference=3e-3), "fs_ff": _run(rms_error_target=1.5e-3)}  # fmt: skip
    m.update(runs)
    return {v["claim"]: v for v in verdicts(m, [{"gamma": 1e-5, "rms_error_reference": 1.4e-3}])}


def test_the_verdicts_are_the_claims_in_order_with_their_statements() -> None:
    """One verdict per claim of ``CLAIMS``, in its order, each with the claim's statement."""
    got = _verdicts()
    assert list(got) == ["a", "b", "c", "ff"] == [key for key, _ in CLAIMS]
    assert all(got[key]["statement"] == statement for key, statement in CLAIMS)
    assert "voltage law (9)" in got["a"]["statement"] and "feedforward" in got["ff"]["statement"]


def test_the_evidence_of_a_quotes_the_voltage_laws_worst_values_and_fs_current() -> None:
    """(a)'s sentence: the voltage law's top frequency and saturation, its peak current against FS's, its error in mm."""
    a = _verdicts()["a"]
    assert a["verdict"] == "reproduced"
    assert a["evidence"] == ("the voltages swing rail to rail at up to 45 Hz, motors saturate up to 30 % of the time, "
                             "currents reach 80 A (FS: 10 A); its position error stays bounded (RMS ||x - x_t|| 3.00 mm): "
                             "the failure is in the actuation")  # fmt: skip


def test_the_evidence_of_b_is_in_mm_volts_percent_and_newtons() -> None:
    """(b)'s sentence: FS's RMS and max ||x - xr|| in mm, its mean voltage change, saturation and peak force."""
    b = _verdicts(fs=_run(rms_error_reference=2.25e-3, max_error_reference=4.5e-3, mean_voltage_step=0.1234,
                          peak_force=61.25))["b"]  # fmt: skip
    assert b["verdict"] == "reproduced"
    assert b["evidence"] == "RMS ||x - xr|| 2.25 mm (max 4.50 mm), 0.123 V mean change per period, 0 % saturation, peak force 61.2 N"


def test_b_is_judged_on_the_reference_error_not_the_target_error() -> None:
    """(b) compares RMS ||x - xr|| (not ||x - x_t||) with the paper's 2.5 mm: a large x_t error alone does not fail it."""
    assert _verdicts(fs=_run(rms_error_target=50e-3))["b"]["verdict"] == "reproduced"
    assert _verdicts(fs=_run(rms_error_reference=2.51e-3, rms_error_target=1e-3),
                     fs_no_corrective=_run(rms_error_reference=9e-3))["b"]["verdict"] == "not reproduced"  # fmt: skip


def test_the_evidence_of_c_states_the_rise_in_percent_and_the_best_gamma() -> None:
    """(c)'s sentence: the RMS ||x - xr|| with and without the corrective term, the rise in %, the best Gamma."""
    c = _verdicts(fs_no_corrective=_run(rms_error_reference=3e-3))["c"]
    assert c["verdict"] == "reproduced"
    assert c["evidence"] == ("without it RMS ||x - xr|| rises from 1.50 to 3.00 mm (+100 %); with the paper's Gamma = 1e-5 "
                             "the FS weights barely adapt in two laps (best Gamma of the sensitivity table: 1e-05, 1.40 mm)")  # fmt: skip
    fall = _verdicts(fs_no_corrective=_run(rms_error_reference=1.2e-3))["c"]
    assert fall["verdict"] == "not reproduced" and "(-20 %)" in fall["evidence"]


def test_c_is_judged_on_the_reference_error() -> None:
    """(c) compares RMS ||x - xr||: a rise of the x_t error alone is no degradation, a fall of it hides none."""
    assert _verdicts(fs_no_corrective=_run(rms_error_target=70e-3))["c"]["verdict"] == "not reproduced"
    assert _verdicts(fs_no_corrective=_run(rms_error_reference=3e-3, rms_error_target=1e-3))["c"]["verdict"] == "reproduced"


def test_the_evidence_of_ff_compares_target_errors_and_voltage_changes() -> None:
    """(ff)'s sentence: both RMS ||x - x_t|| in mm, both mean voltage changes, FS+FF's worst saturation."""
    ff = _verdicts(fs_ff=_run(rms_error_target=1.5e-3, rms_error_reference=9e-3, mean_voltage_step=0.08,
                              saturation_percent=[0.0, 0.125, 0, 0, 0, 0]))["ff"]  # fmt: skip
    assert ff["verdict"] == "holds"
    assert ff["evidence"] == ("RMS ||x - x_t|| 1.50 mm against the paper's law's 7.00 mm, 0.080 V per period against 0.060 V, "
                              "saturation 0.12 % of the worst motor's steps (only while starting from rest)")  # fmt: skip


def test_ff_is_judged_on_the_target_error_not_the_reference_error() -> None:
    """(ff) compares RMS ||x - x_t||: FS+FF with a small x_t error holds whatever its xr error, and not the reverse."""
    assert _verdicts(fs_ff=_run(rms_error_target=1.5e-3, rms_error_reference=50e-3))["ff"]["verdict"] == "holds"
    assert _verdicts(fs_ff=_run(rms_error_target=7e-3, rms_error_reference=0.1e-3))["ff"]["verdict"] == "does not hold"


def test_ff_needs_less_than_half_the_fs_target_error() -> None:
    """(ff) holds below half of FS's RMS ||x - x_t|| (7 mm here: 3.4 mm holds), not at 55 % of it (3.85 mm)."""
    assert _verdicts(fs_ff=_run(rms_error_target=3.4e-3))["ff"]["verdict"] == "holds"
    assert _verdicts(fs_ff=_run(rms_error_target=3.85e-3))["ff"]["verdict"] == "does not hold"


def test_a_needs_the_voltage_laws_own_chattering() -> None:
    """(a) is judged on the voltage law's frequencies: FS chattering does not make the voltage law fail."""
    quiet = _run(saturation_percent=[30.0] * 6, dominant_frequency=[2.0] * 6)
    assert _verdicts(voltage=quiet, fs=_run(dominant_frequency=[45.0] * 6))["a"]["verdict"] == "not reproduced"


def test_the_verdict_table_escapes_pipes_and_is_empty_without_verdicts() -> None:
    """The Markdown table of verdicts: no section without verdicts; '|' of the evidence escaped, verdict in bold."""
    assert _verdict_table([]) == ""
    table = _verdict_table([{"claim": "b", "statement": "it tracks", "verdict": "reproduced", "evidence": "RMS ||x - xr|| 1 mm"}])
    assert table.startswith("\n## Verdicts\n\n")
    assert "(b) it tracks" in table and "**reproduced**" in table and "RMS \\|\\|x - xr\\|\\| 1 mm" in table
    row = [line for line in table.splitlines() if "(b)" in line][0]
    assert row.replace("\\|", "").count("|") == 4  # (three cells: the evidence's own bars do not split it)


def test_a_reproduction_without_the_compared_runs_has_no_verdicts(tmp_path, monkeypatch) -> None:
    """Verdicts need the voltage, fs, fs_no_corrective and fs_ff runs: with fs alone (3 steps, figures stubbed out)
    metrics.json lists none and metrics.md has no Verdicts section; with the four, one per claim."""
    import json

    from controllers.experiments import reproduce

    monkeypatch.setattr(reproduce, "_figures", lambda *args: None)
    monkeypatch.setattr(reproduce, "_arm_picture", lambda *args: None)
    payload = reproduce.run_reproduction(tmp_path / "one", runs=("fs",), max_steps=3)
    assert payload["verdicts"] == [] and json.loads((tmp_path / "one" / "metrics.json").read_text())["verdicts"] == []
    assert "Verdicts" not in (tmp_path / "one" / "metrics.md").read_text()
    payload = reproduce.run_reproduction(tmp_path / "four", runs=("voltage", "fs", "fs_no_corrective", "fs_ff"), max_steps=3)
    assert [v["claim"] for v in payload["verdicts"]] == ["a", "b", "c", "ff"]
    assert "\n## Verdicts\n" in (tmp_path / "four" / "metrics.md").read_text()


# --- a "~" in an output file name (e.g. --json=~/r.json, which the shell does not expand) -------------------------


@pytest.fixture
def home(tmp_path, monkeypatch):
    """A fresh HOME, and a current folder elsewhere (with no '~' folder in it)."""
    (tmp_path / "home").mkdir()
    (tmp_path / "cwd").mkdir()
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    monkeypatch.chdir(tmp_path / "cwd")
    return tmp_path / "home"


def test_an_existing_file_named_with_a_tilde_is_refused(home) -> None:
    """``~/r.json`` that exists in HOME is refused unless overwrite, as the same file named by its full path is."""
    (home / "r.json").write_text("mine")
    with pytest.raises(CommandError, match="exists"):
        check_writable_file(home / "r.json", "--json")
    with pytest.raises(CommandError, match="exists"):
        check_writable_file("~/r.json", "--json")


def test_a_file_named_with_a_tilde_that_passed_the_check_is_written(home) -> None:
    """A name ``check_writable_file`` accepts is one ``write_file`` writes (in HOME), not an OSError after the work."""
    from controllers.experiments.options import write_file

    check_writable_file("~/r.json", "--json")
    write_file("~/r.json", "text\n", "--json")
    assert (home / "r.json").read_text() == "text\n"


def test_an_output_folder_named_with_a_tilde_is_written_in_home(home) -> None:
    """``--out ~/study`` (a ``~`` the shell left alone) is the folder in HOME, not a ``./~`` folder of the current one."""
    from controllers.experiments.options import write_outputs

    write_outputs("~/study", lambda folder: (folder / "a.txt").write_text("x\n"))
    assert (home / "study" / "a.txt").read_text() == "x\n"
    assert not (home.parent / "cwd" / "~").exists()


def test_every_commands_output_option_takes_a_tilde_as_home(home) -> None:
    """The argparse type of every --out/--json option turns ``~/x`` into HOME's x (``train --out=~/run`` included)."""
    assert output_path("~/run") == home / "run"
    assert output_path("run") == Path("run")
