"""How well does a surrogate predict runs it has not seen, and does it know where it is unsure?

:func:`validate` runs three checks on one training table and returns a
:class:`ValidationReport`:

1. **independent hold-out** (seeded, ``test_size`` = 20 %): set aside *first*; the model is
   fitted on the rest (the *design part*, kernel family chosen there too) and scored on the
   hold-out: ``q2_holdout``, ``coverage_95_holdout``. No hold-out point is in any CV fold,
   train or test (``holdout_indices`` / ``cv_indices`` in the report; tested), so the gate's
   figure is independent of the cross-validation;
2. **k-fold cross-validation** on the design part (k = 5, seeded shuffle from another seed
   stream, hyperparameters re-fitted per fold with the kernel family the design-part fit
   chose): every design point predicted once out of fold: ``q2_cv``, ``coverage_95`` (the
   headline coverage), and for a signed target the stable/unstable
   ``classification_accuracy`` with its confusion matrix;
3. **closed-form leave-one-out** on the fit to all points (Rasmussen & Williams eq. 5.12,
   :meth:`surrogate.gp.GPSurrogate.loo`): ``q2_loo``, ``coverage_95_loo`` and the
   standardised residuals, which should look like N(0, 1) draws.

The report also carries the **kernel selection** of the fit to all points (every candidate
with its log marginal likelihood) and its **bound hits** (every hyperparameter at a bound,
with what it means; warnings among them are repeated in ``notes``).

Definitions: ``Q2 = 1 - sum (y - mu)^2 / sum (y - mean(y))^2`` over the predicted points
(their own mean, so a constant predictor scores 0); coverage = share of points inside their
central 95 % predictive interval; classification = share of points where the predicted
mean and the truth lie on the same side of ``threshold`` (``unstable`` = above it).

**Gates** (:class:`Gates`, defaults from the issue): ``q2_holdout >= 0.9``;
``coverage_95`` in ``[0.90, 0.99]``; ``classification_accuracy >= 0.95`` when classifying.
Coverage is a binomial proportion, and with n = 50 points "1.00" (50/50) and "0.98" are not
distinguishable, so the coverage gate fails only when the exact (Clopper-Pearson) 95 %
confidence interval of the observed coverage lies wholly outside the band, i.e. when the
data *show* mis-calibration. The report says which gates failed and why (``reasons``), and
adds a hint when the fitted noise share suggests a rough target.
"""

from __future__ import annotations

import logging
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field

import numpy as np
from scipy import stats
from sklearn.base import clone
from sklearn.model_selection import KFold, train_test_split

from chatter import InvalidParameter

log = logging.getLogger(__name__)

MIN_POINTS = 10
"""Fewest training points :func:`validate` accepts (a 5-fold CV and a 20 % hold-out)."""

ROUGH_NOISE_FRACTION = 1e-6
"""Fitted noise share above which a deterministic target is flagged as rough (a second
signature, since the kernel is chosen by evidence: Matern 3/2 chosen over 5/2 and RBF).

Measured (seed 0, 40-150 LHS points): smooth targets (Branin, Friedman #1, the flutter
margin) fit a share of 1e-15 to 3e-14 (the white term sits at its lower bound); kinked ones
(the flutter index, the four-branch system) 2e-5 to 4e-4. The GP absorbs a kink as a little
"noise" rather than as a shorter length scale, so a small share already is the signature.
"""


@dataclass(frozen=True)
class Gates:
    """Acceptance thresholds of a surrogate (see module docstring)."""

    q2_holdout_min: float = 0.9
    coverage_low: float = 0.90
    coverage_high: float = 0.99
    classification_min: float = 0.95


@dataclass
class ValidationReport:
    """Validation figures of one surrogate; :meth:`to_dict` is what ``validation.json`` holds."""

    n_train: int
    n_holdout: int
    n_folds: int
    q2_holdout: float
    q2_cv: float
    q2_loo: float
    coverage_95: float
    coverage_95_holdout: float
    coverage_95_loo: float
    rmse_cv: float
    classification_accuracy: float | None
    classification_accuracy_holdout: float | None
    confusion_matrix: dict | None
    loo_residuals: dict
    hyperparameters: dict
    passed: bool
    reasons: list[str]
    gates: dict
    extra_holdout: dict | None = None
    notes: list[str] = field(default_factory=list)
    kernel_selection: list[dict] = field(default_factory=list)
    bound_hits: list[dict] = field(default_factory=list)
    holdout_indices: list[int] = field(default_factory=list)
    cv_indices: list[int] = field(default_factory=list)
    context: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        """JSON-friendly dict (NaN -> None)."""
        return _jsonable(asdict(self))


def q2_score(y: np.ndarray, mean: np.ndarray) -> float:
    """``1 - SSE / SST`` about the points' own mean (NaN for a constant truth)."""
    y, mean = np.asarray(y, float), np.asarray(mean, float)
    sst = float(np.sum((y - y.mean()) ** 2))
    return float(1.0 - np.sum((y - mean) ** 2) / sst) if sst > 0 else float("nan")


def coverage(y: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> float:
    """Share of ``y`` inside ``[lower, upper]``."""
    y = np.asarray(y, float)
    return float(np.mean((y >= lower) & (y <= upper))) if y.size else float("nan")


def confusion(y: np.ndarray, mean: np.ndarray, threshold: float) -> dict:
    """Stable/unstable confusion matrix (rows: truth, columns: prediction) and accuracy."""
    truth = np.asarray(y, float) > threshold
    pred = np.asarray(mean, float) > threshold
    tn = int(np.sum(~truth & ~pred))
    fp = int(np.sum(~truth & pred))
    fn = int(np.sum(truth & ~pred))
    tp = int(np.sum(truth & pred))
    n = tn + fp + fn + tp
    return {
        "labels": ["stable", "unstable"],
        "matrix": [[tn, fp], [fn, tp]],
        "accuracy": (tn + tp) / n if n else float("nan"),
        "false_stable": fn,
        "false_unstable": fp,
    }


def score(estimator, X, y, *, threshold: float | None = None) -> dict:
    """Q2, RMSE, 95 % coverage (and classification) of a fitted surrogate on (X, y)."""
    y = np.asarray(y, float)
    if y.ndim == 2 and hasattr(estimator, "combine"):
        y = estimator.combine(y)
    mean = estimator.predict(X)
    lower, upper = estimator.predict_interval(X, 0.95)
    out = {
        "n": int(y.size),
        "q2": q2_score(y, mean),
        "rmse": float(np.sqrt(np.mean((y - mean) ** 2))),
        "coverage_95": coverage(y, lower, upper),
    }
    if threshold is not None:
        out["classification_accuracy"] = confusion(y, mean, threshold)["accuracy"]
    return out


def coverage_interval(k: int, n: int) -> tuple[float, float]:
    """Exact (Clopper-Pearson) 95 % confidence interval of a proportion k/n."""
    if n == 0:
        return (0.0, 1.0)
    ci = stats.binomtest(k, n).proportion_ci(0.95, method="exact")
    return (float(ci.low), float(ci.high))


def validate(
    estimator,
    X,
    y,
    *,
    test_size: float = 0.2,
    n_folds: int = 5,
    random_state: int = 0,
    threshold: float | None = None,
    gates: Gates = Gates(),
    fitted=None,
    extra: tuple | None = None,
    feature_names=None,
) -> ValidationReport:
    """Hold-out, k-fold CV and closed-form LOO validation of ``estimator`` on (X, y).

    ``estimator`` is an unfitted :class:`~surrogate.gp.GPSurrogate` (cloned for every fit);
    ``fitted`` optionally gives its fit to all of (X, y) to reuse for LOO. ``threshold``
    switches on the stable/unstable classification (``0.0`` for the instability index).
    ``extra = (X_extra, y_extra)`` are points not used in training (e.g. those left out of a
    space-filling subset), scored as a further held-out set. ``feature_names`` name the
    inputs in the bound hits.
    """
    X = np.asarray(X, dtype=float)
    Y = np.asarray(y, dtype=float)
    # a model of several components (one GP per root family) is fitted on all of them and
    # scored on the target they make up (its ``combine``)
    y = type(estimator).combine(Y) if Y.ndim == 2 and hasattr(estimator, "combine") else Y
    n = len(y)
    if n < MIN_POINTS:
        raise InvalidParameter(f"validation needs at least {MIN_POINTS} training points; got {n}")
    if not 0 < test_size < 1:
        raise InvalidParameter(f"test_size must be in (0, 1); got {test_size}")

    # 1. independent hold-out, set aside before anything else; two seed streams so the
    # hold-out and the folds are not drawn alike
    split_seed, fold_seed = (int(s.generate_state(1)[0])
                             for s in np.random.SeedSequence(random_state).spawn(2))
    design_idx, holdout_idx = train_test_split(
        np.arange(n), test_size=test_size, random_state=split_seed, shuffle=True
    )
    n_design = len(design_idx)
    if not 2 <= n_folds <= n_design:
        raise InvalidParameter(f"n_folds must be in [2, {n_design}]; got {n_folds}")
    X_tr, y_tr, Y_tr = X[design_idx], y[design_idx], Y[design_idx]
    X_te, y_te = X[holdout_idx], y[holdout_idx]
    holdout = clone(estimator).fit(X_tr, Y_tr)
    ho_mean = holdout.predict(X_te)
    ho_lo, ho_hi = holdout.predict_interval(X_te, 0.95)

    # 2. k-fold CV on the design part, hyperparameters re-fitted per fold (kernel family as
    # chosen on the design part, so the folds do not repeat the selection)
    fold_estimator = _with_chosen_kernel(estimator, holdout)
    cv_mean = np.empty(n_design)
    cv_lo, cv_hi = np.empty(n_design), np.empty(n_design)
    folds = KFold(n_splits=n_folds, shuffle=True, random_state=fold_seed % (2**32 - 1))
    for train_idx, test_idx in folds.split(X_tr):
        m = clone(fold_estimator).fit(X_tr[train_idx], Y_tr[train_idx])
        cv_mean[test_idx] = m.predict(X_tr[test_idx])
        cv_lo[test_idx], cv_hi[test_idx] = m.predict_interval(X_tr[test_idx], 0.95)

    # 3. closed-form LOO on the full fit
    full = fitted if fitted is not None else clone(estimator).fit(X, Y)
    loo = full.loo()
    z = loo.standardized
    loo_summary = {
        "mean": float(np.mean(z)),
        "std": float(np.std(z)),
        "max_abs": float(np.max(np.abs(z))),
        "frac_abs_gt_2": float(np.mean(np.abs(z) > 2)),
        "frac_abs_gt_3": float(np.mean(np.abs(z) > 3)),
        "per_point": {
            "y": loo.y.tolist(),
            "mean": loo.mean.tolist(),
            "std": loo.std.tolist(),
            "standardized": z.tolist(),
        },
    }
    hyper = full.hyperparameters()

    q2_ho = q2_score(y_te, ho_mean)
    cov_cv = coverage(y_tr, cv_lo, cv_hi)
    k_in = int(np.sum((y_tr >= cv_lo) & (y_tr <= cv_hi)))
    cov_ci = coverage_interval(k_in, n_design)

    cls = cls_ho = None
    conf = None
    if threshold is not None:
        conf = confusion(y_tr, cv_mean, threshold)
        cls = conf["accuracy"]
        cls_ho = confusion(y_te, ho_mean, threshold)["accuracy"]

    reasons: list[str] = []
    if not q2_ho >= gates.q2_holdout_min:
        reasons.append(f"q2_holdout {q2_ho:.3f} < {gates.q2_holdout_min}")
    if cov_ci[1] < gates.coverage_low:
        reasons.append(
            f"coverage_95 {cov_cv:.3f} (95% CI {cov_ci[0]:.3f}-{cov_ci[1]:.3f}) below "
            f"{gates.coverage_low}: intervals too narrow (over-confident)"
        )
    elif cov_ci[0] > gates.coverage_high:
        reasons.append(
            f"coverage_95 {cov_cv:.3f} (95% CI {cov_ci[0]:.3f}-{cov_ci[1]:.3f}) above "
            f"{gates.coverage_high}: intervals too wide (under-confident)"
        )
    if cls is not None and not cls >= gates.classification_min:
        reasons.append(
            f"classification_accuracy {cls:.3f} < {gates.classification_min} "
            f"({conf['false_stable']} unstable points predicted stable, "
            f"{conf['false_unstable']} stable predicted unstable)"
        )
    notes: list[str] = []
    nf = hyper.get("noise_fraction")
    if nf is not None and np.isfinite(nf) and nf > ROUGH_NOISE_FRACTION:
        notes.append(
            f"the GP explains a share {nf:.1e} of the target variance as noise: for a "
            "deterministic model this means a rough target (e.g. kinks where the dominant "
            "mode switches); try a transform or a smoother companion target (docs/surrogate.md)"
        )
    families = {c.get("kernel_family") for c in getattr(full, "selection_", [])
                if c.get("chosen")}
    if "matern32" in families and len(getattr(full, "selection_", [])) > 1:
        notes.append(
            "the evidence chose Matern 3/2, the roughest kernel family: a rough target "
            "(e.g. kinks where the dominant mode switches); for a band maximum try one GP "
            "per root family, or a smoother companion target (docs/surrogate.md)"
        )
    if loo_summary["frac_abs_gt_3"] > 0.02:
        notes.append(
            f"{100 * loo_summary['frac_abs_gt_3']:.1f}% of LOO standardised residuals exceed 3 "
            "(0.3% expected): some points are surprises to the GP"
        )
    hits = full.bound_hits(feature_names) if hasattr(full, "bound_hits") else []
    for hit in hits:
        if hit["severity"] != "info":
            where = f" of {hit['feature']}" if hit["feature"] else ""
            notes.append(
                f"{hit['hyperparameter']}{where} at its {hit['bound']} bound "
                f"({hit['value']:.3g}): {hit['meaning']}"
            )
    if reasons and notes:
        reasons.append("hint: " + notes[0])

    extra_out = None
    if extra is not None and len(extra[1]):
        extra_out = score(full, extra[0], extra[1], threshold=threshold)

    report = ValidationReport(
        n_train=n,
        n_holdout=len(y_te),
        n_folds=n_folds,
        q2_holdout=q2_ho,
        q2_cv=q2_score(y_tr, cv_mean),
        q2_loo=q2_score(loo.y, loo.mean),
        coverage_95=cov_cv,
        coverage_95_holdout=coverage(y_te, ho_lo, ho_hi),
        coverage_95_loo=float(np.mean(np.abs(z) <= stats.norm.ppf(0.975))),
        rmse_cv=float(np.sqrt(np.mean((y_tr - cv_mean) ** 2))),
        classification_accuracy=cls,
        classification_accuracy_holdout=cls_ho,
        confusion_matrix=conf,
        loo_residuals=loo_summary,
        hyperparameters=hyper,
        passed=not reasons,
        reasons=reasons,
        gates={**asdict(gates), "coverage_95_ci": list(cov_ci)},
        extra_holdout=extra_out,
        notes=notes,
        kernel_selection=list(getattr(full, "selection_", [])),
        bound_hits=hits,
        holdout_indices=[int(i) for i in holdout_idx],
        cv_indices=[int(i) for i in design_idx],
    )
    report.context["split"] = {
        "holdout": f"{len(y_te)} points set aside first, in no CV fold (q2_holdout, the gate)",
        "cv": f"{n_folds}-fold CV on the other {n_design} points (q2_cv, coverage_95)",
        "loo": f"closed-form leave-one-out on the fit to all {n} points (q2_loo)",
        "kernel": "family and trend chosen by evidence on the design part for the hold-out "
                  "and the folds, on all points for the model",
    }
    log.info(
        "validation: q2_holdout=%.4f q2_cv=%.4f coverage_95=%.3f passed=%s",
        report.q2_holdout,
        report.q2_cv,
        report.coverage_95,
        report.passed,
    )
    return report


def _with_chosen_kernel(estimator, fitted):
    """``estimator`` with the kernel family and trend ``fitted`` chose (when it chose)."""
    params = estimator.get_params()
    if hasattr(fitted, "components_") and "component_kernels" in params:
        if params["component_kernels"] is not None:
            return estimator
        return clone(estimator).set_params(component_kernels=[
            (c.kernel_family_, c.trend_) for c in fitted.components_])
    if params.get("kernel") is not None or not hasattr(fitted, "kernel_family_"):
        return estimator
    out = {}
    if params.get("kernel_family") == "auto":
        out["kernel_family"] = fitted.kernel_family_
    if params.get("trend") == "auto":
        out["trend"] = fitted.trend_
    return clone(estimator).set_params(**out) if out else estimator


def _jsonable(obj):
    if isinstance(obj, Mapping):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.generic):
        obj = obj.item()
    if isinstance(obj, float) and not np.isfinite(obj):
        return None
    return obj
