"""The reconciliation report: JSON (for machines), markdown and a static HTML page (for people).

All three are rendered from the one result dict of :func:`studies.reconcile.reconcile` and
written atomically (:mod:`chatter.atomic`), so a crash never leaves half a report.
"""

from __future__ import annotations

import html
import json
import math
from pathlib import Path

from chatter.atomic import atomic_write_text

__all__ = ["render_markdown", "to_json", "write_report"]

_GAP_ROWS = (
    ("rmse_hz", "frequency RMSE (Hz)"),
    ("chi2_per_n", "chi2 / N (frequencies)"),
    ("stability_agreement", "chatter / no-chatter agreement"),
    ("heldout_rmse_hz", "held-out frequency RMSE (Hz)"),
    ("heldout_chi2_per_n", "held-out chi2 / N"),
    ("gof_p_value", "goodness-of-fit p"),
)


def _clean(obj):
    """JSON-safe copy: NaN/inf -> None, numpy scalars -> Python, tuples -> lists."""
    if isinstance(obj, dict):
        return {str(k): _clean(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_clean(v) for v in obj]
    if hasattr(obj, "item") and not isinstance(obj, str):
        obj = obj.item()
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def to_json(result: dict) -> str:
    """The result as strict JSON text (no NaN)."""
    return json.dumps(_clean(result), indent=2, allow_nan=False) + "\n"


def _fmt(v, digits: int = 3) -> str:
    if v is None:
        return "-"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        if not math.isfinite(v):
            return "-"
        return f"{v:.{digits}g}" if abs(v) < 1e4 else f"{v:.3e}"
    return str(v)


def _measurement(sep: dict | None) -> str:
    """One line: where to measure next, why (expected discrimination) and what each
    hypothesis predicts there."""
    if not sep or not sep.get("conditions"):
        return "no candidate measurement separates them"
    cond = ", ".join(f"{k}={_fmt(v)}" for k, v in sep["conditions"].items()
                     if k not in ("neck_width_mm", "neck_height_mm", "shoulder_edge_mm"))
    kind = "a modal test" if sep.get("kind") == "modal_test" else "a rig run"
    new = ", a new condition" if sep.get("new_condition") else ""
    pred = "; ".join(
        f"{label}: {_fmt(p.get('frequency_hz'))} Hz, growth {_fmt(p.get('instability_per_s'))} 1/s"
        for label, p in (sep.get("prediction") or {}).items())
    runs = sep.get("runs_for_decision")
    return (f"{kind} at {cond}{new} (expected discrimination "
            f"{_fmt(sep.get('expected_discrimination'))} per run, "
            f"{_fmt(runs)} run(s) to decide; predicted {pred})")


def _headline(result: dict) -> str:
    verdict = result["verdict"]
    sep = result.get("separating_measurement")
    if verdict == "named":
        parts = []
        for name in result["effects"]:
            s = result["strength"][name]
            lo, hi = s["interval"]
            parts.append(f"**{name}** (strength {_fmt(s['value'])}, 95 % interval "
                         f"{_fmt(lo)}-{_fmt(hi)} {s['unit']})")
        return "Named " + " and ".join(parts) + "."
    if verdict == "ambiguous":
        a, b = result["ambiguous_between"]
        return (f"Ambiguous between **{a}** and **{b}**; the measurement that "
                f"separates them best: {_measurement(sep)}.")
    if verdict == "confounded":
        c = result["confounded"]
        lo, hi = c["interval"]
        return (f"Confounded: **{c['effect']}** improves the fit, but its strength "
                f"trades off against **{c['with']}** (correlation {_fmt(c['correlation'])}; "
                f"strength {_fmt(c['strength'])}, profile interval {_fmt(lo)}-{_fmt(hi)}), "
                f"so this campaign cannot tell them apart. The measurement that would: "
                f"{_measurement(sep)}.")
    if verdict == "insufficient_data":
        c = result["insufficient"]
        return (f"Insufficient data: **{c['effect']}** is significant, but "
                f"{c['reason']}. The measurement that would decide: {_measurement(sep)}.")
    if verdict == "unexplained":
        partial = result.get("partial_effects") or []
        extra = f" (partly reduced by {', '.join(partial)})" if partial else ""
        return ("Unexplained: a significant gap remains that no candidate effect "
                f"closes{extra}.")
    return "None: no significant disagreement between model and measurements."


def _undetectable(result: dict) -> list[str]:
    rows = result.get("undetectable") or []
    if not rows:
        return []
    lines = ["", "## What this campaign cannot detect", ""]
    for u in rows:
        line = f"* {u['effect']}: {u['reason']}"
        if u.get("separating_measurement"):
            line += f"; to expose it: {_measurement(u['separating_measurement'])}"
        lines.append(line)
    return lines


def render_markdown(result: dict) -> str:
    """A one-page markdown report."""
    lines = [f"# Reconciliation: model `{result.get('model', '?')}` vs "
             f"{result['n_observations']} observations", "", "## Verdict", "",
             _headline(result), "",
             "## Gap before and after", "", "| metric | before | after |", "|---|---|---|"]
    for key, label in _GAP_ROWS:
        lines.append(f"| {label} | {_fmt(result['gap_before'].get(key))} | "
                     f"{_fmt(result['gap_after'].get(key))} |")
    lines += ["", "## Calibrated parameters", "", "| parameter | before | after |",
              "|---|---|---|"]
    before, after = result["params_before"]["values"], result["params_after"]["values"]
    for name in before:
        lines.append(f"| {name} | {_fmt(before[name])} | {_fmt(after.get(name))} |")
    for r in result["rounds"]:
        given = ", ".join(r["given"]) or "base model"
        lines += ["", f"## Candidates, round {r['round']} (given: {given})", "",
                  "| effect | LR statistic | p | p (Holm) | strength | held-out RMSE (Hz) "
                  "| passes |", "|---|---|---|---|---|---|---|"]
        for c in r["candidates"]:
            lines.append(f"| {c['name']} | {_fmt(c['statistic'])} | {_fmt(c['p_value'])} | "
                         f"{_fmt(c['p_holm'])} | {_fmt(c['strength'])} | "
                         f"{_fmt(c.get('heldout_rmse_hz'))} | {_fmt(c['passes'])} |")
        if r.get("pairs"):
            lines += ["", f"## Pairs, round {r['round']} (Holm over singles and pairs)", "",
                      "| effects | LR statistic | p (Holm) | strengths | each adds to the "
                      "other | passes |", "|---|---|---|---|---|---|"]
            for c in r["pairs"][:5]:
                strengths = ", ".join(f"{_fmt(v)}" for v in c["strengths"].values())
                lines.append(f"| {c['name']} | {_fmt(c['statistic'])} | {_fmt(c['p_holm'])} | "
                             f"{strengths} | {_fmt(c['supported'])} | {_fmt(c['passes'])} |")
    lines += _undetectable(result)
    if result.get("calibration_targets"):
        lines += ["", f"{len(result['calibration_targets'])} rows are calibration targets of "
                  "the model (fitted, not counted as agreement): " + ", ".join(
                      f"{r['component'] or r['kind']}"
                      + (f" mode {_fmt(r['mode'])}" if r.get("mode") else "")
                      + f" {_fmt(r['value_hz'])} Hz" for r in result["calibration_targets"])]
    lines += ["", "## Where the base model disagrees (standardised residuals)", "",
              "| covariate | test | p (Holm) | significant |", "|---|---|---|---|"]
    for t in result["localisation_before"]:
        lines.append(f"| {t['covariate']} | {t['test']} | {_fmt(t['p_holm'])} | "
                     f"{_fmt(t['significant'])} |")
    if result.get("residuals"):
        lines += ["", "## Residuals per observation (standardised: observed minus predicted, "
                  "over sigma)", "",
                  "| observation | observed Hz | predicted Hz before | z before | stability "
                  "agrees before | predicted Hz after | z after | stability agrees after | "
                  "outlier after | calibration target |",
                  "|---|---|---|---|---|---|---|---|---|---|"]
        for r in result["residuals"]:
            lines.append(
                f"| {r['label']} | {_fmt(r.get('observed_hz'))} | "
                f"{_fmt(r.get('predicted_hz_before'))} | {_fmt(r.get('z_before'))} | "
                f"{_fmt(r.get('stability_agrees_before'))} | "
                f"{_fmt(r.get('predicted_hz_after'))} | {_fmt(r.get('z_after'))} | "
                f"{_fmt(r.get('stability_agrees_after'))} | {_fmt(r.get('outlier_after'))} | "
                f"{_fmt(r.get('calibration_target'))} |")
    if result.get("ignored_rows"):
        lines += ["", f"{len(result['ignored_rows'])} rows ignored (the model cannot predict "
                  "them): " + ", ".join(f"{r['component']} mode {_fmt(r['mode'])}"
                                         for r in result["ignored_rows"])]
    t = result["timings_s"]
    lines += ["", f"Time: {_fmt(t['total'])} s total, {_fmt(t['model'])} s in the model "
              f"({t['n_model_evaluations']} evaluations), {_fmt(t['statistics'])} s statistics."]
    if "fe" in t:  # an emulator: FE runs (grids, refinement, direct)
        lines += [f"FE runs of the emulator: {t['n_fe_runs']} ({_fmt(t['fe'])} s wall), "
                  f"{t['n_fe_cache_hits']} records from the cache, {t['n_conditions']} "
                  f"operating conditions; interpolation {_fmt(t['interpolation'])} s."]
    left_out = result.get("untrusted_nodes") or []
    if left_out:
        lines += [f"{len(left_out)} FE grid records left out of the emulator's interpolation "
                  "(not a steady sliding state): " + "; ".join(
                      f"{n['glass']} {_fmt(n['speed_rad_s'])} rad/s {_fmt(n['arm_force_n'])} N "
                      f"friction {_fmt(n['friction'])}"
                      + (f" {n['effect']} {_fmt(n['strength'])}" if n["effect"] else "")
                      + f": {n['reason']}" for n in left_out)]
    if t.get("n_unbracketed_predictions"):
        lines += [f"{t['n_unbracketed_predictions']} emulator predictions had no trusted grid "
                  "node around them (infinite model error: uninformative)."]
    lines += [""]
    return "\n".join(lines)


def _html(markdown: str) -> str:
    """A static page: the markdown's tables as HTML tables, the rest as paragraphs."""
    body, table = [], []

    def flush() -> None:
        if table:
            rows = [r for r in table if not set(r.replace("|", "").strip()) <= {"-"}]
            cells = [[html.escape(c.strip()) for c in r.strip("|").split("|")] for r in rows]
            head = "".join(f"<th>{c}</th>" for c in cells[0])
            rest = "".join("<tr>" + "".join(f"<td>{c}</td>" for c in r) + "</tr>"
                           for r in cells[1:])
            body.append(f"<table><tr>{head}</tr>{rest}</table>")
            table.clear()

    for line in markdown.splitlines():
        if line.startswith("|"):
            table.append(line)
            continue
        flush()
        text = html.escape(line).replace("**", "")
        if line.startswith("# "):
            body.append(f"<h1>{text[2:]}</h1>")
        elif line.startswith("## "):
            body.append(f"<h2>{text[3:]}</h2>")
        elif line.strip():
            body.append(f"<p>{text}</p>")
    flush()
    style = ("body{font-family:sans-serif;max-width:60em;margin:2em auto}"
             "table{border-collapse:collapse}td,th{border:1px solid #ccc;padding:2px 8px}")
    return (f"<!doctype html><html><head><meta charset='utf-8'><title>Reconciliation</title>"
            f"<style>{style}</style></head><body>{''.join(body)}</body></html>\n")


def write_report(result: dict, out_dir: str | Path, stem: str = "reconcile") -> dict[str, Path]:
    """Write ``<stem>.json``, ``<stem>.md`` and ``<stem>.html`` into ``out_dir`` atomically.

    The HTML is the dashboard page (``dashboards.reconcile_page``: the verdict, the gap
    before and after with each unit on its own axis, every observation's residual before
    and after, the candidates); without plotly (the ``dashboards`` extra) it is the
    markdown's tables as a static page, which says so.
    """
    out = Path(out_dir)
    markdown = render_markdown(result)
    paths = {
        "json": atomic_write_text(out / f"{stem}.json", to_json(result)),
        "markdown": atomic_write_text(out / f"{stem}.md", markdown),
    }
    try:
        import json as _json

        from dashboards import reconcile_page

        page = reconcile_page(_json.loads(to_json(result)))
        paths["html"] = page.write(out / f"{stem}.html")
    except ImportError:
        paths["html"] = atomic_write_text(
            out / f"{stem}.html", _html(markdown + "\n(Static page: install the dashboards "
                                        "extra, plotly, for the figures.)\n"))
    return paths
