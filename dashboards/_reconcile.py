"""The reconciliation page: where model and measurements disagree, which effect explains it,
and the gap before and after adding it.

Input: a plain dict as ``chatter reconcile --json`` writes it (issue 7's interface):

``verdict``
    ``named``, ``ambiguous``, ``unexplained`` or ``none``;
``effect``
    the named effect or None (a string, or a dict with ``name``, ``strength``, ``interval``);
``candidates``
    one record per candidate effect: ``name`` (or ``effect``), ``statistic``, ``p_value``
    (optionally ``p_holm``), ``held_out_error`` (or ``held_out_rmse_hz``), ``delta_aic``,
    ``strength``, ...;
``gap_before`` / ``gap_after``
    dicts of figures such as ``rmse_hz``, ``chi2_per_n``, ``agreement``, ``held_out_rmse_hz``;
``params_before`` / ``params_after`` (optional)
    calibrated base-model parameters;
``residuals`` (optional)
    one record per observation with a ``label`` (or ``condition``) and ``z_before`` /
    ``z_after`` standardised residuals; or ``residuals_before`` / ``residuals_after``,
    two lists of records with ``label`` and ``z`` (also accepted: ``standardized``,
    ``residual``).

Each part is drawn when present and said missing otherwise.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from chatter import StudyError
from dashboards._load import find_reports, read_json
from dashboards._page import Page, require_plotly

__all__ = ["build_reconcile_page", "reconcile_page"]

_Z_KEYS = ("z", "standardized", "standardised", "residual")


def _num(v: Any) -> float:
    try:
        return float(v)
    except (TypeError, ValueError):
        return math.nan


def _first(d: Mapping[str, Any], keys: Sequence[str], default: Any = None) -> Any:
    for k in keys:
        if k in d and d[k] is not None:
            return d[k]
    return default


def reconcile_page(report: Mapping[str, Any], *, title: str = "Reconciliation") -> Page:
    """The page of one reconciliation report (dict; see the module docstring)."""
    require_plotly()
    if not isinstance(report, Mapping) or "verdict" not in report:
        raise StudyError("reconcile report: expected a dict with 'verdict' (chatter reconcile "
                         "--json)")
    verdict = str(report["verdict"])
    effect = report.get("effect")
    eff_name = effect.get("name") if isinstance(effect, Mapping) else effect
    page = Page(title=title, kind="reconcile",
                subtitle=f"verdict: {verdict}" + (f" ({eff_name})" if eff_name else ""))
    _verdict(page, report, verdict, effect)
    _gap(page, report)
    _residuals(page, report)
    _candidates(page, report, eff_name)
    _params(page, report)
    return page


def build_reconcile_page(source: Any, out_html: str | os.PathLike) -> Path:
    """Write the reconciliation page; ``source`` is the report dict, its JSON file, or a
    folder holding ``reconcile*.json``."""
    if isinstance(source, str | os.PathLike):
        paths = find_reports(source, ("reconcile*.json", "reconciliation*.json"))
        if not paths:
            raise StudyError(f"{source}: no reconcile*.json report found")
        source = read_json(paths[-1])
    return reconcile_page(source).write(out_html)


def _verdict(page: Page, report: Mapping[str, Any], verdict: str, effect: Any) -> None:
    s = page.section("Verdict", "verdict")
    text = {
        "named": "The data support the missing effect(s)",
        "ambiguous": "Two or more effects explain the data equally well",
        "confounded": ("An effect improves the fit, but its strength trades off against a "
                       "calibration parameter: this campaign cannot tell them apart"),
        "insufficient_data": ("An effect is significant, but the evidence rests on too few "
                              "independent condition groups"),
        "unexplained": "Model and data disagree, and no candidate effect explains it",
        "none": "No significant disagreement between model and data",
    }.get(verdict, f"verdict {verdict!r}")
    if isinstance(effect, Mapping):
        detail = ", ".join(f"{k} = {v}" for k, v in effect.items())
        s.note(f"{text}: {detail}.")
    elif effect:
        s.note(f"{text}: {effect}.")
    else:
        s.note(text + ".")
    if verdict == "named" and len(report.get("effects") or []) > 1:
        s.note("effects named together: " + ", ".join(report["effects"]) + ".")
    for key in ("message", "explanation", "confounded", "insufficient",
                "separating_measurement", "ambiguous_between", "undetectable"):
        if report.get(key):
            s.note(f"{key.replace('_', ' ')}: {report[key]}")


#: The gap's measures by unit: each group gets an axis of its own (a frequency error in Hz,
#: a chi2 per observation, a share of runs and a p-value do not share a scale).
_GAP_GROUPS = (
    ("frequency error", "RMSE [Hz]", ("rmse_hz", "heldout_rmse_hz", "held_out_rmse_hz"),
     False),
    ("chi2 per observation", "chi2 / N [-]", ("chi2_per_n", "heldout_chi2_per_n"), False),
    ("chatter agreement", "share of runs [-]", ("stability_agreement", "agreement"), False),
    ("goodness of fit", "p-value [-], log scale", ("gof_p_value",), True),
)


def _gap(page: Page, report: Mapping[str, Any]) -> None:
    before = report.get("gap_before")
    after = report.get("gap_after")
    if not isinstance(before, Mapping) and not isinstance(after, Mapping):
        page.absent("Gap before and after", "The report has no gap_before / gap_after.", "gap")
        return
    import plotly.graph_objects as go
    from plotly.subplots import make_subplots

    before = dict(before or {})
    after = dict(after or {})
    s = page.section("Gap before and after", "gap")
    s.table([{"measure": k, "before": before.get(k), "after": after.get(k)}
             for k in dict.fromkeys([*before, *after])], ["measure", "before", "after"])
    groups = []
    for title, axis, keys, log in _GAP_GROUPS:
        have = [k for k in keys if not (math.isnan(_num(before.get(k)))
                                        and math.isnan(_num(after.get(k))))]
        if have:
            groups.append((title, axis, have, log))
    if not groups:
        s.note("No numeric gap measure to draw.")
        return
    s.note("Each unit on its own axis: the frequency error in Hz, chi2 per observation, the "
           "share of runs whose chatter / no-chatter the model gets right, the goodness-of-fit "
           "p-value (log scale; small: the model does not explain the data). Counts are in "
           "the table.")
    fig = make_subplots(rows=1, cols=len(groups), subplot_titles=[g[0] for g in groups],
                        horizontal_spacing=0.1)
    for i, (_, title, keys, log) in enumerate(groups, start=1):
        for tag, data, colour in (("before", before, "#c53030"), ("after", after, "#2f855a")):
            fig.add_trace(go.Bar(x=keys, y=[_num(data.get(k)) for k in keys], name=tag,
                                 marker={"color": colour}, showlegend=i == 1,
                                 legendgroup=tag), row=1, col=i)
        fig.update_yaxes(title_text=title, type="log" if log else "linear", row=1, col=i)
    fig.update_layout(barmode="group", height=400, margin={"t": 60})
    s.figure("gap", "gap between model and measurements, before and after", fig)


def _z(rec: Mapping[str, Any], suffix: str = "") -> float:
    return _num(_first(rec, [f"{k}{suffix}" for k in _Z_KEYS]))


def _residuals(page: Page, report: Mapping[str, Any]) -> None:
    labels: list[str] = []
    zb: list[float] = []
    za: list[float] = []
    if isinstance(report.get("residuals"), list) and report["residuals"]:
        for i, r in enumerate(report["residuals"]):
            labels.append(str(_first(r, ("label", "condition", "observation"), f"#{i}")))
            zb.append(_z(r, "_before"))
            za.append(_z(r, "_after"))
    else:
        rb = report.get("residuals_before") or []
        ra = report.get("residuals_after") or []
        lab_b = [str(_first(r, ("label", "condition", "observation"), f"#{i}"))
                 for i, r in enumerate(rb)]
        lab_a = [str(_first(r, ("label", "condition", "observation"), f"#{i}"))
                 for i, r in enumerate(ra)]
        labels = list(dict.fromkeys(lab_b + lab_a))
        mb = {lab: _z(r) for lab, r in zip(lab_b, rb, strict=True)}
        ma = {lab: _z(r) for lab, r in zip(lab_a, ra, strict=True)}
        zb = [mb.get(lab, math.nan) for lab in labels]
        za = [ma.get(lab, math.nan) for lab in labels]
    if not labels:
        page.absent("Residuals per condition", "The report has no per-observation residuals.",
                    "residuals")
        return
    import plotly.graph_objects as go

    s = page.section("Residuals per condition", "residuals")
    s.note("Standardised frequency residual (observed minus predicted, over its sigma) of every "
           "observation, before (calibrated base model) and after (with the named effect); "
           "the band is ±2. Observations are numbered in the report's order (hover for the "
           "conditions); quiet runs have no frequency and are not drawn (their agreement is "
           "in the table).")
    fig = go.Figure()
    fig.add_hrect(y0=-2, y1=2, fillcolor="#e2e8f0", opacity=0.5, line_width=0)
    num = list(range(1, len(labels) + 1))
    fig.add_trace(go.Scatter(x=num, y=zb, mode="markers", name="before", text=labels,
                             hovertemplate="%{text}<br>z %{y:.3g}<extra>before</extra>",
                             marker={"color": "#c53030", "size": 9}))
    if any(not math.isnan(v) for v in za):
        fig.add_trace(go.Scatter(x=num, y=za, mode="markers", name="after", text=labels,
                                 hovertemplate="%{text}<br>z %{y:.3g}<extra>after</extra>",
                                 marker={"color": "#2f855a", "size": 9, "symbol": "diamond"}))
    fig.update_layout(yaxis_title="standardised frequency residual [-]",
                      xaxis_title="observation [number]", height=420, margin={"t": 30})
    s.figure("residuals", "residuals per observation, before and after", fig)
    rows = report.get("residuals") if isinstance(report.get("residuals"), list) else None
    if rows:
        cols = ["label", "observed_hz", "predicted_hz_before", "z_before",
                "stability_agrees_before", "predicted_hz_after", "z_after",
                "stability_agrees_after", "outlier_after", "calibration_target"]
        s.table(rows, [c for c in cols if any(c in r for r in rows)],
                caption="every observation, before and after")


def _candidates(page: Page, report: Mapping[str, Any], named: Any) -> None:
    cands = report.get("candidates")
    if isinstance(cands, Mapping):
        cands = [{"name": k, **(v if isinstance(v, Mapping) else {"statistic": v})}
                 for k, v in cands.items()]
    if not cands:
        page.absent("Candidate effects", "The report lists no candidate effects.",
                    "candidates")
        return
    import plotly.graph_objects as go
    from plotly.subplots import make_subplots

    s = page.section("Candidate effects", "candidates")
    names = [str(_first(c, ("name", "effect"), f"#{i}")) for i, c in enumerate(cands)]
    stat = [_num(_first(c, ("statistic", "lr_statistic", "lrt"))) for c in cands]
    pval = [_num(_first(c, ("p_holm", "p_value_holm", "p_value", "p"))) for c in cands]
    held = [_num(_first(c, ("held_out_error", "held_out_rmse_hz", "heldout_rmse_hz")))
            for c in cands]
    colours = ["#2f855a" if n == named else "#718096" for n in names]
    panels = [(t, a, v, log) for t, a, v, log in (
        ("likelihood-ratio statistic", "statistic [-]", stat, False),
        ("p-value (Holm where given)", "p [-], log scale", pval, True),
        ("held-out frequency error", "RMSE [Hz]", held, False))
        if any(not math.isnan(x) for x in v)]
    if panels:
        fig = make_subplots(rows=1, cols=len(panels), subplot_titles=[p[0] for p in panels],
                            horizontal_spacing=0.1)
        for i, (_, title, v, log) in enumerate(panels):
            fig.add_trace(go.Bar(x=names, y=v, marker={"color": colours}, showlegend=False),
                          row=1, col=i + 1)
            fig.update_yaxes(title_text=title, type="log" if log else "linear", row=1,
                             col=i + 1)
        fig.update_layout(height=400, margin={"t": 60})
        s.figure("candidates", "the candidates' scores (the named effect in green)", fig)
    shown = ("statistic", "p_value", "p_holm", "p_bootstrap", "significant", "strength",
             "strength_interval", "unit", "heldout_rmse_hz", "held_out_error",
             "improves_heldout", "passes", "delta_aic")
    rows = [{"effect": n, **{k: c.get(k) for k in shown if k in c}}
            for n, c in zip(names, cands, strict=True)]
    s.table(rows, caption="candidate effects (the full records are in the JSON report)")


def _params(page: Page, report: Mapping[str, Any]) -> None:
    before = report.get("params_before") or report.get("calibrated_before")
    after = report.get("params_after") or report.get("calibrated_after")
    if not isinstance(before, Mapping) and not isinstance(after, Mapping):
        return
    before = dict(before or {})
    after = dict(after or {})
    page.section("Calibrated parameters", "parameters").table(
        [{"parameter": k, "before": before.get(k), "after": after.get(k)}
         for k in dict.fromkeys([*before, *after])], ["parameter", "before", "after"])
