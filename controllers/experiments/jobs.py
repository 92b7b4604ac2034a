"""Running independent jobs in process or through Ray, with a progress bar (``robustness`` and ``compare`` use it).

Jobs are plain picklable values and a module-level function; results come back in the
jobs' order whatever order they finish in, so what a study computes does not depend on
how its jobs were spread over workers.  Ray starts a local cluster of ``num_cpus``
workers, or joins an existing one at ``address``; its workers import this checkout even
when it is not installed (the driver puts it on their ``PYTHONPATH``).

A long study keeps each finished job's result in a :class:`JobStore` (``OUT/.partial``) until
it is written (:func:`run_stored_jobs`): rerunning an interrupted study reuses them, so an
interruption costs only the jobs that were running.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any, Callable, Sequence

__all__ = ["EXECUTORS", "PARTIAL", "run_jobs", "run_stored_jobs", "JobStore", "code_fingerprint", "check_ray_address"]

#: ways to run the jobs
EXECUTORS: tuple[str, ...] = ("serial", "ray")
#: seconds to wait for a Ray cluster's head to answer at ``--address`` (Ray itself retries for minutes)
CONNECT_TIMEOUT = 5.0
#: folder under a study's output that keeps each finished job's result until the study is written
PARTIAL = ".partial"


def check_ray_address(address: str) -> None:
    """Refuse an ``--address`` ``host:port`` (or ``ray://host:port``) where nothing answers, at once.

    ``"auto"`` and ``"local"`` are Ray's own and are left to it.

    :raises ValueError: naming the address.
    """
    import socket

    if address in ("auto", "local"):
        return
    host, sep, port = address.removeprefix("ray://").rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise ValueError(f"--address must be host:port, ray://host:port, 'auto' or 'local', got {address!r}")
    try:
        with socket.create_connection((host.strip("[]"), int(port)), timeout=CONNECT_TIMEOUT):
            pass
    except OSError as exc:
        raise ValueError(f"--address {address}: no Ray cluster answers there ({exc.strerror or exc})") from None


def run_jobs(
    fn: Callable[[Any], Any],
    jobs: Sequence[Any],
    executor: str = "serial",
    address: str | None = None,
    num_cpus: int | None = None,
    progress: bool = False,
    describe: Callable[[Any], str] | None = None,
    log: Callable[[str], None] | None = None,
    on_result: Callable[[int, Any], None] | None = None,
) -> list[Any]:
    """``[fn(job) for job in jobs]``, in process or as Ray tasks (one CPU each).

    :param fn: a module-level function (Ray ships it by reference).
    :param jobs: the jobs.
    :param executor: ``"serial"`` or ``"ray"`` (``address`` implies ``"ray"``).
    :param address: an existing Ray cluster (``None``: start a local one).
    :param num_cpus: CPUs of the local Ray cluster (``None``: all).
    :param progress: show a progress bar over the jobs (tqdm).
    :param describe: a job's name, for ``log``.
    :param log: called with one line per finished job.
    :param on_result: called with ``(index, result)`` as soon as each job finishes (in the order they finish),
        before ``log``: to store results of a long run as they arrive.
    """
    if address is not None:
        executor = "ray"
        check_ray_address(address)
    if executor not in EXECUTORS:
        raise ValueError(f"executor must be one of {EXECUTORS}, got {executor!r}")
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=len(jobs), unit="job", dynamic_ncols=True)
    out: list[Any] = [None] * len(jobs)
    done_count = 0

    def finished(i: int, result: Any) -> None:
        nonlocal done_count
        out[i] = result
        done_count += 1
        if on_result is not None:
            on_result(i, result)
        if bar is not None:
            bar.update(1)
        if log is not None and describe is not None:
            log(f"[{done_count}/{len(jobs)}] {describe(jobs[i])} done")

    try:
        if executor == "serial" or not jobs:
            for i, job in enumerate(jobs):
                finished(i, fn(job))
            return out
        try:
            import ray
        except ImportError as exc:
            raise ValueError("running through Ray needs ray: pip install 'puma-impedance[rl]' (or run serially)") from exc
        started_here = not ray.is_initialized()
        if started_here:
            if address is None:
                root = str(Path(__file__).resolve().parents[2])
                os.environ["PYTHONPATH"] = os.pathsep.join(p for p in (root, os.environ.get("PYTHONPATH")) if p)
            ray.init(
                address="local" if address is None else address,  # (local: a new instance, even beside a running cluster)
                num_cpus=num_cpus if address is None else None,
                include_dashboard=False,
                logging_level="warning",
                log_to_driver=False,
            )
        try:
            remote = ray.remote(num_cpus=1)(fn)
            pending = {remote.remote(job): i for i, job in enumerate(jobs)}
            while pending:
                ready, _ = ray.wait(list(pending), num_returns=1)
                i = pending.pop(ready[0])
                try:
                    result = ray.get(ready[0])
                except ray.exceptions.RayTaskError as exc:  # the job's own error, not Ray's report of it
                    cause = getattr(exc, "cause", None)
                    if isinstance(cause, BaseException):
                        raise cause from exc
                    raise
                finished(i, result)
            return out
        finally:
            if started_here:
                ray.shutdown()
    finally:
        if bar is not None:
            bar.close()


def code_fingerprint() -> str:
    """A digest of what a job's result depends on besides the job: the project's source files
    (``puma_impedance_env``, ``controllers``, ``agents``) and the versions of the numerical libraries."""
    import hashlib
    from importlib.metadata import PackageNotFoundError, version

    digest = hashlib.sha256()
    root = Path(__file__).resolve().parents[2]
    for package in ("puma_impedance_env", "controllers", "agents"):
        for path in sorted((root / package).rglob("*.py")):
            digest.update(str(path.relative_to(root)).encode())
            digest.update(path.read_bytes())
    for name in ("numpy", "scipy", "pin", "torch", "stable-baselines3", "gymnasium"):
        try:
            digest.update(f"{name}={version(name)}".encode())
        except PackageNotFoundError:
            digest.update(f"{name}=absent".encode())
    return digest.hexdigest()


class JobStore:
    """Finished jobs' results as ``folder/<name>.pkl``, each with the job it answers and the code that answered it
    (:func:`code_fingerprint`): a result is reused only if both are equal.

    :param folder: where the results are kept (created on the first save).
    :param name: a job's file name (without ``.pkl``); default: its ``name`` attribute.
    """

    def __init__(self, folder: Path, name: Callable[[Any], str] | None = None) -> None:
        self.folder = Path(folder)
        self.name = name if name is not None else (lambda job: job.name)
        self.fingerprint = code_fingerprint()

    def load(self, job: Any) -> Any | None:
        """The stored result of ``job``, or ``None`` (none stored, another job's, other code's, or cut short)."""
        import pickle

        path = self.folder / f"{self.name(job)}.pkl"
        if not path.exists():
            return None
        try:
            stored_job, fingerprint, result = pickle.loads(path.read_bytes())
        except Exception:  # (a file cut by the interruption, or of an older layout: run the job again)
            return None
        return result if stored_job == job and fingerprint == self.fingerprint else None

    def save(self, job: Any, result: Any) -> None:
        """Keep ``result`` as the answer of ``job`` (atomically: a file is whole or absent)."""
        import pickle

        self.folder.mkdir(parents=True, exist_ok=True)
        path = self.folder / f"{self.name(job)}.pkl"
        tmp = path.with_name(path.name + ".tmp")
        tmp.write_bytes(pickle.dumps((job, self.fingerprint, result)))
        tmp.replace(path)


def run_stored_jobs(
    fn: Callable[[Any], Any],
    jobs: Sequence[Any],
    store: JobStore,
    executor: str = "serial",
    address: str | None = None,
    num_cpus: int | None = None,
    progress: bool = False,
    log: Callable[[str], None] | None = None,
    describe: Callable[[Any], str] | None = None,
) -> list[Any]:
    """:func:`run_jobs` that takes the results ``store`` holds for its jobs and stores each new one as it arrives.

    :param store: the results of an interrupted run of the same jobs.
    :param log: called with one line on the reused results and one per finished job (with ``describe``).
    :param describe: a job's name for ``log`` (default: the store's file name).
    Other parameters: :func:`run_jobs`'s.
    """
    describe = describe if describe is not None else store.name
    results: list[Any] = [store.load(job) for job in jobs]
    reused = sum(r is not None for r in results)
    if reused and log is not None:
        log(f"reusing {reused} finished job(s) of an interrupted run ({store.folder})")
    todo = [i for i, r in enumerate(results) if r is None]
    done_count = reused

    def arrived(k: int, result: Any) -> None:
        nonlocal done_count
        i = todo[k]
        results[i] = result
        store.save(jobs[i], result)
        done_count += 1
        if log is not None:
            log(f"[{done_count}/{len(jobs)}] {describe(jobs[i])} done")

    run_jobs(fn, [jobs[i] for i in todo], executor, address, num_cpus, progress=progress, on_result=arrived)
    return results
