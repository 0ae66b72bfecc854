"""The measurement likelihood: paired frequency residuals plus censored stability terms.

Why this shape: a measured chatter peak says two things (the system is unstable, and one
unstable mode sits at this frequency); a quiet run says one (the system is stable). So

* a ``chatter_peak`` row contributes a Gaussian frequency term, the peak paired with the
  *nearest predicted unstable mode* (the least stable one need not be the one the rig
  excites), and a probit term ``-log Phi(g / s)`` for being unstable;
* a ``no_chatter`` row contributes ``-log Phi(-g / s)``: stability is observed, not missing;
* a ``modal_test`` row contributes a Gaussian frequency term.

``g`` is the predicted growth rate (``instability_index``, 1/s) and ``s`` the model's
``instability_scale_per_s``. Every term is written as a squared residual so that
``0.5 * sum(vector**2)`` is the negative log-likelihood (up to a constant) and
:func:`scipy.optimize.least_squares` minimises it.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pandas as pd
from scipy.special import log_ndtr

#: standardised residual used when the model predicts no mode at all to pair with
NO_MODE_RESIDUAL = 30.0
_Z_CLIP = 30.0


@dataclass(frozen=True)
class Terms:
    """Per-row likelihood terms; arrays of shape ``(n_rows,)``.

    ``freq_std`` (observed - paired) / sigma, NaN on rows without a frequency term;
    ``paired_hz`` the predicted frequency each observed one was paired with;
    ``stab_dev`` the censored deviance ``-2 log Phi(+-g/s)``, NaN on modal rows;
    ``agree`` 1.0/0.0 stable-vs-unstable agreement, NaN on modal rows.
    """

    freq_std: np.ndarray
    paired_hz: np.ndarray
    stab_dev: np.ndarray
    agree: np.ndarray

    def vector(self) -> np.ndarray:
        """Residual vector whose half squared norm is the negative log-likelihood."""
        f = self.freq_std[~np.isnan(self.freq_std)]
        d = self.stab_dev[~np.isnan(self.stab_dev)]
        return np.concatenate([f, np.sqrt(np.maximum(d, 0.0))])

    def nll(self) -> float:
        """Negative log-likelihood (constants dropped)."""
        return 0.5 * float(np.sum(self.vector() ** 2))


def _nearest(value: float, options) -> float:
    best = math.nan
    for f in options or ():
        if math.isfinite(f) and (math.isnan(best) or abs(f - value) < abs(best - value)):
            best = f
    return best


def paired_frequency_hz(
    observed_hz: float,
    unstable_hz=(),
    modes_hz=(),
    fallback_hz: Sequence[float] = (),
) -> float:
    """The predicted frequency an observed chatter peak is compared with.

    The nearest predicted unstable mode; when the model calls the point stable, the nearest
    mode in the band (the stability term then carries the disagreement); models that report
    only scalars fall back to ``fallback_hz`` in order (dominant, then least stable).
    """
    f = _nearest(observed_hz, unstable_hz)
    if math.isnan(f):
        f = _nearest(observed_hz, modes_hz)
    for value in fallback_hz:
        if math.isnan(f) and value is not None and math.isfinite(value):
            f = float(value)
    return f


def _column(prediction: pd.DataFrame, name: str, default) -> list:
    if name in prediction.columns:
        return prediction[name].tolist()
    return [default] * len(prediction)


_MEMO: dict[int, tuple] = {}


def _observations(data: pd.DataFrame) -> tuple[list, np.ndarray, np.ndarray]:
    """kind, value_hz and sigma_hz of a measurements table, memoised per table object (a fit
    reads the same table hundreds of times; tables are not modified in place)."""
    hit = _MEMO.get(id(data))
    if hit is not None and hit[0] is data and hit[1] == data.shape:
        return hit[2]
    arrays = (
        data["kind"].tolist(),
        data["value_hz"].to_numpy(dtype=float),
        data["sigma_hz"].to_numpy(dtype=float),
    )
    if len(_MEMO) >= 256:
        _MEMO.pop(next(iter(_MEMO)))
    _MEMO[id(data)] = (data, data.shape, arrays)
    return arrays


def terms(data: pd.DataFrame, prediction: pd.DataFrame, scale_per_s: float) -> Terms:
    """Likelihood terms of measured ``data`` (schema rows) against a model ``prediction``."""
    n = len(data)
    kind, value, sigma = _observations(data)
    freq_std = np.full(n, np.nan)
    paired = np.full(n, np.nan)
    stab_dev = np.full(n, np.nan)
    agree = np.full(n, np.nan)
    growth = prediction["instability_index"].to_numpy(dtype=float)
    modal_hz = prediction["frequency_hz"].to_numpy(dtype=float)
    unstable = _column(prediction, "unstable_frequencies_hz", ())
    modes = _column(prediction, "mode_frequencies_hz", ())
    dominant = prediction["dominant_frequency_hz"].to_numpy(dtype=float)
    least = np.asarray(_column(prediction, "least_stable_frequency_hz", math.nan), dtype=float)
    for i in range(n):
        if kind[i] == "modal_test":
            paired[i] = modal_hz[i]
        elif kind[i] == "chatter_peak":
            paired[i] = paired_frequency_hz(
                value[i], unstable[i], modes[i], (dominant[i], least[i])
            )
        if kind[i] in ("modal_test", "chatter_peak"):
            if math.isnan(paired[i]):
                freq_std[i] = NO_MODE_RESIDUAL
            else:
                freq_std[i] = (value[i] - paired[i]) / sigma[i]
    stab = np.array([k in ("chatter_peak", "no_chatter") for k in kind], dtype=bool)
    if stab.any():
        g = np.where(np.isfinite(growth), growth, -_Z_CLIP * scale_per_s)[stab]
        z = np.clip(g / scale_per_s, -_Z_CLIP, _Z_CLIP)
        seen = np.array([k == "chatter_peak" for k in kind], dtype=bool)[stab]
        stab_dev[stab] = -2.0 * log_ndtr(np.where(seen, z, -z))
        agree[stab] = ((g > 0) == seen).astype(float)
    return Terms(freq_std=freq_std, paired_hz=paired, stab_dev=stab_dev, agree=agree)


def holm(p_values: np.ndarray) -> np.ndarray:
    """Holm step-down adjusted p-values (family-wise error control, any dependence)."""
    p = np.asarray(p_values, dtype=float)
    m = p.size
    if m == 0:
        return p
    order = np.argsort(p)
    adjusted = np.empty(m)
    running = 0.0
    for rank, i in enumerate(order):
        running = max(running, min(1.0, (m - rank) * p[i]))
        adjusted[i] = running
    return adjusted


def chibar_p_value(statistic: float) -> float:
    """p-value of a likelihood-ratio statistic for one parameter on its boundary (s = 0).

    Under the null the statistic follows the mixture 1/2 chi2_0 + 1/2 chi2_1 (Self and Liang
    1987), so p = 1/2 P(chi2_1 >= D) for D > 0 and 1 at D = 0.
    """
    from scipy.stats import chi2

    if not statistic > 1e-12:
        return 1.0
    return 0.5 * float(chi2.sf(statistic, 1))
