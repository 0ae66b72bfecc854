"""The surrogate page: how well the GP predicts runs it has not seen, before anyone trusts a
Sobol' index or a proposed design computed on it.

Input: a plain dict as ``surrogate.validation.ValidationReport.to_dict()`` writes it
(``validation.json``): the figures ``q2_holdout``, ``q2_cv``, ``q2_loo``, ``coverage_95``...,
``passed``, ``reasons``, ``gates``, ``confusion_matrix``, ``hyperparameters``, ``notes`` and
``loo_residuals`` with ``per_point`` lists ``y``, ``mean``, ``std``, ``standardized``.

Figures: leave-one-out prediction against the FE value with 95 % intervals; the standardised
residuals against the N(0, 1) density they should follow; and, given the fitted model (any
object whose ``predict(DataFrame)`` returns ``<target>_mean`` and ``p_unstable`` columns,
as :class:`surrogate.study.StudySurrogate` does) and the space, two-parameter slices of the
predicted mean and of P(unstable) (e.g. neck width x neck height, the other parameters at the
middle of their range), with the training points on top.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from chatter import StudyError
from dashboards._load import find_reports, read_json
from dashboards._page import Page, require_plotly

__all__ = ["build_surrogate_page", "surrogate_page"]

_FIGURES = ("n_train", "n_holdout", "n_folds", "q2_holdout", "q2_cv", "q2_loo", "coverage_95",
            "coverage_95_holdout", "coverage_95_loo", "rmse_cv", "classification_accuracy",
            "classification_accuracy_holdout")


def _num(v: Any) -> float:
    try:
        return float(v)
    except (TypeError, ValueError):
        return math.nan


def surrogate_page(validation: Mapping[str, Any], *, model: Any = None, space: Any = None,
                   training: Any = None, slice_parameters: tuple[str, str] | None = None,
                   n_grid: int = 41, title: str = "Surrogate validation") -> Page:
    """The page of one validation report (dict); with ``model`` and ``space`` (a
    :class:`doe.ParameterSpace`) also the slices, ``training`` (a table) drawn on them."""
    require_plotly()
    if not isinstance(validation, Mapping) or "q2_holdout" not in validation:
        raise StudyError("surrogate validation: expected a dict with 'q2_holdout' "
                         "(ValidationReport.to_dict(), validation.json)")
    v = validation
    passed = v.get("passed")
    page = Page(title=title, kind="surrogate",
                subtitle=f"gates {'passed' if passed else 'failed'} · n_train {v.get('n_train')}")
    s = page.section("Validation figures", "figures")
    for reason in v.get("reasons") or []:
        s.note(f"gate failed: {reason}")
    for note in v.get("notes") or []:
        s.note(note)
    s.table([{"figure": k, "value": v.get(k)} for k in _FIGURES if k in v],
            ["figure", "value"], caption="validation")
    if v.get("gates"):
        s.table([{"gate": k, "value": g} for k, g in v["gates"].items()], ["gate", "value"],
                caption="gates")
    if isinstance(v.get("confusion_matrix"), Mapping):
        s.table([v["confusion_matrix"]], caption="stable/unstable confusion (cross-validated)")
    per = (v.get("loo_residuals") or {}).get("per_point") or {}
    y = [_num(x) for x in per.get("y") or []]
    mean = [_num(x) for x in per.get("mean") or []]
    std = [_num(x) for x in per.get("std") or []]
    z = [_num(x) for x in per.get("standardized") or []]
    if not y or len(mean) != len(y):
        page.absent("Predicted against FE", "The report has no per-point leave-one-out "
                                            "predictions.", "predicted")
    else:
        import plotly.graph_objects as go

        p = page.section("Predicted against FE", "predicted")
        fig = go.Figure()
        fig.add_trace(go.Scatter(
            x=y, y=mean, mode="markers", name="leave-one-out",
            error_y={"type": "data", "visible": len(std) == len(y),
                     "array": [1.96 * s_ if not math.isnan(s_) else 0 for s_ in std]},
            marker={"color": "#2b6cb0", "size": 7}))
        fin = [t for t in y + mean if not math.isnan(t)]
        if fin:
            lo, hi = min(fin), max(fin)
            fig.add_trace(go.Scatter(x=[lo, hi], y=[lo, hi], mode="lines", name="y = x",
                                     line={"dash": "dash", "color": "#999"}))
        fig.update_layout(xaxis_title="FE value", yaxis_title="GP prediction (LOO, ±95 %)",
                          height=440)
        p.figure("loo", "leave-one-out prediction against the FE value", fig)
        if z and len(z) == len(y):
            zs = [t for t in z if not math.isnan(t)]
            fig = go.Figure()
            fig.add_trace(go.Histogram(x=zs, histnorm="probability density", name="residuals",
                                       marker={"color": "#2b6cb0"}, opacity=0.75))
            grid = [-4 + 8 * i / 200 for i in range(201)]
            fig.add_trace(go.Scatter(x=grid, y=[math.exp(-g * g / 2) / math.sqrt(2 * math.pi)
                                                for g in grid],
                                     mode="lines", name="N(0, 1)", line={"color": "black"}))
            fig.update_layout(xaxis_title="standardised LOO residual", yaxis_title="density",
                              height=380)
            p.figure("residuals", "standardised residuals against N(0, 1)", fig)
    if model is not None and space is not None:
        _slices(page, v, model, space, training, slice_parameters, n_grid)
    else:
        page.absent("Slices of the surrogate", "No fitted model given (run 'chatter fit' on "
                                               "the study): no slices.", "slices")
    hyper = v.get("hyperparameters")
    if isinstance(hyper, Mapping) and hyper:
        page.section("Hyperparameters", "hyperparameters").table(
            [{"name": k, "value": h} for k, h in hyper.items()], ["name", "value"])
    return page


def _slices(page: Page, v: Mapping[str, Any], model: Any, space: Any, training: Any,
            pair: tuple[str, str] | None, n_grid: int) -> None:
    import numpy as np
    import pandas as pd
    import plotly.graph_objects as go
    from plotly.subplots import make_subplots

    numeric = [p.name for p in space.free if p.kind != "categorical"]
    if pair is None:
        pair = (("neck_width_mm", "neck_height_mm")
                if {"neck_width_mm", "neck_height_mm"} <= set(numeric) else tuple(numeric[:2]))
    if len(pair) != 2 or any(n not in numeric for n in pair) or pair[0] == pair[1]:
        page.absent("Slices of the surrogate", f"No slice: need two distinct numeric free "
                                               f"parameters, got {pair!r}.", "slices")
        return
    a, b = pair
    target = (v.get("context") or {}).get("target") or getattr(model, "target",
                                                               "instability_index")
    held = {}
    for p in space.free:
        if p.name in pair:
            continue
        held[p.name] = p.choices[0] if p.kind == "categorical" else (
            int(round((p.low + p.high) / 2)) if p.kind == "integer" else (p.low + p.high) / 2)
    ga = np.linspace(space[a].low, space[a].high, n_grid)
    gb = np.linspace(space[b].low, space[b].high, n_grid)
    A, B = np.meshgrid(ga, gb)
    grid = pd.DataFrame({a: A.ravel(), b: B.ravel(), **{k: [h] * A.size
                                                        for k, h in held.items()}})
    pred = model.predict(grid[space.names])
    mean = np.asarray(pred[f"{target}_mean"], dtype=float).reshape(A.shape)
    has_p = "p_unstable" in pred.columns
    s = page.section("Slices of the surrogate", "slices")
    s.note(f"Slice over {a} x {b}; the other parameters held at "
           + (", ".join(f"{k} = {h:.4g}" if isinstance(h, float) else f"{k} = {h}"
                        for k, h in held.items()) or "nothing") + ". Dots: training points "
           "(all of them, projected onto the slice), red if unstable.")
    cols = 2 if has_p else 1
    titles = [f"mean of {target}"] + (["P(unstable)"] if has_p else [])
    fig = make_subplots(rows=1, cols=cols, subplot_titles=titles, horizontal_spacing=0.14)
    lim = float(np.nanmax(np.abs(mean))) or 1.0
    fig.add_trace(go.Contour(x=ga, y=gb, z=mean, colorscale="RdBu_r", zmin=-lim, zmax=lim,
                             name="mean", colorbar={"x": 0.43 if has_p else 1.0,
                                                    "title": {"text": target}}), row=1, col=1)
    if has_p:
        prob = np.asarray(pred["p_unstable"], dtype=float).reshape(A.shape)
        fig.add_trace(go.Contour(x=ga, y=gb, z=prob, colorscale="Reds", zmin=0, zmax=1,
                                 name="P(unstable)", colorbar={"title": {"text": "P"}}),
                      row=1, col=2)
    if training is not None and len(training) and {a, b} <= set(training.columns):
        ty = (pd.to_numeric(training[target], errors="coerce").to_numpy(dtype=float)
              if target in training.columns else np.full(len(training), np.nan))
        colour = np.where(ty > 0, "#c53030", "#1a202c")
        for c in range(1, cols + 1):
            fig.add_trace(go.Scatter(x=training[a], y=training[b], mode="markers",
                                     name="training points", showlegend=c == 1,
                                     marker={"color": colour, "size": 6,
                                             "line": {"color": "white", "width": 1}}),
                          row=1, col=c)
    for c in range(1, cols + 1):
        fig.update_xaxes(title_text=a, row=1, col=c)
        fig.update_yaxes(title_text=b, row=1, col=c)
    fig.update_layout(height=460, legend={"orientation": "h", "y": -0.2})
    s.figure("slices", f"surrogate over {a} x {b}", fig)


def build_surrogate_page(source: Any, out_html: str | os.PathLike, *,
                         target: str = "instability_index") -> Path:
    """Write the surrogate page; ``source`` is the validation dict, its JSON file, or a study
    folder (its ``surrogates/<target>.validation.json``, and the fitted model for slices)."""
    model = space = training = None
    if isinstance(source, str | os.PathLike):
        folder = Path(source)
        paths = find_reports(source, (f"{target}.validation.json", "*validation*.json"))
        if not paths:
            raise StudyError(f"{source}: no surrogate validation (*.validation.json) found; "
                             "run 'chatter fit' on the study first")
        validation = read_json(paths[0])
        from surrogate.study import legacy_model_path, model_path

        model_file = model_path(folder, target)
        if folder.is_dir() and (model_file.is_file()
                                or legacy_model_path(folder, target).is_file()):
            import doe
            from surrogate.study import load_surrogate

            study = doe.open_study(folder)
            model, space = load_surrogate(model_file), study.space
            res = study.results()
            training = res[res["status"] == "ok"] if len(res) else None
        source = validation
    return surrogate_page(source, model=model, space=space, training=training).write(out_html)
