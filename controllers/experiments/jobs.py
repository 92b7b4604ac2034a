"""Running independent jobs in process or through Ray, with a progress bar (``robustness`` and ``compare`` use it).

Jobs are plain picklable values and a module-level function; results come back in the
jobs' order whatever order they finish in, so what a study computes does not depend on
how its jobs were spread over workers.  Ray starts a local cluster of ``num_cpus``
workers, or joins an existing one at ``address``; its workers import this checkout even
when it is not installed (the driver puts it on their ``PYTHONPATH``).
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any, Callable, Sequence

__all__ = ["EXECUTORS", "run_jobs", "check_ray_address"]

#: ways to run the jobs
EXECUTORS: tuple[str, ...] = ("serial", "ray")
#: seconds to wait for a Ray cluster's head to answer at ``--address`` (Ray itself retries for minutes)
CONNECT_TIMEOUT = 5.0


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
