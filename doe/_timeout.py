"""Per-point time limits and crash isolation for one evaluator call.

Two mechanisms, chosen by where the call runs:

- **hard** (POSIX, main thread of its process: loky workers and serial runs): the call runs in
  a forked child process (its own process group) and the result comes back through a pipe.
  When the limit passes the whole group is killed with SIGKILL, so a hang inside C code (a
  LAPACK call, a stuck solver) is stopped too, and a segfault kills only the child. Forking
  is copy-on-write: a few milliseconds per call, paid only when a limit is set or isolation
  is asked for.
- **soft** (any other thread, e.g. a dask worker's task thread, where forking would risk
  deadlocks on locks held by other threads): the call runs in a daemon thread and the
  caller stops waiting after the limit (:class:`SoftPointTimeout`); the call cannot be
  killed from here. On dask the sweep then restarts the worker through its nanny, which
  stops it (:mod:`doe.backends`).
"""

from __future__ import annotations

import os
import pickle
import select
import signal
import threading
import time
import traceback
from collections.abc import Callable, Mapping
from typing import Any


class PointTimeout(TimeoutError):
    """The evaluator did not return within the per-point time limit."""


class SoftPointTimeout(PointTimeout):
    """The time limit passed but the call could not be killed and is still running."""


class EvaluatorCrashed(RuntimeError):
    """The isolated evaluator process died without returning (signal or os._exit)."""


class RemoteError(Exception):
    """An exception raised by the evaluator in the child process, with its traceback text."""

    def __init__(self, type_name: str, message: str, tb: str) -> None:
        super().__init__(message)
        self.type_name = type_name
        self.tb = tb


def can_hard_limit() -> bool:
    """True when the call may fork (POSIX and the process's main thread)."""
    return hasattr(os, "fork") and threading.current_thread() is threading.main_thread()


def call_limited(
    func: Callable[..., Any],
    kwargs: Mapping[str, Any],
    timeout_s: float | None,
    *,
    isolate: bool = False,
) -> Any:
    """``func(**kwargs)`` under a time limit and/or in an isolated child process.

    Raises PointTimeout when the limit passes, EvaluatorCrashed when the child dies, and
    RemoteError carrying the child's exception and traceback text.
    """
    if timeout_s is None and not isolate:
        return func(**kwargs)
    if can_hard_limit():
        return _call_forked(func, kwargs, timeout_s)
    if timeout_s is None:
        return func(**kwargs)
    return _call_threaded(func, kwargs, timeout_s)


def _call_forked(func: Callable[..., Any], kwargs: Mapping[str, Any], timeout_s: float | None):
    read_fd, write_fd = os.pipe()
    parent_pid = os.getpid()
    pid = os.fork()
    if pid == 0:  # child: never returns
        os.close(read_fd)
        _child(func, kwargs, write_fd, parent_pid)
    os.close(write_fd)
    try:
        os.setpgid(pid, pid)
    except OSError:
        pass  # the child already did it, or already exited
    deadline = None if timeout_s is None else time.monotonic() + timeout_s
    chunks: list[bytes] = []
    timed_out = False
    stopped = True  # until the child's result is read: an interrupt here kills the child
    try:
        while True:
            wait = None if deadline is None else max(0.0, deadline - time.monotonic())
            ready, _, _ = select.select([read_fd], [], [], wait)
            if not ready:
                timed_out = True
                break
            data = os.read(read_fd, 1 << 16)
            if not data:
                break
            chunks.append(data)
        stopped = timed_out
    finally:
        os.close(read_fd)
        if stopped:
            _kill_group(pid)
        _, status = os.waitpid(pid, 0)
    if timed_out:
        raise PointTimeout(f"exceeded the time limit of {timeout_s:g} s; process killed")
    if not chunks:
        if os.WIFSIGNALED(status):
            sig = os.WTERMSIG(status)
            raise EvaluatorCrashed(f"evaluator process died with signal {signal.Signals(sig).name}")
        raise EvaluatorCrashed(
            f"evaluator process exited with status {os.waitstatus_to_exitcode(status)} "
            "without returning"
        )
    kind, payload = pickle.loads(b"".join(chunks))
    if kind == "ok":
        return payload
    raise RemoteError(*payload)


def _child(func, kwargs, write_fd: int, parent_pid: int) -> None:
    code = 0
    try:
        try:
            os.setpgid(0, 0)
        except OSError:
            pass
        exit_with_parent(parent_pid)
        try:
            msg = ("ok", func(**kwargs))
        except BaseException as exc:
            msg = ("error", (type(exc).__name__, str(exc), traceback.format_exc()))
        try:
            data = pickle.dumps(msg)
        except Exception as exc:
            data = pickle.dumps(
                ("error", (type(exc).__name__, f"result is not picklable: {exc}",
                           traceback.format_exc()))
            )
        view = memoryview(data)
        while view:
            n = os.write(write_fd, view)
            view = view[n:]
    except BaseException:
        code = 1
    finally:
        os._exit(code)


def exit_with_parent(parent_pid: int, interval_s: float = 1.0) -> None:
    """Start a watchdog thread: exit this process (status 3) once ``parent_pid`` is no longer
    its parent, i.e. the parent died and the process was re-parented."""

    def watch() -> None:
        while True:
            time.sleep(interval_s)
            if os.getppid() != parent_pid:
                os._exit(3)

    threading.Thread(target=watch, daemon=True, name="doe-watchdog").start()


def _kill_group(pid: int) -> None:
    try:
        os.killpg(pid, signal.SIGKILL)
    except OSError:
        try:
            os.kill(pid, signal.SIGKILL)
        except OSError:
            pass


def _call_threaded(func: Callable[..., Any], kwargs: Mapping[str, Any], timeout_s: float):
    box: dict[str, Any] = {}

    def target() -> None:
        try:
            box["value"] = func(**kwargs)
        except BaseException as exc:
            box["error"] = exc

    thread = threading.Thread(target=target, daemon=True, name="doe-point")
    thread.start()
    thread.join(timeout_s)
    if thread.is_alive():
        raise SoftPointTimeout(
            f"exceeded the time limit of {timeout_s:g} s (the call could not be killed from a "
            "worker thread)"
        )
    if "error" in box:
        raise box["error"]
    return box["value"]
