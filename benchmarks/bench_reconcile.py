"""Reconciliation with the FE emulator: hidden FE effects, nulls, pairs, effects outside it.

Run as a script (not collected by pytest)::

    OPENBLAS_NUM_THREADS=1 python benchmarks/bench_reconcile.py --cache /tmp/fe-cache \\
        --json docs/data/bench_reconcile.json

**Campaign.** The reference campaign's operating conditions (baseline blade, dry and wet
glass, 1.8 / 2.5 / 2.8 rad/s, arm force 10 N), ``--runs`` rig runs each (default 3), plus
three modal tests (rubber blade modes 1-2, windscreen mode 1): 21 observations, drawn by
**direct FE** (the emulator's exact model, ``FEEmulator.direct_predict``: ``fem.evaluate`` at
the emulator's settings) at friction 1.1 dry / 0.6 wet (off the grid's nodes), noise 0.2 Hz,
held-out groups per operating condition (the default).

**Draws.** Every FE library effect at five strengths evenly over 0.2-1.0 of its range, two
seeds each (10 draws per effect); 20 draws with nothing hidden; two effects hidden together
(``stribeck`` with ``water_film``, ``stribeck`` with ``rubber_temperature``, five draws each);
two effects outside the library, added to the drawn peaks: a speed-dependent shift
(+2 Hz per rad/s above 1.8 rad/s) and an offset on wet glass (-2 Hz), five draws each.

**Follow-up.** A draw whose verdict is ``confounded`` or ``insufficient_data``, or whose
hidden effect the report lists as ``undetectable`` with a proposed measurement, gets that
measurement: ``runs_for_decision`` runs (at least 3, at most 6) at the proposed condition,
drawn by direct FE at the same truth with the next seed, and is reconciled again.

**Rates** (the table of docs/reconcile.md): per effect, named at once, and named once the
proposed measurement is added (only draws that were confounded or undetectable); null draws
named or confounded; pairs with both named; outside effects reported ``unexplained`` or
``ambiguous``; where named, the held-out gap (excess deviance per term) after over before.

**Cost.** The emulator's grids are built once, in parallel (``--jobs`` FE workers), and every
FE record (grid, refinement, direct) is kept in the ``--cache`` folder, so a second run of
the bench, or of one draw, makes no FE run; the draws then run ``--jobs`` at a time, each
with its own emulator on the shared cache (refinement nodes are bisection midpoints, the
same for every draw that needs them, so they are computed once). Each draw's summary is
written to ``<cache>/draws/<name>.json`` as it finishes: an interrupted bench resumes.
Numbers depend on the machine's load (reported: load averages and CPU times).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd

from chatter.atomic import atomic_write_json

TRUTH = {"friction_dry": 1.1, "friction_wet": 0.6}
NOISE_HZ = 0.2
STRENGTH_SHARES = (0.2, 0.4, 0.6, 0.8, 1.0)
PAIRS = (("stribeck", "water_film"), ("stribeck", "rubber_temperature"))
PAIR_SHARES = ((0.4, 0.5), (0.6, 0.8), (0.8, 0.6), (1.0, 1.0), (0.5, 0.9))
OUTSIDE = {"speed_shift": "+2 Hz per rad/s above 1.8 rad/s on every peak",
           "wet_offset": "-2 Hz on every wet peak"}


def conditions(runs: int) -> pd.DataFrame:
    rows = [{"campaign": "bench", "design": "baseline", "glass": g, "speed_rad_s": v,
             "arm_force_n": 10.0, "kind": "operating"}
            for g in ("dry", "wet") for v in (1.8, 2.5, 2.8) for _ in range(runs)]
    rows += [{"campaign": "bench", "design": "baseline", "kind": "modal_test",
              "component": c, "mode": m}
             for c, m in (("rubber_blade", 1), ("rubber_blade", 2), ("windscreen", 1))]
    return pd.DataFrame(rows)


class Direct:
    """The emulator's exact model as a forward model (to draw data from)."""

    def __init__(self, emulator) -> None:
        self.emulator = emulator
        self.effects = emulator.effects
        self.calibration_parameters = emulator.calibration_parameters
        self.instability_scale_per_s = emulator.instability_scale_per_s

    def predict(self, conditions, params, effects):
        return self.emulator.direct_predict(conditions, params, effects)


def draw_specs(n_null: int) -> list[dict]:
    from studies.reconcile.fe_model import fem_effect_specs

    specs = []
    library = fem_effect_specs()
    for e, spec in library.items():
        for k, share in enumerate(STRENGTH_SHARES):
            for seed in (0, 1):
                specs.append({"name": f"{e}-{k}-{seed}", "set": "effect", "hidden":
                              {e: round(share * spec.max_strength, 6)}, "seed": 100 * k + seed})
    for seed in range(n_null):
        specs.append({"name": f"null-{seed}", "set": "null", "hidden": {}, "seed": 1000 + seed})
    for a, b in PAIRS:
        for k, (sa, sb) in enumerate(PAIR_SHARES):
            specs.append({"name": f"{a}+{b}-{k}", "set": "pair", "seed": 2000 + k,
                          "hidden": {a: round(sa * library[a].max_strength, 6),
                                     b: round(sb * library[b].max_strength, 6)}})
    for kind in OUTSIDE:
        for seed in range(5):
            specs.append({"name": f"{kind}-{seed}", "set": "outside", "outside": kind,
                          "hidden": {}, "seed": 3000 + seed})
    return specs


def draw(direct, frame: pd.DataFrame, spec: dict, seed: int) -> pd.DataFrame:
    """Data of one draw: direct FE at the truth, noise, the outside effect if any."""
    from studies.reconcile import synthesize

    data = synthesize(direct, frame, spec["hidden"], params=TRUTH, noise_hz=NOISE_HZ,
                      seed=seed)
    peak = (data["kind"] == "chatter_peak").to_numpy()
    if spec.get("outside") == "speed_shift":
        data.loc[peak, "value_hz"] += 2.0 * (data.loc[peak, "speed_rad_s"] - 1.8)
    elif spec.get("outside") == "wet_offset":
        data.loc[peak & (data["glass"] == "wet").to_numpy(), "value_hz"] -= 2.0
    return data


def summary(result: dict) -> dict:
    keys = ("verdict", "effect", "effects", "partial_effects", "strength", "confounded",
            "insufficient", "ambiguous_between", "conflict", "refinement")
    out = {k: result.get(k) for k in keys}
    out["candidates"] = [{k: c.get(k) for k in ("name", "statistic", "p_holm", "strength",
                                                 "passes", "r2", "confounded_with")}
                         for c in result["candidates"]]
    out["pairs"] = [{k: c.get(k) for k in ("name", "statistic", "p_holm", "strengths",
                                           "supported", "passes")}
                    for c in result.get("pairs", [])[:3]]
    out["undetectable"] = [{k: u.get(k) for k in ("effect", "confounded_with", "r2", "reason")}
                           for u in result["undetectable"]]
    sep = result.get("separating_measurement") or next(
        (u["separating_measurement"] for u in result["undetectable"]
         if "separating_measurement" in u), None)
    out["separating_measurement"] = None if sep is None else {
        k: sep.get(k) for k in ("conditions", "kind", "new_condition",
                                "expected_discrimination", "runs_for_decision", "between")}
    for gap in ("gap_before", "gap_after"):
        out[gap] = {k: result[gap].get(k) for k in (
            "rmse_hz", "chi2_per_n", "stability_agreement", "deviance_per_n", "n_outliers",
            "heldout_rmse_hz", "heldout_deviance_per_n", "heldout_excess_deviance_per_n",
            "gof_p_value", "source")}
    conf = result.get("confirmation")
    out["confirmation"] = None if conf is None else {
        k: conf.get(k) for k in ("confirmed", "statistic_vs_base", "p_adjusted",
                                 "emulator_error_at_fit")}
    out["params_after"] = result["params_after"]["values"]
    out["timings_s"] = result["timings_s"]
    return out


def _follow_up(result: dict, spec: dict) -> dict | None:
    """The proposed measurement of a confounded, insufficient or undetectable verdict."""
    if result["verdict"] in ("confounded", "insufficient_data"):
        return result.get("separating_measurement")
    hidden = set(spec["hidden"])
    for u in result["undetectable"]:
        if u["effect"] in hidden and "separating_measurement" in u:
            return u["separating_measurement"]
    return None


def run_draw(spec: dict, args: dict) -> dict:
    """One draw (and its follow-up), in a worker: its own emulator on the shared cache."""
    from studies.reconcile import ReconcileOptions, reconcile
    from studies.reconcile.emulator import fe_emulator

    out_file = Path(args["cache"]) / "draws" / f"{spec['name']}.json"
    if out_file.exists():
        return json.loads(out_file.read_text())
    em = fe_emulator(args["grid_friction"], args["grid_strength"], cache_dir=args["cache"])
    direct = Direct(em)
    frame = conditions(args["runs"])
    cpu0, wall0 = time.process_time(), time.perf_counter()
    data = draw(direct, frame, spec, spec["seed"])
    result = reconcile(data, em, options=ReconcileOptions(seed=0))
    rec = {"spec": spec, "result": summary(result),
           "wall_s": time.perf_counter() - wall0, "cpu_s": time.process_time() - cpu0}
    proposal = _follow_up(result, spec)
    if proposal is not None and proposal.get("conditions"):
        cond = dict(proposal["conditions"])
        n = int(min(6, max(3, proposal.get("runs_for_decision") or 3)))
        if proposal.get("kind") == "modal_test":
            extra = pd.DataFrame([{**cond, "campaign": "bench", "kind": "modal_test"}] * n)
        else:
            extra = pd.DataFrame([{**cond, "campaign": "bench", "kind": "operating"}] * n)
        more = draw(direct, pd.concat([frame, extra], ignore_index=True), spec, spec["seed"])
        second = reconcile(more, em, options=ReconcileOptions(seed=0))
        rec["follow_up"] = {"added": {**cond, "runs": n, "kind": proposal.get("kind")},
                            "result": summary(second)}
    rec["fe"] = em.stats()
    rec["wall_s_total"] = time.perf_counter() - wall0
    rec["cpu_s_total"] = time.process_time() - cpu0
    atomic_write_json(out_file, json.loads(json.dumps(rec, default=_plain)))
    return rec


def _run_draw_item(item: tuple[dict, dict]) -> dict:
    return run_draw(*item)


def _plain(v):
    if hasattr(v, "item"):
        return v.item()
    if isinstance(v, set | tuple):
        return list(v)
    return str(v)


def _named_all(res: dict, effects) -> bool:
    return res["verdict"] == "named" and set(effects) <= set(res["effects"])


def rates(records: list[dict]) -> dict:
    """The table's rates from the draw records (module docstring)."""
    out: dict = {"effects": {}}
    by_set: dict[str, list] = {}
    for r in records:
        by_set.setdefault(r["spec"]["set"], []).append(r)
    for r in by_set.get("effect", []):
        (e, s), = r["spec"]["hidden"].items()
        row = out["effects"].setdefault(e, {"n": 0, "named": 0, "flagged": 0,
                                            "named_after_follow_up": 0, "wrong_effect": 0,
                                            "gap_ratios": [], "verdicts": {}})
        row["n"] += 1
        res = r["result"]
        row["verdicts"][res["verdict"]] = row["verdicts"].get(res["verdict"], 0) + 1
        if _named_all(res, [e]):
            row["named"] += 1
            before = res["gap_before"]["heldout_excess_deviance_per_n"]
            after = res["gap_after"]["heldout_excess_deviance_per_n"]
            if before and after is not None and before > 0:
                row["gap_ratios"].append(after / before)
        elif res["verdict"] == "named":
            row["wrong_effect"] += 1
        if "follow_up" in r:
            row["flagged"] += 1
            if _named_all(r["follow_up"]["result"], [e]):
                row["named_after_follow_up"] += 1
    for row in out["effects"].values():
        row["named_or_after_follow_up"] = (row["named"] + row["named_after_follow_up"]) / row["n"]
        g = row.pop("gap_ratios")
        row["gap_ratio_median"] = float(np.median(g)) if g else None
        row["gap_ratio_max"] = float(np.max(g)) if g else None
    nulls = by_set.get("null", [])
    out["null"] = {"n": len(nulls), "named_or_confounded": sum(
        r["result"]["verdict"] in ("named", "confounded") for r in nulls),
        "verdicts": _count(nulls)}
    pairs = by_set.get("pair", [])
    out["pairs"] = {"n": len(pairs), "both_named": sum(
        _named_all(r["result"], r["spec"]["hidden"]) for r in pairs), "verdicts": _count(pairs)}
    outside = by_set.get("outside", [])
    out["outside"] = {"n": len(outside), "unexplained_or_ambiguous": sum(
        r["result"]["verdict"] in ("unexplained", "ambiguous") for r in outside),
        "named": sum(r["result"]["verdict"] == "named" for r in outside),
        "verdicts": _count(outside)}
    return out


def _count(records) -> dict:
    c: dict[str, int] = {}
    for r in records:
        c[r["result"]["verdict"]] = c.get(r["result"]["verdict"], 0) + 1
    return c


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=3, help="rig runs per condition")
    ap.add_argument("--grid-friction", type=int, default=4)
    ap.add_argument("--grid-strength", type=int, default=3)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--null", type=int, default=20, help="null draws")
    ap.add_argument("--only", default=None, help="comma-separated draw sets or names")
    ap.add_argument("--cache", default="/tmp/bench-reconcile-cache")
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)
    if os.environ.get("OPENBLAS_NUM_THREADS") != "1":
        print("note: set OPENBLAS_NUM_THREADS=1 for comparable numbers", file=sys.stderr)

    from studies.reconcile.emulator import fe_emulator, joblib_map
    from studies.reconcile.fe_model import fem_effect_specs

    cache = Path(args.cache)
    cache.mkdir(parents=True, exist_ok=True)
    load_before = os.getloadavg()
    t_all = time.perf_counter()
    specs = draw_specs(args.null)
    if args.only:
        keep = set(args.only.split(","))
        specs = [s for s in specs if s["set"] in keep or s["name"] in keep]
    # 1. the grids of every condition and effect, once, in parallel (then cached)
    em = fe_emulator(args.grid_friction, args.grid_strength, cache_dir=cache,
                     map=joblib_map(args.jobs), progress=True)
    frame = conditions(args.runs)
    start = time.perf_counter()
    em.build(frame, list(fem_effect_specs()))
    build = {"wall_s": time.perf_counter() - start, **em.stats()}
    # 2. the truths of every draw by direct FE, in parallel
    direct = Direct(em)
    start = time.perf_counter()
    geometry = frame.assign(neck_width_mm=1.0, neck_height_mm=1.0, shoulder_edge_mm=0.0)
    truths = {json.dumps(s["hidden"], sort_keys=True): s["hidden"] for s in specs}
    for hidden in truths.values():
        direct.predict(geometry, TRUTH, hidden)
    truth_build = {"wall_s": time.perf_counter() - start,
                   "n_truths": len(truths), "n_direct_runs": em.stats()["n_direct_runs"]}
    # 3. the draws, --jobs at a time, each with its own emulator on the shared cache
    opts = {"cache": str(cache), "grid_friction": args.grid_friction,
            "grid_strength": args.grid_strength, "runs": args.runs}
    start = time.perf_counter()
    records = []
    # the draws on the emulator's own worker pool (doe.backends.loky_map: a joblib Parallel
    # would try to take over that reusable loky executor and fail)
    for k, rec in enumerate(joblib_map(args.jobs)(_run_draw_item, [(s, opts) for s in specs])):
        records.append(rec)
        res = rec["result"]
        follow = rec.get("follow_up", {}).get("result", {}).get("verdict")
        print(f"[{k + 1}/{len(specs)}] {rec['spec']['name']}: {res['verdict']} "
              f"{res['effects'] or ''}{' -> ' + follow if follow else ''} "
              f"({rec['wall_s_total']:.0f} s)", file=sys.stderr, flush=True)
    draws_wall = time.perf_counter() - start
    out = {
        "machine": {"cpus": os.cpu_count(), "load_before": load_before,
                    "load_after": os.getloadavg(), "jobs": args.jobs},
        "campaign": {"n_observations": int(len(frame)), "truth": TRUTH, "noise_hz": NOISE_HZ,
                     "runs": args.runs, "outside": OUTSIDE},
        "grid": {"n_friction": args.grid_friction, "n_strength": args.grid_strength},
        "time_s": {"grid_build": build, "truths": truth_build, "draws_wall": draws_wall,
                   "draws_cpu_sum": float(sum(r["cpu_s_total"] for r in records)),
                   "draw_wall_median": float(np.median([r["wall_s_total"] for r in records])),
                   "draw_cpu_median": float(np.median([r["cpu_s_total"] for r in records])),
                   "total_wall": time.perf_counter() - t_all},
        "rates": rates(records),
        "draws": records,
    }
    text = json.dumps(out, indent=2, default=_plain)
    print(json.dumps({k: out[k] for k in ("machine", "time_s", "rates")}, indent=2,
                     default=_plain))
    if args.json:
        atomic_write_json(args.json, json.loads(text))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
