"""Reconcile a model with measurements: calibrate, localise, test effects, name one, repeat.

Why each step is the way it is:

1. **Calibrate** the base model's uncertain parameters (bounded least squares on the
   robust likelihood of :mod:`studies.reconcile._likelihood`, several starts: the pairing of
   peaks with modes makes the objective multi-modal).
2. **Localise**: a model can be wrong on average yet right where it matters, or the other way
   round; the standardised residuals are tested against every condition (Kruskal-Wallis for
   categories, Spearman for numbers), Holm-corrected, so the report says *where* it is wrong.
3. **Test candidates**: each effect is refitted with its strength free. Strength 0 is the
   base model, on the boundary, so the likelihood-ratio statistic follows the mixture
   1/2 chi2_0 + 1/2 chi2_1; p-values are Holm-corrected across candidates, and (optionally)
   the leader's is replaced by a parametric-bootstrap one drawn from the fitted null model.
   Significant candidates are confirmed on held-out condition groups (GroupKFold). When no
   single effect can be named (none passes, two explain the data alike, or the leader's
   rival fails the held-out check), **pairs** are tested: both strengths free, the
   chi-bar-squared mixture of two boundary parameters, Holm over singles and pairs
   together, and each member must add significantly to the other alone (at ``alpha / 2``
   each). Under the global null the two stages together reject with probability at most
   ``2 alpha`` in the worst case; a false member of a pair must also pass its test given
   the other; the benchmark's null draws measure the rate.
4. **Decide**: name an effect only if significant, better on held-out groups than the
   current model *on at least two independent condition groups* (else ``insufficient_data``:
   the evidence rests on one group), ahead of every other candidate by ``min_delta_aic``
   (else ``ambiguous``, or ``unexplained`` when the rival fails the held-out check), and
   **not confounded**: when the strength trades off against a calibration parameter (the
   strength's squared multiple correlation with the other free parameters, from the
   Gauss-Newton information, >= ``max_r2``, and that trade-off leaves it loose: a marginal
   95 % half-width of at least half the estimate, a flat profile) the verdict is
   ``confounded``, naming the parameter. Every such verdict names the measurement that
   would decide, chosen by the expected discrimination it computes
   (:mod:`studies.reconcile.discrimination`). Candidates that do not pass but are
   confounded in that sense, or whose profile is flat (at half its bound the effect moves
   the data, and refitting the calibration takes it back), or that move no observation at
   all, are listed as ``undetectable`` by this campaign, whatever the verdict, with the
   measurement that would expose the two most hidden of them when nothing is named.
   ``unexplained`` also when a gap remains (goodness of fit or localised structure).
5. **Repeat** with the named effect added, until nothing more passes.

Around the decision, for an emulator (a model with ``refine``): after each decision the
emulator refines its grid where its estimated error is large at the fitted points and the
decision is made again (at most ``max_refine_passes`` times); the final fit of a named
effect, and ``gap_after``, are then confirmed by the exact model (``direct_predict``).
"""

from __future__ import annotations

import itertools
import logging
import math
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pandas as pd
from scipy import stats
from scipy.optimize import least_squares

from chatter import InvalidParameter
from studies.reconcile._likelihood import OUTLIER_FRACTION, Terms, chibar_p_value, holm, terms
from studies.reconcile.model import CachedModel, ForwardModel

logger = logging.getLogger(__name__)

__all__ = ["Fit", "ReconcileOptions", "calibrate", "localise", "profile_interval", "reconcile"]

VERDICTS = ("named", "confounded", "ambiguous", "unexplained", "insufficient_data", "none")
_CATEGORICAL = ("campaign", "design", "glass", "kind")
_NUMERIC = ("speed_rad_s", "arm_force_n", "neck_width_mm", "neck_height_mm")


@dataclass(frozen=True)
class ReconcileOptions:
    """Settings of the workflow (validated here, once).

    ``alpha`` level of the candidate tests (Holm family-wise); ``alpha_gof`` level of the
    "a gap remains" checks (goodness of fit and localisation); ``min_delta_aic`` lead the
    named effect needs over every other candidate; ``n_starts`` calibration starts;
    ``n_folds`` held-out group folds; ``n_bootstrap`` parametric-bootstrap replicates for
    the leading candidate (0 = asymptotic mixture only); ``max_effects`` rounds of step 5;
    ``heldout_all`` cross-validates every candidate, not only the significant ones (which
    are the only ones the decision needs); ``max_r2`` the squared multiple correlation of a
    strength with the calibration parameters from which it counts as confounded;
    ``pairs`` tests pairs of effects when no single one passes; ``max_refine_passes`` how
    often an emulator may refine its grid and the decision be made again; ``confirm``
    confirms a named fit by the exact model when the model offers ``direct_predict``;
    ``min_groups`` the independent held-out condition groups a named effect must improve.
    """

    alpha: float = 0.01
    alpha_gof: float = 0.001
    min_delta_aic: float = 4.0
    n_starts: int = 4
    n_folds: int = 4
    n_bootstrap: int = 0
    max_effects: int = 2
    seed: int = 0
    heldout_all: bool = False
    max_r2: float = 0.9
    pairs: bool = True
    max_refine_passes: int = 2
    confirm: bool = True
    min_groups: int = 2

    def __post_init__(self) -> None:
        for name in ("alpha", "alpha_gof", "max_r2"):
            v = getattr(self, name)
            if not 0.0 < v < 1.0:
                raise InvalidParameter(f"{name}: expected 0 < {name} < 1, got {v}")
        if not self.min_delta_aic >= 0:
            raise InvalidParameter(f"min_delta_aic: expected >= 0, got {self.min_delta_aic}")
        for name, low in (("n_starts", 1), ("n_folds", 2), ("n_bootstrap", 0),
                          ("max_effects", 1), ("seed", 0), ("max_refine_passes", 0),
                          ("min_groups", 1)):
            v = getattr(self, name)
            if not isinstance(v, int | np.integer) or v < low:
                raise InvalidParameter(f"{name}: expected an integer >= {low}, got {v!r}")


@dataclass(frozen=True)
class Fit:
    """A calibrated model: parameter values, effect strengths and their 95 % intervals.

    ``intervals`` are Wald intervals from the Gauss-Newton information at the optimum,
    clipped to the bounds (a strength on its bound gets a one-sided interval);
    ``information`` that information (free names x free names, unit-cube coordinates),
    from which :meth:`confounding` reads how far a strength trades off against the others.
    """

    effects: tuple[str, ...]
    params: dict[str, float]
    strengths: dict[str, float]
    nll: float
    n_free: int
    intervals: dict[str, tuple[float, float]] = field(default_factory=dict)
    names: tuple[str, ...] = ()
    information: np.ndarray | None = field(default=None, repr=False, compare=False)
    bounds: dict[str, tuple[float, float]] = field(default_factory=dict, repr=False)

    def confounding(self, name: str) -> dict:
        """How far strength ``name`` is confounded with the other free parameters.

        ``r2``: its squared multiple correlation with them, ``1 - 1 / (I_ss (I^-1)_ss)``
        (the share of its information lost when the others are free too; 1 = a flat
        profile); ``with``: the parameter most correlated with it (the posterior
        correlation from ``I^-1``); ``correlation``: that correlation. ``r2`` is None when
        the data carry no information on the strength at all.
        """
        if self.information is None or name not in self.names:
            return {"r2": None, "with": None, "correlation": None}
        info = self.information
        j = self.names.index(name)
        if not info[j, j] > 1e-12 * max(1.0, float(np.max(np.abs(np.diag(info))))):
            return {"r2": None, "with": None, "correlation": None, "uninformed": True}
        cov = np.linalg.pinv(info)
        r2 = float(np.clip(1.0 - 1.0 / (info[j, j] * cov[j, j]), 0.0, 1.0)) \
            if cov[j, j] > 0 else 1.0
        best, corr = None, 0.0
        for k, other in enumerate(self.names):
            if k == j or not (cov[k, k] > 0 and cov[j, j] > 0):
                continue
            c = float(cov[j, k] / math.sqrt(cov[j, j] * cov[k, k]))
            if abs(c) > abs(corr):
                best, corr = other, c
        low, high = self.bounds.get(name, (0.0, 1.0))
        half = 1.96 * math.sqrt(max(cov[j, j], 0.0)) * (high - low)
        value = self.strengths.get(name, self.params.get(name, 0.0))
        return {"r2": r2, "with": best, "correlation": corr,
                "relative_halfwidth": half / value if value > 0 else math.inf}

    @property
    def values(self) -> dict[str, float]:
        """Parameters and strengths in one mapping (a start for the next fit)."""
        return {**self.params, **self.strengths}


class _Problem:
    """The data, the model and the free names of one fit (unit-cube scaling inside)."""

    def __init__(self, model: CachedModel, data: pd.DataFrame, effects: Sequence[str]):
        self.model = model
        self.data = data
        self.effects = tuple(effects)
        self.scale = float(getattr(model, "instability_scale_per_s", 1.0))
        spec = model.calibration_parameters
        self.param_names = tuple(spec)
        self.names = self.param_names + self.effects
        self.low = np.array([spec[n][0] for n in self.param_names]
                            + [0.0 for _ in self.effects], dtype=float)
        self.high = np.array([spec[n][1] for n in self.param_names]
                             + [model.effects[e].max_strength for e in self.effects], dtype=float)

    def split(self, x: np.ndarray) -> tuple[dict[str, float], dict[str, float]]:
        values = dict(zip(self.names, (float(v) for v in x), strict=True))
        params = {n: min(max(values[n], lo), hi) for n, lo, hi in
                  zip(self.param_names, self.low, self.high, strict=False)}
        strengths = {e: max(values[e], 0.0) for e in self.effects}
        return params, strengths

    def terms_at(self, x: np.ndarray, data: pd.DataFrame | None = None) -> Terms:
        data = self.data if data is None else data
        params, strengths = self.split(x)
        return terms(data, self.model.predict(data, params, strengths), self.scale)

    def to_x(self, values: Mapping[str, float]) -> np.ndarray:
        spec = self.model.calibration_parameters
        x = [values.get(n, spec[n][2]) for n in self.param_names]
        x += [values.get(e, 0.0) for e in self.effects]
        return np.clip(np.array(x, dtype=float), self.low, self.high)


def _solve(problem: _Problem, starts: Sequence[Mapping[str, float]]) -> Fit:
    width = problem.high - problem.low

    def residual(u: np.ndarray) -> np.ndarray:
        return problem.terms_at(problem.low + u * width).vector()

    best = None
    for start in starts:
        u0 = (problem.to_x(start) - problem.low) / width
        result = least_squares(residual, np.clip(u0, 0.0, 1.0), bounds=(0.0, 1.0),
                               method="trf", diff_step=1e-4, ftol=1e-7, xtol=1e-7,
                               max_nfev=200)
        if best is None or result.cost < best.cost:
            best = result
    x = problem.low + best.x * width
    params, strengths = problem.split(x)
    intervals = {}
    jac = best.jac
    try:
        cov_u = np.linalg.pinv(jac.T @ jac)
        sd = np.sqrt(np.clip(np.diag(cov_u), 0.0, None)) * width
    except np.linalg.LinAlgError:  # pragma: no cover - pinv rarely fails
        sd = np.full(len(x), np.nan)
    for name, value, s, lo, hi in zip(problem.names, x, sd, problem.low, problem.high,
                                      strict=True):
        intervals[name] = (float(max(lo, value - 1.96 * s)), float(min(hi, value + 1.96 * s)))
    return Fit(effects=problem.effects, params=params, strengths=strengths,
               nll=float(best.cost), n_free=len(x), intervals=intervals,
               names=problem.names, information=jac.T @ jac,
               bounds={n: (float(lo), float(hi)) for n, lo, hi in
                       zip(problem.names, problem.low, problem.high, strict=True)})


def calibrate(
    model: ForwardModel,
    data: pd.DataFrame,
    effects: Sequence[str] = (),
    options: ReconcileOptions | None = None,
    starts: Sequence[Mapping[str, float]] | None = None,
) -> Fit:
    """Calibrate the model's parameters (and the strengths of ``effects``) to ``data``.

    Starts: the defaults (strengths at 10 % of their bound) plus ``n_starts - 1`` Latin
    hypercube points (seeded), unless ``starts`` are given.
    """
    options = options or ReconcileOptions()
    cached = model if isinstance(model, CachedModel) else CachedModel(model)
    for e in effects:
        if e not in cached.effects:
            raise InvalidParameter(f"effect {e!r} unknown; accepted: {', '.join(cached.effects)}")
    problem = _Problem(cached, data, effects)
    if starts is None:
        default = {n: cached.calibration_parameters[n][2] for n in problem.param_names}
        default.update({e: 0.1 * cached.effects[e].max_strength for e in effects})
        starts = [default]
        if options.n_starts > 1:
            lhs = stats.qmc.LatinHypercube(d=len(problem.names), seed=options.seed)
            points = lhs.random(options.n_starts - 1)
            for u in points:
                x = problem.low + u * (problem.high - problem.low)
                starts.append(dict(zip(problem.names, x.tolist(), strict=True)))
    return _solve(problem, starts)


def localise(data: pd.DataFrame, freq_std: np.ndarray, alpha: float = 0.01) -> list[dict]:
    """Where the standardised frequency residuals depend on a condition.

    One test per condition with at least two levels: Kruskal-Wallis over the levels of a
    categorical column, Spearman's rank correlation with a numeric one (and Kruskal-Wallis
    over its levels when it has 3-8, for non-monotone patterns), plus a one-sample t-test of
    the overall mean. p-values are Holm-corrected together; ``significant`` is at
    ``alpha``. Returns one dict per test: covariate, test, statistic, p_value, p_holm,
    significant, and the mean residual per level (categorical) or the correlation (numeric).
    """
    ok = ~np.isnan(freq_std)
    frame = data.loc[ok].copy()
    r = freq_std[ok]
    frame["_r"] = r
    results = []
    if r.size >= 3:
        t = stats.ttest_1samp(r, 0.0)
        results.append({"covariate": "(overall)", "test": "t-test mean = 0",
                        "statistic": float(t.statistic), "p_value": float(t.pvalue),
                        "mean_residual": float(np.mean(r))})
    for col in _CATEGORICAL:
        if col not in frame.columns:
            continue
        key = frame[col].astype(str)
        if col != "kind":
            key = key.where(frame["kind"] != "modal_test", "(modal)")
        groups = {k: g["_r"].to_numpy() for k, g in frame.groupby(key)}
        groups = {k: v for k, v in groups.items() if v.size >= 2}
        if len(groups) < 2:
            continue
        h = stats.kruskal(*groups.values())
        results.append({"covariate": col, "test": "Kruskal-Wallis",
                        "statistic": float(h.statistic), "p_value": float(h.pvalue),
                        "mean_residual": {k: float(np.mean(v)) for k, v in groups.items()}})
    operating = frame["kind"] != "modal_test"
    for col in _NUMERIC:
        if col not in frame.columns:
            continue
        x = pd.to_numeric(frame.loc[operating, col], errors="coerce").to_numpy(dtype=float)
        y = frame.loc[operating, "_r"].to_numpy()
        keep = np.isfinite(x)
        if keep.sum() < 4 or np.unique(x[keep]).size < 2:
            continue
        rho = stats.spearmanr(x[keep], y[keep])
        p = float(rho.pvalue) if np.isfinite(rho.pvalue) else 1.0
        results.append({"covariate": col, "test": "Spearman",
                        "statistic": float(np.nan_to_num(rho.statistic)), "p_value": p})
        # a few discrete levels: also test a non-monotone dependence
        levels = {v: y[keep][x[keep] == v] for v in np.unique(x[keep])}
        levels = {k: v for k, v in levels.items() if v.size >= 2}
        if 3 <= len(levels) <= 8:
            h = stats.kruskal(*levels.values())
            results.append({"covariate": col, "test": "Kruskal-Wallis (levels)",
                            "statistic": float(h.statistic), "p_value": float(h.pvalue),
                            "mean_residual": {str(k): float(np.mean(v))
                                              for k, v in levels.items()}})
    adjusted = holm(np.array([t["p_value"] for t in results]))
    for t, p in zip(results, adjusted, strict=True):
        t["p_holm"] = float(p)
        t["significant"] = bool(p < alpha)
    return results


def observation_residuals(data: pd.DataFrame, before: Terms, after: Terms) -> list[dict]:
    """Every observation with its residual under the calibrated base model (``before``) and
    the final model (``after``): ``label`` (campaign, design, glass, speed, force, kind and
    for modal tests the component and mode), ``kind``, ``observed_hz``, the paired predicted
    frequency and the standardised frequency residual ``z`` (observed minus paired, over
    sigma; None for a quiet run) before and after, and, for operating rows, whether the
    model agrees that the run chattered (or not); ``outlier`` where the robust frequency
    term's outlier part explains the row better (a likely mispairing), and
    ``calibration_target`` on rows a model constant was fitted to (their agreement is not
    counted). What the report's residual figure draws, and what a reader checks observation
    by observation."""
    out = []
    kinds = data["kind"].astype(str).to_numpy()
    counted = _counted(data)
    for i in range(len(data)):
        row = data.iloc[i]
        bits = [str(row.get(c)) for c in ("campaign", "design", "glass") if _present(row.get(c))]
        for c, unit in (("speed_rad_s", "rad/s"), ("arm_force_n", "N"),
                        ("friction_coefficient", "mu")):
            v = _fnum(row.get(c))
            if v is not None:
                bits.append(f"{v:g} {unit}" if unit != "mu" else f"mu {v:g}")
        if kinds[i] == "modal_test":
            mode = _fnum(row.get("mode"))
            bits.append(f"{row.get('component')} mode {'?' if mode is None else f'{mode:g}'}")
        bits.append(kinds[i].replace("_", " "))
        rec = {"label": f"#{i + 1} " + " / ".join(bits), "kind": kinds[i],
               "observed_hz": _fnum(row.get("value_hz")),
               "calibration_target": not bool(counted[i])}
        for tag, t in (("before", before), ("after", after)):
            z = float(t.freq_std[i])
            rec[f"z_{tag}"] = z if math.isfinite(z) else None
            f = float(t.paired_hz[i])
            rec[f"predicted_hz_{tag}"] = f if math.isfinite(f) else None
            a = float(t.agree[i])
            rec[f"stability_agrees_{tag}"] = None if not math.isfinite(a) else bool(a > 0.5)
            rec[f"outlier_{tag}"] = bool(t.outlier[i] > 0.5)
        out.append(rec)
    return out


def _fnum(v: Any) -> float | None:
    """A finite float, or None (missing, NaN, text)."""
    try:
        x = float(v)
    except (TypeError, ValueError):
        return None
    return x if math.isfinite(x) else None


def _present(v: Any) -> bool:
    return v is not None and not (isinstance(v, float) and not math.isfinite(v)) and str(v)


def _counted(data: pd.DataFrame) -> np.ndarray:
    """Rows whose agreement counts: every row but calibration targets (a value a constant of
    the model was fitted to agrees by construction and validates nothing)."""
    if "calibration_target" not in data.columns:
        return np.ones(len(data), dtype=bool)
    flag = data["calibration_target"].fillna("").astype(str).str.strip()
    return (flag == "").to_numpy()


def _gap(t: Terms, data: pd.DataFrame, heldout: Mapping[str, float] | None = None) -> dict:
    counted = _counted(data)
    freq = ~np.isnan(t.freq_std) & counted
    resid_hz = (data["value_hz"].to_numpy(dtype=float) - t.paired_hz)[freq]
    resid_hz = resid_hz[np.isfinite(resid_hz)]
    stab = ~np.isnan(t.agree) & counted
    n_terms = int(freq.sum() + stab.sum())
    deviance = float(np.sum(t.freq_dev[freq]) + np.sum(t.stab_dev[stab]))
    out = {
        "rmse_hz": float(np.sqrt(np.mean(resid_hz**2))) if resid_hz.size else math.nan,
        "chi2_per_n": float(np.mean(t.freq_std[freq] ** 2)) if freq.any() else math.nan,
        "stability_agreement": float(np.mean(t.agree[stab])) if stab.any() else math.nan,
        "stability_deviance": float(np.sum(t.stab_dev[stab])),
        "deviance_per_n": deviance / n_terms if n_terms else math.nan,
        "n_outliers": int(np.nansum(t.outlier[freq])),
        "n_frequency": int(freq.sum()),
        "n_stability": int(stab.sum()),
        "n_calibration_targets": int((~counted).sum()),
    }
    if heldout is not None:
        out.update({k: v for k, v in heldout.items() if k != "group_deviance"})
    return out


def _folds(data: pd.DataFrame, n_folds: int) -> list[tuple[np.ndarray, np.ndarray]]:
    """GroupKFold over the operating condition groups; modal tests always stay in training
    (they pin the structure's stiffness; holding them out would test extrapolation from
    operating runs to component tests, not the operating conditions)."""
    from sklearn.model_selection import GroupKFold

    modal = (data["kind"] == "modal_test").to_numpy()
    operating = np.flatnonzero(~modal)
    groups = data["group"].astype(str).to_numpy()[operating]
    k = min(n_folds, np.unique(groups).size)
    if k < 2:
        return []
    always = np.flatnonzero(modal)
    out = []
    for train, test in GroupKFold(n_splits=k).split(operating, groups=groups):
        out.append((np.sort(np.concatenate([operating[train], always])), operating[test]))
    return out


def _same_terms(a: Terms, b: Terms) -> bool:
    return all(np.array_equal(x, y, equal_nan=True) for x, y in (
        (a.paired_hz, b.paired_hz), (a.freq_std, b.freq_std), (a.stab_dev, b.stab_dev)))


def uninformed_in_folds(model: CachedModel, data: pd.DataFrame, folds,
                        values: Mapping[str, float]) -> list[dict]:
    """The calibration parameters each held-out fold's training rows cannot inform.

    Why: a fold's refit sets its parameters from its training rows only; a parameter that
    moves none of their likelihood terms (e.g. ``friction_wet`` when the fold holds out every
    wet run) stays where the refit starts, and that fold's held-out error measures the start,
    not the model. Test: move each parameter from ``values`` to its farther bound and see
    whether any training term (paired frequency, its standardised residual, the stability
    deviance) changes. Returns one entry per fold with such parameters: ``fold``,
    ``heldout_groups``, ``uninformed``, and ``affects_heldout`` (those of them that move the
    held-out rows' terms: the fold then cannot judge its held-out groups); empty when every
    fold informs every parameter.
    """
    out = []
    spec = model.calibration_parameters
    for i, (train, test) in enumerate(folds):
        problem = _Problem(model, data.iloc[train], ())
        held = _Problem(model, data.iloc[test], ())
        x0 = problem.to_x(values)
        t0, h0 = problem.terms_at(x0), held.terms_at(x0)
        blind, acting = [], []
        for j, name in enumerate(problem.param_names):
            lo, hi = spec[name][0], spec[name][1]
            x = x0.copy()
            x[j] = lo if abs(x0[j] - lo) > abs(x0[j] - hi) else hi
            if _same_terms(t0, problem.terms_at(x)):
                blind.append(name)
                if not _same_terms(h0, held.terms_at(x)):
                    acting.append(name)
        if blind:
            out.append({"fold": i, "uninformed": blind, "affects_heldout": acting,
                        "heldout_groups": sorted(set(data.iloc[test]["group"].astype(str)))})
    return out


def _n_terms(data: pd.DataFrame) -> int:
    kind = data["kind"]
    return int(kind.isin(["chatter_peak", "modal_test"]).sum()
               + kind.isin(["chatter_peak", "no_chatter"]).sum())


def _informative_groups(data: pd.DataFrame, folds, fold_checks: list[dict],
                        n_free: int) -> set[str]:
    """Held-out groups whose fold's training rows can fit a candidate (more observation
    terms than its ``n_free`` free parameters) and inform every parameter acting on them."""
    bad = {c["fold"] for c in fold_checks if c["affects_heldout"]}
    out: set[str] = set()
    for i, (train, test) in enumerate(folds):
        if i not in bad and _n_terms(data.iloc[train]) > n_free:
            out |= set(data.iloc[test]["group"].astype(str))
    return out


def _heldout(model: CachedModel, data: pd.DataFrame, effects: Sequence[str],
             start: Mapping[str, float], folds,
             fallback: Mapping[str, float] | None = None) -> dict:
    """Held-out errors over condition-group folds (calibration targets not scored).

    Each fold refits from the full-data optimum ``start`` and, when given, from ``fallback``
    (the current model, new strengths 0): a fold whose data move the optimum across a
    pairing switch then still finds the nested solution. ``group_deviance`` maps each
    held-out group to the summed deviance of its rows (for the independent-groups check).
    """
    starts = [start] if fallback is None else [start, fallback]
    sq_hz, chi2, dev, n_freq, n_terms = 0.0, 0.0, 0.0, 0, 0
    groups: dict[str, float] = {}
    counted = _counted(data)
    for train, test in folds:
        train_data, test_data = data.iloc[train], data.iloc[test]
        problem = _Problem(model, train_data, effects)
        fit = _solve(problem, starts)
        t = problem.terms_at(problem.to_x(fit.values), test_data)
        keep = counted[test]
        f = ~np.isnan(t.freq_std) & keep
        resid = (test_data["value_hz"].to_numpy(dtype=float) - t.paired_hz)[f]
        resid = np.where(np.isnan(resid), 0.0, resid)
        sq_hz += float(np.sum(resid**2))
        chi2 += float(np.sum(t.freq_std[f] ** 2))
        s = ~np.isnan(t.stab_dev) & keep
        row_dev = np.where(f, np.nan_to_num(t.freq_dev), 0.0) + np.where(
            s, np.nan_to_num(t.stab_dev), 0.0)
        dev += float(np.sum(row_dev))
        for g, d in zip(test_data["group"].astype(str), row_dev, strict=True):
            groups[g] = groups.get(g, 0.0) + float(d)
        n_freq += int(f.sum())
        n_terms += int(f.sum() + s.sum())
    if not folds:
        return {"heldout_rmse_hz": math.nan, "heldout_chi2_per_n": math.nan,
                "heldout_deviance_per_n": math.nan, "heldout_excess_deviance_per_n": math.nan,
                "group_deviance": {}}
    per_n = dev / n_terms if n_terms else math.nan
    return {
        "heldout_rmse_hz": math.sqrt(sq_hz / n_freq) if n_freq else math.nan,
        "heldout_chi2_per_n": chi2 / n_freq if n_freq else math.nan,
        "heldout_deviance_per_n": per_n,
        # the gap itself: above what a correct model scores (1 per frequency term, about
        # 0 per confidently right stability term)
        "heldout_excess_deviance_per_n": per_n - n_freq / n_terms if n_terms else math.nan,
        "group_deviance": groups,
    }


def _candidate_starts(model: CachedModel, base: Fit, names: Sequence[str]
                      ) -> list[dict[str, float]]:
    """Starts of a refit with ``names`` free: from ``base``, each at 0 and at 40 % of its
    bound (so the nested fit can only improve on ``base``), and from the calibration's
    defaults with each at 40 %: the base fit can sit in a local optimum that an effect
    leaves (a water film silencing the wet runs: the base calibration lowers the friction
    until every run is quiet, and a refit started there stays there; toy water film 0.25,
    D = 1.3 from the base, 161 at the truth)."""
    levels = itertools.product((0.0, 0.4), repeat=len(names))
    starts = [{**base.values, **{n: f * model.effects[n].max_strength
                                 for n, f in zip(names, combo, strict=True)}}
              for combo in levels]
    defaults = {k: v[2] for k, v in model.calibration_parameters.items()}
    starts.append({**base.values, **defaults,
                   **{n: 0.4 * model.effects[n].max_strength for n in names}})
    return starts


def _bootstrap_p(model: CachedModel, data: pd.DataFrame, null: Fit, name: str,
                 statistic: float, n_bootstrap: int, seed: int) -> float:
    """Parametric-bootstrap p-value of ``name``'s statistic under the fitted null model."""
    from studies.reconcile.synthesize import synthesize

    sigma = data["sigma_hz"].to_numpy(dtype=float)
    fill = float(np.nanmedian(sigma)) if np.isfinite(sigma).any() else 0.5
    sigma = np.where(np.isnan(sigma), fill, sigma)
    conditions = data.assign(kind=np.where(data["kind"] == "modal_test", "modal_test",
                                           "operating"))
    exceed = 0
    for b in range(n_bootstrap):
        draw = synthesize(model, conditions, effects=null.strengths, params=null.params,
                          noise_hz=sigma, seed=seed + 1000 + b)
        draw["group"] = data["group"].to_numpy()
        f0 = _solve(_Problem(model, draw, null.effects), [null.values])
        f1 = _solve(_Problem(model, draw, null.effects + (name,)),
                    _candidate_starts(model, null, (name,)))
        exceed += int(2.0 * max(f0.nll - f1.nll, 0.0) >= statistic)
    return (1 + exceed) / (n_bootstrap + 1)


def profile_interval(model: ForwardModel, data: pd.DataFrame, fit: Fit, name: str,
                     level: float = 0.95) -> tuple[float, float]:
    """Profile-likelihood interval of one effect strength (the others refitted per point).

    Why not Wald: a strength near its bound, or one seen only through censored
    (chatter / no chatter) terms, has a lopsided likelihood the curvature misrepresents.
    The ends are the roots of 2 (nll(s) - nll_min) = chi2_1 quantile (Brent), or the bound
    when the profile stays below it.
    """
    from scipy.optimize import brentq

    cached = model if isinstance(model, CachedModel) else CachedModel(model)
    problem = _Problem(cached, data, tuple(e for e in fit.effects if e != name))
    high = cached.effects[name].max_strength
    threshold = float(stats.chi2.ppf(level, 1))
    s_hat = fit.strengths[name]

    def excess(value: float) -> float:
        nll = _solve(_Fixed(problem, {name: float(value)}), [fit.values]).nll
        return 2.0 * (nll - fit.nll) - threshold

    xtol = 1e-4 * high
    low = 0.0 if s_hat <= xtol or excess(0.0) <= 0 else brentq(excess, 0.0, s_hat, xtol=xtol)
    up = high if s_hat >= high - xtol or excess(high) <= 0 else brentq(
        excess, s_hat, high, xtol=xtol)
    return (float(low), float(up))


class _Fixed(_Problem):
    """A problem with some effect strengths held fixed (for profiles)."""

    def __init__(self, base: _Problem, fixed: Mapping[str, float]) -> None:
        super().__init__(base.model, base.data, base.effects)
        self.fixed = dict(fixed)

    def split(self, x: np.ndarray) -> tuple[dict[str, float], dict[str, float]]:
        params, strengths = super().split(x)
        return params, {**strengths, **self.fixed}


def _fixed_fit(model: CachedModel, data: pd.DataFrame, start: Fit, fixed: Mapping[str, float]
               ) -> Fit:
    """The calibration refitted with the strengths ``fixed`` (a point on a profile)."""
    problem = _Problem(model, data, tuple(e for e in start.effects if e not in fixed))
    fit = _solve(_Fixed(problem, fixed), [start.values])
    return Fit(effects=tuple(start.effects) + tuple(e for e in fixed if e not in start.effects),
               params=fit.params, strengths={**fit.strengths, **fixed}, nll=fit.nll,
               n_free=fit.n_free, intervals=fit.intervals)


def _gof_p(t: Terms, n_free: int) -> float:
    """Goodness of fit under the robust likelihood: a chi2 test of the rows the Gaussian part
    explains and a binomial test of the number of outlying rows against the mixture's
    outlier share, combined by Bonferroni (either failing says a gap remains)."""
    f = ~np.isnan(t.freq_dev)
    if not f.any():
        return 1.0
    inlier = f & (t.outlier == 0)
    p_chi2 = float(stats.chi2.sf(float(np.sum(t.freq_dev[inlier])),
                                 max(1, int(inlier.sum()) - n_free))) if inlier.any() else 1.0
    n_out = int(np.sum(f & (t.outlier == 1)))
    p_out = float(stats.binom.sf(n_out - 1, int(f.sum()), OUTLIER_FRACTION)) if n_out else 1.0
    return min(1.0, 2.0 * min(p_chi2, p_out))


def _untrusted_nodes(cached: CachedModel) -> list[dict]:
    """An emulator's grid records left out of its interpolation (not converged, or steady
    sliding statically unstable), each with its operating point and reason; [] otherwise."""
    listing = getattr(cached.model, "untrusted_nodes", None)
    return listing() if callable(listing) else []


def _timings(cached: CachedModel, total: float, stats_model: Mapping) -> dict:
    """Total, inside the model's predictions, the rest (statistics); for an emulator also the
    wall time of every FE run it made (``fe``: grid builds, refinement, direct runs, whether
    inside a prediction or not), the rest of its prediction time (``interpolation``) and
    the counts. ``fe + interpolation + statistics = total``."""
    out = {"total": total, "model": stats_model["model_time_s"],
           "statistics": total - stats_model["model_time_s"],
           "n_model_evaluations": stats_model["n_evaluations"]}
    inner = getattr(cached.model, "stats", None)
    if callable(inner):
        fe = inner()
        fe_inside = stats_model.get("model_fe_time_s", 0.0)
        out["statistics"] = total - out["model"] - (fe["fe_time_s"] - fe_inside)
        out.update({"fe": fe["fe_time_s"], "interpolation": out["model"] - fe_inside,
                    "fe_cpu": fe["fe_cpu_time_s"], "n_fe_runs": fe["n_fe_runs"],
                    "n_fe_cache_hits": fe["n_cache_hits"], "n_conditions": fe["n_conditions"],
                    "n_unbracketed_predictions": fe.get("n_unbracketed_predictions", 0)})
    return out


def _prepare(model: CachedModel, measurements: pd.DataFrame) -> tuple[pd.DataFrame, list[dict]]:
    """Drop rows the model cannot predict (e.g. a modal test of a component it lacks)."""
    data = measurements.reset_index(drop=True)
    pred = model.predict(data, {}, {})
    modal = (data["kind"] == "modal_test").to_numpy()
    unknown = modal & np.isnan(pred["frequency_hz"].to_numpy(dtype=float))
    ignored = [{"row": int(i), "kind": "modal_test", "component": data["component"].iloc[i],
                "mode": _fnum(data["mode"].iloc[i]), "reason": "the model has no such mode"}
               for i in np.flatnonzero(unknown)]
    return data.loc[~unknown].reset_index(drop=True), ignored


# --------------------------------------------------------------------------------------------
# one decision: candidates, pairs, verdict


@dataclass
class _Context:
    """What every step of one decision shares."""

    model: CachedModel
    data: pd.DataFrame
    options: ReconcileOptions
    folds: list
    informative: set[str]


def _label(names: Sequence[str]) -> str:
    return "+".join(names)


def _evaluate(ctx: _Context, current: Fit, current_heldout: dict, table: list[dict],
              fits: dict[str, Fit]) -> None:
    """Held-out check, independent groups and the pass flags of every significant row."""
    for c in table:
        if c["significant"] or ctx.options.heldout_all:
            fit = fits[c["name"]]
            zero = {e: 0.0 for e in c["effects"]}
            held = _heldout(ctx.model, ctx.data, fit.effects, fit.values, ctx.folds,
                            fallback={**current.values, **zero})
            groups = held.pop("group_deviance")
            base_groups = current_heldout.get("group_deviance", {})
            improved = sorted(g for g in ctx.informative & set(groups)
                              if groups[g] < base_groups.get(g, math.inf) - 1e-9)
            c.update(held)
            c["improves_heldout"] = bool(
                held["heldout_deviance_per_n"] < current_heldout["heldout_deviance_per_n"])
            c["groups_improved"] = improved
            c["n_informative_groups"] = len(ctx.informative)
        else:
            c.update({"heldout_rmse_hz": None, "heldout_chi2_per_n": None,
                      "heldout_deviance_per_n": None, "heldout_excess_deviance_per_n": None,
                      "improves_heldout": None,
                      "groups_improved": None, "n_informative_groups": len(ctx.informative)})
        enough = len(c["groups_improved"] or ()) >= ctx.options.min_groups
        c["passes"] = bool(c["significant"] and c["improves_heldout"] and enough)
        c["insufficient"] = bool(c["significant"] and not c["passes"] and (
            len(ctx.informative) < ctx.options.min_groups
            or (c["improves_heldout"] and not enough)))
        c["confounded"] = any(_is_confounded(v, ctx.options) for v in c["confounding"].values())


#: A confounded strength's marginal 95 % half-width is at least this share of its estimate:
#: a strong trade-off that the data still pin down (a narrow profile) is not confounding.
LOOSE_HALFWIDTH = 0.5


def _is_confounded(conf: Mapping, options: ReconcileOptions) -> bool:
    """The strength trades off against another parameter (``r2 >= max_r2``) and is left
    loose by it (marginal half-width >= :data:`LOOSE_HALFWIDTH` of the estimate)."""
    r2 = conf.get("r2")
    return bool(r2 is not None and r2 >= options.max_r2
                and conf.get("relative_halfwidth", math.inf) >= LOOSE_HALFWIDTH)


def _confounding_of(fit: Fit, names: Sequence[str]) -> dict[str, dict]:
    return {n: fit.confounding(n) for n in names}


def _singles(ctx: _Context, current: Fit, remaining: Sequence[str], round_no: int
             ) -> tuple[list[dict], dict[str, Fit]]:
    table, fits = [], {}
    for name in remaining:
        fit = _solve(_Problem(ctx.model, ctx.data, current.effects + (name,)),
                     _candidate_starts(ctx.model, current, (name,)))
        fits[name] = fit
        statistic = 2.0 * max(current.nll - fit.nll, 0.0)
        conf = _confounding_of(fit, (name,))
        table.append({
            "name": name, "effects": [name],
            "statistic": statistic,
            "p_value": chibar_p_value(statistic),
            "strength": fit.strengths[name],
            "strength_interval": list(fit.intervals[name]),
            "unit": ctx.model.effects[name].unit,
            "confounding": conf,
            "confounded_with": conf[name].get("with"),
            "r2": conf[name].get("r2"),
        })
    opts = ctx.options
    if opts.n_bootstrap and table:
        lead = max(table, key=lambda c: c["statistic"])
        if lead["statistic"] > 0:
            lead["p_bootstrap"] = _bootstrap_p(
                ctx.model, ctx.data, current, lead["name"], lead["statistic"],
                opts.n_bootstrap, opts.seed + 7919 * round_no)
            lead["p_asymptotic"] = lead["p_value"]
            lead["p_value"] = lead["p_bootstrap"]
    _adjust(table, table, opts.alpha)
    return table, fits


def _adjust(table: list[dict], family: list[dict], alpha: float) -> None:
    """Holm-adjusted p-values of ``table``'s rows within ``family`` (which contains them)."""
    adjusted = holm(np.array([c["p_value"] for c in family]))
    by_id = {id(c): float(p) for c, p in zip(family, adjusted, strict=True)}
    best_stat = max(c["statistic"] for c in table)
    for c in table:
        c["p_holm"] = by_id[id(c)]
        c["delta_aic"] = best_stat - c["statistic"]
        c["significant"] = bool(c["p_holm"] < alpha and c.get("supported", True))


def _pairs(ctx: _Context, current: Fit, remaining: Sequence[str], singles: list[dict],
           single_fits: dict[str, Fit]) -> tuple[list[dict], dict[str, Fit]]:
    """Every pair of the remaining effects, both strengths free (module docstring)."""
    table, fits = [], {}
    alpha = ctx.options.alpha
    for a, b in itertools.combinations(remaining, 2):
        # starts: the current model and each member's own fit with the other at 0, so the
        # pair fits at least as well as either alone (the tests given the other are >= 0)
        starts = [{**current.values, a: 0.0, b: 0.0},
                  {**single_fits[a].values, b: 0.0}, {**single_fits[b].values, a: 0.0}]
        fit = _solve(_Problem(ctx.model, ctx.data, current.effects + (a, b)), starts)
        name = _label((a, b))
        fits[name] = fit
        statistic = 2.0 * max(current.nll - fit.nll, 0.0)
        # each member must add to the other alone: the data support both
        given = {a: 2.0 * max(single_fits[b].nll - fit.nll, 0.0),
                 b: 2.0 * max(single_fits[a].nll - fit.nll, 0.0)}
        p_given = {k: chibar_p_value(v) for k, v in given.items()}
        table.append({
            "name": name, "effects": [a, b], "statistic": statistic,
            "p_value": chibar_p_value(statistic, 2),
            "strengths": {e: fit.strengths[e] for e in (a, b)},
            "strength_intervals": {e: list(fit.intervals[e]) for e in (a, b)},
            "statistic_given_other": given, "p_given_other": p_given,
            "supported": bool(all(p < alpha / 2 for p in p_given.values())),
            "confounding": _confounding_of(fit, (a, b)),
        })
    if table:
        # Holm over singles and pairs together: the family grows by the pairs
        family = [dict(c) for c in singles] + table
        _adjust(table, family, alpha)
    return table, fits


def _loose_on_profile(ctx: _Context, row: dict, fit: Fit) -> bool:
    """Confirm a Wald-confounded row on the profile likelihood (the Gauss-Newton half-width
    is unreliable when the information is near singular): loose when a flagged strength's
    95 % profile interval is at least :data:`LOOSE_HALFWIDTH` of its estimate either side.
    The profile intervals are kept in the row (``profile_intervals``)."""
    row["profile_intervals"] = {}
    loose = False
    for e in row["effects"]:
        if not _is_confounded(row["confounding"][e], ctx.options):
            continue
        lo, hi = profile_interval(ctx.model, ctx.data, fit, e)
        row["profile_intervals"][e] = [lo, hi]
        value = fit.strengths[e]
        half = (hi - lo) / (2 * value) if value > 0 else math.inf
        row["confounding"][e]["profile_relative_halfwidth"] = half
        loose = loose or half >= LOOSE_HALFWIDTH
    return loose


def _choose(ctx: _Context, table: list[dict], fits: Mapping[str, Fit]) -> dict:
    """The outcome of one table: ``accept`` (the row), or a verdict with its detail."""
    ordered = sorted(table, key=lambda c: -c["statistic"])
    passing = [c for c in ordered if c["passes"]]
    if not passing:
        significant = [c for c in ordered if c["significant"]]
        if significant and significant[0]["insufficient"]:
            return {"verdict": "insufficient_data", "row": significant[0]}
        return {"verdict": None}
    best = passing[0]
    rivals = [c for c in ordered if c["name"] != best["name"]
              and c["statistic"] > best["statistic"] - ctx.options.min_delta_aic]
    failing = [c for c in rivals if not c["passes"]]
    if failing:
        # a rival fits the data as well or better but fails the held-out check: the
        # evidence does not single out any effect
        return {"verdict": "unexplained", "row": best,
                "conflict": {"passing": best["name"], "failing_heldout": failing[0]["name"]}}
    if rivals:
        return {"verdict": "ambiguous", "row": best, "rival": rivals[0]}
    if best["confounded"]:
        if _loose_on_profile(ctx, best, fits[best["name"]]):
            return {"verdict": "confounded", "row": best}
        best["confounded"] = False  # a strong trade-off, but the data pin the strength
    return {"verdict": "accept", "row": best}


#: Candidates whose Holm p-value is below this are near enough to a decision for an emulator
#: to refine its grid at their fits (the others are far from any threshold).
REFINE_P = 0.5


def _relevant(table: list[dict], fits: Mapping[str, Fit]) -> list[Fit]:
    return [fits[c["name"]] for c in table if c["p_holm"] < REFINE_P]


@dataclass
class _Decision:
    base: Fit
    base_heldout: dict
    current: Fit
    current_heldout: dict
    accepted: list[str]
    rounds: list[dict]
    fits: list[Fit]
    fold_checks: list[dict]
    outcome: dict | None = None
    outcome_fits: tuple = ()
    unresolved: dict | None = None
    family_size: int = 1


def _decide(cached: CachedModel, data: pd.DataFrame, names: Sequence[str],
            options: ReconcileOptions, folds) -> _Decision:
    base = calibrate(cached, data, (), options)
    fold_checks = uninformed_in_folds(cached, data, folds, base.values)
    n_free = len(cached.calibration_parameters) + 1  # a single candidate's refit
    ctx = _Context(cached, data, options, folds,
                   _informative_groups(data, folds, fold_checks, n_free))
    base_heldout = _heldout(cached, data, (), base.values, folds)
    dec = _Decision(base=base, base_heldout=base_heldout, current=base,
                    current_heldout=base_heldout, accepted=[], rounds=[], fits=[base],
                    fold_checks=fold_checks)
    for round_no in range(options.max_effects):
        remaining = [e for e in names if e not in dec.accepted]
        if not remaining:
            break
        singles, fits = _singles(ctx, dec.current, remaining, round_no)
        _evaluate(ctx, dec.current, dec.current_heldout, singles, fits)
        dec.fits += _relevant(singles, fits)
        record = {"round": round_no + 1, "given": list(dec.accepted),
                  "candidates": sorted(singles, key=lambda c: -c["statistic"])}
        dec.rounds.append(record)
        dec.family_size = len(singles)
        choice = _choose(ctx, singles, fits)
        if (choice["verdict"] != "accept" and not dec.accepted and options.pairs
                and len(remaining) >= 2 and options.max_effects >= 2):
            # no single effect can be named (none passes, or two explain the data alike, or
            # the leader's rival fails the held-out check): perhaps both are there
            pairs, pair_fits = _pairs(ctx, dec.current, remaining, singles, fits)
            _evaluate(ctx, dec.current, dec.current_heldout, pairs, pair_fits)
            dec.fits += _relevant(pairs, pair_fits)
            record["pairs"] = sorted(pairs, key=lambda c: -c["statistic"])
            dec.family_size = len(singles) + len(pairs)
            fits = {**fits, **pair_fits}
            pair_choice = _choose(ctx, pairs, fits)
            if choice["verdict"] is None or pair_choice["verdict"] == "accept":
                choice = pair_choice
        verdict = choice["verdict"]
        if verdict is None:
            break
        row = choice["row"]
        if verdict != "accept":
            if dec.accepted:  # a first effect is established; the rest is reported only
                dec.unresolved = {"verdict": verdict, "candidate": row["name"],
                                  **({"rival": choice["rival"]["name"]}
                                     if "rival" in choice else {}),
                                  **({"conflict": choice["conflict"]}
                                     if "conflict" in choice else {})}
            else:
                dec.outcome = choice
                dec.outcome_fits = (fits[row["name"]],
                                    fits[choice["rival"]["name"]] if "rival" in choice
                                    else None)
            break
        dec.accepted += row["effects"]
        dec.current = fits[row["name"]]
        dec.current_heldout = {k: row[k] for k in (
            "heldout_rmse_hz", "heldout_chi2_per_n", "heldout_deviance_per_n",
            "heldout_excess_deviance_per_n")}
        dec.current_heldout["group_deviance"] = _heldout(
            cached, data, dec.current.effects, dec.current.values, folds)["group_deviance"] \
            if round_no + 1 < options.max_effects else {}
        if len(dec.accepted) >= options.max_effects:
            break
    return dec


# --------------------------------------------------------------------------------------------
# the report around a decision


def _separating(cached: CachedModel, data: pd.DataFrame, fit_a: Fit, fit_b: Fit,
                labels: tuple[str, str], alpha: float,
                target_statistic: float | None = None) -> dict:
    from studies.reconcile.discrimination import separating_measurement

    return separating_measurement(cached, data, fit_a, fit_b, labels, alpha=alpha,
                                  target_statistic=target_statistic)


def _fit_label(fit: Fit) -> str:
    active = {e: s for e, s in fit.strengths.items() if s > 0}
    return ", ".join(f"{e} {s:.3g}" for e, s in active.items()) or "base model"


#: Undetectable candidates that get the measurement that would expose them (each costs a
#: search over candidate measurements: direct FE runs for an emulator's new conditions).
MAX_EXPOSED = 2

#: Share of its bound at which a candidate's profile is probed for flatness (undetectable).
PROBE_SHARE = 0.5


def _probe(cached: CachedModel, data: pd.DataFrame, base: Fit, name: str
           ) -> tuple[Fit, float, float]:
    """The candidate at :data:`PROBE_SHARE` of its bound: the calibration refitted there (a
    point of the profile), the deviance over the base fit with the calibration kept
    (``fixed``) and refitted (``profile``), as absolute values."""
    s = PROBE_SHARE * cached.effects[name].max_strength
    problem = _Problem(cached, data, (name,))
    nll_kept = problem.terms_at(problem.to_x({**base.values, name: s})).nll()
    ridge = _fixed_fit(cached, data, base, {name: s})
    # absolute changes: an effect that improves the fit there is seen too
    return ridge, 2.0 * abs(nll_kept - base.nll), 2.0 * abs(ridge.nll - base.nll)


def _most_moved(cached: CachedModel, base: Fit, ridge: Fit) -> str:
    """The calibration parameter that moved most (share of its range) to absorb an effect."""
    def share(p: str) -> float:
        low, high, _ = cached.calibration_parameters[p]
        return abs(ridge.params[p] - base.params[p]) / (high - low)

    return max(base.params, key=share)


def _undetectable(cached: CachedModel, data: pd.DataFrame, dec: _Decision,
                  options: ReconcileOptions) -> list[dict]:
    """Round-one candidates the campaign cannot tell from the calibration, whatever the
    verdict: what this campaign could not have detected. Each is probed at
    :data:`PROBE_SHARE` of its bound, with the calibration kept and refitted: *no
    observation responds* when even the kept calibration's deviance stays below the test's
    critical value; a **flat profile** when the kept deviance reaches it but refitting the
    calibration takes it back below (the calibration parameter that moved most is named:
    the water film absorbed by the wet friction; the trade-off is not local, so the
    correlation at a fit near zero strength can miss it); else *confounded* when its
    strength's correlation with the calibration (Gauss-Newton, at its fit) is near 1 and
    leaves it loose. Sorted by how visible the effect would be with the calibration kept
    (the most hidden first); each entry carries its probe."""
    if not dec.rounds:
        return []
    critical = float(stats.chi2.isf(2 * options.alpha, 1))
    out = []
    for c in dec.rounds[0]["candidates"]:
        if c["passes"]:
            continue
        conf = c["confounding"][c["name"]]
        ridge, kept, profile = _probe(cached, data, dec.base, c["name"])
        probe = {"probe_strength": ridge.strengths[c["name"]], "fixed_deviance": kept,
                 "profile_deviance": profile, "critical_deviance": critical}
        if kept < critical:
            out.append({"effect": c["name"], "test": "probe",
                        "reason": ("no observation of this campaign responds to it (at strength "
                                   f"{ridge.strengths[c['name']]:.3g} the deviance is {kept:.3g} "
                                   "with the calibration kept)"), **probe})
        elif profile < critical:
            moved = _most_moved(cached, dec.base, ridge)
            out.append({"effect": c["name"], "confounded_with": moved, "test": "profile",
                        "correlation": conf.get("correlation"), "r2": conf.get("r2"),
                        "reason": (f"refitting {moved} absorbs it (a flat profile: at strength "
                                   f"{ridge.strengths[c['name']]:.3g} the deviance is "
                                   f"{kept:.3g} with the calibration kept, {profile:.3g} "
                                   "refitted)"), **probe, "_ridge": ridge})
        elif _is_confounded(conf, options):
            out.append({"effect": c["name"], "confounded_with": conf["with"],
                        "test": "information", "correlation": conf["correlation"],
                        "r2": conf["r2"],
                        "reason": f"its strength trades off against {conf['with']}",
                        **probe, "_ridge": ridge})
    out.sort(key=lambda u: -u["fixed_deviance"])
    return out


def _confirm(cached: CachedModel, data: pd.DataFrame, dec: _Decision, base_terms: Terms,
             heldout: dict, options: ReconcileOptions) -> dict | None:
    """The final fit by the exact model (``direct_predict``): its gap, its statistic against
    the base fit, and the emulator's error there."""
    direct = getattr(cached.model, "direct_predict", None)
    if direct is None or not dec.accepted or not options.confirm:
        return None
    fit = dec.current
    scale = float(getattr(cached, "instability_scale_per_s", 1.0))
    exact = direct(data, fit.params, fit.strengths)
    t = terms(data, exact, scale)
    emulated = cached.predict(data, fit.params, fit.strengths)
    statistic = 2.0 * max(base_terms.nll() - t.nll(), 0.0)
    p = min(1.0, chibar_p_value(statistic, min(len(dec.accepted), 2)) * dec.family_size)
    operating = (data["kind"] != "modal_test").to_numpy()
    freq_err = []
    for fe, em in zip(exact["mode_frequencies_hz"][operating],
                      emulated["mode_frequencies_hz"][operating], strict=True):
        em = np.asarray(em, float)
        freq_err += [float(np.min(np.abs(em - f))) for f in fe if em.size]
    index_err = np.abs(exact["instability_index"].to_numpy(float)
                       - emulated["instability_index"].to_numpy(float))[operating]
    return {
        "statistic_vs_base": statistic, "p_adjusted": p,
        "confirmed": bool(p < options.alpha),
        "gap_after": _gap(t, data, heldout),
        "nll_direct": t.nll(),
        "emulator_error_at_fit": {
            "max_frequency_hz": max(freq_err, default=math.nan),
            "max_instability_per_s": float(np.nanmax(index_err)) if index_err.size else math.nan,
        },
        "n_conditions": int(data.loc[operating].drop_duplicates(
            ["design", "glass", "speed_rad_s", "arm_force_n"]).shape[0]),
        "terms": t,
    }


def _calibration_rows(data: pd.DataFrame, before: Terms, after: Terms) -> list[dict]:
    counted = _counted(data)
    out = []
    for i in np.flatnonzero(~counted):
        r = data.iloc[i]
        out.append({"row": int(i), "kind": r["kind"], "campaign": r.get("campaign"),
                    "glass": r.get("glass") or None, "speed_rad_s": _fnum(r["speed_rad_s"]),
                    "component": r.get("component") or None, "mode": _fnum(r["mode"]),
                    "value_hz": _fnum(r["value_hz"]),
                    "paired_before_hz": _fnum(before.paired_hz[i]),
                    "paired_after_hz": _fnum(after.paired_hz[i]),
                    "calibration_target": r["calibration_target"],
                    "note": "a calibration target of the model: not counted as agreement"})
    return out


def reconcile(
    measurements: pd.DataFrame,
    model: ForwardModel,
    effects: Sequence[str] | None = None,
    options: ReconcileOptions | None = None,
) -> dict:
    """Run the whole workflow (module docstring); return a JSON-ready report dict.

    ``measurements`` in the schema of :mod:`studies.reconcile.measurements`; ``effects`` the
    candidate names (default: all of ``model.effects``). Keys of the result: ``verdict``
    (one of :data:`VERDICTS`), ``effect``, ``effects``, ``strength`` (value and interval),
    ``confounded``, ``insufficient``, ``ambiguous_between``, ``separating_measurement``,
    ``undetectable``, ``candidates`` (first round), ``pairs``, ``rounds``, ``localisation``
    (before and after), ``gap_before``, ``gap_after``, ``confirmation``, ``params_before``,
    ``params_after``, ``residuals`` (:func:`observation_residuals`: each observation before
    and after), ``calibration_targets``, ``ignored_rows``, ``refinement``, ``timings_s``,
    ``options``. "After" is the final model as ``gap_after`` has it: the direct FE runs of
    the confirmation when there are any, else the forward model (the emulator).
    """
    start_time = time.perf_counter()
    options = options or ReconcileOptions()
    cached = model if isinstance(model, CachedModel) else CachedModel(model)
    names = list(cached.effects) if effects is None else list(effects)
    for e in names:
        if e not in cached.effects:
            raise InvalidParameter(
                f"effects: {e!r} unknown; accepted: {', '.join(cached.effects) or 'none'}"
            )
    data, ignored = _prepare(cached, measurements)
    n_terms = _n_terms(data)
    if n_terms < 3:
        raise InvalidParameter(
            f"measurements: expected at least 3 usable observation terms, got {n_terms}"
        )
    folds = _folds(data, options.n_folds)
    build = getattr(cached.model, "build", None)
    if callable(build):  # an emulator: every grid the candidates need, in one parallel build
        build(data, names)
    refine = getattr(cached.model, "refine", None)
    refinement = []
    for pass_no in range(options.max_refine_passes + 1):
        dec = _decide(cached, data, names, options, folds)
        if refine is None or pass_no == options.max_refine_passes:
            break
        n_new = int(refine(data, dec.fits))
        refinement.append({"pass": pass_no + 1, "n_fe_runs": n_new})
        if n_new == 0:
            break
        cached.clear()

    problem = _Problem(cached, data, ())
    base_terms = problem.terms_at(problem.to_x(dec.base.values))
    gap_before = _gap(base_terms, data, dec.base_heldout)
    localisation_before = localise(data, base_terms.freq_std, options.alpha_gof)
    current = dec.current
    final_problem = _Problem(cached, data, current.effects)
    final_terms = final_problem.terms_at(final_problem.to_x(current.values))
    gap_after = _gap(final_terms, data, dec.current_heldout)
    localisation_after = localise(data, final_terms.freq_std, options.alpha_gof)
    gap_before["gof_p_value"] = _gof_p(base_terms, dec.base.n_free)
    gap_after["gof_p_value"] = _gof_p(final_terms, current.n_free)

    outcome = dec.outcome or {"verdict": None}
    verdict = outcome["verdict"]
    accepted = dec.accepted
    detail: dict = {"confounded": None, "insufficient": None, "ambiguous_between": None,
                    "separating_measurement": None, "conflict": outcome.get("conflict")}
    if verdict == "ambiguous":
        fa, fb = dec.outcome_fits
        detail["ambiguous_between"] = [outcome["row"]["name"], outcome["rival"]["name"]]
        detail["separating_measurement"] = _separating(
            cached, data, fa, fb, tuple(detail["ambiguous_between"]), options.alpha)
    elif verdict == "confounded":
        row, (fit, _) = outcome["row"], dec.outcome_fits
        worst = max(row["profile_intervals"], key=lambda e: row["confounding"][e][
            "profile_relative_halfwidth"])
        conf = row["confounding"][worst]
        lo, hi = row["profile_intervals"][worst]
        detail["confounded"] = {"effect": row["name"], "strength": fit.strengths[worst],
                                "interval": [lo, hi], "with": conf["with"],
                                "correlation": conf["correlation"], "r2": conf["r2"]}
        ends = [_fixed_fit(cached, data, fit, {worst: s}) for s in (lo, hi)]
        # the runs must make the strength identifiable, not only tell the ends apart: the
        # data put the profile's ends about 15.4 (2 x 1.96)^2 apart; a half-width of h
        # times the estimate shrinks to LOOSE_HALFWIDTH with (h / LOOSE_HALFWIDTH)^2 times
        # the information, so the added runs must bring that much more
        h = (hi - lo) / (2 * fit.strengths[worst]) if fit.strengths[worst] > 0 else 4.0
        target = ((h / LOOSE_HALFWIDTH) ** 2 - 1.0) * (2 * 1.96) ** 2
        detail["separating_measurement"] = _separating(
            cached, data, ends[0], ends[1], (f"{worst} {lo:.3g}", f"{worst} {hi:.3g}"),
            options.alpha, target_statistic=target)
    elif verdict == "insufficient_data":
        row, (fit, _) = outcome["row"], dec.outcome_fits
        detail["insufficient"] = {
            "effect": row["name"], "groups_improved": row.get("groups_improved"),
            "n_informative_groups": row.get("n_informative_groups"),
            "reason": (f"the evidence rests on fewer than {options.min_groups} independent "
                       "condition groups")}
        detail["separating_measurement"] = _separating(
            cached, data, fit, current, (_fit_label(fit), _fit_label(current)),
            options.alpha)
    structure_left = any(t["significant"] for t in localisation_after)
    if verdict is None:
        p_left = gap_after["gof_p_value"] if accepted else gap_before["gof_p_value"]
        gap_left = p_left < options.alpha_gof or structure_left
        verdict = "unexplained" if gap_left else ("named" if accepted else "none")

    confirmation = None
    gap_after_emulator = None
    after_terms = final_terms  # the model gap_after describes
    if accepted:
        confirmation = _confirm(cached, data, dec, base_terms, dec.current_heldout, options)
        if confirmation is not None:
            t_direct = after_terms = confirmation.pop("terms")
            gap_after_emulator = gap_after
            gap_after = confirmation.pop("gap_after")
            gap_after["gof_p_value"] = _gof_p(t_direct, current.n_free)
            gap_after["source"] = "direct"
            if verdict == "named" and not confirmation["confirmed"]:
                verdict = "unexplained"
                detail["conflict"] = {"not_confirmed_by_direct_model": _label(accepted)}

    undetectable = _undetectable(cached, data, dec, options)
    if verdict in ("none", "unexplained") and not accepted:
        # the measurement that would expose the (at most two) most hidden of them
        for u in [u for u in undetectable if "confounded_with" in u][:MAX_EXPOSED]:
            ridge = u["_ridge"]
            u["separating_measurement"] = _separating(
                cached, data, ridge, dec.base, (_fit_label(ridge), "base model"),
                options.alpha)
    for u in undetectable:
        u.pop("_ridge", None)

    named = verdict == "named"
    strength = None
    if named:
        strength = {name: {"value": current.strengths[name],
                           "interval": list(profile_interval(cached, data, current, name)),
                           "interval_method": "profile likelihood, 95 %",
                           "unit": cached.effects[name].unit} for name in accepted}
    stats_model = cached.stats()
    total = time.perf_counter() - start_time
    round_one = dec.rounds[0] if dec.rounds else {}
    return {
        "verdict": verdict,
        "effect": accepted[0] if named else None,
        "effects": list(accepted) if named else [],
        "partial_effects": list(accepted) if verdict == "unexplained" else [],
        "strength": strength,
        **detail,
        "undetectable": undetectable,
        "unresolved_further": dec.unresolved,
        "candidates": round_one.get("candidates", []),
        "pairs": round_one.get("pairs", []),
        "rounds": dec.rounds,
        "gap_before": gap_before,
        "gap_after": gap_after,
        "gap_after_emulator": gap_after_emulator,
        "confirmation": confirmation,
        "params_before": {"values": dec.base.params, "intervals": {
            k: list(dec.base.intervals[k]) for k in dec.base.params}},
        "params_after": {"values": current.params, "intervals": {
            k: list(current.intervals[k]) for k in current.params}},
        "localisation_before": localisation_before,
        "localisation_after": localisation_after,
        "residuals": observation_residuals(data, base_terms, after_terms),
        "calibration_targets": _calibration_rows(data, base_terms, after_terms),
        "model": getattr(cached, "name", "model"),
        "n_observations": int(len(data)),
        "ignored_rows": ignored,
        "heldout_folds_uninformed": dec.fold_checks,
        "refinement": refinement,
        "untrusted_nodes": _untrusted_nodes(cached),
        "timings_s": _timings(cached, total, stats_model),
        "options": {k: getattr(options, k) for k in options.__dataclass_fields__},
    }
