"""The sweep runner: evaluate a design in parallel, store each finished chunk atomically,
resume after a crash, and record failures instead of dying on them.

One control loop serves every backend (serial, loky, dask, an injected executor): it maps
:func:`doe._worker.evaluate_task` over the pending points through a *mapper*
(:mod:`doe.backends`) and writes results as they arrive. Per-point errors and time-outs
become ``failed`` rows inside the worker. If the backend itself breaks (a worker process
killed by a segfault or the OOM killer), the unfinished points are run once more, each in
its own forked child process, so one poisonous point cannot take the sweep down; a second
backend failure stops the sweep with a StudyError, everything finished so far kept. On dask
a dead worker costs only its own point (``KilledWorker``, a failed row).

Before a run evaluates anything (holding the study's lock) it removes the temporary files
that killed runs left behind and sets aside results parts that are not this study's, each
said in one logged line (:mod:`doe.store`).
"""

from __future__ import annotations

import contextlib
import logging
import math
import os
import signal
import statistics
import threading
import time
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from chatter import InvalidParameter, StudyError
from doe import _worker, store
from doe._environment import git_revision, host_info, now_iso, package_versions
from doe._worker import evaluate_task, failed_record
from doe.backends import check_backend, open_mapper
from doe.evaluators import MappingEvaluator as _MappingEvaluator
from doe.evaluators import as_keyword_evaluator, check_evaluator, evaluator_spec
from doe.progress import Progress
from doe.space import ParameterSpace
from doe.store import RESERVED, Study

logger = logging.getLogger(__name__)

Evaluator = Callable[..., Mapping[str, Any]]
_FLUSH_TARGET_S = 1.0  # auto chunking: flush about once a second, or every point if slower
_MAX_CHUNK = 1000


def _check_outputs(outputs: Any, evaluate: Any) -> tuple[str, ...]:
    """The outputs every point must return (``outputs=`` or the evaluator's ``outputs``)."""
    if outputs is None:
        outputs = getattr(evaluate, "outputs", None)
        if outputs is None and isinstance(evaluate, _MappingEvaluator):
            outputs = getattr(evaluate.func, "outputs", None)
    if outputs is None:
        return ()
    if isinstance(outputs, str) or not all(isinstance(o, str) for o in outputs):
        raise InvalidParameter(f"outputs: expected a sequence of output names, got {outputs!r}")
    return tuple(outputs)


def _check_options(timeout_s: Any, retries: Any, chunk_size: Any) -> None:
    if timeout_s is not None and (
        isinstance(timeout_s, bool) or not isinstance(timeout_s, int | float)
        or not math.isfinite(timeout_s) or timeout_s <= 0
    ):
        raise InvalidParameter(
            f"timeout_s: expected a positive number of seconds, got {timeout_s!r}"
        )
    if isinstance(retries, bool) or not isinstance(retries, int) or retries < 0:
        raise InvalidParameter(f"retries: expected an integer >= 0, got {retries!r}")
    if chunk_size is not None and (
        isinstance(chunk_size, bool) or not isinstance(chunk_size, int) or chunk_size < 1
    ):
        raise InvalidParameter(f"chunk_size: expected a positive integer, got {chunk_size!r}")


def normalise_design(space: ParameterSpace, design_df: pd.DataFrame, *, first_id: int = 0):
    """Validate a design table against the space and give it ``point_id`` and clean dtypes."""
    if not isinstance(design_df, pd.DataFrame):
        raise InvalidParameter(f"design: expected a DataFrame, got {type(design_df).__name__}")
    if not len(design_df):
        raise InvalidParameter("design: no points")
    extra = [c for c in design_df.columns if c != "point_id" and c not in space.names]
    if extra:
        raise InvalidParameter(
            f"design table: unknown column(s) {', '.join(map(str, extra))}; expected the free "
            f"parameters {', '.join(space.names)}"
        )
    space.to_unit(design_df)  # raises on a missing column or a value out of range
    out = pd.DataFrame()
    if "point_id" in design_df.columns:
        ids = design_df["point_id"]
        if ids.isna().any() or not all(float(i).is_integer() and i >= 0 for i in ids):
            raise InvalidParameter("design table: point_id must be non-negative integers")
        if ids.duplicated().any():
            raise InvalidParameter("design table: duplicate point_id values")
        out["point_id"] = ids.astype(np.int64).to_numpy()
    else:
        out["point_id"] = np.arange(first_id, first_id + len(design_df), dtype=np.int64)
    for p in space.free:
        col = design_df[p.name].to_numpy()
        if p.kind == "continuous":
            out[p.name] = col.astype(float)
        elif p.kind == "integer":
            out[p.name] = col.astype(float).astype(np.int64)
        else:
            out[p.name] = pd.Series([_native(v) for v in col], dtype=object)
    return out


def _native(v: Any) -> Any:
    return v.item() if isinstance(v, np.generic) else v


def _same_design(stored: pd.DataFrame, given: pd.DataFrame, space: ParameterSpace) -> str | None:
    """None if every given point equals the stored point of the same id, else a reason."""
    merged = given.merge(stored, on="point_id", how="left", suffixes=("", "__stored"),
                         indicator=True)
    missing = merged.loc[merged["_merge"] == "left_only", "point_id"]
    if len(missing):
        return f"point {int(missing.iloc[0])} is not in the stored design"
    for name in space.names:
        a, b = merged[name].to_numpy(), merged[f"{name}__stored"].to_numpy()
        if space[name].kind == "categorical":
            diff = np.array([x != y for x, y in zip(a, b, strict=True)])
        else:
            diff = ~np.isclose(a.astype(float), b.astype(float), rtol=1e-12, atol=0.0)
        if diff.any():
            i = int(np.argmax(diff))
            return (f"point {int(merged['point_id'].iloc[i])}: {name} = {_native(a[i])!r}, "
                    f"stored {_native(b[i])!r}")
    return None


def _is_study(path: Path) -> bool:
    return (path / store.MANIFEST_FILE).is_file()


def run_sweep(
    space: ParameterSpace,
    design_df: pd.DataFrame,
    evaluate: Evaluator,
    out_dir: str | os.PathLike,
    *,
    jobs: int = 2,
    backend: str = "loky",
    scheduler: str | None = None,
    timeout_s: float | None = None,
    retries: int = 0,
    chunk_size: int | None = None,
    seed: int | None = None,
    resume: bool = False,
    progress: bool = True,
    executor: Any = None,
    evaluator: str | None = None,
    outputs: tuple[str, ...] | None = None,
) -> Study:
    """Evaluate every point of ``design_df`` with ``evaluate`` and store them in ``out_dir``.

    ``resume=True`` continues an existing study (only missing or failed points run; the
    space and design must match the stored ones) and starts a new one if there is none.
    ``executor`` (an object with ``.map`` or a map-like callable) replaces the backend.
    ``evaluator`` is the spec recorded in the manifest (default: ``module:qualname``).
    ``outputs``: names every point must return, not None (default: the evaluator's
    ``outputs`` attribute, if any); a point without one is a failed row. ``scheduler``: a
    dask scheduler address or scheduler file. Everything is validated before the study
    directory is created.
    """
    if not isinstance(space, ParameterSpace):
        raise InvalidParameter(f"space: expected a ParameterSpace, got {type(space).__name__}")
    _check_options(timeout_s, retries, chunk_size)
    if executor is None:
        check_backend(backend, jobs, scheduler)
    evaluate = as_keyword_evaluator(evaluate, space)
    check_evaluator(space, evaluate)
    required = _check_outputs(outputs, evaluate)
    design = normalise_design(space, design_df)
    path = Path(out_dir)
    exists = _is_study(path)
    if exists and not resume:
        raise StudyError(
            f"study directory {path} already exists; pass --resume to continue it, or choose "
            "another --out"
        )
    if exists:
        stored = store.open_study(path)
        store.check_writable(path)
        if stored.space.parameters != space.parameters:
            raise StudyError(
                f"resume: the space differs from the one stored in {path / store.SPACE_FILE}; "
                "resume with the same space file and --fidelity, or choose another --out"
            )
        reason = _same_design(stored.design(), design, space)
        if reason:
            raise StudyError(
                f"resume: the design differs from the stored one ({reason}); resume with the "
                "same --n, --seed and --design, or choose another --out"
            )
    elif path.exists() and (not path.is_dir() or any(path.iterdir())):
        raise StudyError(f"--out {path}: exists and is not an empty folder or a study")
    spec = evaluator or evaluator_spec(evaluate)
    quality = design_df.attrs.get("quality")
    if seed is None and isinstance(quality, Mapping):
        seed = quality.get("seed")
    if not exists:
        store.clean_temps(path)  # a half-made study of a killed sweep next to it
    with open_mapper(backend, jobs, scheduler, executor, retries=retries) as (mapper, info):
        if not exists:
            store.create_study(path, space, design, _new_manifest(space, design, quality,
                                                                  seed, spec))
        study = Study(path)
        with store.locked(path):
            _tidy(study)
            pending = study.pending_ids()
            _execute(study, pending, evaluate, mapper, info, kind="resume" if exists else "sweep",
                     evaluator=spec, timeout_s=timeout_s, retries=retries,
                     chunk_size=chunk_size, progress=progress, required=required)
    return study


def _tidy(study: Study) -> None:
    """Under the study's lock: remove killed runs' temporary files, set foreign parts aside."""
    store.clean_temps(study.path)
    store.read_records(study.path, set_aside=True)


def add_points(
    study_or_path: Study | str | os.PathLike,
    new_points_df: pd.DataFrame,
    evaluate: Evaluator,
    *,
    jobs: int = 2,
    backend: str = "loky",
    scheduler: str | None = None,
    timeout_s: float | None = None,
    retries: int = 0,
    chunk_size: int | None = None,
    progress: bool = True,
    executor: Any = None,
    evaluator: str | None = None,
    outputs: tuple[str, ...] | None = None,
) -> Study:
    """Append new design points (ids continue the numbering) to a study and evaluate them.

    The extended design is written first, so a crash while evaluating leaves the new points
    pending for a later ``run_sweep(..., resume=True)`` or ``chatter sweep --resume``.
    """
    study = study_or_path if isinstance(study_or_path, Study) else store.open_study(study_or_path)
    _check_options(timeout_s, retries, chunk_size)
    if executor is None:
        check_backend(backend, jobs, scheduler)
    evaluate = as_keyword_evaluator(evaluate, study.space)
    check_evaluator(study.space, evaluate)
    required = _check_outputs(outputs, evaluate)
    store.check_writable(study.path)
    if "point_id" in getattr(new_points_df, "columns", ()):
        new_points_df = new_points_df.drop(columns="point_id")
    old = study.design()
    start = int(old["point_id"].max()) + 1 if len(old) else 0
    new = normalise_design(study.space, new_points_df, first_id=start)
    spec = evaluator or evaluator_spec(evaluate)
    with open_mapper(backend, jobs, scheduler, executor, retries=retries) as (mapper, info):
        with store.locked(study.path):
            _tidy(study)
            store.write_design(study.path, pd.concat([old, new], ignore_index=True))
            manifest = study.manifest
            manifest.setdefault("design", {}).setdefault("additions", []).append(
                {"at": now_iso(), "n_points": len(new), "first_point_id": start,
                 "quality": new_points_df.attrs.get("quality")}
            )
            manifest["design"]["n_points"] = len(old) + len(new)
            store.write_manifest(study.path, manifest)
            _execute(study, new["point_id"].tolist(), evaluate, mapper, info, kind="add_points",
                     evaluator=spec, timeout_s=timeout_s, retries=retries,
                     chunk_size=chunk_size, progress=progress, required=required)
    return study


def _new_manifest(space, design, quality, seed, spec) -> dict[str, Any]:
    return {
        "format": store.FORMAT,
        "study_id": store.new_study_id(),
        "created_at": now_iso(),
        "started_at": None,
        "ended_at": None,
        "seed": seed,
        "fidelity": space.fixed.get("fidelity"),
        "evaluator": spec,
        "design": {"n_points": len(design), "quality": dict(quality) if quality else None},
        "environment": {
            "versions": package_versions(),
            "git_revision": git_revision(),
            **host_info(),
        },
        "runs": [],
        "timings": None,
    }


class _Writer:
    """Buffers finished records and flushes them as one atomic results part."""

    def __init__(self, study: Study, manifest: dict[str, Any], run: dict[str, Any],
                 chunk_size: int | None) -> None:
        self.study = study
        self.manifest = manifest
        self.run = run
        self.chunk_size = chunk_size
        self.space = study.space
        self.design = study.design().set_index("point_id")
        prev = store.read_records(study.path)
        self.prev_attempts = dict(zip(prev["point_id"], prev["attempts"], strict=True))
        self.buffer: list[dict[str, Any]] = []
        self.t0 = time.monotonic()
        self.n_finished = 0

    def add(self, record: dict[str, Any]) -> None:
        self.buffer.append(record)
        self.n_finished += 1
        if self.chunk_size is not None:
            due = len(self.buffer) >= self.chunk_size
        else:
            per_point = (time.monotonic() - self.t0) / self.n_finished
            target = min(_MAX_CHUNK, max(1, int(_FLUSH_TARGET_S / max(per_point, 1e-9))))
            due = len(self.buffer) >= target
        if due:
            self.flush()

    def _row(self, rec: dict[str, Any]) -> dict[str, Any]:
        pid = rec["point_id"]
        row: dict[str, Any] = {"point_id": pid}
        point = self.design.loc[pid]
        for name in self.space.names:
            row[name] = _native(point[name])
        row.update(self.space.fixed)
        for key, value in rec["outputs"].items():
            if key in row:
                if row[key] == value:
                    continue  # the evaluator echoes an input: keep one column
                key = f"output_{key}"
            elif key in RESERVED or key.startswith("_"):
                key = f"output_{key}"
            row[key] = value
        prev = self.prev_attempts.get(pid)
        prev = 0 if prev is None or prev != prev else int(prev)
        row.update({
            "status": rec["status"],
            "error": rec["error"],
            "elapsed_s": rec["elapsed_s"],
            "attempts": prev + int(rec["attempts"]),
            "_finished_at": rec["finished_at"],
            "_worker": rec["worker"],
            "_run": len(self.manifest["runs"]),
        })
        return row

    def flush(self) -> None:
        if not self.buffer:
            return
        records, self.buffer = self.buffer, []
        store.append_failures(self.study.path, records)
        rows = pd.DataFrame([self._row(r) for r in records])
        front = ["point_id", *self.space.names, *self.space.fixed]
        tail = ["status", "error", "elapsed_s", "attempts", "_finished_at", "_worker", "_run"]
        middle = [c for c in rows.columns if c not in front and c not in tail]
        rows = rows[front + middle + tail]
        identity = store.part_identity(self.manifest.get("study_id"), self.design.reset_index(),
                                       self.space.names, rows["point_id"].tolist())
        store.write_part(self.study.path, rows, identity)
        self.run["n_finished"] += len(records)
        self.run["n_ok"] += sum(r["status"] == "ok" for r in records)
        self.run["n_failed"] += sum(r["status"] != "ok" for r in records)
        self.run["updated_unix"] = time.time()
        store.write_manifest(self.study.path, self.manifest)


def _execute(
    study: Study,
    point_ids: list[int],
    evaluate: Evaluator,
    mapper,
    info: dict[str, Any],
    *,
    kind: str,
    evaluator: str,
    timeout_s: float | None,
    retries: int,
    chunk_size: int | None,
    progress: bool,
    required: tuple[str, ...] = (),
) -> None:
    """The control loop (caller holds the study lock)."""
    manifest = study.manifest
    host = host_info()
    run = {
        "kind": kind,
        "state": "running",
        "started_at": now_iso(),
        "ended_at": None,
        "started_unix": time.time(),
        "updated_unix": time.time(),
        "host": host["host"],
        "pid": host["pid"],
        "argv": host["argv"],
        **info,
        "evaluator": evaluator,
        "timeout_s": timeout_s,
        "retries": retries,
        "chunk_size": chunk_size,
        "n_planned": len(point_ids),
        "n_finished": 0,
        "n_ok": 0,
        "n_failed": 0,
    }
    manifest["runs"].append(run)
    manifest["started_at"] = manifest.get("started_at") or run["started_at"]
    store.write_manifest(study.path, manifest)
    with _interrupts_noted():
        _loop(study, point_ids, evaluate, mapper, manifest, run, timeout_s=timeout_s,
              retries=retries, chunk_size=chunk_size, progress=progress, kind=kind,
              required=required)


@contextlib.contextmanager
def _interrupts_noted():
    """While the sweep runs, a real SIGINT or SIGTERM is noted before its handler raises
    KeyboardInterrupt, so the worker code tells it from a KeyboardInterrupt raised by the
    evaluator (a failed point)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = {}
    for sig in (signal.SIGINT, signal.SIGTERM):
        handler = signal.getsignal(sig)
        if callable(handler):
            previous[sig] = handler

            def noting(signum, frame, _handler=handler):
                _worker.note_interrupt()
                return _handler(signum, frame)

            signal.signal(sig, noting)
    try:
        yield
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        _worker.clear_interrupt()


def _loop(study, point_ids, evaluate, mapper, manifest, run, *, timeout_s, retries,
          chunk_size, progress, kind, required) -> None:
    writer = _Writer(study, manifest, run, chunk_size)
    design = writer.design
    space = study.space
    bar = Progress(len(point_ids), enabled=progress, label=f"{kind} {study.path.name}")

    def task(pid: int, isolate: bool) -> tuple:
        params = {name: _native(design.loc[pid, name]) for name in space.names}
        params.update(space.fixed)
        return (evaluate, pid, params, timeout_s, retries, isolate, owner, required)

    owner = os.getpid()
    remaining = set(point_ids)
    t_start = time.monotonic()
    try:
        for isolate in (False, True):
            items = [task(pid, isolate) for pid in sorted(remaining)]
            if not items:
                break
            try:
                for record in mapper(evaluate_task, items, failed_record):
                    remaining.discard(record["point_id"])
                    writer.add(record)
                    bar.update(record["status"])
                break
            except Exception as exc:
                writer.flush()
                message = " ".join(f"{type(exc).__name__}: {exc}".split())[:300]
                if isolate or not remaining:
                    raise StudyError(
                        f"sweep backend failed twice ({message}); {len(remaining)} point(s) "
                        f"left pending in {study.path}; fix the cause and rerun with --resume"
                    ) from exc
                logger.warning(
                    "backend failure (%s); re-running %d unfinished point(s), each in its own "
                    "process", message, len(remaining)
                )
                run["backend_failure"] = message
        writer.flush()
        run["state"] = "finished"
    except KeyboardInterrupt:
        writer.flush()
        run["state"] = "interrupted"
        raise
    except BaseException:
        run["state"] = "failed"
        raise
    finally:
        bar.close()
        run["ended_at"] = now_iso()
        run["updated_unix"] = time.time()
        run["wall_s"] = time.monotonic() - t_start
        if run["state"] == "finished":
            manifest["ended_at"] = run["ended_at"]
            store.compact(study.path)
            manifest["timings"] = _timings(store.read_records(study.path))
        store.write_manifest(study.path, manifest)


def _timings(records: pd.DataFrame) -> dict[str, Any] | None:
    if not len(records):
        return None
    el = {int(i): float(t) for i, t in zip(records["point_id"], records["elapsed_s"],
                                           strict=True) if t == t}
    values = list(el.values())
    return {
        "n_points": len(el),
        "total_s": float(sum(values)),
        "mean_s": statistics.fmean(values) if values else None,
        "median_s": statistics.median(values) if values else None,
        "max_s": max(values) if values else None,
        "per_point_s": {str(k): round(v, 6) for k, v in el.items()},
    }
