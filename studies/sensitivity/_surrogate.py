"""A validated GP surrogate of one study output, predicting from tables of named parameters.

Sobol' indices and the proposal search need a predictor that takes the same tables the
evaluator takes (named, unit-suffixed columns, categoricals as labels) and carries its
validation verdict. :class:`StudySurrogate` is that adapter: the ``surrogate`` package's
:class:`~surrogate.encoding.InputEncoder` turns a table into unit-cube features (one-hot for
``glass``), :class:`~surrogate.gp.GPSurrogate` predicts, and ``validation_`` holds the
:func:`surrogate.validation.validate` report (``passed``, ``reasons``...) that the
sensitivity gate reads.

:func:`fit_study_surrogate` fits one on a study's ``ok`` rows. It is fitted in memory each
time: persisting fitted models in the study directory belongs to the ``surrogate`` package
(``chatter fit``); any object with ``predict(X, return_std=...)`` and ``validation_`` can be
passed to the study functions instead.
"""

from __future__ import annotations

import logging
import os
from collections.abc import Mapping
from typing import Any

import pandas as pd

from chatter import InvalidParameter, StudyError

__all__ = ["StudySurrogate", "fit_study_surrogate"]

log = logging.getLogger(__name__)


class StudySurrogate:
    """``predict(table, return_std=False)`` of a fitted GP over a parameter space.

    Parameters
    ----------
    encoder
        ``surrogate.encoding.InputEncoder`` of the space (free inputs + fixed values).
    model
        A fitted ``GPSurrogate`` on ``encoder.transform`` features.
    target
        Name of the output it predicts.
    validation
        The validation report as a dict (``passed``, ``reasons``, ``q2_holdout``...).
    n_train, n_dropped
        Training rows used, and rows dropped (failed points, missing output, duplicates).
    """

    def __init__(
        self,
        encoder: Any,
        model: Any,
        *,
        target: str,
        validation: Mapping[str, Any] | None = None,
        n_train: int = 0,
        n_dropped: int = 0,
    ) -> None:
        self.encoder = encoder
        self.model = model
        self.target = target
        self.validation_ = dict(validation) if validation is not None else None
        self.n_train = int(n_train)
        self.n_dropped = int(n_dropped)

    def predict(self, X: pd.DataFrame, return_std: bool = False) -> Any:
        """Predicted mean (and standard deviation) at the rows of ``X``, shape (n,)."""
        features = self.encoder.transform(_drop_unknown(X, self.encoder))
        return self.model.predict(features, return_std=return_std)

    def sample_paths(self, n_paths: int, *, seed: int = 0) -> Any:
        """Posterior sample paths called with tables (``surrogate.study.FramePaths``)."""
        from surrogate.study import FramePaths

        return FramePaths(self.encoder, self.model, n_paths, seed=seed)

    def summary(self) -> dict[str, Any]:
        """The figures a report quotes: validation headline numbers and training counts."""
        v = self.validation_ or {}
        keys = ("passed", "reasons", "q2_holdout", "q2_cv", "coverage_95",
                "classification_accuracy")
        return {
            "target": self.target,
            "n_train": self.n_train,
            "n_dropped": self.n_dropped,
            **{k: v.get(k) for k in keys},
        }


def _drop_unknown(X: pd.DataFrame, encoder: Any) -> pd.DataFrame:
    """Keep the encoder's columns only (outputs and bookkeeping columns may ride along)."""
    known = set(encoder.names) | set(encoder.fixed)
    return X[[c for c in X.columns if c in known]]


def fit_study_surrogate(
    study: Any,
    target: str = "instability_index",
    *,
    seed: int = 0,
    n_restarts: int = 3,
    validate: bool = True,
) -> StudySurrogate:
    """Fit and validate a surrogate of ``target`` on a study's successful points.

    ``study`` is a ``doe.Study`` or a study directory. The fit is ``chatter fit``'s
    (:func:`surrogate.study.fit_study`, not written to the study): failed, non-finite and
    untrusted rows dropped, duplicates merged (counted in ``n_dropped``), the kernel chosen
    by evidence; the classification gate is
    switched on for the signed targets (threshold 0). With ``validate=False`` the model
    carries no verdict (and the gate refuses it).
    """
    import doe
    from surrogate.study import fit_study

    if isinstance(study, str | os.PathLike):
        study = doe.open_study(study)
    results = study.results()
    if target not in results.columns:
        outputs = [c for c in results.columns if c not in study.space.names
                   and c not in study.space.fixed and c not in doe.store.RESERVED]
        raise InvalidParameter(
            f"target: {target!r} is not an output of {study.path}; outputs: {outputs}"
        )
    try:
        fitted, report = fit_study(study.path, target, n_restarts=int(n_restarts),
                                   seed=int(seed), run_validation=validate, write=False)
    except InvalidParameter as exc:
        if "usable points" in str(exc):
            raise StudyError(f"surrogate of {target}: {exc}; run a larger sweep") from None
        raise
    report_dict = report.to_dict() if report is not None else None
    if report_dict is not None:
        log.info("surrogate of %s: passed=%s %s", target, report_dict["passed"],
                 report_dict["reasons"])
    n_train = int(fitted.info["n_used"])
    return StudySurrogate(
        fitted.encoder, fitted.model, target=target, validation=report_dict, n_train=n_train,
        n_dropped=len(results) - n_train,
    )
