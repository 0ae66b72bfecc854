"""The study directory: one folder per sweep, self-describing and safe against crashes.

Layout::

    STUDY/
      space.toml            the parameter space (free and fixed parameters)
      design.parquet        point_id + one column per free parameter
      manifest.json         versions, git revision, seed, fidelity, host, runs, timings, quality
      results/part-NNNNNN.parquet
                            finished points, one file per flushed chunk
      logs/failures.log     tracebacks of failed attempts
      rejected/             results parts set aside: not this study's, or unreadable
      .lock                 held (flock) by the process running the sweep

Every file is written to a temporary name and renamed into place (``chatter.atomic``), and
a new study is assembled in a temporary sibling folder renamed into place at the end, so a
crash at any moment leaves the last good state and never a half-made study. A point may
appear in several parts (a failed point re-run on resume); the latest part wins.

Every part carries its study's identity (``df.attrs["chatter_part"]``, stored in the Parquet
metadata): the study id of the manifest and a SHA-256 of the design rows of its points. A
part is used only if it is readable, has this study's id, and its points and parameter values
are this study's design; any other part (copied in from another study, truncated, corrupt,
empty) is named in one logged line and never used, and the next run that holds the study's
lock moves it to ``rejected/``. Studies made before parts carried an identity (no
``study_id`` in the manifest) are checked on their points and values alone.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import logging
import os
import re
import shutil
import tempfile
import time
import uuid
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from chatter import StudyError
from chatter.atomic import (
    atomic_write,
    atomic_write_json,
    atomic_write_text,
    clean_stale_temps,
    temp_suffix,
)
from doe._environment import pid_alive
from doe.space import ParameterSpace

try:
    import fcntl
except ImportError as _exc:  # pragma: no cover - exercised by a test with fcntl hidden
    raise ImportError(
        "wiper-chatter needs a POSIX system (Linux, macOS): the study store locks a study "
        "with fcntl.flock, which this platform does not have"
    ) from _exc

logger = logging.getLogger(__name__)

FORMAT = "chatter-study/1"
SPACE_FILE = "space.toml"
DESIGN_FILE = "design.parquet"
MANIFEST_FILE = "manifest.json"
RESULTS_DIR = "results"
LOG_FILE = "logs/failures.log"
LOCK_FILE = ".lock"
REJECTED_DIR = "rejected"
RESERVED = ("point_id", "status", "error", "elapsed_s", "attempts")
PART_FORMAT = "chatter-part/1"
_PART = re.compile(r"^part-(\d{6,})\.parquet$")
_ATTRS_KEY = "chatter_part"
#: Folders of a study where commands write files atomically (temporary names inside).
_WRITTEN_DIRS = ("", RESULTS_DIR, "logs", "surrogates", "reports", "proposals", "sensitivity",
                 "cea")


# -- writing -------------------------------------------------------------------------------
def _write_parquet(df: pd.DataFrame, path: Path, attrs: dict[str, Any] | None = None) -> None:
    def write(tmp: str) -> None:
        table = _arrow_safe(df)
        if attrs is not None:
            table = table.copy()
            table.attrs = dict(attrs)
        table.to_parquet(tmp, index=False)

    atomic_write(path, write)


def new_study_id() -> str:
    """A fresh random identity for a study (32 hex digits)."""
    return uuid.uuid4().hex


def _canonical(value: Any) -> Any:
    return value.item() if isinstance(value, np.generic) else value


def design_sha256(design: pd.DataFrame, names: Sequence[str]) -> str:
    """SHA-256 of design rows (``point_id`` and the free parameters ``names``), in point
    order: the same rows give the same hash whatever the table's dtypes or row order."""
    rows = design.sort_values("point_id", kind="stable")
    cols = [rows["point_id"].tolist()] + [rows[n].tolist() for n in names]
    table = [[int(r[0]), *(_canonical(v) for v in r[1:])] for r in zip(*cols, strict=True)]
    text = json.dumps({"names": list(names), "rows": table}, default=str, allow_nan=True)
    return hashlib.sha256(text.encode()).hexdigest()


def part_identity(study_id: str | None, design: pd.DataFrame, names: Sequence[str],
                  point_ids: Sequence[int]) -> dict[str, Any]:
    """What a results part records about its study: the format, the study id and the hash
    of the design rows of ``point_ids``."""
    ids = sorted({int(i) for i in point_ids})
    rows = design[design["point_id"].isin(ids)]
    return {"format": PART_FORMAT, "study_id": study_id, "n_points": len(ids),
            "design_sha256": design_sha256(rows, names)}


def _arrow_safe(df: pd.DataFrame) -> pd.DataFrame:
    """Object columns mixing strings, booleans and numbers become JSON strings (Arrow needs
    one type per column); pure columns are left untouched."""
    out = df
    for col in df.columns:
        if df[col].dtype != object:
            continue
        kinds = {
            "str" if isinstance(v, str) else "bool" if isinstance(v, bool) else "num"
            for v in df[col]
            if v is not None and not (isinstance(v, float) and v != v)
        }
        if len(kinds) > 1:
            if out is df:
                out = df.copy()
            out[col] = [
                v if v is None or isinstance(v, str) else json.dumps(v) for v in df[col]
            ]
    return out


def create_study(
    path: Path, space: ParameterSpace, design: pd.DataFrame, manifest: dict[str, Any]
) -> None:
    """Assemble a new study in a temporary sibling folder and rename it into place."""
    path = Path(path)
    if path.exists() and (not path.is_dir() or any(path.iterdir())):
        raise StudyError(
            f"study directory {path} already exists and is not empty; pass resume=True "
            "(--resume) to continue it, or choose another --out"
        )
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{path.name}.", suffix=temp_suffix(), dir=path.parent))
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, 0o777 & ~umask)  # mkdtemp makes it private; a study is an ordinary folder
    try:
        atomic_write_text(tmp / SPACE_FILE, space.to_toml())
        _write_parquet(design, tmp / DESIGN_FILE)
        (tmp / RESULTS_DIR).mkdir()
        (tmp / LOG_FILE).parent.mkdir()
        atomic_write_json(tmp / MANIFEST_FILE, manifest)
        try:
            os.replace(tmp, path)  # an empty existing folder is replaced atomically too
        except OSError as exc:  # another process made the study first (two sweeps at once)
            if path.exists():
                raise StudyError(
                    f"study directory {path} was created by another process while this one "
                    "prepared it; pass --resume to continue it, or choose another --out"
                ) from None
            raise StudyError(f"--out {path}: cannot create the study ({exc.strerror})") from None
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def write_design(path: Path, design: pd.DataFrame) -> None:
    _write_parquet(design, Path(path) / DESIGN_FILE)


def write_manifest(path: Path, manifest: dict[str, Any]) -> None:
    atomic_write_json(Path(path) / MANIFEST_FILE, manifest)


def _parts(path: Path) -> list[tuple[int, Path]]:
    folder = Path(path) / RESULTS_DIR
    if not folder.is_dir():
        return []
    found = []
    for p in folder.iterdir():
        m = _PART.match(p.name)
        if m:
            found.append((int(m.group(1)), p))
    return sorted(found)


def write_part(path: Path, rows: pd.DataFrame, identity: dict[str, Any] | None = None) -> Path:
    """Write one chunk of finished points as the next results part (atomic), with its
    study's identity (:func:`part_identity`; computed from the stored study when None)."""
    path = Path(path)
    if identity is None:
        study = Study(path)
        identity = part_identity(study.manifest.get("study_id"), study.design(),
                                 study.space.names, rows["point_id"].tolist())
    parts = _parts(path)
    seq = parts[-1][0] + 1 if parts else 1
    target = path / RESULTS_DIR / f"part-{seq:06d}.parquet"
    _write_parquet(rows, target, attrs={_ATTRS_KEY: identity})
    return target


def append_failures(path: Path, records: Sequence[dict[str, Any]]) -> None:
    """Append the tracebacks of failed points to logs/failures.log (before their part is
    written, so a logged failure may exist without its row after a crash, never the reverse)."""
    text = "".join(
        f"=== point {r['point_id']} failed after {r['attempts']} attempt(s) on {r['worker']} "
        f"at {time.strftime('%Y-%m-%dT%H:%M:%S', time.localtime(r['finished_at']))} ===\n"
        f"{r['traceback']}\n"
        for r in records
        if r.get("traceback")
    )
    if not text:
        return
    log = Path(path) / LOG_FILE
    log.parent.mkdir(parents=True, exist_ok=True)
    with open(log, "a", encoding="utf-8") as fh:
        fh.write(text)
        fh.flush()
        os.fsync(fh.fileno())


def compact(path: Path) -> None:
    """Merge this study's parts into one (latest record per point). Crash-safe: the merged
    part is written before the old ones are removed, and duplicates resolve to the same rows.
    Parts that are not this study's are left alone (set aside by :func:`read_records`)."""
    scan = _scan(Path(path))
    if len(scan.good) <= 1:
        return
    merged = _merge([df for _, df in scan.good])
    identity = part_identity(scan.study_id, scan.design, scan.names, merged["point_id"].tolist())
    target = write_part(path, merged, identity)
    for p, _ in scan.good:
        if p != target:
            p.unlink(missing_ok=True)


@contextlib.contextmanager
def locked(path: Path) -> Iterator[None]:
    """Hold an exclusive lock on the study while a sweep runs; released even on SIGKILL."""
    check_writable(path)
    try:
        fh = open(Path(path) / LOCK_FILE, "a+")
    except OSError as exc:
        raise StudyError(f"study {path}: cannot open its lock file ({exc.strerror})") from None
    try:
        try:
            fcntl.flock(fh.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise StudyError(
                f"study {path} is being run by another process; wait for it or stop it first"
            ) from None
        yield
    finally:
        fh.close()


def check_writable(path: Path) -> None:
    """StudyError unless this process may write in the study (and its results folder)."""
    path = Path(path)
    for folder in (path, path / RESULTS_DIR):
        if folder.is_dir() and not os.access(folder, os.W_OK | os.X_OK):
            raise StudyError(
                f"study {path} is read-only here ({folder} is not writable); copy it to a "
                "writable folder to run it, or use the read-only commands (status, dashboard)"
            )


def clean_temps(path: Path) -> list[Path]:
    """Remove the temporary files that killed writers left in the study (and the half-made
    study folder of a killed ``create_study`` next to it); one logged line says what went."""
    path = Path(path)
    folders = [path / d if d else path for d in _WRITTEN_DIRS]
    removed = clean_stale_temps(folders)
    removed += clean_stale_temps([path.parent], prefix=f"{path.name}.")
    if removed:
        names = ", ".join(_rel(p, path) for p in removed[:5])
        more = f" and {len(removed) - 5} more" if len(removed) > 5 else ""
        logger.warning("removed %d temporary file(s) left by an interrupted run in %s: %s%s",
                       len(removed), path, names, more)
    return removed


def _rel(p: Path, root: Path) -> str:
    try:
        return str(p.relative_to(root))
    except ValueError:
        return str(p)


# -- reading -------------------------------------------------------------------------------
class _Scan:
    """This study's valid parts (path, frame) in order, and the rejected ones (path, why)."""

    def __init__(self, study_id, design, names, good, bad) -> None:
        self.study_id = study_id
        self.design = design
        self.names = names
        self.good: list[tuple[Path, pd.DataFrame]] = good
        self.bad: list[tuple[Path, str]] = bad


_reported: set[tuple[str, float, str]] = set()


def _read_manifest(path: Path) -> dict[str, Any]:
    try:
        return json.loads((path / MANIFEST_FILE).read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise StudyError(f"{path / MANIFEST_FILE}: unreadable ({exc})") from None


def _read_design(path: Path) -> pd.DataFrame:
    file = path / DESIGN_FILE
    try:
        design = pd.read_parquet(file)
    except FileNotFoundError:
        raise StudyError(f"{path} is not a study directory: missing {DESIGN_FILE}") from None
    except Exception as exc:  # pyarrow raises many types for a damaged file
        raise StudyError(
            f"{file}: unreadable ({type(exc).__name__}: {_short(exc)}); the study's design is "
            "damaged; restore it from a copy or start a new study"
        ) from None
    if "point_id" not in design.columns:
        raise StudyError(f"{file}: not a design table (no point_id column)")
    design.attrs = {}
    return design


def _short(exc: BaseException) -> str:
    return " ".join(str(exc).split())[:160]


def _check_part(df: pd.DataFrame, study_id: str | None, design: pd.DataFrame,
                names: Sequence[str]) -> str | None:
    """None if ``df`` is a part of this study, else why not (one phrase)."""
    meta = df.attrs.get(_ATTRS_KEY)
    if study_id is not None:
        if not isinstance(meta, dict):
            return "carries no study identity (written by another or an older study)"
        if meta.get("study_id") != study_id:
            return f"written by another study (id {str(meta.get('study_id'))[:8]})"
    for col in ("point_id", "status"):
        if col not in df.columns:
            return f"not a results part (no {col} column)"
    if not len(df):
        return None
    ids = pd.to_numeric(df["point_id"], errors="coerce")
    if ids.isna().any() or not np.all(np.mod(ids.to_numpy(dtype=float), 1) == 0):
        return "its point ids are not integers"
    known = design.set_index("point_id")
    foreign = sorted(set(ids.astype(np.int64)) - set(known.index))
    if foreign:
        return f"point id(s) {', '.join(map(str, foreign[:3]))} are not in this study's design"
    rows = known.loc[ids.astype(np.int64).to_numpy()]
    for name in names:
        if name not in df.columns:
            return f"no {name} column"
        a, b = df[name].to_numpy(), rows[name].to_numpy()
        if not pd.api.types.is_numeric_dtype(design[name]):
            diff = np.array([x != y for x, y in zip(a, b, strict=True)], dtype=bool)
        else:
            try:
                diff = ~np.isclose(a.astype(float), b.astype(float), rtol=1e-12, atol=0.0)
            except (TypeError, ValueError):
                return f"its {name} column is not numeric"
        if diff.any():
            i = int(np.argmax(diff))
            return (f"point {int(ids.iloc[i])} has {name} = {_canonical(a[i])!r}, this study's "
                    f"design {_canonical(b[i])!r} (foreign parameters)")
    if isinstance(meta, dict) and meta.get("design_sha256") is not None:
        sub = design[design["point_id"].isin(set(ids.astype(np.int64)))]
        if meta["design_sha256"] != design_sha256(sub, names):
            return "its design hash is not this study's"
    return None


def _scan(path: Path) -> _Scan:
    manifest = _read_manifest(path)
    study_id = manifest.get("study_id")
    design = _read_design(path)
    names = [c for c in design.columns if c != "point_id"]
    good, bad = [], []
    for _, p in _parts(path):
        try:
            df = pd.read_parquet(p)
        except Exception as exc:  # truncated, empty or corrupt file: pyarrow raises many types
            bad.append((p, f"unreadable Parquet ({type(exc).__name__}: {_short(exc)[:80]})"))
            continue
        reason = _check_part(df, study_id, design, names)
        if reason:
            bad.append((p, reason))
            continue
        df.attrs = {}
        good.append((p, df))
    return _Scan(study_id, design, names, good, bad)


def _merge(frames: list[pd.DataFrame]) -> pd.DataFrame:
    frames = [f for f in frames if len(f)]
    if not frames:
        return pd.DataFrame({c: pd.Series(dtype=object) for c in RESERVED})
    df = pd.concat(frames, ignore_index=True) if len(frames) > 1 else frames[0]
    df = df.drop_duplicates("point_id", keep="last")
    df = df.sort_values("point_id", kind="stable").reset_index(drop=True)
    # one representation whatever the parts held: object column, None when the point is ok
    err = df["error"].astype(object)
    df["error"] = err.where(err.notna(), None)
    df.attrs = {}
    return df


def _set_aside(path: Path, bad: list[tuple[Path, str]]) -> None:
    folder = path / REJECTED_DIR
    folder.mkdir(exist_ok=True)
    for p, _ in bad:
        target = folder / p.name
        n = 1
        while target.exists():
            target = folder / f"{p.name}.{n}"
            n += 1
        os.replace(p, target)


def read_records(path: Path, *, set_aside: bool = False) -> pd.DataFrame:
    """All result rows (with the ``_`` metadata columns), latest record per point, from this
    study's parts only. Parts that are not (another study's, unreadable) are named in one
    logged line and skipped; with ``set_aside`` (the caller holds the study's lock) they are
    also moved to ``rejected/``."""
    path = Path(path)
    scan = _scan(path)
    if scan.bad:
        if set_aside:
            _set_aside(path, scan.bad)
        _report(path, scan.bad, moved=set_aside)
    return _merge([df for _, df in scan.good])


def _report(path: Path, bad: list[tuple[Path, str]], *, moved: bool) -> None:
    key = [(str(p), p.stat().st_mtime if p.exists() else 0.0, why) for p, why in bad]
    if not moved and all(k in _reported for k in key):
        return  # said once in this process
    _reported.update(key)
    what = "; ".join(f"{p.name}: {why}" for p, why in bad[:3])
    more = f"; and {len(bad) - 3} more" if len(bad) > 3 else ""
    where = (f"moved to {path / REJECTED_DIR}" if moved
             else "the next sweep --resume moves them to rejected/")
    logger.warning("%s: %d results part(s) not used, not this study's or unreadable (%s%s); %s",
                   path, len(bad), what, more, where)


class Study:
    """A study directory opened for reading (see the module docstring for its layout)."""

    def __init__(self, path: str | os.PathLike) -> None:
        self.path = Path(path)
        for name in (SPACE_FILE, DESIGN_FILE, MANIFEST_FILE):
            if not (self.path / name).is_file():
                raise StudyError(
                    f"{self.path} is not a study directory: missing {name}"
                )
        self.space = ParameterSpace.from_toml(self.path / SPACE_FILE)

    def __repr__(self) -> str:
        return f"Study({str(self.path)!r})"

    @property
    def manifest(self) -> dict[str, Any]:
        return _read_manifest(self.path)

    def design(self) -> pd.DataFrame:
        """The design table: ``point_id`` plus one column per free parameter."""
        return _read_design(self.path)

    def results(self, *, include_meta: bool = False) -> pd.DataFrame:
        """One row per finished point of the design, latest attempt, sorted by ``point_id``.

        Columns: ``point_id``, the parameters (free and fixed), the evaluator's outputs,
        ``status`` ("ok" or "failed"), ``error``, ``elapsed_s``, ``attempts``. With
        ``include_meta`` also ``_finished_at`` (unix time), ``_worker`` and ``_run``.
        """
        df = read_records(self.path)
        ids = set(self.design()["point_id"].tolist())
        df = df[df["point_id"].isin(ids)].reset_index(drop=True)
        if not include_meta:
            df = df[[c for c in df.columns if not str(c).startswith("_")]]
        return df

    def pending_ids(self) -> list[int]:
        """Design points missing from the results or failed (what a resume evaluates)."""
        res = read_records(self.path)
        ok = set(res.loc[res["status"] == "ok", "point_id"].tolist())
        return [int(i) for i in self.design()["point_id"] if int(i) not in ok]

    def status(self) -> dict[str, Any]:
        """Counts (``done`` = ok, ``failed``, ``pending`` = not yet evaluated), rate, ETA."""
        res = self.results()
        total = len(self.design())
        done = int((res["status"] == "ok").sum())
        failed = int((res["status"] == "failed").sum())
        manifest = self.manifest
        runs = manifest.get("runs") or [{}]
        run = runs[-1]
        state = run.get("state", "created")
        if state == "running" and not _still_running(run):
            state = "stopped"
        n_session = int(run.get("n_finished", 0))
        started = run.get("started_unix")
        updated = run.get("updated_unix")
        # while running, the rate is measured up to now: a hanging point lowers it and
        # lengthens the ETA instead of leaving the rate of the last finished point
        end = time.time() if state == "running" else updated
        rate = None
        if n_session and started and end and end > started:
            rate = n_session / (end - started)
        eta = None
        if state == "running" and rate:
            eta = max(0, int(run.get("n_planned", 0)) - n_session) / rate
        idle = time.time() - updated if state == "running" and updated else None
        return {
            "path": str(self.path),
            "total": total,
            "done": done,
            "failed": failed,
            "pending": total - done - failed,
            "state": state,
            "rate_per_s": rate,
            "eta_s": eta,
            "idle_s": idle,
        }


def _still_running(run: dict[str, Any]) -> bool:
    import socket

    pid = run.get("pid")
    if run.get("host") != socket.gethostname() or not isinstance(pid, int):
        return True  # another machine: trust the manifest
    return pid_alive(pid)


def open_study(path: str | os.PathLike) -> Study:
    """Open an existing study directory."""
    return Study(path)


def load_study(path: str | os.PathLike) -> pd.DataFrame:
    """The results of a study as a DataFrame (``open_study(path).results()``)."""
    return open_study(path).results()
