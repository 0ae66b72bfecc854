"""The study directory: one folder per sweep, self-describing and safe against crashes.

Layout::

    STUDY/
      space.toml            the parameter space (free and fixed parameters)
      design.parquet        point_id + one column per free parameter
      manifest.json         versions, git revision, seed, fidelity, host, runs, timings, quality
      results/part-NNNNNN.parquet
                            finished points, one file per flushed chunk
      logs/failures.log     tracebacks of failed attempts
      .lock                 held (flock) by the process running the sweep

Every file is written to a temporary name and renamed into place (``chatter.atomic``), and
a new study is assembled in a temporary sibling folder renamed into place at the end, so a
crash at any moment leaves the last good state and never a half-made study. A point may
appear in several parts (a failed point re-run on resume); the latest part wins.
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import logging
import os
import re
import shutil
import tempfile
import time
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import pandas as pd

from chatter import StudyError
from chatter.atomic import atomic_write, atomic_write_json, atomic_write_text
from doe._environment import pid_alive
from doe.space import ParameterSpace

logger = logging.getLogger(__name__)

FORMAT = "chatter-study/1"
SPACE_FILE = "space.toml"
DESIGN_FILE = "design.parquet"
MANIFEST_FILE = "manifest.json"
RESULTS_DIR = "results"
LOG_FILE = "logs/failures.log"
LOCK_FILE = ".lock"
RESERVED = ("point_id", "status", "error", "elapsed_s", "attempts")
_PART = re.compile(r"^part-(\d{6,})\.parquet$")


# -- writing -------------------------------------------------------------------------------
def _write_parquet(df: pd.DataFrame, path: Path) -> None:
    atomic_write(path, lambda tmp: _arrow_safe(df).to_parquet(tmp, index=False))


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
    tmp = Path(tempfile.mkdtemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent))
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, 0o777 & ~umask)  # mkdtemp makes it private; a study is an ordinary folder
    try:
        atomic_write_text(tmp / SPACE_FILE, space.to_toml())
        _write_parquet(design, tmp / DESIGN_FILE)
        (tmp / RESULTS_DIR).mkdir()
        (tmp / LOG_FILE).parent.mkdir()
        atomic_write_json(tmp / MANIFEST_FILE, manifest)
        os.replace(tmp, path)  # an empty existing folder is replaced atomically too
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


def write_part(path: Path, rows: pd.DataFrame) -> Path:
    """Write one chunk of finished points as the next results part (atomic)."""
    parts = _parts(path)
    seq = parts[-1][0] + 1 if parts else 1
    target = Path(path) / RESULTS_DIR / f"part-{seq:06d}.parquet"
    _write_parquet(rows, target)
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
    """Merge all parts into one (latest record per point). Crash-safe: the merged part is
    written before the old ones are removed, and duplicates resolve to the same rows."""
    parts = _parts(path)
    if len(parts) <= 1:
        return
    merged = read_records(path)
    target = write_part(path, merged)
    for _, p in parts:
        if p != target:
            p.unlink(missing_ok=True)


@contextlib.contextmanager
def locked(path: Path) -> Iterator[None]:
    """Hold an exclusive lock on the study while a sweep runs; released even on SIGKILL."""
    fh = open(Path(path) / LOCK_FILE, "a+")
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


# -- reading -------------------------------------------------------------------------------
def read_records(path: Path) -> pd.DataFrame:
    """All result rows (with the ``_`` metadata columns), latest record per point."""
    frames = [pd.read_parquet(p) for _, p in _parts(path)]
    frames = [f for f in frames if len(f)]
    if not frames:
        return pd.DataFrame({c: pd.Series(dtype=object) for c in RESERVED})
    df = pd.concat(frames, ignore_index=True) if len(frames) > 1 else frames[0]
    df = df.drop_duplicates("point_id", keep="last")
    df = df.sort_values("point_id", kind="stable").reset_index(drop=True)
    # one representation whatever the parts held: object column, None when the point is ok
    err = df["error"].astype(object)
    df["error"] = err.where(err.notna(), None)
    return df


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
        try:
            return json.loads((self.path / MANIFEST_FILE).read_text(encoding="utf-8"))
        except (OSError, json.JSONDecodeError) as exc:
            raise StudyError(f"{self.path / MANIFEST_FILE}: unreadable ({exc})") from None

    def design(self) -> pd.DataFrame:
        """The design table: ``point_id`` plus one column per free parameter."""
        return pd.read_parquet(self.path / DESIGN_FILE)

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
        rate = None
        if n_session and started and updated and updated > started:
            rate = n_session / (updated - started)
        eta = None
        if state == "running" and rate:
            eta = max(0, int(run.get("n_planned", 0)) - n_session) / rate
        return {
            "path": str(self.path),
            "total": total,
            "done": done,
            "failed": failed,
            "pending": total - done - failed,
            "state": state,
            "rate_per_s": rate,
            "eta_s": eta,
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
