"""Which measurement would tell two fitted models apart: the expected discrimination.

Why: an ``ambiguous``, ``confounded`` or ``insufficient_data`` verdict is only useful with the
next measurement to make, and that choice should follow from the two hypotheses, not from a
rule of thumb. For every candidate measurement (an operating condition, or a component modal
test) the expected likelihood-ratio statistic that one more run there adds between the two
fitted models is computed, and the largest wins.

For one run at a condition, hypothesis ``a`` expects chatter with probability
``P_a = Phi(g_a / s_a)`` (growth rate ``g``, probit scale ``s`` widened by the model's own
error), a peak at its least stable mode's frequency ``f_a``, else a quiet run; a modal test
at its component frequency. The run's Kullback-Leibler divergence is that expected
observation scored by the workflow's own likelihood under both hypotheses
(:func:`studies.reconcile._likelihood.terms`: pairing, robust frequency term, probit terms)::

    KL(a || b) = P_a [L_b(peak f_a) - L_a(peak f_a)] + (1 - P_a) [L_b(quiet) - L_a(quiet)]

with ``L`` the negative log-likelihood of the row (at the expected value, not averaged over
the noise: exact for a Gaussian frequency term). The expected statistic ``2 log LR`` of one
run, averaged over which of the two is true, is the J-divergence
``KL(a || b) + KL(b || a)``. ``runs_for_decision`` is how many such runs would bring the
expected statistic to the critical value of the one-sided test at ``alpha`` (or to a larger
target: to pin down a confounded strength, see :mod:`studies.reconcile.workflow`).

Candidates: for a cheap model the factorial of the measured designs, both glasses, the
measured speeds and arm forces plus half the lowest and 1.5 times the highest, and every
component mode the model knows; for an expensive one (``expensive_conditions``: an emulator)
the measured conditions, each varied one factor at a time (the other glass; speed half the
lowest and 1.5 times the highest; arm force 0.6 times the lowest and 1.5 times the highest
at the middle speed), the new ones predicted by the model's ``direct_predict`` (exact FE,
two runs per new condition, at hypotheses rounded to 3 significant digits so that repeated
plans share the FE cache).
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Mapping

import numpy as np
import pandas as pd
from scipy import stats
from scipy.special import ndtr

from studies.reconcile._likelihood import terms
from studies.reconcile.measurements import default_sigma_hz

__all__ = ["expected_discrimination", "measurement_candidates", "modal_candidates",
           "separating_measurement"]

_CONDITION_COLUMNS = ("design", "neck_width_mm", "neck_height_mm", "shoulder_edge_mm", "glass",
                      "speed_rad_s", "arm_force_n")
#: FE operating range of the speed (rad/s) and arm force (N) (``fem.operating``)
_SPEED_RANGE = (0.1, 10.0)
_FORCE_RANGE = (0.5, 60.0)
_P_CLIP = 1e-9


def _row_deviance(kind: str, value: np.ndarray, sigma: np.ndarray, pred: pd.DataFrame,
                  scale_per_s: float) -> np.ndarray:
    """The likelihood's deviance (frequency plus stability term) of one observation per
    row of ``pred``: a ``kind`` row at ``value`` Hz (``no_chatter``: no value)."""
    obs = pd.DataFrame({"kind": [kind] * len(pred), "value_hz": value, "sigma_hz": sigma})
    t = terms(obs, pred.reset_index(drop=True), scale_per_s)
    return t.row_deviance()


def expected_discrimination(pred_a: pd.DataFrame, pred_b: pd.DataFrame, kind: np.ndarray,
                            sigma_hz: np.ndarray, scale_per_s: float) -> np.ndarray:
    """Expected likelihood-ratio statistic of one run per row (module docstring).

    ``pred_a``, ``pred_b``: the two models' predictions of the same rows (protocol columns);
    ``kind``: ``modal_test`` or an operating kind per row; ``sigma_hz``: the measurement's
    1-sigma per row. The divergence is the workflow's own likelihood
    (:func:`studies.reconcile._likelihood.terms`: the robust frequency term, the pairing, the
    probit terms) evaluated at the observation each hypothesis expects (its least stable
    mode's peak, or a quiet run, or its modal frequency), so a mode the other hypothesis
    also has, or one far-off peak, is not counted as more than the likelihood would.
    """
    pred_a = pred_a.reset_index(drop=True)
    pred_b = pred_b.reset_index(drop=True)
    sigma = np.asarray(sigma_hz, float)
    modal = np.asarray(kind) == "modal_test"

    def peak_of(p):
        least = p["least_stable_frequency_hz"] if "least_stable_frequency_hz" in p.columns \
            else p["dominant_frequency_hz"]
        return np.where(modal, p["frequency_hz"].to_numpy(float), least.to_numpy(float))

    def chatter_probability(p):
        g = p["instability_index"].to_numpy(float)
        err = (np.nan_to_num(p["instability_error_per_s"].to_numpy(float))
               if "instability_error_per_s" in p.columns else 0.0)
        return np.where(np.isfinite(g), ndtr(np.nan_to_num(g) / np.hypot(scale_per_s, err)),
                        np.nan)

    def kl(pa, pb):
        """KL(a || b): a's expected observation scored under both."""
        f = peak_of(pa)
        total = np.zeros(len(pa))
        for obs_kind, rows in (("modal_test", modal), ("chatter_peak", ~modal)):
            if not rows.any():
                continue
            d = _row_deviance(obs_kind, f, sigma, pb, scale_per_s) \
                - _row_deviance(obs_kind, f, sigma, pa, scale_per_s)
            total = np.where(rows, 0.5 * d, total)
        p = chatter_probability(pa)
        quiet = 0.5 * (_row_deviance("no_chatter", np.full(len(pa), np.nan), sigma, pb,
                                     scale_per_s)
                       - _row_deviance("no_chatter", np.full(len(pa), np.nan), sigma, pa,
                                       scale_per_s))
        operating = np.nan_to_num(p) * total + (1 - np.nan_to_num(p)) * quiet
        out = np.where(modal, total, operating)
        usable = np.isfinite(f) | (~modal & np.isfinite(p))
        return np.where(usable & np.isfinite(out), np.maximum(out, 0.0), 0.0)

    return kl(pred_a, pred_b) + kl(pred_b, pred_a)


def _levels(values) -> list:
    return sorted({v for v in values if isinstance(v, str) or pd.notna(v)})


def measurement_candidates(data: pd.DataFrame, expensive: bool,
                           modal: pd.DataFrame | None = None) -> pd.DataFrame:
    """Candidate measurements (module docstring): operating rows (``kind = operating``,
    ``measured`` true for conditions already in ``data``) and modal-test rows."""
    operating = data[data["kind"] != "modal_test"]
    geometry = operating.groupby("design")[["neck_width_mm", "neck_height_mm",
                                            "shoulder_edge_mm"]].first()
    measured = operating[list(_CONDITION_COLUMNS)].drop_duplicates().reset_index(drop=True)
    speeds = _levels(operating["speed_rad_s"])
    forces = _levels(operating["arm_force_n"])
    low_v = [float(np.clip(0.5 * min(speeds), *_SPEED_RANGE))] if speeds else []
    high_v = [float(np.clip(1.5 * max(speeds), *_SPEED_RANGE))] if speeds else []
    new_f = ([float(np.clip(0.6 * min(forces), *_FORCE_RANGE)),
              float(np.clip(1.5 * max(forces), *_FORCE_RANGE))] if forces else [6.0, 15.0])
    rows = []
    if not expensive:
        designs = _levels(operating["design"]) or [""]
        for design, glass, v, f in itertools.product(
                designs, ["dry", "wet"], sorted(set(speeds + low_v + high_v)),
                sorted(set(forces + new_f)) if forces else [np.nan]):
            rows.append({"design": design, "glass": glass, "speed_rad_s": v, "arm_force_n": f})
    else:
        rows = measured.to_dict("records")
        for r in measured.to_dict("records"):
            rows.append({**r, "glass": "dry" if r["glass"] == "wet" else "wet"})
            for v in low_v + high_v:
                rows.append({**r, "speed_rad_s": v})
        if speeds:
            middle = speeds[len(speeds) // 2]
            for r in measured[measured["speed_rad_s"] == middle].to_dict("records"):
                for f in new_f:
                    rows.append({**r, "arm_force_n": f})
    grid = pd.DataFrame(rows)
    for col in ("neck_width_mm", "neck_height_mm", "shoulder_edge_mm"):
        if col not in grid.columns or grid[col].isna().any():
            mapped = grid["design"].map(geometry[col]) if len(geometry) else np.nan
            grid[col] = grid[col].fillna(mapped) if col in grid.columns else mapped
            grid[col] = grid[col].fillna({"neck_width_mm": 1.0, "neck_height_mm": 1.0,
                                          "shoulder_edge_mm": 0.0}[col])
    grid = grid.drop_duplicates(subset=list(_CONDITION_COLUMNS)).reset_index(drop=True)
    grid["measured"] = _row_keys(grid).isin(set(_row_keys(measured)))
    grid["friction_coefficient"] = np.nan
    grid["kind"] = "operating"
    if modal is not None and len(modal):
        m = modal.copy()
        m["kind"] = "modal_test"
        m["measured"] = True
        grid = pd.concat([grid, m], ignore_index=True)
    return grid


def modal_candidates(data: pd.DataFrame, known=()) -> pd.DataFrame:
    """Candidate modal tests: the measured ones and every ``(component, mode)`` the model
    knows (``modal_test_candidates``), on the measured designs' geometry."""
    cols = ["design", "neck_width_mm", "neck_height_mm", "shoulder_edge_mm"]
    designs = data[cols].drop_duplicates("design") if len(data) else pd.DataFrame(
        [{"design": "baseline", "neck_width_mm": 1.0, "neck_height_mm": 1.0,
          "shoulder_edge_mm": 0.0}])
    modal = data[data["kind"] == "modal_test"]
    pairs = {(str(c), int(m)) for c, m in zip(modal["component"], modal["mode"], strict=True)}
    pairs |= {(str(c), int(m)) for c, m in known}
    rows = [{**d, "component": c, "mode": m} for d in designs.to_dict("records")
            for c, m in sorted(pairs)]
    return pd.DataFrame(rows, columns=cols + ["component", "mode"])


def _row_keys(frame: pd.DataFrame) -> pd.Series:
    """One text key per row of the condition columns (numbers to 9 significant digits)."""
    def text(v) -> str:
        if isinstance(v, str):
            return v
        return "nan" if pd.isna(v) else f"{float(v):.9g}"

    return frame[list(_CONDITION_COLUMNS)].apply(
        lambda r: "|".join(text(v) for v in r), axis=1)


def _round(values: Mapping[str, float]) -> dict[str, float]:
    return {k: float(f"{v:.3g}") for k, v in values.items()}


def separating_measurement(model, data: pd.DataFrame, fit_a, fit_b, labels: tuple[str, str],
                           alpha: float = 0.01, modal: pd.DataFrame | None = None,
                           target_statistic: float | None = None) -> dict:
    """The candidate measurement with the largest expected discrimination between two fits.

    ``model`` is the workflow's :class:`~studies.reconcile.model.CachedModel`; ``fit_a``,
    ``fit_b`` have ``params`` and ``strengths``; ``labels`` name them in the result;
    ``modal``: candidate modal-test rows (component, mode, geometry), default
    :func:`modal_candidates`. ``target_statistic``: the expected statistic between the two
    that the added runs should reach (default: the critical value of the one-sided test at
    ``alpha``). Returns ``conditions`` (of the best), ``kind``, ``new_condition``,
    ``expected_discrimination`` (expected statistic per run), ``runs_for_decision``,
    ``prediction`` (frequency Hz and instability index 1/s under each label), ``ranking``
    (the best five) and ``n_candidates``.
    """
    inner = getattr(model, "model", model)
    expensive = bool(getattr(inner, "expensive_conditions", False))
    if modal is None:
        modal = modal_candidates(data, getattr(inner, "modal_test_candidates", ()))
    grid = measurement_candidates(data, expensive, modal)
    direct = getattr(inner, "direct_predict", None)
    if expensive and direct is None:  # new conditions cannot be predicted cheaply: skip them
        grid = grid[grid["measured"]].reset_index(drop=True)
    new = (~grid["measured"]).to_numpy(dtype=bool)
    pa, pb = (model.predict(grid.loc[~new], f.params, f.strengths) for f in (fit_a, fit_b))
    if new.any():
        predict = direct if expensive else model.predict
        rnd = _round if expensive else dict
        qa, qb = (predict(grid.loc[new], rnd(f.params), rnd(f.strengths))
                  for f in (fit_a, fit_b))
        pa = pd.concat([pa, qa]).loc[grid.index]
        pb = pd.concat([pb, qb]).loc[grid.index]
    kind = grid["kind"].to_numpy()
    freq = np.where(kind == "modal_test", pa["frequency_hz"].to_numpy(float),
                    pa.get("least_stable_frequency_hz", pa["dominant_frequency_hz"])
                    .to_numpy(float))
    sigma = _sigma(data, kind, freq)
    scale = float(getattr(model, "instability_scale_per_s", 1.0))
    score = expected_discrimination(pa.reset_index(drop=True), pb.reset_index(drop=True), kind,
                                    sigma, scale)
    critical = float(stats.chi2.isf(2 * alpha, 1))
    target = critical if target_statistic is None else max(critical, float(target_statistic))
    order = np.argsort(-score, kind="stable")

    def entry(i: int) -> dict:
        row = grid.iloc[i]
        cond = {k: _plain(row[k]) for k in (list(_CONDITION_COLUMNS) + ["component", "mode"])
                if k in row.index and (isinstance(row[k], str) and row[k] or
                                       not isinstance(row[k], str) and pd.notna(row[k]))}
        if kind[i] == "modal_test":
            cond = {k: v for k, v in cond.items() if k not in ("glass", "speed_rad_s",
                                                                "arm_force_n")}
        else:
            cond.pop("component", None)
            cond.pop("mode", None)
        j = float(score[i])

        def at(p):
            r = p.iloc[i]
            f = r["frequency_hz"] if kind[i] == "modal_test" else r.get(
                "least_stable_frequency_hz", r["dominant_frequency_hz"])
            return {"frequency_hz": _plain(f), "instability_per_s": _plain(
                r["instability_index"])}

        return {"conditions": cond, "kind": str(kind[i]), "new_condition": bool(new[i]),
                "expected_discrimination": j,
                "runs_for_decision": (int(math.ceil(target / j)) if j > 0 else None),
                "prediction": {labels[0]: at(pa), labels[1]: at(pb)}}

    best = entry(int(order[0])) if len(order) else {}
    return {**best, "critical_statistic": critical, "target_statistic": target,
            "n_candidates": int(len(grid)),
            "ranking": [entry(int(i)) for i in order[:5]], "between": list(labels)}


def _sigma(data: pd.DataFrame, kind: np.ndarray, freq_hz: np.ndarray) -> np.ndarray:
    """The 1-sigma a new measurement would have: the median of the measured ones of its kind,
    else the documented default."""
    out = np.empty(len(kind))
    for i, (k, f) in enumerate(zip(kind, freq_hz, strict=True)):
        obs = "modal_test" if k == "modal_test" else "chatter_peak"
        s = data.loc[data["kind"] == obs, "sigma_hz"].to_numpy(float)
        s = s[np.isfinite(s)]
        out[i] = float(np.median(s)) if s.size else default_sigma_hz(
            obs, f if math.isfinite(f) else 10.0)
    return out


def _plain(v):
    if hasattr(v, "item"):
        v = v.item()
    if isinstance(v, float) and not math.isfinite(v):
        return None
    return v
