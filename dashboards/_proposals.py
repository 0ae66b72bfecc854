"""The proposals page: quiet designs the search found, checked by the FE model, next to the
presets.

Input: a plain dict in the shape ``studies.proposals.ProposalReport.to_dict()`` writes:
``proposals`` (verified-quiet candidates), ``candidates`` and ``presets`` (each entry with
``label``, ``parameters``, ``predicted`` (the robust objective, an upper bound of the worst
instability index), ``predicted_mean``, ``verified`` (worst FE index, None if it failed),
``verified_quiet``, ``rank``...), ``settings``, ``search``; optionally ``trials``: the
completed optuna trials as records (``trial``, the design parameters, ``objective``,
``feasible``), as ``studies.proposals.trials_frame`` returns them.

Figures: the optuna history (objective per trial and the best so far); parallel coordinates
of the trials coloured by objective; predicted against verified for candidates and presets
(points below 0 on the verified axis are quiet; off the diagonal the surrogate was wrong);
candidates and presets on one scale.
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

__all__ = ["build_proposals_page", "proposals_page"]


def _num(v: Any) -> float:
    try:
        x = float(v)
    except (TypeError, ValueError):
        return math.nan
    return x


def proposals_page(report: Mapping[str, Any], *,
                   trials: Sequence[Mapping[str, Any]] | None = None,
                   title: str = "Design proposals") -> Page:
    """The page of one proposal report (dict); ``trials`` overrides ``report["trials"]``."""
    require_plotly()
    if not isinstance(report, Mapping) or not any(
            k in report for k in ("proposals", "candidates", "presets")):
        raise StudyError("proposal report: expected a dict with 'proposals', 'candidates' "
                         "and 'presets' (ProposalReport.to_dict())")
    candidates = list(report.get("candidates") or [])
    presets = list(report.get("presets") or [])
    proposals = list(report.get("proposals") or [])
    trials = list(trials if trials is not None else report.get("trials") or [])
    settings = dict(report.get("settings") or {})
    search = dict(report.get("search") or {})
    target = settings.get("target", "instability_index")
    page = Page(title=title, kind="proposals",
                subtitle=f"{len(proposals)} verified-quiet proposal(s) of {len(candidates)} "
                         f"candidate(s); {len(presets)} preset(s)")
    _summary(page, proposals, settings, search)
    _history(page, trials, target)
    _verified(page, candidates, presets, target)
    return page


def build_proposals_page(source: Any, out_html: str | os.PathLike, *,
                         trials: Any = None) -> Path:
    """Write the proposals page; ``source`` is the report dict, its JSON file, or a folder
    holding ``proposals*.json``; ``trials`` records, or a CSV/JSON file of them."""
    if isinstance(source, str | os.PathLike):
        paths = [p for p in find_reports(source, ("proposals*.json", "proposal*.json"))
                 if "trials" not in p.name]
        if not paths:
            raise StudyError(f"{source}: no proposals*.json report found")
        source = read_json(paths[-1])
    if isinstance(trials, str | os.PathLike):
        trials = _read_trials(Path(trials))
    return proposals_page(source, trials=trials).write(out_html)


def _read_trials(path: Path) -> list[dict[str, Any]]:
    if path.suffix.lower() == ".csv":
        import pandas as pd

        try:
            return pd.read_csv(path).to_dict(orient="records")
        except (OSError, ValueError) as exc:
            raise StudyError(f"{path}: unreadable trials table ({exc})") from None
    data = read_json(path)
    if isinstance(data, Mapping):
        data = data.get("trials", [])
    return list(data)


def _summary(page: Page, proposals: list, settings: dict, search: dict) -> None:
    s = page.section("Proposed designs", "proposals")
    crit = settings.get("quiet_criterion")
    if crit:
        s.note(f"Quiet means: {crit}. Only candidates the FE model verified quiet are "
               "proposed.")
    if proposals:
        names = list(dict.fromkeys(k for p in proposals for k in (p.get("parameters") or {})))
        rows = [{"label": p.get("label"), "rank": p.get("rank"),
                 **{k: (p.get("parameters") or {}).get(k) for k in names},
                 "predicted": p.get("predicted"), "verified": p.get("verified")}
                for p in proposals]
        s.table(rows, caption="verified-quiet designs")
    else:
        s.note("No candidate was verified quiet at every operating point.")
    info = {k: v for k, v in {**search, **settings}.items()
            if not isinstance(v, Mapping | list)}
    if info:
        s.table([{"setting": k, "value": v} for k, v in info.items()], ["setting", "value"],
                caption="search and objective")


def _history(page: Page, trials: list, target: str) -> None:
    if not trials:
        page.absent("Search history", "No optuna trials in the report (pass them as "
                                      "'trials' or --trials): no history or parallel "
                                      "coordinates.", "history")
        return
    import plotly.graph_objects as go

    s = page.section("Search history", "history")
    trials = sorted(trials, key=lambda t: _num(t.get("trial", t.get("number"))))
    num = [_num(t.get("trial", t.get("number"))) for t in trials]
    obj = [_num(t.get("objective", t.get("value"))) for t in trials]
    best, run = [], math.inf
    for v in obj:
        if not math.isnan(v):
            run = min(run, v)
        best.append(run if math.isfinite(run) else None)
    fig = go.Figure()
    fig.add_trace(go.Scatter(x=num, y=obj, mode="markers", name="trial",
                             marker={"color": "#2b6cb0", "size": 6}))
    fig.add_trace(go.Scatter(x=num, y=best, mode="lines", name="best so far",
                             line={"shape": "hv", "color": "#c53030"}))
    fig.add_hline(y=0.0, line={"color": "black", "dash": "dot", "width": 1})
    fig.update_layout(xaxis_title="trial", yaxis_title=f"objective (robust upper bound of "
                                                       f"{target})", height=400)
    s.figure("history", "optuna history: objective per trial", fig)
    skip = {"trial", "number", "objective", "value", "feasible", "state"}
    dims = [k for k in dict.fromkeys(k for t in trials for k in t)
            if k not in skip and all(not math.isnan(_num(t.get(k))) for t in trials)]
    if dims:
        finite = [v for v in obj if not math.isnan(v)]
        lo, hi = (min(finite), max(finite)) if finite else (0.0, 1.0)
        fig = go.Figure(go.Parcoords(
            line={"color": [lo if math.isnan(v) else v for v in obj], "colorscale": "RdBu_r",
                  "showscale": True, "cmin": lo, "cmax": hi,
                  "colorbar": {"title": {"text": "objective"}}},
            dimensions=[{"label": k, "values": [_num(t.get(k)) for t in trials]}
                        for k in dims] + [{"label": "objective", "values": obj}],
        ))
        fig.update_layout(height=440, margin={"l": 80, "r": 80})
        s.figure("parallel", "parallel coordinates of the trials", fig)


def _verified(page: Page, candidates: list, presets: list, target: str) -> None:
    entries = [("candidate", e) for e in candidates] + [("preset", e) for e in presets]
    if not entries:
        page.absent("Predicted against verified", "No candidates or presets in the report.",
                    "verified")
        return
    import plotly.graph_objects as go

    s = page.section("Predicted against verified", "verified")
    s.note(f"x: the surrogate's robust upper bound of the worst {target} over the operating "
           f"points; y: the worst {target} the FE model found. Below the dotted line the "
           "design is quiet; filled markers are verified quiet. Missing y: the FE run failed.")
    fig = go.Figure()
    for group, colour, symbol in (("candidate", "#2b6cb0", "circle"),
                                  ("preset", "#c05621", "square")):
        sel = [e for g, e in entries if g == group]
        if not sel:
            continue
        fig.add_trace(go.Scatter(
            x=[_num(e.get("predicted")) for e in sel],
            y=[_num(e.get("verified")) for e in sel],
            mode="markers+text", text=[str(e.get("label")) for e in sel],
            textposition="top center", name=group,
            marker={"size": 11, "color": colour,
                    "symbol": [symbol if e.get("verified_quiet") else f"{symbol}-open"
                               for e in sel], "line": {"color": colour, "width": 2}},
        ))
    vals = [v for _, e in entries for v in (_num(e.get("predicted")), _num(e.get("verified")))
            if not math.isnan(v)]
    if vals:
        lo, hi = min(vals), max(vals)
        pad = 0.05 * (hi - lo or 1.0)
        fig.add_trace(go.Scatter(x=[lo - pad, hi + pad], y=[lo - pad, hi + pad], mode="lines",
                                 name="predicted = verified", hoverinfo="skip",
                                 line={"color": "#999", "dash": "dash"}))
    fig.add_hline(y=0.0, line={"color": "black", "dash": "dot", "width": 1})
    fig.update_layout(xaxis_title=f"predicted (upper bound) [{target}]",
                      yaxis_title=f"verified by FE (worst) [{target}]", height=460)
    s.figure("predicted-verified", "predicted against verified", fig)
    ordered = sorted(entries, key=lambda ge: (ge[0] != "candidate", _num(ge[1].get("verified"))
                                              if not math.isnan(_num(ge[1].get("verified")))
                                              else math.inf))
    labels = [str(e.get("label")) for _, e in ordered]
    fig = go.Figure()
    fig.add_trace(go.Bar(y=labels, x=[_num(e.get("verified")) for _, e in ordered],
                         orientation="h", name="verified (FE, worst)",
                         marker={"color": ["#2f855a" if e.get("verified_quiet") else "#c53030"
                                           for _, e in ordered]}))
    fig.add_trace(go.Scatter(y=labels, x=[_num(e.get("predicted")) for _, e in ordered],
                             mode="markers", name="predicted (upper bound)",
                             marker={"symbol": "line-ns-open", "size": 16, "color": "black"}))
    fig.add_vline(x=0.0, line={"color": "black", "width": 1})
    fig.update_layout(height=140 + 34 * len(labels), xaxis_title=target,
                      yaxis={"autorange": "reversed", "automargin": True})
    s.figure("presets-scale", "candidates and presets on one scale", fig)
    cols = ["group", "label", "rank", "predicted", "predicted_mean", "verified",
            "verified_quiet", "n_points", "n_failed", "n_unstable_points", "all_converged"]
    s.table([{"group": g, **{c: e.get(c) for c in cols[1:]}} for g, e in entries], cols,
            caption="every verified design")
