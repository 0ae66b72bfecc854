"""Surrogates of a study: fit to a sweep's table, validate, persist, predict, refine.

This module is the bridge between the study directory (read through :mod:`doe`) and the
numeric estimator (:class:`surrogate.gp.GPSurrogate`, which knows nothing of tables):

- :func:`training_data` turns a study's results into GP inputs: rows whose ``status`` is not
  ``ok`` or whose target is missing/not finite are **excluded and counted**; rows with the
  same encoded inputs are **merged** (their target averaged, the count reported), because a
  deterministic model gives them the same value and duplicates make the covariance matrix
  singular; past ``n_max`` usable points a space-filling subset is used (:mod:`surrogate.subset`).
- :func:`fit_study` fits and validates (:func:`surrogate.validation.validate`) and writes
  ``STUDY/surrogates/<target>.model.json`` and ``<target>.validation.json`` atomically.
- :class:`StudySurrogate` is what is saved: the input encoder (built from the study's
  space), the fitted GP, the target, the stability threshold, a SHA-256 hash of the
  training data and the package versions. :meth:`StudySurrogate.predict` takes a table.
- :func:`refine_study` runs the AK-MCS boundary refinement (:mod:`surrogate.adaptive`) with
  each batch evaluated in parallel by the sweep runner (``doe.add_points``), so added
  points land in the study like any other.

Models are stored as data (:mod:`surrogate.model_file`: JSON, rebuilt on load, never
unpickled), so a study folder from someone else cannot run code when it is read; a
``.joblib`` model of an older version is refused with a one-line message saying to refit.
"""

from __future__ import annotations

import hashlib
import importlib.metadata
import json
import logging
import os
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from sklearn.base import clone

import doe
from chatter import InvalidParameter, StudyError, __version__
from chatter.atomic import atomic_write_json, atomic_write_text
from surrogate.adaptive import RefinementResult, refine_boundary
from surrogate.encoding import InputEncoder
from surrogate.gp import GPSurrogate
from surrogate.subset import N_HYPER, farthest_point_subset, fit_hyper_subset
from surrogate.validation import MIN_POINTS, Gates, ValidationReport, validate

log = logging.getLogger(__name__)

FORMAT = "chatter-surrogate/2"
LEGACY_SUFFIX = ".joblib"
MODEL_SUFFIX = ".model.json"
SURROGATE_DIR = "surrogates"
DEFAULT_TARGET = "instability_index"
DEFAULT_EVALUATOR = "fem:evaluate"
N_MAX = 2000
"""Most points an exact GP is fitted on (see :mod:`surrogate.subset` and docs/surrogate.md)."""

_SIGNED_TARGETS = {"instability_index": 0.0, "chatter_index": 0.0}
TRUST_COLUMNS = ("converged", "steady_sliding_stable")
"""Boolean output columns with which an evaluator marks results it stands behind (see
:func:`training_data`); a column a study does not have is ignored."""


def default_threshold(target: str) -> float | None:
    """Stability threshold of a signed target (0 for the instability index), else None."""
    return _SIGNED_TARGETS.get(target)


@dataclass(frozen=True)
class TrainingData:
    """GP training set drawn from a study table (``Z`` encoded in the unit cube)."""

    X: pd.DataFrame
    Z: np.ndarray
    y: np.ndarray
    n_rows: int
    n_failed: int
    n_duplicates: int
    n_untrusted: int = 0
    extra: np.ndarray | None = None

    @property
    def n_used(self) -> int:
        """Distinct usable points."""
        return len(self.y)


def _trust_columns(trust_column: str | tuple[str, ...] | None) -> tuple[str, ...]:
    """``trust_column`` as a tuple of column names (empty for None)."""
    if trust_column is None:
        return ()
    return (trust_column,) if isinstance(trust_column, str) else tuple(trust_column)


def trusted_rows(
    results: pd.DataFrame, trust_column: str | tuple[str, ...] | None = TRUST_COLUMNS
) -> np.ndarray:
    """Boolean mask: every present trust column true (True everywhere for ``None``).

    True is ``True``/``1``/``1.0`` (boolean Parquet columns, or upcast ones) or, for tables
    read back from CSV, the strings ``"true"``/``"1"``/``"yes"`` in any case; anything else
    (False, 0, NaN, None, other strings) is untrusted. The one rule for the surrogates, the
    sensitivity studies and the proposals' verification.
    """
    mask = np.ones(len(results), dtype=bool)
    for col in _trust_columns(trust_column):
        if col in results.columns:
            mask &= results[col].map(_is_true).to_numpy(dtype=bool)
    return mask


def _is_true(value: object) -> bool:
    if isinstance(value, str):
        return value.strip().lower() in {"true", "1", "yes"}
    return value is True or (isinstance(value, bool | np.bool_ | int | np.integer | float
                                        | np.floating) and bool(value == 1))


def training_data(
    results: pd.DataFrame,
    encoder: InputEncoder,
    target: str,
    *,
    trust_column: str | tuple[str, ...] | None = TRUST_COLUMNS,
    extra_columns: tuple[str, ...] | list[str] = (),
) -> TrainingData:
    """Usable, de-duplicated training points of ``target`` from a results table.

    ``extra_columns`` ride along (same rows, merged duplicates averaged alike) as
    ``TrainingData.extra`` (shape (n, len(extra_columns)); the root families' targets).

    ``trust_column`` names the boolean outputs with which the evaluator marks results it
    does not stand behind (``fem.evaluate``: ``converged`` is false when the preload stopped
    short of the full arm force, so the modes belong to a lighter load than the point asked
    for; ``steady_sliding_stable`` is false when the sliding state itself diverges
    statically, so its complex roots describe an equilibrium the wiper never sits in). Rows
    where any of them is false are excluded and counted in ``n_untrusted``; columns a study
    does not have are ignored; ``trust_column=None`` keeps every ok row.
    """
    check_target(target, encoder)
    if target not in results.columns:
        numeric = [
            c
            for c in results.columns
            if c not in encoder.names and c not in encoder.fixed
            and pd.api.types.is_numeric_dtype(results[c])
            and c not in ("point_id", "elapsed_s", "attempts")
        ]
        raise InvalidParameter(
            f"--target: unknown column {target!r}; numeric outputs of this study: "
            f"{', '.join(numeric) or 'none'}"
        )
    values = pd.to_numeric(results[target], errors="coerce").to_numpy(dtype=float, copy=True)
    ok = np.isfinite(values)
    if "status" in results.columns:
        ok &= (results["status"] == "ok").to_numpy()
    n_failed = int((~ok).sum())
    trusted = trusted_rows(results, trust_column)
    n_untrusted = int((ok & ~trusted).sum())
    ok &= trusted
    X = results.loc[ok, encoder.names].reset_index(drop=True)
    y = values[ok]
    extra = (results.loc[ok, list(extra_columns)].to_numpy(dtype=float)
             if extra_columns else None)
    Z = encoder.transform(X) if len(X) else np.empty((0, encoder.n_features))
    n_dup = 0
    if len(Z):
        keys = pd.DataFrame(np.round(Z, 12))
        groups = keys.groupby(list(keys.columns), sort=False).ngroup().to_numpy()
        n_dup = len(groups) - int(groups.max()) - 1
        if n_dup:
            first = pd.Series(np.arange(len(groups))).groupby(groups).first().to_numpy()
            y = pd.Series(y).groupby(groups).mean().to_numpy()
            if extra is not None:
                extra = pd.DataFrame(extra).groupby(groups).mean().to_numpy()
            X, Z = X.iloc[first].reset_index(drop=True), Z[first]
    return TrainingData(X, Z, y, len(results), n_failed, n_dup, n_untrusted, extra)


def check_target(target: Any, encoder: InputEncoder | None = None) -> str:
    """``target`` if it can be an output to fit: a column name (it names the model file,
    which therefore stays in ``STUDY/surrogates/``), not an input of the study (free or
    fixed) nor a bookkeeping column; else a one-line InvalidParameter."""
    doe.check_name(target, "--target")
    if encoder is not None and (target in encoder.names or target in encoder.fixed):
        raise InvalidParameter(
            f"--target: {target!r} is an input of the study, not an output; fit an output "
            "the evaluator returns"
        )
    if target in doe.store.RESERVED:
        raise InvalidParameter(f"--target: {target!r} is a bookkeeping column, not an output")
    return target


def check_threshold(threshold: Any, what: str = "--threshold") -> float | None:
    """``threshold`` as a float if it is None or a finite number, else InvalidParameter."""
    if threshold is None:
        return None
    if isinstance(threshold, bool) or not isinstance(threshold, int | float | np.number) or (
            not np.isfinite(threshold)):
        raise InvalidParameter(f"{what}: expected a finite number, got {threshold!r}")
    return float(threshold)


def _inside(path: Path, folder: Path) -> Path:
    """``path`` if it resolves inside ``folder``, else StudyError (never write elsewhere)."""
    if not path.resolve().is_relative_to(folder.resolve()):
        raise StudyError(f"{path}: outside {folder}; refusing to write there")
    return path


def data_hash(Z: np.ndarray, y: np.ndarray, feature_names: list[str]) -> str:
    """SHA-256 of the encoded training inputs, targets and feature names."""
    h = hashlib.sha256()
    h.update(json.dumps(feature_names).encode())
    h.update(np.ascontiguousarray(Z, dtype=float).tobytes())
    h.update(np.ascontiguousarray(y, dtype=float).tobytes())
    return h.hexdigest()


def _versions() -> dict[str, str]:
    out = {"chatter": __version__}
    for pkg in ("scikit-learn", "numpy", "scipy", "joblib"):
        try:
            out[pkg] = importlib.metadata.version(pkg)
        except importlib.metadata.PackageNotFoundError:  # pragma: no cover
            out[pkg] = "unknown"
    return out


@dataclass
class StudySurrogate:
    """A fitted surrogate of one study output, with what is needed to trust and reuse it."""

    encoder: InputEncoder
    model: GPSurrogate
    target: str
    threshold: float | None
    space: dict
    info: dict = field(default_factory=dict)

    def predict(self, points: pd.DataFrame) -> pd.DataFrame:
        """Mean, std, 95 % interval (and ``p_unstable`` = P(target > threshold)) per row.

        ``points`` holds the free parameters (fixed ones may be given if they equal the
        study's values); anything else is a one-line InvalidParameter.
        """
        if not isinstance(points, pd.DataFrame) or not len(points):
            raise InvalidParameter("points: expected a non-empty table of parameter values")
        z = self.encoder.transform(self.encoder.check_frame(points))
        mean, std = self.model.predict(z, return_std=True)
        lower, upper = self.model.predict_interval(z, 0.95)
        out = points[self.encoder.names].reset_index(drop=True).copy()
        t = self.target
        out[f"{t}_mean"], out[f"{t}_std"] = mean, std
        out[f"{t}_lower_95"], out[f"{t}_upper_95"] = lower, upper
        if self.threshold is not None:
            out["p_unstable"] = self.model.probability_above(z, self.threshold)
        return out

    def sample_paths(self, n_paths: int, *, seed: int = 0) -> FramePaths:
        """Posterior sample paths over tables of parameters (for Sobol' with the GP's error)."""
        return FramePaths(self.encoder, self.model, n_paths, seed=seed)


class FramePaths:
    """Posterior sample paths of a study surrogate, called with tables of named parameters.

    ``paths(frame) -> array (n, n_paths)``; the anchors of the conditional simulation are
    valid points of the space (one-hot columns exact), drawn with ``seed``.
    """

    def __init__(self, encoder: InputEncoder, model: Any, n_paths: int, *, seed: int = 0,
                 n_anchors: int = 1024):
        rng = np.random.default_rng(seed)
        anchors = encoder.sample_unit(int(n_anchors), rng)
        self.encoder = encoder
        self.paths = model.sample_paths(n_paths, seed=seed, anchors=anchors)
        self.n_paths = int(n_paths)
        self.variance_captured = self.paths.variance_captured

    def __call__(self, frame: pd.DataFrame) -> np.ndarray:
        known = set(self.encoder.names) | set(self.encoder.fixed)
        frame = frame[[c for c in frame.columns if c in known]]
        return self.paths(self.encoder.transform(frame))


def model_path(study_path: str | os.PathLike, target: str = DEFAULT_TARGET) -> Path:
    """Where :func:`fit_study` stores the model of ``target``."""
    return Path(study_path) / SURROGATE_DIR / f"{target}{MODEL_SUFFIX}"


def legacy_model_path(study_path: str | os.PathLike, target: str = DEFAULT_TARGET) -> Path:
    """Where versions before the data format stored it (a pickle; never loaded)."""
    return Path(study_path) / SURROGATE_DIR / f"{target}{LEGACY_SUFFIX}"


def surrogate_to_dict(surrogate: StudySurrogate) -> dict:
    """The model file's content: everything as data (see :mod:`surrogate.model_file`)."""
    from surrogate.model_file import model_to_dict
    from surrogate.validation import _jsonable

    return {
        "format": FORMAT,
        "target": surrogate.target,
        "threshold": surrogate.threshold,
        "space": _jsonable(surrogate.space),
        "encoder": _jsonable(surrogate.encoder.to_dict()),
        "info": _jsonable(surrogate.info),
        "model": model_to_dict(surrogate.model),
    }


def surrogate_from_dict(data: Any, where: str) -> StudySurrogate:
    """Rebuild a StudySurrogate from :func:`surrogate_to_dict`'s content (refits the GP)."""
    from surrogate.model_file import model_from_dict

    if not isinstance(data, dict) or data.get("format") != FORMAT:
        got = data.get("format") if isinstance(data, dict) else type(data).__name__
        raise StudyError(f"{where}: not a {FORMAT} model file (format {got!r}); refit it "
                         "with 'chatter fit'")
    try:
        encoder = InputEncoder.from_dict(data["encoder"])
        target, threshold = str(data["target"]), data["threshold"]
        space, info = dict(data["space"]), dict(data["info"])
    except (KeyError, TypeError, ValueError, InvalidParameter) as exc:
        raise StudyError(f"{where}: malformed model file ({exc}); refit it") from None
    if threshold is not None and (isinstance(threshold, bool)
                                  or not isinstance(threshold, int | float)):
        raise StudyError(f"{where}: threshold must be a number or null; refit it")
    model = model_from_dict(data.get("model"), where)
    X_train = getattr(model, "X_train_raw_", None)
    if X_train is not None and info.get("data_hash") is not None and data_hash(
        X_train, model.y_train_raw_, encoder.feature_names
    ) != info["data_hash"]:
        raise StudyError(f"{where}: the training data does not match its recorded hash "
                         "(edited or damaged); refit it")
    return StudySurrogate(encoder=encoder, model=model, target=target, threshold=threshold,
                          space=space, info=info)


def save_surrogate(surrogate: StudySurrogate, path: str | os.PathLike) -> Path:
    """Write ``surrogate`` to ``path`` atomically as JSON (no pickle)."""
    text = json.dumps(surrogate_to_dict(surrogate), allow_nan=False)
    return atomic_write_text(path, text + "\n")


def _refuse_pickle(path: Path) -> None:
    raise StudyError(
        f"{path}: a pickled model from an older version; pickles are never loaded (they can "
        "run code): refit it with 'chatter fit' (writes <target>.model.json)"
    )


def load_surrogate(path: str | os.PathLike) -> StudySurrogate:
    """Read a model written by :func:`save_surrogate`; StudyError if missing or corrupt.

    Nothing is unpickled: the file is JSON, the GP is rebuilt from its data. A ``.joblib``
    path, or a file that starts like a pickle, is refused with a one-line message; so is a
    missing ``.model.json`` next to an old ``.joblib``.
    """
    path = Path(path)
    if path.suffix == LEGACY_SUFFIX:
        _refuse_pickle(path)
    if not path.is_file():
        legacy = path.with_name(path.name.removesuffix(MODEL_SUFFIX) + LEGACY_SUFFIX)
        if path.name.endswith(MODEL_SUFFIX) and legacy.is_file():
            _refuse_pickle(legacy)
        raise StudyError(f"{path}: no surrogate model; run 'chatter fit' on the study first")
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise StudyError(f"{path}: cannot read the model ({exc.strerror})") from None
    if raw[:1] == b"\x80":  # pickle protocol 2+ opcode: refuse without looking further
        _refuse_pickle(path)
    try:
        data = json.loads(raw.decode("utf-8"))
    except (UnicodeDecodeError, ValueError):
        raise StudyError(f"{path}: corrupt surrogate model (not JSON); refit it") from None
    surrogate = surrogate_from_dict(data, str(path))
    saved = surrogate.info.get("versions", {}).get("scikit-learn")
    now = _versions()["scikit-learn"]
    if saved and saved != now:
        log.warning(
            "%s was fitted with scikit-learn %s, running %s; the GP was rebuilt from its data "
            "(refit if predictions look off)", path, saved, now,
        )
    return surrogate


def fit_study(
    study_path: str | os.PathLike,
    target: str = DEFAULT_TARGET,
    *,
    threshold: float | None = None,
    transform: str = "none",
    n_restarts: int = 5,
    seed: int = 0,
    n_max: int = N_MAX,
    n_hyper: int = N_HYPER,
    gates: Gates | None = None,
    run_validation: bool = True,
    write: bool = True,
    trust_column: str | tuple[str, ...] | None = TRUST_COLUMNS,
    families: bool = False,
    kernel_family: str = "auto",
) -> tuple[StudySurrogate, ValidationReport | None]:
    """Fit (and validate) a GP of ``target`` over a study's free parameters.

    ``threshold`` defaults to 0 for the instability index (switching on the stable/unstable
    classification and ``p_unstable``) and None otherwise. Past ``n_hyper`` points the
    hyperparameters are optimised on a space-filling subset and frozen (also in the
    validation folds); past ``n_max`` the GP is conditioned on a subset and the rest scored
    as an extra hold-out. With ``write`` the model and the validation are stored under
    ``STUDY/surrogates/``. Rows the evaluator marks untrusted (``trust_column`` false) are
    left out and counted (:func:`training_data`). ``families=True``: one GP per root family
    and their maximum (:mod:`surrogate.families`) for a band-maximum target
    (``chatter_index``; the study needs the per-mode lists); off by default, since on the
    FE study of 18 Dec it did not beat one GP in cross-validation (docs/surrogate.md).
    ``kernel_family``: ``auto`` (by evidence) or one of ``surrogate.gp.KERNEL_FAMILIES``.
    """
    if not isinstance(n_max, int) or n_max < MIN_POINTS:
        raise InvalidParameter(f"n_max must be an integer >= {MIN_POINTS}; got {n_max!r}")
    if not isinstance(n_hyper, int) or n_hyper < MIN_POINTS:
        raise InvalidParameter(f"n_hyper must be an integer >= {MIN_POINTS}; got {n_hyper!r}")
    from surrogate import families as fam

    threshold = check_threshold(threshold)
    study = doe.open_study(study_path)
    encoder = InputEncoder.from_space(study.space)
    check_target(target, encoder)
    folder = Path(study.path) / SURROGATE_DIR
    if write:  # fail before fitting, not after: a read-only study, killed fits' leftovers
        doe.store.check_writable(study.path)
        if folder.is_dir() and not os.access(folder, os.W_OK | os.X_OK):
            raise StudyError(f"{folder}: not writable; copy the study to a writable folder")
        doe.store.clean_temps(study.path)
    results = study.results()
    data = training_data(results, encoder, target, trust_column=trust_column)
    need = max(MIN_POINTS, encoder.n_features + 1)
    if data.n_used < need:
        raise InvalidParameter(
            f"study {study.path}: {data.n_used} usable points of {target!r} "
            f"({data.n_failed} failed, {data.n_untrusted} untrusted, "
            f"{data.n_duplicates} duplicates) for "
            f"{encoder.n_features} inputs; need at least {need}"
        )
    if threshold is None:
        threshold = default_threshold(target)
    use_families = bool(families)
    family_info: dict = {}
    Z, y, extra = data.Z, data.y, None
    if use_families:
        ft = fam.family_targets(results, encoder, target, trust_column=trust_column)
        y = ft.Y  # (n, K): one column per root family; scored on their maximum
        family_info = {"families": ft.names, "family_edges_hz": ft.edges,
                       "family_band_hz": ft.band_hz}
    if data.n_used > n_max:
        keep = farthest_point_subset(Z, n_max, seed=seed)
        rest = np.setdiff1d(np.arange(data.n_used), keep)
        extra = (Z[rest], y[rest])
        Z, y = Z[keep], y[keep]
    if use_families:
        estimator = fam.FamilyMaxSurrogate(
            bounds=[(0.0, 1.0)] * encoder.n_features, n_restarts_optimizer=n_restarts,
            kernel_family=kernel_family,
            random_state=seed, n_hyper=n_hyper, family_names=family_info["families"],
        )
        if transform != "none":
            raise InvalidParameter("--transform: not available with --families (fit the "
                                   "root families untransformed, or use --families off)")
        model = clone(estimator).fit(Z, y)
        frozen = estimator
        y_hashed = model.y_train_raw_
    else:
        estimator = GPSurrogate(
            bounds=[(0.0, 1.0)] * encoder.n_features,
            n_restarts_optimizer=n_restarts,
            target_transform=transform,
            kernel_family=kernel_family,
            random_state=seed,
        )
        model, frozen = fit_hyper_subset(estimator, Z, y, n_hyper, seed=seed)
        y_hashed = y
    report = None
    if run_validation:
        report = validate(
            frozen, Z, y, threshold=threshold, gates=gates or Gates(), random_state=seed,
            fitted=model, extra=extra, feature_names=encoder.feature_names,
        )
    info = {
        "study": str(study.path),
        "data_hash": data_hash(Z, y_hashed, encoder.feature_names),
        "versions": _versions(),
        "n_rows": data.n_rows,
        "n_failed": data.n_failed,
        "n_untrusted": data.n_untrusted,
        "trust_columns": list(_trust_columns(trust_column)),
        "n_duplicates": data.n_duplicates,
        "n_used": data.n_used,
        "n_train": len(y),
        "n_left_out": 0 if extra is None else len(extra[1]),
        "n_hyper": min(n_hyper, len(y)),
        "hyperparameters_refit_per_fold": len(y) <= n_hyper or use_families,
        "transform": transform,
        "seed": seed,
        "model": "family_max" if use_families else "gp",
        **family_info,
        "hyperparameters": model.hyperparameters(),
    }
    surrogate = StudySurrogate(
        encoder=encoder, model=model, target=target, threshold=threshold,
        space=study.space.to_dict(), info=info,
    )
    if report is not None:
        report.context.update({k: v for k, v in info.items() if k != "hyperparameters"})
        report.context["target"] = target
        report.context["threshold"] = threshold
    if write:
        save_surrogate(surrogate, _inside(model_path(study.path, target), folder))
        if report is not None:
            atomic_write_json(_inside(validation_path(study.path, target), folder),
                              report.to_dict())
    return surrogate, report


def validation_path(study_path: str | os.PathLike, target: str = DEFAULT_TARGET) -> Path:
    """Where :func:`fit_study` stores the validation of ``target``."""
    return Path(study_path) / SURROGATE_DIR / f"{target}.validation.json"


def resolve_evaluator(evaluate: Callable[..., Any] | str) -> tuple[Callable[..., Any], str]:
    """A callable and its spec; ``"fem"`` means ``fem:evaluate``, imported only now."""
    if callable(evaluate):
        return evaluate, doe.evaluator_spec(evaluate)
    spec = DEFAULT_EVALUATOR if evaluate == "fem" else evaluate
    return doe.import_callable(spec), spec


def refine_study(
    study_path: str | os.PathLike,
    *,
    budget: int,
    batch_size: int = 4,
    evaluate: Callable[..., Any] | str = DEFAULT_EVALUATOR,
    target: str = DEFAULT_TARGET,
    threshold: float = 0.0,
    u_stop: float = 2.0,
    n_candidates: int = 10_000,
    transform: str = "none",
    n_restarts: int = 2,
    seed: int = 0,
    jobs: int = 2,
    backend: str = "loky",
    scheduler: str | None = None,
    timeout_s: float | None = None,
    retries: int = 0,
    executor: Any = None,
    progress: bool = False,
) -> RefinementResult:
    """Add up to ``budget`` points to a study where the sign of ``target`` is uncertain.

    Each batch of ``batch_size`` points is appended with ``doe.add_points`` and evaluated
    in parallel by the sweep runner (``jobs`` workers of ``backend``, a dask ``scheduler``,
    or ``executor``; ``timeout_s`` per point), so an interrupted refinement leaves evaluated
    points in the study and the rest pending.
    ``evaluate`` is a callable or a ``module:function`` spec (default ``fem:evaluate``,
    imported lazily).
    """
    threshold = check_threshold(threshold)
    study = doe.open_study(study_path)
    encoder = InputEncoder.from_space(study.space)
    data = training_data(study.results(), encoder, target)
    need = max(MIN_POINTS // 2, encoder.n_features + 1)
    if data.n_used < need:
        raise InvalidParameter(
            f"study {study.path}: {data.n_used} usable points of {target!r}; refinement "
            f"needs at least {need} to start from"
        )
    func, spec = resolve_evaluator(evaluate)

    def evaluate_batch(points: pd.DataFrame) -> np.ndarray:
        start = int(study.design()["point_id"].max()) + 1
        doe.add_points(
            study, points, func, jobs=jobs, backend=backend, scheduler=scheduler,
            timeout_s=timeout_s, retries=retries, executor=executor, progress=progress,
            evaluator=spec,
        )
        res = study.results()
        res = res[res["point_id"] >= start].sort_values("point_id")
        if target not in res.columns:
            return np.full(len(points), np.nan)
        vals = pd.to_numeric(res[target], errors="coerce").to_numpy(dtype=float, copy=True)
        vals[(res["status"] != "ok").to_numpy()] = np.nan
        vals[~trusted_rows(res)] = np.nan  # untrusted results are not boundary evidence
        return vals

    estimator = GPSurrogate(
        n_restarts_optimizer=n_restarts, target_transform=transform, random_state=seed
    )
    return refine_boundary(
        evaluate_batch, data.X, data.y, encoder=encoder, budget=budget,
        batch_size=batch_size, n_candidates=n_candidates, u_stop=u_stop,
        threshold=threshold, estimator=estimator, random_state=seed,
    )
