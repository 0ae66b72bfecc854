"""One GP per root family, and their maximum: a surrogate of a band's largest real part.

Why: the FE ``chatter_index`` is the largest real part over the modes at or below 100 Hz,
and on the wiper studies different roots take turns being the largest (a 36-42 Hz root at
three quarters of the points, a 74-78 Hz one at most others). Each root's real part is
smooth in the design space; their maximum kinks wherever the dominant root changes, and a
stationary GP of the maximum smooths the kink (docs/surrogate.md: 5-fold CV Q2 0.779 ->
0.862 at default fidelity, 0.847 -> 0.912 at coarse, when one GP per family replaced one GP
of the index). So:

- :func:`family_edges` splits the band into **root families** where the data say roots do
  not live: the pooled frequencies of every mode in the band, over the study's trusted
  points, in 2 Hz bins; a run of bins without a root of any point is a gap, and the families
  are the populated runs between gaps (edges at the gaps' middles), merged until every
  family has a root at (almost) every point. A first version that called a bin holding 2 %
  of the points' roots a gap cut a family where its roots thin out (31 Hz on the 300-point
  coarse study of 18 Dec): roots then moved between families and the hold-out Q2 fell to
  0.2;
- :func:`family_targets` gives each family's largest real part per training point (its
  maximum over families is the index itself, exactly);
- :class:`FamilyMaxSurrogate` fits one :class:`~surrogate.gp.GPSurrogate` per family (kernel
  by evidence each) and predicts the maximum. The family GPs are fitted separately and
  treated as independent, so ``P(max <= t) = prod_k Phi((t - mu_k) / sd_k)``: the reported
  value is the predictive **median** of the maximum, the 95 % interval its exact 2.5 % and
  97.5 % quantiles under that model, ``std`` half the central 68 % range, and
  ``probability_above(t) = 1 - P(max <= t)``. Posterior sample paths of the maximum are the
  maximum of the families' paths.

It is a surrogate of one study output like the single GP (same validation, same model
file: :mod:`surrogate.model_file` kind ``family_max``), behind ``chatter fit --families on``.
Off by default: on the 300-point coarse study of 18 Dec it raised the gate's hold-out Q2
(0.928 against 0.901) but not the 5-fold CV Q2 on all points (0.804 against 0.818, three
fold seeds; docs/surrogate.md).
"""

from __future__ import annotations

import json
from collections.abc import Sequence

import numpy as np
import pandas as pd
from scipy import stats
from sklearn.base import BaseEstimator, RegressorMixin
from sklearn.utils.validation import check_is_fitted

from chatter import InvalidParameter
from surrogate.gp import GPSurrogate, LOOResult

BAND_HZ = {"chatter_index": 100.0}
"""Targets that are a band's largest real part, and the band's upper frequency (Hz)."""

FREQ_COLUMN, REAL_COLUMN = "mode_frequencies_hz", "mode_real_parts"


def _modes(value) -> np.ndarray:
    """A per-mode list cell (a list, an array, or its JSON text in Parquet) as floats."""
    if isinstance(value, str):
        value = json.loads(value)
    if value is None or (isinstance(value, float) and np.isnan(value)):
        return np.empty(0)
    return np.asarray(value, dtype=float).reshape(-1)


def has_modes(results: pd.DataFrame) -> bool:
    """Does the table carry the per-mode lists the families are built from?"""
    return FREQ_COLUMN in results.columns and REAL_COLUMN in results.columns


def family_edges(frequencies: Sequence[np.ndarray], band_hz: float, *, bin_hz: float = 2.0,
                 empty_share: float = 0.0, absent_share: float = 0.01) -> list[float]:
    """Frequencies (Hz) splitting ``[0, band_hz]`` into root families (module docstring).

    ``frequencies`` holds, per point, the frequencies of its modes in the band. A gap is a
    run of ``bin_hz`` bins holding at most ``empty_share`` of the points' roots (0: no root
    of any point); an edge is a gap's middle. Then every family must have a root at all but
    ``absent_share`` of the points (a family GP predicts everywhere, so a family that is
    often absent would stand in for roots that are not there): the edge above (for the top
    family, below) an often absent family is dropped until none is.
    """
    n_points = len(frequencies)
    freqs = [np.asarray(f, dtype=float) for f in frequencies]
    freqs = [f[(f >= 0) & (f <= band_hz)] for f in freqs]
    pooled = np.concatenate(freqs) if n_points else np.empty(0)
    if not len(pooled):
        return []
    bins = np.arange(0.0, band_hz + bin_hz, bin_hz)
    counts, _ = np.histogram(pooled, bins=bins)
    populated = counts > empty_share * n_points
    edges: list[float] = []
    i, n = 0, len(counts)
    seen_family = False
    while i < n:
        if populated[i]:
            seen_family = True
            i += 1
            continue
        j = i
        while j < n and not populated[j]:
            j += 1
        if seen_family and j < n:  # a gap between two populated runs
            edges.append(float(0.5 * (bins[i] + bins[j])))
        i = j
    while edges:
        cuts = [-np.inf, *edges, np.inf]
        absent = [np.mean([not np.any((f >= lo) & (f < hi)) for f in freqs])
                  for lo, hi in zip(cuts[:-1], cuts[1:], strict=True)]
        worst = int(np.argmax(absent))
        if absent[worst] <= absent_share:
            break
        edges.pop(min(worst, len(edges) - 1))
    return edges


def family_names(edges: Sequence[float], band_hz: float) -> list[str]:
    """``"0-20Hz"``, ``"20-44Hz"``...: one name per family."""
    cuts = [0.0, *edges, band_hz]
    return [f"{lo:g}-{hi:g}Hz" for lo, hi in zip(cuts[:-1], cuts[1:], strict=True)]


def family_values(results: pd.DataFrame, edges: Sequence[float], band_hz: float) -> np.ndarray:
    """Per row, each family's largest real part (NaN where the family has no mode)."""
    freqs = results[FREQ_COLUMN].map(_modes)
    reals = results[REAL_COLUMN].map(_modes)
    k = len(edges) + 1
    out = np.full((len(results), k), np.nan)
    for row, (f, r) in enumerate(zip(freqs, reals, strict=True)):
        if len(f) != len(r):
            continue
        keep = (f >= 0) & (f <= band_hz)
        fam = np.digitize(f[keep], edges)
        for j in range(k):
            sel = fam == j
            if sel.any():
                out[row, j] = float(np.max(r[keep][sel]))
    return out


class FamilyTargets:
    """The family-max training set of one study output (see :func:`family_targets`)."""

    def __init__(self, Z, Y, y, names, edges, band_hz, data):
        self.Z, self.Y, self.y = Z, Y, y
        self.names, self.edges, self.band_hz = names, edges, band_hz
        self.data = data


_DEFAULT = object()


def family_targets(results: pd.DataFrame, encoder, target: str = "chatter_index", *,
                   trust_column=_DEFAULT, band_hz: float | None = None) -> FamilyTargets:
    """Training inputs and per-family targets of a band-max ``target`` from a study table.

    Rows are selected and merged as :func:`surrogate.study.training_data` does (the same
    trust columns by default); ``Y[:, k]`` is family k's largest real part, ``y`` the
    target itself (which equals the row maximum of ``Y`` wherever every family is present).
    """
    from surrogate.study import TRUST_COLUMNS, training_data

    if band_hz is None:
        band_hz = BAND_HZ.get(target)
    if band_hz is None:
        raise InvalidParameter(f"--families: {target!r} is not a band maximum "
                               f"(known: {', '.join(BAND_HZ)})")
    if not has_modes(results):
        raise InvalidParameter(f"--families: the study has no {FREQ_COLUMN}/{REAL_COLUMN} "
                               "columns to build root families from")
    trust = TRUST_COLUMNS if trust_column is _DEFAULT else trust_column
    probe = training_data(results, encoder, target, trust_column=trust)
    mask = _selected_rows(results, target, trust)
    freqs = [f for f in results.loc[mask, FREQ_COLUMN].map(_modes)]
    edges = family_edges(freqs, band_hz)
    values = family_values(results, edges, band_hz)
    names = family_names(edges, band_hz)
    cols = [f"__family_{j}" for j in range(len(names))]
    table = results.copy()
    for j, col in enumerate(cols):
        table[col] = values[:, j]
    data = training_data(table, encoder, target, trust_column=trust, extra_columns=cols)
    if data.n_used != probe.n_used:  # pragma: no cover - the same selection by construction
        raise InvalidParameter("family targets: row selection differs from the target's")
    return FamilyTargets(data.Z, data.extra, data.y, names, edges, band_hz, data)


def _selected_rows(results: pd.DataFrame, target: str, trust) -> np.ndarray:
    from surrogate.study import trusted_rows

    values = pd.to_numeric(results[target], errors="coerce").to_numpy(dtype=float)
    ok = np.isfinite(values)
    if "status" in results.columns:
        ok &= (results["status"] == "ok").to_numpy()
    return ok & trusted_rows(results, trust)


# --------------------------------------------------------------------------- estimator
def max_quantile(mu: np.ndarray, sd: np.ndarray, q: float, iters: int = 60) -> np.ndarray:
    """Quantile ``q`` of ``max_k N(mu_k, sd_k^2)`` (independent), rows of (m, K), bisection."""
    lo = np.max(mu - 9.0 * sd, axis=1)
    hi = np.max(mu + 9.0 * sd, axis=1)
    for _ in range(iters):
        mid = 0.5 * (lo + hi)
        cdf = _max_cdf(mu, sd, mid)
        below = cdf < q
        lo = np.where(below, mid, lo)
        hi = np.where(below, hi, mid)
    return 0.5 * (lo + hi)


def _max_cdf(mu: np.ndarray, sd: np.ndarray, t: np.ndarray) -> np.ndarray:
    with np.errstate(divide="ignore", invalid="ignore"):
        z = (t[:, None] - mu) / sd
    p = np.where(sd > 0, stats.norm.cdf(z), (t[:, None] >= mu).astype(float))
    return np.prod(p, axis=1)


class FamilyMaxSurrogate(RegressorMixin, BaseEstimator):
    """The maximum of one GP per root family (module docstring).

    ``fit(X, Y)`` takes ``Y`` of shape (n, K), one column per family (NaN where a family has
    no root: that GP is fitted on the other points); the scored target is the row maximum
    (:meth:`combine`). Parameters are those of the component GPs; ``n_hyper`` as in
    :func:`surrogate.subset.fit_hyper_subset` (per component).
    """

    model_kind_ = "family_max"

    def __init__(self, *, bounds=None, kernel_family: str = "auto", trend: str = "auto",
                 n_restarts_optimizer: int = 5, random_state=0, n_hyper: int = 500,
                 family_names: Sequence[str] | None = None, component_kernels=None):
        self.bounds = bounds
        self.kernel_family = kernel_family
        self.trend = trend
        self.n_restarts_optimizer = n_restarts_optimizer
        self.random_state = random_state
        self.n_hyper = n_hyper
        self.family_names = family_names
        self.component_kernels = component_kernels

    @staticmethod
    def combine(Y: np.ndarray) -> np.ndarray:
        """The scored target of per-family values: their row maximum."""
        Y = np.asarray(Y, dtype=float)
        return np.nanmax(Y, axis=1) if Y.ndim == 2 else Y

    def _component(self, k: int) -> GPSurrogate:
        family, trend = self.kernel_family, self.trend
        if self.component_kernels is not None:
            family, trend = self.component_kernels[k]
        return GPSurrogate(bounds=self.bounds, kernel_family=family, trend=trend,
                           n_restarts_optimizer=self.n_restarts_optimizer,
                           random_state=self.random_state)

    def fit(self, X, Y):
        """Fit one GP per column of ``Y``; returns self."""
        from surrogate.subset import fit_hyper_subset

        X = np.asarray(X, dtype=float)
        Y = np.asarray(Y, dtype=float)
        if Y.ndim != 2 or len(Y) != len(X) or Y.shape[1] < 1:
            raise InvalidParameter(f"Y must have shape ({len(X)}, K >= 1); got {Y.shape}")
        if self.component_kernels is not None and len(self.component_kernels) != Y.shape[1]:
            raise InvalidParameter(f"component_kernels: {len(self.component_kernels)} given "
                                   f"for {Y.shape[1]} families")
        comps = []
        for k in range(Y.shape[1]):
            have = np.isfinite(Y[:, k])
            if have.sum() < 3:
                raise InvalidParameter(
                    f"family {k}: {int(have.sum())} points with a root; need at least 3")
            model, _ = fit_hyper_subset(self._component(k), X[have], Y[have, k], self.n_hyper,
                                        seed=self.random_state if isinstance(
                                            self.random_state, int) else 0)
            comps.append(model)
        self.components_ = comps
        self.n_features_in_ = X.shape[1]
        self.X_train_raw_, self.Y_train_ = X, Y
        self.y_train_raw_ = self.combine(Y)
        names = list(self.family_names) if self.family_names is not None else [
            f"family{k}" for k in range(Y.shape[1])]
        self.families_ = names
        return self

    # -------------------------------------------------------------- prediction
    def _moments(self, X) -> tuple[np.ndarray, np.ndarray]:
        check_is_fitted(self, "components_")
        mus, sds = zip(*(c.predict(X, return_std=True) for c in self.components_), strict=True)
        return np.column_stack(mus), np.column_stack(sds)

    def predict(self, X, return_std: bool = False):
        """Predictive median of the maximum (and half its central 68 % range)."""
        mu, sd = self._moments(X)
        med = max_quantile(mu, sd, 0.5)
        if not return_std:
            return med
        lo, hi = max_quantile(mu, sd, stats.norm.cdf(-1.0)), max_quantile(mu, sd,
                                                                            stats.norm.cdf(1.0))
        return med, 0.5 * (hi - lo)

    def predict_interval(self, X, level: float = 0.95) -> tuple[np.ndarray, np.ndarray]:
        """Exact central interval of the maximum under independent family GPs."""
        if not 0 < level < 1:
            raise InvalidParameter(f"level must be in (0, 1); got {level!r}")
        mu, sd = self._moments(X)
        return (max_quantile(mu, sd, 0.5 - level / 2), max_quantile(mu, sd, 0.5 + level / 2))

    def probability_above(self, X, threshold: float = 0.0) -> np.ndarray:
        """``P(max > threshold)``."""
        mu, sd = self._moments(X)
        return 1.0 - _max_cdf(mu, sd, np.full(len(mu), float(threshold)))

    def sample_paths(self, n_paths: int, *, seed: int = 0, anchors=None, n_anchors: int = 1024):
        """Paths of the maximum: the maximum of independent family paths."""
        check_is_fitted(self, "components_")
        seeds = np.random.SeedSequence(seed).spawn(len(self.components_))
        parts = [c.sample_paths(n_paths, seed=int(s.generate_state(1)[0]), anchors=anchors,
                                n_anchors=n_anchors) for c, s in zip(self.components_, seeds,
                                                                     strict=True)]
        return _MaxPaths(parts)

    # -------------------------------------------------------------- validation
    def loo(self) -> LOOResult:
        """Leave-one-out of the maximum from each family's closed-form LOO (all families
        present at the point; elsewhere the point is scored by the families it has)."""
        check_is_fitted(self, "components_")
        n, k = self.Y_train_.shape
        mu, sd = np.full((n, k), -np.inf), np.zeros((n, k))
        for j, comp in enumerate(self.components_):
            have = np.isfinite(self.Y_train_[:, j])
            loo = comp.loo()
            mu[have, j], sd[have, j] = loo.mean, loo.std
        y = self.y_train_raw_
        med = max_quantile(mu, sd, 0.5)
        lo, hi = max_quantile(mu, sd, 0.025), max_quantile(mu, sd, 0.975)
        s_lo, s_hi = max_quantile(mu, sd, stats.norm.cdf(-1.0)), max_quantile(
            mu, sd, stats.norm.cdf(1.0))
        std = 0.5 * (s_hi - s_lo)
        with np.errstate(divide="ignore", invalid="ignore"):
            z = np.where(std > 0, (y - med) / std, 0.0)
        return LOOResult(y=y, mean=med, std=std, lower=lo, upper=hi, latent_mean=med,
                         latent_std=std, standardized=z)

    def hyperparameters(self) -> dict[str, object]:
        """Per-family hyperparameters; ``noise_fraction`` is the largest family's."""
        check_is_fitted(self, "components_")
        comps = [c.hyperparameters() for c in self.components_]
        nf = [c["noise_fraction"] for c in comps if np.isfinite(c["noise_fraction"])]
        return {"families": dict(zip(self.families_, comps, strict=True)),
                "noise_fraction": max(nf) if nf else float("nan")}

    def bound_hits(self, feature_names=None) -> list[dict]:
        """Bound hits of every family GP, each with its ``family``."""
        out = []
        for name, comp in zip(self.families_, self.components_, strict=True):
            out += [{**h, "family": name} for h in comp.bound_hits(feature_names)]
        return out

    @property
    def selection_(self) -> list[dict]:
        return [{**c, "family": name} for name, comp in zip(self.families_, self.components_,
                                                              strict=True)
                for c in comp.selection_]


class _MaxPaths:
    def __init__(self, parts):
        self.parts = parts
        self.n_paths = parts[0].n_paths
        self.variance_captured = min(p.variance_captured for p in parts)

    def __call__(self, X) -> np.ndarray:
        return np.max(np.stack([p(X) for p in self.parts]), axis=0)


def _to_dict(model: FamilyMaxSurrogate) -> dict:
    from surrogate.model_file import _plain, gp_to_dict

    params = model.get_params(deep=False)
    if not (params["random_state"] is None or isinstance(params["random_state"], int)):
        params["random_state"] = None
    return {"kind": "family_max", "params": {k: _plain(v) for k, v in params.items()},
            "families": list(model.families_),
            "Y": [[None if not np.isfinite(v) else float(v) for v in row]
                  for row in model.Y_train_],
            "X": _plain(model.X_train_raw_),
            "components": [gp_to_dict(c) for c in model.components_]}


def _from_dict(data, where: str = "model") -> FamilyMaxSurrogate:
    from chatter import StudyError
    from surrogate.model_file import _array, gp_from_dict

    params = data.get("params")
    allowed = set(FamilyMaxSurrogate().get_params())
    if not isinstance(params, dict) or set(params) != allowed:
        raise StudyError(f"{where}: family model parameters missing or unknown; refit it")
    comps = data.get("components")
    if not isinstance(comps, list) or not comps:
        raise StudyError(f"{where}: family model without components; refit it")
    model = FamilyMaxSurrogate(**{
        k: (tuple(map(tuple, v)) if k in ("bounds", "component_kernels") and v else v)
        for k, v in params.items()})
    model.components_ = [gp_from_dict(c, f"{where}.components[{i}]")
                         for i, c in enumerate(comps)]
    Y = np.array([[np.nan if v is None else v for v in row] for row in data.get("Y") or []],
                 dtype=float)
    X = _array(data.get("X"), f"{where}.X", 2)
    if Y.shape != (len(X), len(comps)):
        raise StudyError(f"{where}: family targets of shape {Y.shape}; refit it")
    model.X_train_raw_, model.Y_train_ = X, Y
    model.y_train_raw_ = model.combine(Y)
    model.n_features_in_ = X.shape[1]
    model.families_ = [str(n) for n in data.get("families") or []]
    return model


def _register() -> None:
    from surrogate.model_file import register

    register("family_max", _to_dict, _from_dict)


_register()
__all__ = ["FamilyMaxSurrogate", "family_edges", "family_names", "family_targets",
           "family_values", "has_modes", "max_quantile"]
