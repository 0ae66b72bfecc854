"""The sweep page: what a study directory holds, read through :func:`doe.open_study`.

Sections, each present when its data exist and otherwise shown greyed out with the reason:

- **overview**: the space (free and fixed parameters), counts (done, failed, pending), seed,
  fidelity, evaluator, versions and the runs;
- **stability maps**: for every pair of numeric free parameters, the designs coloured by the
  signed ``instability_index`` (blue damped, red growing, white at 0), unstable points
  drawn as outlined diamonds; the dominant chatter frequency of the unstable points over the
  same pairs; and the least stable mode of every design as frequency against real part,
  the way the reference shows its results (real part on a symmetric log scale);
- **coverage**: the design as a scatter matrix coloured stable / unstable / failed / pending,
  so holes in the space and clusters of failures show at a glance;
- **outputs**: count, range and median of every numeric output;
- **failures**: the failed points, their parameters and errors, grouped by message;
- **timings**: the distribution of per-point wall time and the progress of the runs.

Nothing here evaluates a point: the page reads stored files only.
"""

from __future__ import annotations

import itertools
import os
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from dashboards._page import Page, require_plotly
from dashboards._scales import symlog, symlog_axis

__all__ = ["build_sweep_page", "sweep_page"]

INDEX = "instability_index"
FREQUENCY = "dominant_frequency_hz"
_MAX_MAP_PARAMETERS = 5  # -> at most 10 pairs
_STATE_COLOURS = {"stable": "#2b6cb0", "unstable": "#c53030", "failed": "#555555",
                  "pending": "#bbbbbb"}


def _numeric(series: pd.Series) -> np.ndarray:
    return pd.to_numeric(series, errors="coerce").to_numpy(dtype=float)


def _param_label(space: Any, name: str) -> str:
    p = space[name]
    return f"{name} [{p.unit}]" if p.unit and not name.endswith(f"_{p.unit}") else name


def sweep_page(study_path: str | os.PathLike) -> Page:
    """The sweep page of the study at ``study_path`` (raises StudyError if it is not one)."""
    import doe

    require_plotly()
    study = doe.open_study(study_path)
    space = study.space
    manifest = study.manifest
    design = study.design()
    results = study.results(include_meta=True)
    status = study.status()

    title = space.name or Path(study_path).name
    page = Page(title=f"Sweep: {title}", kind="sweep",
                subtitle=f"{status['done']}/{status['total']} points done, "
                         f"{status['failed']} failed, {status['pending']} pending "
                         f"({status['state']}) · {Path(study_path)}")

    _overview(page, space, manifest, status)
    ok = results[results["status"] == "ok"] if len(results) else results
    _stability(page, space, ok)
    _coverage(page, space, design, results)
    _outputs(page, space, ok)
    _failures(page, space, results, Path(study_path))
    _timings(page, results, manifest)
    return page


def build_sweep_page(study_path: str | os.PathLike, out_html: str | os.PathLike) -> Path:
    """Write the sweep page of ``study_path`` to ``out_html`` (atomically); returns the path."""
    return sweep_page(study_path).write(out_html)


# -- sections ------------------------------------------------------------------------------
def _overview(page: Page, space: Any, manifest: dict[str, Any], status: dict[str, Any]) -> None:
    s = page.section("Overview", "overview")
    if space.description:
        s.note(space.description)
    env = manifest.get("environment") or {}
    versions = env.get("versions") or {}
    s.table([
        {"item": "points in design", "value": status["total"]},
        {"item": "done (ok)", "value": status["done"]},
        {"item": "failed", "value": status["failed"]},
        {"item": "pending", "value": status["pending"]},
        {"item": "state", "value": status["state"]},
        {"item": "seed", "value": manifest.get("seed")},
        {"item": "fidelity", "value": manifest.get("fidelity")},
        {"item": "evaluator", "value": manifest.get("evaluator")},
        {"item": "created", "value": manifest.get("created_at")},
        {"item": "ended", "value": manifest.get("ended_at")},
        {"item": "git revision", "value": env.get("git_revision")},
        {"item": "versions", "value": versions},
    ], ["item", "value"], caption="Study")
    rows = []
    for p in space.parameters:
        if p.is_fixed:
            rng = f"fixed = {p.value}"
        elif p.kind == "categorical":
            rng = "{" + ", ".join(map(str, p.choices or ())) + "}"
        else:
            rng = f"[{p.low}, {p.high}]"
        rows.append({"parameter": p.name, "kind": "fixed" if p.is_fixed else p.kind,
                     "unit": p.unit, "range": rng, "description": p.description})
    s.table(rows, ["parameter", "kind", "unit", "range", "description"],
            caption="Parameter space")
    quality = (manifest.get("design") or {}).get("quality")
    if isinstance(quality, dict) and quality:
        s.table([{"measure": k, "value": v} for k, v in quality.items()],
                ["measure", "value"], caption="Design (sampler and space-filling quality)")
    runs = manifest.get("runs") or []
    if runs:
        s.table([{k: r.get(k) for k in ("kind", "state", "started_at", "ended_at", "wall_s",
                                         "backend", "jobs", "n_planned", "n_ok", "n_failed")}
                 for r in runs], caption="Runs")


def _stability(page: Page, space: Any, ok: pd.DataFrame) -> None:
    title = "Stability maps"
    if not len(ok):
        page.absent(title, "No point has finished successfully yet: the stability maps appear "
                           "once the sweep has results.", "stability")
        return
    if INDEX not in ok.columns:
        page.absent(title, f"The evaluator's outputs have no {INDEX!r} column (outputs: "
                           f"{', '.join(_output_columns(space, ok)) or 'none'}), so there is "
                           "no stability to map.", "stability")
        return
    import plotly.graph_objects as go
    from plotly.subplots import make_subplots

    s = page.section(title, "stability")
    y = _numeric(ok[INDEX])
    unstable = y > 0
    s.note(f"{int(unstable.sum())} of {len(y)} finished designs are unstable "
           f"({INDEX} > 0, a growing mode). Colour: {INDEX} in 1/s, blue damped, red "
           "growing, white at the boundary; unstable designs are outlined diamonds.")
    numeric = [p.name for p in space.free if p.kind != "categorical"][:_MAX_MAP_PARAMETERS]
    pairs = list(itertools.combinations(numeric, 2))
    pid = ok["point_id"].to_numpy(dtype=np.int64)
    freq = _numeric(ok[FREQUENCY]) if FREQUENCY in ok.columns else np.full(len(ok), np.nan)
    if pairs:
        ncols = min(3, len(pairs))
        nrows = -(-len(pairs) // ncols)
        lim = float(np.nanmax(np.abs(y))) if np.isfinite(y).any() else 1.0
        lim = lim or 1.0
        for key, colour_by in (("stability-index", "index"), ("stability-frequency", "freq")):
            if colour_by == "freq" and not np.isfinite(freq[unstable]).any():
                s.note("No unstable design has a dominant frequency, so there is no "
                       "frequency map.")
                continue
            fig = make_subplots(rows=nrows, cols=ncols, horizontal_spacing=0.08,
                                vertical_spacing=0.12,
                                subplot_titles=[f"{b} vs {a}" for a, b in pairs])
            for i, (a, b) in enumerate(pairs):
                r, c = divmod(i, ncols)
                xa, yb = _numeric(ok[a]), _numeric(ok[b])
                base = f"point %{{customdata}}<br>{a}: %{{x:.4g}}<br>{b}: %{{y:.4g}}"
                h_idx = base + f"<br>{INDEX}: %{{marker.color:.4g}}<extra></extra>"
                h_freq = base + "<br>f: %{marker.color:.4g} Hz<extra></extra>"
                h_plain = base + "<extra></extra>"
                if colour_by == "index":
                    traces = [
                        go.Scatter(x=xa[~unstable], y=yb[~unstable], mode="markers",
                                   name="stable", legendgroup="stable", showlegend=False,
                                   customdata=pid[~unstable], hovertemplate=h_idx,
                                   marker={"color": y[~unstable], "coloraxis": "coloraxis",
                                           "size": 7, "symbol": "circle"}),
                        go.Scatter(x=xa[unstable], y=yb[unstable], mode="markers",
                                   name="unstable", legendgroup="unstable", showlegend=False,
                                   customdata=pid[unstable], hovertemplate=h_idx,
                                   marker={"color": y[unstable], "coloraxis": "coloraxis",
                                           "size": 10, "symbol": "diamond",
                                           "line": {"color": "black", "width": 1.5}}),
                    ]
                else:
                    traces = [
                        go.Scatter(x=xa[~unstable], y=yb[~unstable], mode="markers",
                                   name="stable", legendgroup="stable", showlegend=False,
                                   customdata=pid[~unstable], hovertemplate=h_plain,
                                   marker={"color": "#cccccc", "size": 5}),
                        go.Scatter(x=xa[unstable], y=yb[unstable], mode="markers",
                                   name="unstable", legendgroup="unstable", showlegend=False,
                                   customdata=pid[unstable], hovertemplate=h_freq,
                                   marker={"color": freq[unstable], "coloraxis": "coloraxis",
                                           "size": 10, "symbol": "diamond",
                                           "line": {"color": "black", "width": 1}}),
                    ]
                for t in traces:
                    fig.add_trace(t, row=r + 1, col=c + 1)
                fig.update_xaxes(title_text=_param_label(space, a), row=r + 1, col=c + 1)
                fig.update_yaxes(title_text=_param_label(space, b), row=r + 1, col=c + 1)
            # Legend entries as separate marker-only traces of fixed colour: plotly.js draws
            # a legend symbol of a trace coloured through a shared colour axis with an invalid
            # colour (a console warning per entry) once two such traces are in the legend.
            for name, marker in (
                ("stable", {"color": "#999999"} if colour_by == "index"
                 else {"color": "#cccccc", "size": 5}),
                ("unstable", {"color": "#999999", "size": 10, "symbol": "diamond",
                              "line": {"color": "black", "width": 1.5}}),
            ):
                fig.add_trace(go.Scatter(x=[None], y=[None], mode="markers", name=name,
                                         legendgroup=name, marker=marker, hoverinfo="skip"))
            if colour_by == "index":
                fig.update_layout(coloraxis={"colorscale": "RdBu_r", "cmin": -lim, "cmax": lim,
                                             "colorbar": {"title": {"text": f"{INDEX} [1/s]"}}})
                title_text = f"{INDEX} over pairs of parameters"
            else:
                fig.update_layout(coloraxis={"colorscale": "Viridis",
                                             "colorbar": {"title": {"text": "f [Hz]"}}})
                title_text = "dominant frequency of the unstable designs"
            height = 330 * nrows + 100
            fig.update_layout(height=height, margin={"t": 90, "b": 40},
                              legend={"orientation": "h", "yanchor": "bottom",
                                      "y": 1.0 + 45 / height, "x": 0})
            s.figure(key, title_text, fig)
    else:
        s.note("Fewer than two numeric free parameters: no pairwise maps.")
    # frequency against real part of the least stable mode, per design
    fcol = "least_stable_frequency_hz" if "least_stable_frequency_hz" in ok.columns else FREQUENCY
    f_all = _numeric(ok[fcol]) if fcol in ok.columns else np.full(len(ok), np.nan)
    has = np.isfinite(f_all) & np.isfinite(y)
    if has.any():
        fig = go.Figure()
        for name, sel, colour in (("stable", has & ~unstable, _STATE_COLOURS["stable"]),
                                  ("unstable", has & unstable, _STATE_COLOURS["unstable"])):
            if sel.any():
                fig.add_trace(go.Scatter(x=symlog(y[sel]), y=f_all[sel], mode="markers",
                                         name=name, customdata=np.column_stack([pid[sel],
                                                                                y[sel]]),
                                         hovertemplate="point %{customdata[0]}<br>real part: "
                                         "%{customdata[1]:.4g} 1/s<br>f: %{y:.4g} Hz"
                                         "<extra></extra>",
                                         marker={"color": colour, "size": 8}))
        fig.add_vline(x=0.0, line={"color": "black", "dash": "dash", "width": 1})
        fig.update_layout(xaxis=symlog_axis(y[has].tolist(), f"real part ({INDEX})"),
                          yaxis_title=f"{fcol} [Hz]", height=420)
        s.figure("stability-modes", "least stable mode of each design: frequency against "
                                    "real part", fig)
    else:
        s.note("No design has a known frequency of its least stable mode.")


def _coverage(page: Page, space: Any, design: pd.DataFrame, results: pd.DataFrame) -> None:
    import plotly.graph_objects as go

    s = page.section("Design coverage", "coverage")
    state = pd.Series("pending", index=design["point_id"].to_numpy())
    if len(results):
        res = results.set_index("point_id")
        failed = res.index[res["status"] != "ok"]
        state.loc[state.index.intersection(failed)] = "failed"
        okr = res[res["status"] == "ok"]
        if INDEX in okr.columns:
            y = _numeric(okr[INDEX])
            state.loc[okr.index[y > 0]] = "unstable"
            state.loc[okr.index[~(y > 0)]] = "stable"
        else:
            state.loc[okr.index] = "stable"  # "ok" without a stability verdict
    labels = state.to_numpy()
    if INDEX not in results.columns:
        labels = np.where(labels == "stable", "done", labels)
    counts = Counter(labels.tolist())
    s.note("Points by state: " + ", ".join(f"{k} {v}" for k, v in sorted(counts.items())) + ".")
    names = space.names
    fig = go.Figure()
    colours = {**_STATE_COLOURS, "done": _STATE_COLOURS["stable"]}
    for label in ("stable", "done", "unstable", "failed", "pending"):
        sel = labels == label
        if not sel.any():
            continue
        sub = design[sel]
        fig.add_trace(go.Splom(
            dimensions=[{"label": n, "values": sub[n].tolist()} for n in names],
            name=label, text=[f"point {i}" for i in sub["point_id"]],
            marker={"color": colours[label], "size": 5, "opacity": 0.8,
                    "line": {"width": 0}},
            diagonal_visible=len(names) == 1, showupperhalf=False,
        ))
    size = max(380, min(900, 170 * len(names)))
    fig.update_layout(height=size, dragmode="select", hovermode="closest",
                      legend={"orientation": "h", "y": 1.03, "x": 0})
    s.figure("coverage-matrix", "design points, pairwise, by state", fig)


def _output_columns(space: Any, df: pd.DataFrame) -> list[str]:
    skip = set(space.names) | set(space.fixed) | {"point_id", "status", "error", "elapsed_s",
                                                   "attempts"}
    return [c for c in df.columns if c not in skip and not str(c).startswith("_")]


def _outputs(page: Page, space: Any, ok: pd.DataFrame) -> None:
    cols = _output_columns(space, ok) if len(ok) else []
    rows = []
    for c in cols:
        v = _numeric(ok[c])
        fin = v[np.isfinite(v)]
        if not fin.size:
            continue
        rows.append({"output": c, "n": int(fin.size), "min": float(fin.min()),
                     "median": float(np.median(fin)), "max": float(fin.max())})
    if not rows:
        page.absent("Outputs", "No numeric outputs among the finished points.", "outputs")
        return
    page.section("Outputs", "outputs").table(rows, ["output", "n", "min", "median", "max"],
                                             caption="numeric outputs of the finished points")


def _failures(page: Page, space: Any, results: pd.DataFrame, path: Path) -> None:
    import plotly.graph_objects as go

    failed = results[results["status"] != "ok"] if len(results) else results
    if not len(failed):
        page.absent("Failures", "No failed points.", "failures")
        return
    s = page.section("Failures", "failures")
    errors = [(str(e).strip().splitlines() or ["(no message)"])[0][:120]
              if e is not None and e == e else "(no message)" for e in failed["error"]]
    counts = Counter(errors).most_common(15)
    s.note(f"{len(failed)} point(s) failed. Tracebacks are in {path / 'logs/failures.log'}.")
    fig = go.Figure(go.Bar(x=[n for _, n in counts], y=[m for m, _ in counts],
                           orientation="h", marker={"color": _STATE_COLOURS["failed"]}))
    fig.update_layout(height=120 + 28 * len(counts), xaxis_title="points",
                      yaxis={"automargin": True, "autorange": "reversed"})
    s.figure("failures-errors", "failed points by error message", fig)
    cols = ["point_id", *space.names, "attempts", "error"]
    rows = [{c: (r.get(c) if c != "error" else err) for c in cols}
            for r, err in zip(failed.to_dict(orient="records"), errors, strict=True)]
    s.table(rows, cols, caption="failed points")


def _timings(page: Page, results: pd.DataFrame, manifest: dict[str, Any]) -> None:
    import plotly.graph_objects as go

    el = _numeric(results["elapsed_s"]) if len(results) else np.array([])
    if not np.isfinite(el).any():
        page.absent("Timings", "No timings recorded yet.", "timings")
        return
    s = page.section("Timings", "timings")
    t = manifest.get("timings") or {}
    fin = el[np.isfinite(el)]
    s.table([{"points": int(fin.size), "total_s": float(fin.sum()),
              "mean_s": float(fin.mean()), "median_s": float(np.median(fin)),
              "max_s": float(fin.max()), "recorded total_s": t.get("total_s")}],
            caption="wall time per point")
    ok = (results["status"] == "ok").to_numpy()
    fig = go.Figure()
    for name, sel, colour in (("ok", ok, _STATE_COLOURS["stable"]),
                              ("failed", ~ok, _STATE_COLOURS["failed"])):
        vals = el[sel & np.isfinite(el)]
        if vals.size:
            fig.add_trace(go.Histogram(x=vals, name=name, marker={"color": colour},
                                       opacity=0.75))
    fig.update_layout(barmode="overlay", xaxis_title="elapsed per point [s]",
                      yaxis_title="points", height=340)
    s.figure("timings-histogram", "time per point", fig)
    if "_finished_at" in results.columns:
        done = _numeric(results["_finished_at"])
        sel = np.isfinite(done)
        if sel.any():
            order = np.argsort(done[sel])
            t0 = done[sel][order][0]
            workers = results["_worker"].astype(str).to_numpy()[sel][order] \
                if "_worker" in results.columns else np.array(["?"] * int(sel.sum()))
            fig = go.Figure()
            fig.add_trace(go.Scatter(x=done[sel][order] - t0, y=np.arange(1, sel.sum() + 1),
                                     mode="lines", name="finished points",
                                     line={"shape": "hv"}))
            fig.update_layout(xaxis_title="time since the first finished point [s]",
                              yaxis_title="points finished", height=340)
            s.figure("timings-progress", "progress of the runs", fig)
            per_worker = Counter(workers.tolist())
            s.table([{"worker": w, "points": n} for w, n in sorted(per_worker.items())],
                    caption="points per worker")
