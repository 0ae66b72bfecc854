"""Where points are evaluated: one ``map`` interface for serial, joblib/loky, dask and any
injected executor, so the runner has a single code path.

A *mapper* is ``mapper(func, items) -> iterable of func(item)``, in any order (the runner
matches results by ``point_id``). :func:`open_mapper` builds one for a backend name and
cleans up (workers, clusters) when the sweep ends:

- ``"serial"``: the built-in ``map`` in this process.
- ``"loky"``: ``joblib.Parallel(n_jobs=jobs, return_as="generator_unordered")`` on local
  worker processes, with ``inner_max_num_threads=1`` (OMP/BLAS env vars set to 1 in workers).
- ``"dask"``: the same joblib call under ``parallel_config(backend="dask")`` on a
  ``dask.distributed`` cluster: the scheduler at ``scheduler`` or, when none is given, a
  ``LocalCluster`` of ``jobs`` single-threaded worker processes started for the sweep.
- ``executor=``: an object with ``.map(func, items)`` (``concurrent.futures`` executors,
  ``multiprocessing`` pools, a dask ``Client``'s executor) or a plain map-like callable.
"""

from __future__ import annotations

import contextlib
import logging
from collections.abc import Callable, Iterable, Iterator
from typing import Any

from chatter import InvalidParameter, StudyError

logger = logging.getLogger(__name__)

BACKENDS = ("loky", "dask", "serial")
Mapper = Callable[[Callable[[Any], Any], list], Iterable[Any]]


def _joblib_mapper(n_jobs: int) -> Mapper:
    from joblib import Parallel, delayed

    def mapper(func: Callable[[Any], Any], items: list) -> Iterable[Any]:
        return Parallel(n_jobs=n_jobs, return_as="generator_unordered")(
            delayed(func)(item) for item in items
        )

    return mapper


def check_backend(backend: str, jobs: int, scheduler: str | None) -> None:
    """Validate backend arguments (one-line errors naming the field)."""
    if backend not in BACKENDS:
        raise InvalidParameter(f"backend: expected one of {', '.join(BACKENDS)}, got {backend!r}")
    if isinstance(jobs, bool) or not isinstance(jobs, int) or jobs < 1:
        raise InvalidParameter(f"jobs: expected a positive integer, got {jobs!r}")
    if scheduler is not None and backend != "dask":
        raise InvalidParameter(f"scheduler: only used with backend 'dask', got backend {backend!r}")


@contextlib.contextmanager
def open_mapper(
    backend: str = "loky",
    jobs: int = 2,
    scheduler: str | None = None,
    executor: Any = None,
) -> Iterator[tuple[Mapper, dict[str, Any]]]:
    """A mapper for the backend, and a description of it for the manifest."""
    if executor is not None:
        mapper = executor.map if hasattr(executor, "map") else executor
        if not callable(mapper):
            raise InvalidParameter("executor: expected an object with .map or a map-like callable")
        yield mapper, {"backend": "executor", "executor": type(executor).__name__}
        return
    check_backend(backend, jobs, scheduler)
    if backend == "serial":
        yield map, {"backend": "serial", "jobs": 1}
        return
    from joblib import parallel_config

    if backend == "loky":
        with parallel_config(backend="loky", inner_max_num_threads=1):
            yield _joblib_mapper(jobs), {"backend": "loky", "jobs": jobs}
        return
    with _dask_client(jobs, scheduler) as (client, info):
        with parallel_config(backend="dask", client=client):
            yield _joblib_mapper(-1), info


@contextlib.contextmanager
def _dask_client(jobs: int, scheduler: str | None) -> Iterator[tuple[Any, dict[str, Any]]]:
    try:
        from distributed import Client, LocalCluster
    except ImportError:
        raise StudyError(
            "backend 'dask' needs dask.distributed; install it with pip install "
            "'wiper-chatter[dask]'"
        ) from None
    cluster = None
    try:
        if scheduler:
            try:
                client = Client(scheduler, timeout="10s", set_as_default=False)
            except (OSError, TimeoutError) as exc:
                raise StudyError(f"scheduler: cannot connect to {scheduler!r} ({exc})") from None
        else:
            cluster = LocalCluster(
                n_workers=jobs, threads_per_worker=1, processes=True, dashboard_address=None
            )
            client = Client(cluster, set_as_default=False)
        n_workers = len(client.scheduler_info().get("workers", {}))
        info = {
            "backend": "dask",
            "scheduler": client.scheduler.address,
            "local_cluster": cluster is not None,
            "n_workers": n_workers,
            "jobs": jobs if cluster is not None else n_workers,
        }
        try:
            yield client, info
        finally:
            client.close()
    finally:
        if cluster is not None:
            cluster.close()
