"""Where the FE model stands behind its results: a classifier of the trusted region.

Why: the surrogate of the chatter index is fitted on trusted points only (the preload
converged and the steady sliding state does not diverge statically, ``surrogate.study.
TRUST_COLUMNS``), so in the untrusted region it extrapolates, and an optimiser follows it
there. In the five-parameter FE study the search went to 1.94 mm necks, where FE
verification found the lip spragging (docs/proposals.md, model card section 10): a whole
round spent on designs that cannot be verified quiet. So the search gets a constraint: the
probability that a design's result is trusted, at every operating point, must be at least
``min_trust``.

The probability comes from scikit-learn's ``GaussianProcessClassifier`` (Laplace
approximation, an anisotropic RBF kernel on the unit-cube encoding of the study's free
parameters, the same encoding as the surrogates), fitted on every successful row of the
study with the label "trusted". It is a smooth map of a boundary the FE model drew, not a
physical law: the proposals' verification still checks the trust flags of every verified
point. When every row is trusted (or none, or the study has no trust columns) there is no
boundary to learn and no constraint is added (:func:`fit_trust_classifier` returns None).
"""

from __future__ import annotations

import warnings
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd

from chatter import InvalidParameter

__all__ = ["TRUST_OUTPUT", "TrustClassifier", "check_min_trust", "fit_trust_classifier"]

#: The constraint's name in the objective and the report (``constraint_p_trusted``).
TRUST_OUTPUT = "p_trusted"


@dataclass(frozen=True)
class TrustClassifier:
    """P(trusted) at design and operating points; ``predict`` follows the surrogates'."""

    encoder: Any
    classifier: Any
    n_points: int
    n_untrusted: int

    def predict(self, X: pd.DataFrame, return_std: bool = False):
        """Probability of a trusted result per row (and zeros as its 'std', for the
        objective's ``(mean, std)`` protocol: the constraint uses the mean)."""
        Z = self.encoder.transform(X)
        p = self.classifier.predict_proba(Z)[:, 1]
        return (p, np.zeros_like(p)) if return_std else p

    def summary(self) -> dict[str, Any]:
        return {"model": "GaussianProcessClassifier", "kernel": str(self.classifier.kernel_),
                "n_points": self.n_points, "n_untrusted": self.n_untrusted}


def fit_trust_classifier(
    results: pd.DataFrame,
    encoder: Any,
    *,
    trust_columns: Iterable[str] | None = None,
    seed: int = 0,
) -> TrustClassifier | None:
    """Fit P(trusted) on the successful rows of ``results`` (None: nothing to learn).

    ``trust_columns`` default :data:`surrogate.study.TRUST_COLUMNS`; a row is trusted when
    every one of them present in ``results`` is true (``surrogate.study.trusted_rows``).
    """
    from sklearn.exceptions import ConvergenceWarning
    from sklearn.gaussian_process import GaussianProcessClassifier
    from sklearn.gaussian_process.kernels import RBF, ConstantKernel

    from surrogate.study import TRUST_COLUMNS, trusted_rows

    columns = tuple(TRUST_COLUMNS if trust_columns is None else trust_columns)
    if not any(c in results.columns for c in columns):
        return None
    ok = results
    if "status" in results.columns:
        ok = results[results["status"].astype(str) == "ok"]
    if len(ok) == 0:
        return None
    y = trusted_rows(ok, columns).astype(int)
    if y.min() == y.max():
        return None
    Z = encoder.transform(ok[encoder.names])
    n = Z.shape[1]
    # Bounds wide enough for what the labels do: an input the boundary does not depend on
    # drives its length scale up (to 100, 100 times the unit cube), and a sharp, noise-free
    # boundary drives the amplitude up; both end at a bound by design, so sklearn's
    # warning that a bound was reached says nothing here and is silenced.
    kernel = ConstantKernel(1.0, (1e-2, 1e3)) * RBF(np.full(n, 0.5), (1e-2, 1e2))
    clf = GaussianProcessClassifier(kernel, n_restarts_optimizer=2, random_state=seed)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        clf.fit(Z, y)
    return TrustClassifier(encoder, clf, n_points=int(len(y)), n_untrusted=int((y == 0).sum()))


def check_min_trust(min_trust: float | None) -> float | None:
    """``min_trust`` in [0, 1) (None or 0: no constraint)."""
    if min_trust is None:
        return None
    value = float(min_trust)
    if not (np.isfinite(value) and 0.0 <= value < 1.0):
        raise InvalidParameter(f"min_trust: accepted range 0 to < 1 (0: off), got {min_trust}")
    return value or None
