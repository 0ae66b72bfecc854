"""What runs on a worker for one design point: limit threads, call, retry, build the record.

Everything the evaluator raises is caught here and turned into a ``failed`` record, so a bad
point never reaches the sweep's control loop: an exception, a ``KeyboardInterrupt`` raised
by the evaluator itself (not the user's Ctrl-C, which stops the sweep), outputs that are not
finite numbers (NaN, inf), an output the evaluator declares (``outputs``) missing or None,
an output name that is not a column name. Workers never touch the study directory; only
the parent process writes, so a dying worker cannot corrupt it.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import socket
import time
import traceback
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np

from doe._timeout import PointTimeout, RemoteError, SoftPointTimeout, call_limited, exit_with_parent
from doe.space import NAME_PATTERN

_controller = None
_watching = False
_interrupted = False


class InvalidOutput(ValueError):
    """The evaluator returned an output the study cannot store as a result."""


def note_interrupt() -> None:
    """Record that this process received a real interrupt (Ctrl-C, SIGTERM): a
    ``KeyboardInterrupt`` seen now stops the sweep instead of failing the point."""
    global _interrupted
    _interrupted = True


def clear_interrupt() -> None:
    global _interrupted
    _interrupted = False


def init_worker(owner_pid: int) -> None:
    """Initializer of a loky worker (a direct child of the sweep process): watch the sweep
    from the start, so a worker that has not run a task yet exits too when the sweep is
    killed; exit at once if the sweep died while this worker was starting."""
    if os.getppid() != owner_pid:
        os._exit(3)
    _watch_owner(owner_pid)


def _watch_owner(owner_pid: int | None) -> None:
    """In a worker process started by the sweep (loky), exit when the sweep process dies.

    A SIGKILLed sweep would otherwise leave its workers computing points nobody will store,
    on the cores the resumed sweep needs. Only direct children of the sweep are watched:
    never the sweep process itself (serial runs) nor remote dask workers.
    """
    global _watching
    if _watching or owner_pid is None or os.getpid() == owner_pid:
        return
    if os.getppid() == owner_pid:
        exit_with_parent(owner_pid)
        _watching = True


def _limit_threads():
    """One BLAS/OpenMP thread per worker: n_jobs workers on n_jobs cores, no oversubscription.

    The threadpoolctl controller (which scans the loaded libraries) is built once per process.
    """
    global _controller
    if _controller is None:
        from threadpoolctl import ThreadpoolController

        _controller = ThreadpoolController()
    return _controller.limit(limits=1)


def _json_default(obj: Any) -> Any:
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return dataclasses.asdict(obj)
    if isinstance(obj, set | frozenset):
        return sorted(obj, key=repr)
    return str(obj)


def encode_outputs(out: Any, required: tuple[str, ...] = ()) -> dict[str, Any]:
    """Validate an evaluator's return value and flatten it to table cells.

    Scalars (str, int, float, bool, None; numpy scalars become Python ones) are kept; any
    other value is JSON-encoded into a string cell. Raises :class:`InvalidOutput` for a
    name that is not a column name (letters, digits, ``_``; it becomes a file name when a
    surrogate is fitted to it), a number that is NaN or infinite, and a ``required`` output
    that is missing or None.
    """
    if not isinstance(out, Mapping):
        raise TypeError(f"evaluator returned {type(out).__name__}; expected a mapping of outputs")
    cells: dict[str, Any] = {}
    for key, value in out.items():
        if not isinstance(key, str):
            raise TypeError(f"evaluator output key {key!r} is not a string")
        if not NAME_PATTERN.match(key):
            raise InvalidOutput(
                f"output name {key!r} is not a column name (letters, digits and _, not "
                "starting with a digit)"
            )
        if isinstance(value, np.generic):
            value = value.item()
        if isinstance(value, float) and not math.isfinite(value):
            raise InvalidOutput(f"output {key!r} is {value!r}, not a finite number")
        if value is None or isinstance(value, str | bool | int | float):
            cells[key] = value
        else:
            cells[key] = json.dumps(value, default=_json_default, allow_nan=True)
    missing = [k for k in required if cells.get(k) is None]
    if missing:
        raise InvalidOutput(
            f"output {missing[0]!r} missing or None (the evaluator declares "
            f"{', '.join(required)})"
        )
    return cells


def _describe(exc: BaseException) -> tuple[str, str]:
    if isinstance(exc, RemoteError):
        return f"{exc.type_name}: {exc}", exc.tb
    return f"{type(exc).__name__}: {exc}", "".join(traceback.format_exception(exc))


def evaluate_point(
    evaluate: Callable[..., Any],
    point_id: int,
    params: Mapping[str, Any],
    timeout_s: float | None = None,
    retries: int = 0,
    isolate: bool = False,
    owner_pid: int | None = None,
    required: tuple[str, ...] = (),
) -> dict[str, Any]:
    """Evaluate one point with up to ``retries`` extra attempts; never raises for the point
    (only for a real interrupt of this process, :func:`note_interrupt`).

    ``owner_pid`` is the sweep process: a worker forked or spawned by it exits when it dies.
    ``required``: outputs that must be present and not None (see :func:`encode_outputs`).
    """
    _watch_owner(owner_pid)
    t0 = time.perf_counter()
    errors: list[str] = []
    tracebacks: list[str] = []
    outputs: dict[str, Any] = {}
    status = "failed"
    attempts = 0
    stuck = False
    with _limit_threads():
        for attempt in range(1, retries + 2):
            attempts = attempt
            try:
                outputs = encode_outputs(
                    call_limited(evaluate, params, timeout_s, isolate=isolate), required
                )
                status = "ok"
                break
            except PointTimeout as exc:
                stuck = isinstance(exc, SoftPointTimeout)
                errors.append(f"PointTimeout: {exc}")
                tracebacks.append(f"attempt {attempt}: PointTimeout: {exc}\n")
                if stuck:
                    break  # the call still runs: another attempt would run beside it
            except KeyboardInterrupt as exc:
                if _interrupted:
                    raise  # the user's Ctrl-C or a SIGTERM: stop the sweep
                message, tb = _describe(exc)
                errors.append(f"{message} (raised by the evaluator)")
                tracebacks.append(f"attempt {attempt}:\n{tb}")
            except (Exception, SystemExit) as exc:
                message, tb = _describe(exc)
                errors.append(message)
                tracebacks.append(f"attempt {attempt}:\n{tb}")
    error = None
    if status == "failed":
        error = " ".join(errors[-1].split())
        if len(error) > 500:
            error = error[:497] + "..."
    elapsed = time.perf_counter() - t0
    record = {
        "point_id": int(point_id),
        "status": status,
        "error": error,
        "elapsed_s": elapsed if math.isfinite(elapsed) else None,
        "attempts": attempts,
        "outputs": outputs,
        "traceback": "".join(tracebacks) if status == "failed" else None,
        "finished_at": time.time(),
        "worker": f"{socket.gethostname()}:{os.getpid()}",
    }
    if stuck:
        record["stuck"] = True
    return record


def failed_record(item: tuple, exc: BaseException, *, attempts: int = 1) -> dict[str, Any]:
    """The ``failed`` record of a task the backend lost (its worker died under it)."""
    message = " ".join(f"{type(exc).__name__}: {exc}".split())
    if type(exc).__name__ == "KilledWorker":
        message = ("KilledWorker: the dask worker evaluating this point died (segfault, out of "
                   "memory or killed) as often as the scheduler allows (allowed-failures)")
    return {
        "point_id": int(item[1]),
        "status": "failed",
        "error": message[:500],
        "elapsed_s": None,
        "attempts": attempts,
        "outputs": {},
        "traceback": f"{message}\n",
        "finished_at": time.time(),
        "worker": "dask",
    }


def evaluate_task(task: tuple) -> dict[str, Any]:
    """Single-argument form of :func:`evaluate_point`, for ``map``-style executors."""
    return evaluate_point(*task)
