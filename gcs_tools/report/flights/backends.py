"""Backends: where the jobs run.

:class:`LocalBackend` (a process pool, the default) or :class:`RayBackend`
(``ray.remote(run_job)``, the optional ``ray`` extra; a local Ray or a cluster). A backend has
``slots``, ``submit(job) -> handle``, ``wait(handles) -> some done``, ``result(handle)`` and
``close()``; :func:`gcs_tools.report.flights.margins.campaign` drives one. Both pickle
:func:`~gcs_tools.report.flights.jobs.run_job` by its module path, and every job is seeded from
its scenario, so both give the same results.
"""

from __future__ import annotations

from collections.abc import Callable
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor
from concurrent.futures import wait as futures_wait
from typing import Any

import autopilot
from gcs_tools.report.flights.jobs import Job, run_job


class LocalBackend:
    """A local process pool of `workers` processes (in this process when workers <= 1)."""

    name = "local"

    def __init__(self, workers: int = 2, pool: ProcessPoolExecutor | None = None) -> None:
        self.slots = max(1, int(workers))
        self._own = pool is None and self.slots > 1
        self.pool = pool if pool is not None else (
            ProcessPoolExecutor(self.slots) if self.slots > 1 else None)

    def submit(self, job: Job) -> Future:
        if self.pool is None:
            f: Future = Future()
            f.set_result(run_job(job))
            return f
        return self.pool.submit(run_job, job)

    def wait(self, handles: list) -> list:
        """Some of handles that are done (at least one)."""
        done, _ = futures_wait(handles, return_when=FIRST_COMPLETED)
        return [h for h in handles if h in done]

    @staticmethod
    def result(handle: Future) -> dict[str, Any]:
        return handle.result()

    def close(self) -> None:
        if self._own and self.pool is not None:
            self.pool.shutdown()


class RayBackend:
    """The same jobs on Ray (``pip install 'heli-ftampc[ray]'``): ``ray.remote(run_job)``.

    address None starts a local Ray with `workers` CPUs; "auto" or "ray://HOST:PORT" joins a
    cluster (its nodes need this package installed). Each job is seeded from its scenario, so a
    job gives the same result wherever it runs.
    """

    name = "ray"

    def __init__(self, address: str | None = None, workers: int = 2) -> None:
        import ray

        self.ray = ray
        env = {"env_vars": dict(autopilot.BLAS_ENV)}  # a Ray worker loads numpy first
        self._own = not ray.is_initialized()
        if self._own:
            kw: dict[str, Any] = {"runtime_env": env, "log_to_driver": False,
                                  "include_dashboard": False}
            if address is None:
                kw["num_cpus"] = max(1, int(workers))
            ray.init(address=address, **kw)
        self._fn = ray.remote(num_cpus=1)(run_job)
        self.slots = max(1, int(ray.cluster_resources().get("CPU", workers)))

    def submit(self, job: Job):
        return self._fn.remote(job)

    def wait(self, handles: list) -> list:
        ready, _ = self.ray.wait(handles, num_returns=1)
        return ready

    def result(self, handle) -> dict[str, Any]:
        return self.ray.get(handle)

    def close(self) -> None:
        if self._own:
            self.ray.shutdown()


def make_backend(name: str = "local", workers: int = 2, address: str | None = None):
    if name == "local":
        return LocalBackend(workers)
    if name == "ray":
        return RayBackend(address, workers)
    raise ValueError(f"backend must be 'local' or 'ray', got {name!r}")


def run_jobs(jobs: list[Job], workers: int = 2, pool: ProcessPoolExecutor | None = None,
             done: Callable[[], None] | None = None, backend=None) -> list[dict[str, Any]]:
    """run_job over jobs (results in job order): on `backend`, else on pool or a new local pool
    of `workers` processes. ``[run_job(j) for j in jobs]`` gives the same results."""
    if not jobs:
        return []
    be = backend or LocalBackend(workers, pool)
    try:
        left = {be.submit(j): i for i, j in enumerate(jobs)}
        res: list[Any] = [None] * len(jobs)
        while left:
            for h in be.wait(list(left)):
                res[left.pop(h)] = be.result(h)
                if done:
                    done()
        return res
    finally:
        if backend is None:
            be.close()

