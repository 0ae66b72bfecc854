"""The measurement likelihood: robust paired frequency terms plus censored stability terms.

Why this shape: a measured chatter peak says two things (one mode of the system is unstable,
and it sits at this frequency); a quiet run says one (the system is stable). So

* a ``chatter_peak`` row is **paired** with the predicted mode that explains it best: the
  mode ``m`` that minimises the row's cost ``freq(obs - f_m) - log Phi(r_m / s)``, i.e. a mode
  at the measured frequency *whose stability agrees with the observation* (the least stable
  mode need not be the one the rig excites; a mode at 45.47 Hz that the model calls just
  stable explains a 45.46 Hz peak better than an unstable one at 10 Hz). The row contributes
  that mode's frequency term and its probit term ``-log Phi(r_m / s)``. Models that report
  no per-mode real parts fall back to the nearest unstable mode (then the nearest mode) and
  the probit of the instability index;
* a ``no_chatter`` row contributes ``-log Phi(-g / s)``: stability is observed, not missing;
* a ``modal_test`` row contributes a frequency term.

**Robust frequency term.** One wrong pairing (a peak of a mode the model does not have,
a misread spectrum) must not veto an effect that explains every other row, so the frequency
density is a mixture of the Gaussian and an outlier term uniform over a width ``W``::

    p(obs) = (1 - eps) N(obs; f, sigma_eff) + eps / W

``eps`` = :data:`OUTLIER_FRACTION` (5 %), ``W`` = :data:`OUTLIER_WIDTH_HZ` (100 Hz, the
chatter band), for chatter peaks only: a modal test's pairing is stated (component and
mode), not searched, so there is no mispairing to guard against, and its term stays Gaussian
(a robust one let a fit drop three tight modal tests as outliers to move a stiffness
factor; a modal test far off is a gap the goodness of fit reports). Near the paired mode it is
the Gaussian; beyond about 4 sigma a residual costs at most ``-log(eps sigma sqrt(2 pi) / W)``
(about 7 nats at sigma = 0.5 Hz) instead of growing without bound.

**The model's own error.** An emulator reports its estimated interpolation error per mode
(``mode_frequency_errors_hz``, ``mode_real_part_errors_per_s``) and for the instability index
(``instability_error_per_s``); it adds in quadrature: ``sigma_eff^2 = sigma^2 + e_f^2`` in the
frequency term (with its normalisation, so a large error is not a free pass) and
``s_eff^2 = s^2 + e_r^2`` in the probit terms. A coarse grid then widens the evidence instead
of shifting it.

``g`` is the predicted growth rate (``instability_index``, 1/s) and ``s`` the model's
``instability_scale_per_s``. Every term is written as a signed square root of its deviance so
that ``0.5 * sum(vector**2)`` is the negative log-likelihood (up to a constant: each term is
zero at a perfect match with no model error) and :func:`scipy.optimize.least_squares`
minimises it.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pandas as pd
from scipy.special import log_ndtr

#: standardised residual reported when the model predicts no mode at all to pair with
NO_MODE_RESIDUAL = 30.0
#: share of frequency observations allowed to be outliers (the mixture's outlier weight)
OUTLIER_FRACTION = 0.05
#: width (Hz) of the uniform outlier density of a chatter peak: the chatter band
OUTLIER_WIDTH_HZ = 100.0
_Z_CLIP = 30.0
_LOG_SQRT_2PI = 0.5 * math.log(2 * math.pi)


@dataclass(frozen=True)
class Terms:
    """Per-row likelihood terms; arrays of shape ``(n_rows,)``.

    ``freq_std`` (observed - paired) / sigma (the measurement's sigma: what reports show),
    NaN on rows without a frequency term; ``freq_dev`` the robust frequency deviance
    (``2 x`` the term's negative log-likelihood, >= 0, with the model's error), NaN where
    ``freq_std`` is; ``outlier`` 1.0 where the outlier part of the mixture explains the row
    better than the Gaussian; ``paired_hz`` the predicted frequency each observed one was
    paired with; ``paired_real_per_s`` that mode's real part (NaN when not known);
    ``stab_dev`` the censored deviance ``-2 log Phi(+-g/s)``, NaN on modal rows; ``agree``
    1.0/0.0 stable-vs-unstable agreement of the condition (instability index), NaN on modal
    rows.
    """

    freq_std: np.ndarray
    paired_hz: np.ndarray
    stab_dev: np.ndarray
    agree: np.ndarray
    freq_dev: np.ndarray
    outlier: np.ndarray
    paired_real_per_s: np.ndarray

    def vector(self) -> np.ndarray:
        """Residual vector whose half squared norm is the negative log-likelihood."""
        f = ~np.isnan(self.freq_dev)
        sign = np.where(self.freq_std[f] < 0, -1.0, 1.0)
        d = self.stab_dev[~np.isnan(self.stab_dev)]
        return np.concatenate([sign * np.sqrt(np.maximum(self.freq_dev[f], 0.0)),
                               np.sqrt(np.maximum(d, 0.0))])

    def nll(self) -> float:
        """Negative log-likelihood (constants dropped)."""
        return 0.5 * float(np.sum(self.vector() ** 2))

    def row_deviance(self) -> np.ndarray:
        """Deviance of each row (frequency plus stability term; 0 where a row has none)."""
        return np.nan_to_num(self.freq_dev) + np.nan_to_num(self.stab_dev)


def frequency_deviance(z_eff: np.ndarray, sigma_eff: np.ndarray, sigma: np.ndarray,
                       width_hz: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Robust deviance of standardised residuals ``z_eff = (obs - f) / sigma_eff``.

    ``2 (-log p(obs) + log p_best)`` with ``p`` the Gaussian-plus-outlier mixture of the
    module docstring and ``p_best`` its value at a perfect match with no model error (so the
    deviance is >= 0 and 0 only there). Returns the deviance and whether the outlier part
    dominates (its share of ``p`` > 1/2).
    """
    z = np.asarray(z_eff, dtype=float)
    se = np.asarray(sigma_eff, dtype=float)
    s = np.asarray(sigma, dtype=float)
    w = np.asarray(width_hz, dtype=float)
    log_gauss = math.log1p(-OUTLIER_FRACTION) - 0.5 * z**2 - _LOG_SQRT_2PI - np.log(se)
    log_out = math.log(OUTLIER_FRACTION) - np.log(w)
    log_p = np.logaddexp(log_gauss, log_out)
    log_best = np.logaddexp(math.log1p(-OUTLIER_FRACTION) - _LOG_SQRT_2PI - np.log(s), log_out)
    return np.maximum(2.0 * (log_best - log_p), 0.0), log_out > log_gauss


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
    """The predicted frequency an observed chatter peak is compared with, for models that
    report no per-mode real parts.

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


def pair_mode(observed_hz: float, sigma_hz: float, width_hz: float, freqs, reals,
              freq_errors=None, real_errors=None, scale_per_s: float = 5.0) -> int:
    """Index of the mode a chatter peak pairs with: the smallest robust frequency deviance
    plus probit deviance of being unstable (module docstring); -1 when there is no mode."""
    f = np.asarray(freqs, dtype=float)
    r = np.asarray(reals, dtype=float)
    if f.size == 0:
        return -1
    ef = np.zeros(f.size) if freq_errors is None else np.asarray(freq_errors, dtype=float)
    er = np.zeros(f.size) if real_errors is None else np.asarray(real_errors, dtype=float)
    se = np.hypot(sigma_hz, ef)
    dev, _ = frequency_deviance((observed_hz - f) / se, se, sigma_hz, width_hz)
    z = np.clip(r / np.hypot(scale_per_s, er), -_Z_CLIP, _Z_CLIP)
    cost = 0.5 * dev - log_ndtr(z)
    cost = np.where(np.isfinite(f) & np.isfinite(r), cost, np.inf)
    m = int(np.argmin(cost))
    return m if np.isfinite(cost[m]) else -1


def _column(prediction: pd.DataFrame, name: str, default) -> list:
    if name in prediction.columns:
        return prediction[name].tolist()
    return [default] * len(prediction)


_MEMO: dict[int, tuple] = {}


def _observations(data: pd.DataFrame) -> tuple[list, np.ndarray, np.ndarray, np.ndarray]:
    """kind, value_hz, sigma_hz and the outlier width (infinite: none) of a table, memoised per
    table object (a fit reads the same table hundreds of times; tables are not modified in
    place)."""
    hit = _MEMO.get(id(data))
    if hit is not None and hit[0] is data and hit[1] == data.shape:
        return hit[2]
    kind = data["kind"].tolist()
    value = data["value_hz"].to_numpy(dtype=float)
    # modal tests: no outlier term (an infinite width: the Gaussian alone)
    width = np.where(np.array([k == "modal_test" for k in kind], dtype=bool), np.inf,
                     OUTLIER_WIDTH_HZ)
    arrays = (kind, value, data["sigma_hz"].to_numpy(dtype=float), width)
    if len(_MEMO) >= 256:
        _MEMO.pop(next(iter(_MEMO)))
    _MEMO[id(data)] = (data, data.shape, arrays)
    return arrays


def _padded(rows: list, n_modes: int, fill: float) -> np.ndarray:
    """(n_rows, n_modes) array of per-row tuples, padded with ``fill``."""
    out = np.full((len(rows), n_modes), fill)
    for i, r in enumerate(rows):
        if r is not None and len(r):
            out[i, :len(r)] = r
    return out


def terms(data: pd.DataFrame, prediction: pd.DataFrame, scale_per_s: float) -> Terms:
    """Likelihood terms of measured ``data`` (schema rows) against a model ``prediction``."""
    n = len(data)
    kind, value, sigma, width = _observations(data)
    kinds = np.asarray(kind, dtype=object)
    peak = kinds == "chatter_peak"
    modal = kinds == "modal_test"
    paired = np.full(n, np.nan)
    paired_real = np.full(n, np.nan)
    ferr = np.zeros(n)
    stab_dev = np.full(n, np.nan)
    agree = np.full(n, np.nan)
    growth = prediction["instability_index"].to_numpy(dtype=float)
    gerr = np.nan_to_num(np.asarray(_column(prediction, "instability_error_per_s", 0.0),
                                    dtype=float))
    paired[modal] = prediction["frequency_hz"].to_numpy(dtype=float)[modal]
    stab_growth = np.where(np.isfinite(growth), growth, -_Z_CLIP * scale_per_s)
    stab_scale = np.hypot(scale_per_s, gerr)
    if peak.any():
        modes = _column(prediction, "mode_frequencies_hz", ())
        reals = _column(prediction, "mode_real_parts", None)
        with_reals = np.array([peak[i] and reals[i] is not None and len(reals[i]) > 0
                               and len(reals[i]) == len(modes[i]) for i in range(n)], bool)
        rows = np.flatnonzero(with_reals)
        if rows.size:
            m = max(len(modes[i]) for i in rows)
            f = _padded([modes[i] for i in rows], m, np.nan)
            r = _padded([reals[i] for i in rows], m, np.nan)
            fe_col = _column(prediction, "mode_frequency_errors_hz", None)
            re_col = _column(prediction, "mode_real_part_errors_per_s", None)
            fe = _padded([fe_col[i] for i in rows], m, 0.0)
            re = _padded([re_col[i] for i in rows], m, 0.0)
            obs, sig, w = value[rows, None], sigma[rows, None], width[rows, None]
            se = np.hypot(sig, fe)
            with np.errstate(invalid="ignore"):
                dev, _ = frequency_deviance((obs - f) / se, se, sig, w)
                z = np.clip(r / np.hypot(scale_per_s, re), -_Z_CLIP, _Z_CLIP)
                cost = 0.5 * dev - log_ndtr(z)
            cost = np.where(np.isfinite(f) & np.isfinite(r), cost, np.inf)
            best = np.argmin(cost, axis=1)
            ok = np.isfinite(cost[np.arange(rows.size), best])
            k = np.arange(rows.size)[ok]
            hit, b = rows[ok], best[ok]
            paired[hit], paired_real[hit] = f[k, b], r[k, b]
            ferr[hit] = fe[k, b]
            stab_growth[hit] = r[k, b]
            stab_scale[hit] = np.hypot(scale_per_s, re[k, b])
        rest = np.flatnonzero(peak & ~with_reals)
        if rest.size:
            unstable = _column(prediction, "unstable_frequencies_hz", ())
            dominant = prediction["dominant_frequency_hz"].to_numpy(dtype=float)
            least = np.asarray(_column(prediction, "least_stable_frequency_hz", math.nan),
                               dtype=float)
            for i in rest:
                paired[i] = paired_frequency_hz(
                    value[i], unstable[i], modes[i], (dominant[i], least[i]))
    has_freq = peak | modal
    missing = has_freq & np.isnan(paired)
    freq_std = np.where(has_freq, (value - paired) / sigma, np.nan)
    freq_std[missing] = NO_MODE_RESIDUAL
    sigma_eff = np.hypot(sigma, ferr)
    z_eff = np.where(missing, np.inf, (value - np.nan_to_num(paired)) / sigma_eff)
    dev, out = frequency_deviance(np.where(has_freq, z_eff, 0.0), np.where(has_freq, sigma_eff,
                                  1.0), np.where(has_freq, sigma, 1.0), width)
    freq_dev = np.where(has_freq, dev, np.nan)
    outlier = np.where(has_freq, out.astype(float), np.nan)
    stab = peak | (kinds == "no_chatter")
    if stab.any():
        z = np.clip(stab_growth / stab_scale, -_Z_CLIP, _Z_CLIP)[stab]
        seen = peak[stab]
        stab_dev[stab] = -2.0 * log_ndtr(np.where(seen, z, -z))
        g = np.where(np.isfinite(growth), growth, -_Z_CLIP * scale_per_s)[stab]
        agree[stab] = ((g > 0) == seen).astype(float)
    return Terms(freq_std=freq_std, paired_hz=paired, stab_dev=stab_dev, agree=agree,
                 freq_dev=freq_dev, outlier=outlier, paired_real_per_s=paired_real)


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


def chibar_p_value(statistic: float, n_boundary: int = 1) -> float:
    """p-value of a likelihood-ratio statistic for ``n_boundary`` strengths on their
    boundary (all 0) under the null.

    One parameter: the mixture 1/2 chi2_0 + 1/2 chi2_1 (Self and Liang 1987), so
    p = 1/2 P(chi2_1 >= D) for D > 0 and 1 at D = 0. Two: the chi-bar-squared mixture
    1/4 chi2_0 + 1/2 chi2_1 + 1/4 chi2_2 (the weights of two boundary parameters with
    uncorrelated estimates; correlation moves weight between the chi2_0 and chi2_2 terms).
    """
    from scipy.stats import chi2

    if not statistic > 1e-12:
        return 1.0
    if n_boundary == 1:
        return 0.5 * float(chi2.sf(statistic, 1))
    if n_boundary == 2:
        return float(0.5 * chi2.sf(statistic, 1) + 0.25 * chi2.sf(statistic, 2))
    raise ValueError(f"n_boundary: expected 1 or 2, got {n_boundary}")
