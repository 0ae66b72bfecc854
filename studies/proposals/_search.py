"""The optuna search over design parameters: persistent, resumable, shareable between processes.

Storage (``open_storage``): by default a journal file in the study's ``optuna/`` folder
(``optuna.storages.journal.JournalFileBackend``: an append-only log with file locks, safe for
several worker *processes* on one machine, no database needed); an RDB URL
(``sqlite:///...``, ``postgresql://...``) when several machines share one search (with
optuna's heartbeat, so a trial of a killed worker is failed after ``RDB_GRACE_S``).

A killed run can leave optuna's journal lock behind (a symlink ``optuna.journal.lock``) and
trials RUNNING that will never finish. The journal is always opened by its absolute path (a
relative lock target dangles, and optuna then waits on it forever), and
:func:`journal_session` takes a shared ``flock`` on ``.optuna.journal.users`` for the whole
run: a run that finds no other run on the journal (it gets the lock exclusively first)
removes a left-over journal lock and marks the RUNNING trials FAIL, each said in one line.

Resuming (``design_search``): the study is created with ``load_if_exists=True`` and ``n_trials``
is the *total* number of completed trials wanted, so a stopped run continues where it stopped
and two workers on one storage share the budget (``MaxTrialsCallback``; a trial still running
when the budget is reached completes, so the total may exceed ``n_trials`` by up to the
number of workers minus one). A trial left RUNNING by a killed process never completes and
is not counted. The settings (bounds, kappa, operating points...) are stored with the study;
resuming with different ones is refused, since old and new trial values would not compare.

Sampler: ``TPESampler(multivariate=True, constant_liar=True, seed=...)``. TPE is sample
efficient on a few continuous inputs and handles constraints natively (optuna >= 5 reads the
values a trial records with ``Trial.set_constraint``; older versions get a
``constraints_func``), multivariate TPE models the interaction of neck width and height, and
the constant liar keeps parallel workers from proposing the same point. NSGA-II (the other
constraint-aware sampler) is a multi-objective genetic algorithm that needs populations of
~50 per generation: wasteful for one objective. Each run's sampler seed is derived from
``(seed, worker, trials already stored)``, so a fresh run is reproducible and a resumed or
second worker does not replay the first one's random draws.

Seeding: the sweep's designs (in the caller's order, within the bounds, up to
``max_seed_trials``) are enqueued with ``skip_if_exists=True`` so a resumed run does not
enqueue them twice.
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import logging
import os
import warnings
from collections.abc import Iterable, Iterator, Mapping
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from chatter import InvalidParameter, StudyError
from studies.proposals._objective import RobustObjective

__all__ = ["design_search", "journal_session", "open_storage", "trials_frame"]

log = logging.getLogger(__name__)

_SETTINGS_ATTR = "chatter_settings"
#: RDB storages: a worker records a heartbeat this often, and a RUNNING trial without one
#: for the grace period (its worker was killed) is failed by the next worker.
RDB_HEARTBEAT_S = 60
RDB_GRACE_S = 180


def open_storage(storage: Any = None, *, default_path: str | Path | None = None) -> Any:
    """An optuna storage from None, a URL, a journal-file path, or a storage object.

    ``None`` gives a journal file at ``default_path`` (in-memory when that is None too); a
    string with ``://`` an RDB storage (checked by connecting); another string a journal
    file at that path. Raises StudyError naming the storage when it cannot be opened.
    """
    import optuna
    from optuna.storages import JournalStorage
    from optuna.storages.journal import JournalFileBackend

    if storage is None:
        if default_path is None:
            return None
        storage = str(default_path)
    if not isinstance(storage, str):
        return storage
    if "://" in storage:
        from sqlalchemy.exc import SQLAlchemyError

        try:
            with warnings.catch_warnings():  # the heartbeat is "experimental" in optuna 4-5
                warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
                return optuna.storages.RDBStorage(
                    storage, heartbeat_interval=RDB_HEARTBEAT_S, grace_period=RDB_GRACE_S)
        except (SQLAlchemyError, ImportError, OSError, ValueError) as exc:
            reason = " ".join(str(exc).split())[:200]
            raise StudyError(
                f"storage {storage!r}: cannot open the database ({type(exc).__name__}: "
                f"{reason}); check the URL, the server and its driver"
            ) from exc
    path = Path(storage).absolute()  # optuna's lock symlink points at this path
    if path.is_dir():
        raise StudyError(f"storage {storage!r}: is a folder; expected a journal file name")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        return JournalStorage(JournalFileBackend(str(path)))
    except OSError as exc:
        raise StudyError(f"storage {storage!r}: cannot open the journal file ({exc})") from exc


def _journal_path(storage: Any, default_path: str | Path | None) -> Path | None:
    if storage is None:
        storage = None if default_path is None else str(default_path)
    if not isinstance(storage, str) or "://" in storage:
        return None
    return Path(storage).absolute()


@contextlib.contextmanager
def journal_session(storage: Any = None, *, default_path: str | Path | None = None
                    ) -> Iterator[None]:
    """Hold a shared claim on a journal-file storage for a run (nothing for an RDB URL or a
    storage object); the first claimant cleans up after killed runs (module docstring)."""
    path = _journal_path(storage, default_path)
    if path is None:
        yield
        return
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        guard = open(path.parent / f".{path.name}.users", "a+")
    except OSError as exc:
        raise StudyError(f"storage {str(path)!r}: cannot use its folder ({exc})") from None
    try:
        try:
            fcntl.flock(guard.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
            alone = True
        except BlockingIOError:
            alone = False
        if alone:
            _recover_journal(path)
        fcntl.flock(guard.fileno(), fcntl.LOCK_SH)
        yield
    finally:
        guard.close()


def _recover_journal(path: Path) -> None:
    """No other run uses the journal: remove a left-over lock, fail RUNNING trials."""
    import optuna

    lock = Path(f"{path}.lock")
    if os.path.lexists(lock):
        lock.unlink()
        log.warning("removed the optuna journal lock %s left by a killed run", lock)
    if not path.is_file() or path.stat().st_size == 0:
        return
    storage = open_storage(str(path))
    n = 0
    for name in optuna.get_all_study_names(storage):
        study_id = storage.get_study_id_from_name(name)
        for t in storage.get_all_trials(study_id, deepcopy=False,
                                        states=(optuna.trial.TrialState.RUNNING,)):
            trial_id = storage.get_trial_id_from_study_id_trial_number(study_id, t.number)
            storage.set_trial_state_values(trial_id, optuna.trial.TrialState.FAIL)
            n += 1
    if n:
        log.warning("marked %d trial(s) left RUNNING by a killed run as FAIL in %s", n, path)


def design_search(
    objective: RobustObjective,
    design_bounds: Mapping[str, tuple[float, float]],
    *,
    n_trials: int,
    storage: Any = None,
    study_name: str = "proposals",
    seed: int = 0,
    seed_designs: pd.DataFrame | None = None,
    max_seed_trials: int | None = None,
    worker: int = 0,
    callbacks: Iterable[Any] = (),
    settings: Mapping[str, Any] | None = None,
) -> Any:
    """Run (or resume) the search until ``n_trials`` trials are complete; return the study.

    Parameters
    ----------
    objective
        Scores a design (lower is quieter); see :class:`RobustObjective`.
    design_bounds
        ``name -> (low, high)`` searched by ``suggest_float``.
    n_trials
        Total completed trials wanted in the stored study (counting earlier runs).
    storage
        Anything :func:`open_storage` accepts (already opened storages pass through).
    seed_designs
        Designs to evaluate first (the sweep's), columns = design names.
    max_seed_trials
        At most this many seed designs (default ``n_trials // 2``).
    worker
        Distinguishes concurrent workers' sampler seeds (0, 1, ...).
    callbacks
        Extra optuna callbacks ``(study, trial)``, run after each trial.
    settings
        Extra settings stored with the study and checked on resume.
    """
    import optuna

    if isinstance(n_trials, bool) or not isinstance(n_trials, (int, np.integer)) or n_trials < 1:
        raise InvalidParameter(f"n_trials must be an integer >= 1, got {n_trials!r}")
    bounds = _check_bounds(design_bounds)
    stored = _canonical(
        {"design_bounds": {k: list(v) for k, v in bounds.items()}, **objective.describe(),
         **dict(settings or {})}
    )
    backend = open_storage(storage)
    if backend is None:
        backend = optuna.storages.InMemoryStorage()
    study = optuna.create_study(
        storage=backend,
        study_name=study_name,
        direction="minimize",
        load_if_exists=True,
        sampler=optuna.samplers.RandomSampler(seed=int(seed)),
    )
    _check_settings(study, stored, study_name)
    entropy = [int(seed), int(worker), len(study.trials)]
    run_seed = int(np.random.SeedSequence(entropy).generate_state(1)[0])
    study = optuna.load_study(study_name=study_name, storage=backend, sampler=_sampler(run_seed))
    if seed_designs is not None and len(seed_designs):
        _enqueue(study, seed_designs, bounds, max_seed_trials, n_trials)
    done = _n_complete(study)
    remaining = int(n_trials) - done
    if remaining <= 0:
        log.info("study %s already has %d complete trials (>= %d)", study_name, done, n_trials)
        return study
    log.info("study %s: %d trials done, running %d more", study_name, done, remaining)
    stop = optuna.study.MaxTrialsCallback(int(n_trials), states=(optuna.trial.TrialState.COMPLETE,))
    study.optimize(
        _TrialObjective(objective, bounds),
        n_trials=remaining,
        callbacks=[stop, *callbacks],
    )
    return study


def trials_frame(study: Any, design_names: Iterable[str]) -> pd.DataFrame:
    """Completed trials: number, design values, ``objective`` and every recorded figure."""
    import optuna

    names = list(design_names)
    rows = []
    for t in study.get_trials(deepcopy=False, states=(optuna.trial.TrialState.COMPLETE,)):
        if any(n not in t.params for n in names):
            continue
        row = {"trial": t.number, **{n: t.params[n] for n in names}, "objective": t.value}
        row.update({k: v for k, v in t.user_attrs.items() if k != "constraints"})
        rows.append(row)
    df = pd.DataFrame(rows)
    if len(df) and "feasible" not in df.columns:
        df["feasible"] = True
    return df


class _TrialObjective:
    """Define-by-run adapter: suggest the design, score it, record the figures."""

    def __init__(self, objective: RobustObjective, bounds: Mapping[str, tuple[float, float]]):
        self.objective = objective
        self.bounds = dict(bounds)

    def __call__(self, trial: Any) -> float:
        design = {n: trial.suggest_float(n, lo, hi) for n, (lo, hi) in self.bounds.items()}
        row = self.objective.score_one(design)
        for key, value in row.items():
            if key != "objective":
                trial.set_user_attr(key, value)
        names = self.objective.constraint_names
        if names:
            values = [float(row[n]) for n in names]
            trial.set_user_attr("constraints", values)
            if hasattr(trial, "set_constraint"):
                for name, value in zip(names, values, strict=True):
                    trial.set_constraint(name, value)
        return float(row["objective"])


def _sampler(seed: int) -> Any:
    import optuna

    kwargs: dict[str, Any] = {"seed": seed, "multivariate": True, "constant_liar": True}
    if not hasattr(optuna.trial.Trial, "set_constraint"):  # optuna < 5
        kwargs["constraints_func"] = _constraints_from_attrs
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
        return optuna.samplers.TPESampler(**kwargs)


def _constraints_from_attrs(trial: Any) -> list[float]:
    return list(trial.user_attrs.get("constraints", []))


def _n_complete(study: Any) -> int:
    import optuna

    return len(study.get_trials(deepcopy=False, states=(optuna.trial.TrialState.COMPLETE,)))


def _enqueue(
    study: Any,
    designs: pd.DataFrame,
    bounds: Mapping[str, tuple[float, float]],
    max_seed_trials: int | None,
    n_trials: int,
) -> None:
    names = list(bounds)
    missing = [n for n in names if n not in designs.columns]
    if missing:
        raise InvalidParameter(f"seed designs lack design column(s) {missing}")
    cap = max(1, n_trials // 2) if max_seed_trials is None else int(max_seed_trials)
    table = designs[names].astype(float).drop_duplicates()
    inside = np.ones(len(table), dtype=bool)
    for n, (lo, hi) in bounds.items():
        inside &= (table[n] >= lo).to_numpy() & (table[n] <= hi).to_numpy()
    table = table[inside].head(cap)
    for row in table.to_dict(orient="records"):
        study.enqueue_trial({k: float(v) for k, v in row.items()}, skip_if_exists=True)
    log.info("enqueued %d seed designs (of %d within bounds)", len(table), int(inside.sum()))


def _check_bounds(bounds: Mapping[str, tuple[float, float]]) -> dict[str, tuple[float, float]]:
    if not bounds:
        raise InvalidParameter("design search: no design parameter to search")
    out = {}
    for name, b in bounds.items():
        lo, hi = (float(b[0]), float(b[1]))
        if not (np.isfinite(lo) and np.isfinite(hi) and lo < hi):
            raise InvalidParameter(
                f"design bounds of {name} must be finite with low < high, got ({lo}, {hi})"
            )
        out[name] = (lo, hi)
    return out


def _canonical(obj: Any) -> Any:
    return json.loads(json.dumps(obj, sort_keys=True, default=_json_default))


def _json_default(x: Any) -> Any:
    if isinstance(x, np.generic):
        return x.item()
    return str(x)


def _check_settings(study: Any, settings: Any, study_name: str) -> None:
    previous = study.user_attrs.get(_SETTINGS_ATTR)
    if previous is None:
        study.set_user_attr(_SETTINGS_ATTR, settings)
        return
    if previous != settings:
        diff = sorted(
            k for k in set(previous) | set(settings) if previous.get(k) != settings.get(k)
        )
        raise StudyError(
            f"optuna study {study_name!r} exists in the storage with other settings "
            f"(differs in: {', '.join(diff)}); resume with the same settings or give "
            "another study name"
        )
