"""Where points are evaluated: one ``map`` interface for serial, loky, dask and any injected
executor, so the runner has a single code path.

A *mapper* is ``mapper(func, items, on_error) -> iterable of records``, in any order (the
runner matches records by ``point_id``). ``on_error(item, exc)`` turns a task that the
backend lost for one point alone (a dask worker that died under it) into a ``failed``
record; an exception that breaks the whole pool is raised instead, and the runner re-runs
the unfinished points each in its own process. :func:`open_mapper` builds a mapper for a
backend name and cleans up (workers, clusters) when the sweep ends:

- ``"serial"``: the built-in ``map`` in this process.
- ``"loky"``: joblib's loky process pool (``get_reusable_executor``) on ``jobs`` local
  workers, futures collected as they finish. Each worker starts a watchdog when it starts
  (not at its first task), so workers of a killed sweep exit within a second, and runs with
  one BLAS/OpenMP thread.
- ``"dask"``: futures on a ``dask.distributed`` cluster (``client.map`` + ``as_completed``):
  the scheduler at ``scheduler`` (an address ``tcp://host:8786`` or a scheduler file written
  by ``dask scheduler --scheduler-file`` or dask-jobqueue) or, when none is given, a
  ``LocalCluster`` of ``jobs`` single-threaded worker processes started for the sweep. A
  worker that dies (segfault, out of memory, SIGKILL) costs its point a reschedule; a point
  whose task still dies (``KilledWorker``, after the scheduler's ``allowed-failures``) is run
  again alone once the others are done (a point queued beside a crashing one then passes;
  ``retries`` more tries), and a failed row if it kills its worker again. A point over its
  time limit is recorded as timed out and its worker restarted through its nanny, which
  stops the call (a hard limit; without a nanny the call cannot be stopped and says so).
- ``executor=``: an object with ``.map(func, items)`` (``concurrent.futures`` executors,
  ``multiprocessing`` pools) or a plain map-like callable.
"""

from __future__ import annotations

import contextlib
import logging
import os
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path
from typing import Any

from chatter import InvalidParameter, StudyError

logger = logging.getLogger(__name__)

BACKENDS = ("loky", "dask", "serial")
OnError = Callable[[Any, BaseException], Any]
Mapper = Callable[..., Iterable[Any]]
#: Idle loky workers are kept this long for the next sweep of the same process (joblib's
#: default); workers of a dead sweep leave at once (watchdog).
LOKY_IDLE_S = 300
#: Environment of every loky worker: one BLAS/OpenMP thread (n_jobs workers on n_jobs cores).
ONE_THREAD_ENV = {name: "1" for name in (
    "OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "VECLIB_MAXIMUM_THREADS",
    "NUMEXPR_NUM_THREADS", "BLIS_NUM_THREADS")}


def check_backend(backend: str, jobs: int, scheduler: str | None) -> None:
    """Validate backend arguments (one-line errors naming the field)."""
    if backend not in BACKENDS:
        raise InvalidParameter(f"backend: expected one of {', '.join(BACKENDS)}, got {backend!r}")
    if isinstance(jobs, bool) or not isinstance(jobs, int) or jobs < 1:
        raise InvalidParameter(f"jobs: expected a positive integer, got {jobs!r}")
    if scheduler is not None and backend != "dask":
        raise InvalidParameter(f"scheduler: only used with backend 'dask', got backend {backend!r}")
    if scheduler is not None and (not isinstance(scheduler, str) or not scheduler.strip()):
        raise InvalidParameter(
            f"scheduler: expected an address (tcp://host:8786) or a scheduler file, got "
            f"{scheduler!r}"
        )


def _plain(map_like: Callable) -> Mapper:
    def mapper(func: Callable, items: list, on_error: OnError | None = None) -> Iterable[Any]:
        return map_like(func, items)

    return mapper


@contextlib.contextmanager
def open_mapper(
    backend: str = "loky",
    jobs: int = 2,
    scheduler: str | None = None,
    executor: Any = None,
    *,
    retries: int = 0,
) -> Iterator[tuple[Mapper, dict[str, Any]]]:
    """A mapper for the backend, and a description of it for the manifest. ``retries``:
    dask resubmits a point whose worker died under it this many times."""
    if executor is not None:
        map_like = executor.map if hasattr(executor, "map") else executor
        if not callable(map_like):
            raise InvalidParameter("executor: expected an object with .map or a map-like callable")
        yield _plain(map_like), {"backend": "executor", "executor": type(executor).__name__}
        return
    check_backend(backend, jobs, scheduler)
    if backend == "serial":
        yield _plain(map), {"backend": "serial", "jobs": 1}
        return
    if backend == "loky":
        yield _loky_mapper(jobs, os.getpid()), {"backend": "loky", "jobs": jobs}
        return
    with dask_client(jobs, scheduler) as (client, info):
        yield DaskMapper(client, retries=retries), info


def _loky_mapper(jobs: int, owner_pid: int) -> Mapper:
    from concurrent.futures import as_completed

    # joblib's factory, not loky's ``get_reusable_executor``: the reusable pool is one per
    # process, and a plain loky pool left behind by a sweep breaks the next
    # ``joblib.Parallel(backend="loky")`` in the same process (it reuses the pool and
    # expects joblib's temp-folder manager on it: the demo's CEA stage after its sweep).
    from joblib.executor import get_memmapping_executor

    from doe._worker import init_worker

    def mapper(func: Callable, items: list, on_error: OnError | None = None) -> Iterator[Any]:
        pool = get_memmapping_executor(
            jobs, timeout=LOKY_IDLE_S, initializer=init_worker,
            initargs=(owner_pid,), env=ONE_THREAD_ENV,
        )
        futures = [pool.submit(func, item) for item in items]
        try:
            for future in as_completed(futures):
                yield future.result()  # a dead worker breaks the pool: raised to the runner
        finally:
            for future in futures:
                future.cancel()

    return mapper


# -- dask ----------------------------------------------------------------------------------
class _Boxed:
    """An argument handed to dask as an opaque object: dask < 2024.12 reads a tuple whose
    first element is callable (our tasks' ``(evaluate, point_id, ...)``) as a task to run."""

    __slots__ = ("item",)

    def __init__(self, item: Any) -> None:
        self.item = item


class _DaskTask:
    """What a dask worker runs: ``func(item)``, plus the worker's address when the call
    overran its time limit and is still running (the client then restarts that worker)."""

    def __init__(self, func: Callable[[Any], dict[str, Any]]) -> None:
        self.func = func

    def __call__(self, boxed: _Boxed) -> dict[str, Any]:
        record = self.func(boxed.item)
        if isinstance(record, dict) and record.pop("stuck", False):
            try:
                from distributed import get_worker

                record["dask_worker"] = get_worker().address
            except (ImportError, ValueError):
                pass
        return record


class DaskMapper:
    """Futures on a dask client: ``client.map`` + ``as_completed``, one failed record per
    point the cluster lost (KilledWorker), hard time limits by restarting the worker."""

    def __init__(self, client: Any, *, retries: int = 0) -> None:
        self.client = client
        self.retries = retries

    def __call__(self, func: Callable, items: list, on_error: OnError | None = None
                 ) -> Iterator[Any]:
        from distributed import as_completed

        func = _DaskTask(func)
        # pure=False: a point asked for twice (a retry) is computed again, not looked up
        futures = self.client.map(func, [_Boxed(i) for i in items], pure=False)
        item_of = {f.key: item for f, item in zip(futures, items, strict=True)}
        suspects: list[Any] = []
        try:
            for future in as_completed(futures, loop=self.client.loop):
                item = item_of[future.key]
                record, _ = self._outcome(future, on_error)
                if record is None:
                    suspects.append(item)  # its worker died: run it again, alone, below
                    continue
                yield record
            # A point queued beside one that kills its worker dies with it, so each point
            # whose worker died is run again alone, after the others: an innocent one then
            # passes, a poisonous one kills only its own worker (``retries`` more times).
            for item in suspects:
                for _ in range(self.retries + 1):
                    future = self.client.submit(func, _Boxed(item), pure=False)
                    futures.append(future)
                    record, exc = self._outcome(future, on_error, wait=True)
                    if record is not None:
                        break
                yield record if record is not None else on_error(item, exc)
        finally:
            self.client.cancel([f for f in futures if not f.done()])

    def _outcome(self, future: Any, on_error: OnError | None, *, wait: bool = False
                 ) -> tuple[dict[str, Any] | None, BaseException | None]:
        """(record, None) for a finished future; (None, KilledWorker) when its worker died;
        anything else (a cancelled task, a lost scheduler) raises: the pool is broken."""
        if wait:
            from distributed import as_completed

            for _ in as_completed([future], loop=self.client.loop):
                pass
        if future.status == "finished":
            record = future.result()
            self._stop_stuck_call(record)
            return record, None
        exc = future.exception() if future.status == "error" else None
        if exc is None or on_error is None:
            raise StudyError(f"dask lost a task ({future.status}: {exc!r})")
        if type(exc).__name__ != "KilledWorker":
            raise exc
        return None, exc

    def _stop_stuck_call(self, record: dict[str, Any]) -> None:
        address = record.pop("dask_worker", None)
        if address is None:
            return
        try:
            result = self.client.restart_workers([address], raise_for_error=False)
        except Exception as exc:  # the scheduler refuses, the nanny is gone...
            result = {address: f"{type(exc).__name__}: {exc}"}
        status = result.get(address) if isinstance(result, dict) else None
        if status == "OK":
            record["error"] = (record.get("error") or "") + "; its worker was restarted"
            return
        logger.warning(
            "point %s overran its time limit on dask worker %s, which could not be restarted "
            "(%s; start workers with a nanny, the default of 'dask worker'); the call keeps "
            "running there", record.get("point_id"), address, status)


def _scheduler_kwargs(scheduler: str) -> dict[str, Any]:
    """``scheduler_file=`` for a path to an existing file, else ``address=``."""
    path = Path(scheduler).expanduser()
    if path.is_file():
        return {"scheduler_file": str(path)}
    if scheduler.endswith(".json") or os.sep in scheduler and "://" not in scheduler:
        raise StudyError(f"scheduler: the scheduler file {scheduler} does not exist")
    return {"address": scheduler}


@contextlib.contextmanager
def dask_client(jobs: int = 2, scheduler: str | None = None
                ) -> Iterator[tuple[Any, dict[str, Any]]]:
    """A dask client: connected to ``scheduler`` (address or scheduler file) or to a
    ``LocalCluster`` of ``jobs`` single-threaded worker processes made here (and closed)."""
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
            kwargs = _scheduler_kwargs(scheduler)
            try:
                client = Client(**kwargs, timeout="10s", set_as_default=False)
            except (OSError, TimeoutError, ValueError) as exc:
                reason = " ".join(str(exc).split())[:200]
                raise StudyError(f"scheduler: cannot connect to {scheduler!r} ({reason})") from None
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


class _Unboxing:
    """``func(boxed.item)``: a plain function of a :class:`_Boxed` argument, for dask."""

    def __init__(self, func: Callable[[Any], Any]) -> None:
        self.func = func

    def __call__(self, boxed: _Boxed) -> Any:
        return self.func(boxed.item)


def loky_map(jobs: int) -> Callable[[Callable, list], Iterator[Any]]:
    """``map(func, items)`` on ``jobs`` loky workers, results as they finish, for callers
    outside the sweep runner (the reconciliation's FE grid): the same reusable pool as the
    sweeps (one BLAS thread per worker, workers leave when this process dies)."""
    mapper = _loky_mapper(jobs, os.getpid())

    def loky(func: Callable, items: list) -> Iterator[Any]:
        return mapper(func, items)

    return loky


def dask_map(client: Any) -> Callable[[Callable, list], list]:
    """``map(func, items) -> list`` (in order) on a dask client, for callers outside the
    sweep runner (the reconciliation's FE grid): futures, an error raised as it comes."""

    def mapper(func: Callable, items: list) -> list:
        futures = client.map(_Unboxing(func), [_Boxed(i) for i in items], pure=False)
        try:
            return client.gather(futures)
        except Exception as exc:
            if type(exc).__name__ != "KilledWorker":
                raise
            raise StudyError(
                f"a dask worker died while evaluating ({' '.join(str(exc).split())[:200]}); "
                "what finished is kept, rerun to continue"
            ) from None
        finally:
            client.cancel([f for f in futures if not f.done()])

    return mapper
