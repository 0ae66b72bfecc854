"""Reconciliation with the FE emulator: one synthetic campaign of about 20 observations.

Run as a script (not collected by pytest)::

    OPENBLAS_NUM_THREADS=1 python benchmarks/bench_reconcile.py \
        --cache /tmp/fe-cache --json docs/data/bench_reconcile.json

1. **Data**: the operating conditions of the reference campaign B (baseline blade, dry and
   wet glass, 1.8 / 2.5 / 2.8 rad/s, arm force 10 N), ``--runs`` rig runs each (default 3),
   plus three modal tests (rubber blade modes 1-2, windscreen mode 1): 21 observations,
   drawn by **direct FE** (``fem.evaluate``, the emulator's settings) at friction 1.1 dry /
   0.6 wet (off the grid's nodes) with a hidden library effect (default ``stribeck`` 0.5),
   noise 0.2 Hz.
2. **Reconciliation** with ``fem:emulator`` (grid ``--grid-friction`` x ``--grid-strength``,
   every candidate of the FE effect library, ``--jobs`` FE workers, a cold cache): wall time
   split into direct FE (data), emulator building (FE runs), interpolation, statistics.
3. **Emulator error**: the emulator at the true parameters and strength against the direct
   FE records of the data (every mode below 100 Hz, the instability index); and, when an
   effect is named, the additive two-effect approximation against direct FE at one point.

Held-out groups: campaign / glass / speed (``_group_by_speed``), not the schema's default
campaign / design / glass. With one design the default gives two groups, dry and wet, and a
fold that holds out all wet runs has nothing left to fit ``friction_wet`` on: its held-out
error then depends on where the refit happened to start (a run named the hidden effect, the
next, with FE records 1e-5 apart, did not). Holding out one speed at a time keeps both
friction coefficients informed by the other speeds.

The conditions are the reference campaign's on purpose: the cold grid built here is what
``chatter reconcile ../shared/reference`` then reuses (``--cache``). Prints a JSON summary and
writes it to ``--json PATH``. Numbers depend on the machine's load (reported).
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


def _conditions(runs: int) -> pd.DataFrame:
    rows = [{"campaign": "bench", "design": "baseline", "glass": g, "speed_rad_s": v,
             "arm_force_n": 10.0, "kind": "operating"}
            for g in ("dry", "wet") for v in (1.8, 2.5, 2.8) for _ in range(runs)]
    rows += [{"campaign": "bench", "design": "baseline", "kind": "modal_test",
              "component": c, "mode": m}
             for c, m in (("rubber_blade", 1), ("rubber_blade", 2), ("windscreen", 1))]
    return pd.DataFrame(rows)


class _Records:
    """Direct FE records computed once (in parallel), kept in ``folder`` (resumable)."""

    def __init__(self, mapper, folder: Path):
        self.mapper = mapper
        self.folder = folder
        self.records: dict[str, dict] = {}
        self.fe_time_s = 0.0

    def _file(self, p) -> Path:
        import hashlib

        return self.folder / f"{hashlib.sha256(_k(p).encode()).hexdigest()[:32]}.json"

    def compute(self, points: list[dict]) -> None:
        from fem import evaluate

        todo = []
        for p in points:
            if _k(p) in self.records:
                continue
            if self._file(p).exists():
                self.records[_k(p)] = json.loads(self._file(p).read_text())
            elif p not in todo:
                todo.append(p)
        start = time.perf_counter()
        for p, r in zip(todo, self.mapper(evaluate, todo), strict=True):
            self.records[_k(p)] = r
            atomic_write_json(self._file(p), r)
        self.fe_time_s += time.perf_counter() - start

    def __call__(self, p):
        if _k(p) not in self.records:  # not foreseen: computed here, serially
            self.compute([p])
        return self.records[_k(p)]


def _k(p) -> str:
    return json.dumps(p, sort_keys=True)


def _direct(records: _Records):
    from studies.reconcile.emulator import FE_CHATTER_BAND_HZ, FE_FIXED, FEComponentModes
    from studies.reconcile.fe_model import EvaluatorModel, fem_effect_specs

    return EvaluatorModel(records, effects=fem_effect_specs(), fixed=FE_FIXED,
                          component_modes=FEComponentModes("coarse"),
                          band_hz=FE_CHATTER_BAND_HZ, name="fem:evaluate")


def _points(model, frame: pd.DataFrame, params: dict, effects: dict) -> list[dict]:
    from studies.reconcile.model import check_effects, check_params

    p, s = check_params(model, params), check_effects(model, effects)
    return [model._point(r, p, s) for r in frame.to_dict("records")
            if r.get("kind") != "modal_test"]


def _emulator_error(emulator, records: _Records, direct, frame, params, effects) -> dict:
    """Emulator vs direct FE in the chatter band: every direct mode there against the nearest
    emulated one (Hz), and the instability index (1/s), per distinct condition."""
    from studies.reconcile.emulator import band_summary

    operating = frame[frame["kind"] != "modal_test"].drop_duplicates(
        ["glass", "speed_rad_s", "arm_force_n"]).reset_index(drop=True)
    pred = emulator.predict(operating, params, effects)
    points = _points(direct, operating, params, effects)
    records.compute(points)
    df, dr = [], []
    per = []
    for i, p in enumerate(points):
        rec = records(p)
        _, index, _, f_true, _ = band_summary(rec["mode_frequencies_hz"],
                                              rec["mode_real_parts"], emulator.band_hz)
        f_em = np.array(pred["mode_frequencies_hz"].iloc[i])
        errs = [float(np.min(np.abs(f_em - f))) if f_em.size else float("nan")
                for f in f_true]
        df += errs
        dr.append(abs(float(pred["instability_index"].iloc[i]) - index))
        per.append({"glass": p["glass"], "speed_rad_s": p["speed_rad_s"],
                    "fe_instability_per_s": index,
                    "emulator_instability_per_s": float(pred["instability_index"].iloc[i]),
                    "max_freq_error_hz": max(errs, default=float("nan"))})
    return {"n_conditions": len(points), "params": params, "effects": effects,
            "freq_abs_error_hz": {"median": float(np.nanmedian(df)), "max": float(np.nanmax(df)),
                                  "n_modes": len(df)},
            "instability_abs_error_per_s": {"median": float(np.median(dr)),
                                            "max": float(np.max(dr))},
            "per_condition": per}


def _group_by_speed(data: pd.DataFrame) -> pd.DataFrame:
    """Held-out group of every operating row: campaign / glass / speed (module docstring)."""
    data = data.copy()
    op = (data["kind"] != "modal_test").to_numpy()
    data.loc[op, "group"] = (data.loc[op, "campaign"].astype(str) + "/"
                             + data.loc[op, "glass"].astype(str) + "/"
                             + data.loc[op, "speed_rad_s"].map("{:g}".format))
    return data


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--effect", default="stribeck")
    ap.add_argument("--strength", type=float, default=0.5)
    ap.add_argument("--runs", type=int, default=3, help="rig runs per condition")
    ap.add_argument("--grid-friction", type=int, default=3)
    ap.add_argument("--grid-strength", type=int, default=2)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--seed", type=int, default=3)
    ap.add_argument("--cache", default=None, help="FE record cache (default: a fresh one)")
    ap.add_argument("--null", action="store_true",
                    help="also reconcile a draw with nothing hidden (reuses the grids)")
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)
    if os.environ.get("OPENBLAS_NUM_THREADS") != "1":
        print("note: set OPENBLAS_NUM_THREADS=1 for comparable numbers", file=sys.stderr)

    from studies.reconcile import ReconcileOptions, reconcile, synthesize
    from studies.reconcile.emulator import fe_emulator, joblib_map

    mapper = joblib_map(args.jobs)
    cache = Path(args.cache or f"/tmp/bench-reconcile-{os.getpid()}")
    truth = {"friction_dry": 1.1, "friction_wet": 0.6}
    t_all = time.perf_counter()
    load_before = os.getloadavg()

    records = _Records(mapper, cache / "direct")
    direct = _direct(records)
    conditions = _conditions(args.runs)
    hidden = {args.effect: args.strength}
    # the data: direct FE at the distinct operating points, in parallel, then drawn
    geometry = conditions.assign(neck_width_mm=1.0, neck_height_mm=1.0, shoulder_edge_mm=0.0)
    records.compute(_points(direct, geometry, truth, hidden))
    data = _group_by_speed(synthesize(direct, conditions, hidden, params=truth, noise_hz=0.2,
                                      seed=args.seed))
    t_data = records.fe_time_s

    emulator = fe_emulator(args.grid_friction, args.grid_strength, cache_dir=cache, map=mapper)
    start = time.perf_counter()
    result = reconcile(data, emulator, options=ReconcileOptions(seed=0))
    t_reconcile = time.perf_counter() - start
    fe = emulator.stats()
    t = result["timings_s"]
    out = {
        "machine": {"cpus": os.cpu_count(), "load_before": load_before,
                    "load_after": os.getloadavg(), "jobs": args.jobs},
        "data": {"n_observations": int(len(data)), "kinds": data["kind"].value_counts().to_dict(),
                 "hidden": hidden, "truth": truth, "noise_hz": 0.2, "seed": args.seed,
                 "direct_fe_s": t_data, "n_direct_fe": len(records.records)},
        "observations": json.loads(data.to_json(orient="records")),
        "grid": {"n_friction": args.grid_friction, "n_strength": args.grid_strength},
        "reconcile": {"verdict": result["verdict"], "effect": result["effect"],
                      "strength": result["strength"],
                      "candidates": [{k: c.get(k) for k in ("name", "statistic", "p_value",
                                                            "p_holm", "strength",
                                                            "heldout_rmse_hz", "passes")}
                                     for c in result["candidates"]],
                      "gap_before": result["gap_before"], "gap_after": result["gap_after"],
                      "params_after": result["params_after"]["values"]},
        "time_s": {"reconcile_wall": t_reconcile, "fe_build_wall": fe["fe_time_s"],
                   "fe_build_cpu": fe["fe_cpu_time_s"], "n_fe_runs": fe["n_fe_runs"],
                   "n_cache_hits": fe["n_cache_hits"],
                   "interpolation": t["model"] - fe["fe_time_s"],
                   "statistics": t["statistics"], "n_predictions": t["n_model_evaluations"],
                   "direct_fe_data": t_data},
    }
    out["emulator_error_at_truth"] = _emulator_error(emulator, records, direct, conditions,
                                                     truth, hidden)
    named = result["effect"]
    if named:
        other = "curved_glass" if named != "curved_glass" else "stribeck"
        strength = result["strength"][named]["value"]
        two = {named: strength, other: 0.5 * emulator.effects[other].max_strength}
        check = _emulator_error(emulator, records, direct, conditions.iloc[[0]],
                                result["params_after"]["values"], two)
        out["two_effect_check"] = check
    if args.null:
        records.compute(_points(direct, geometry, truth, {}))
        null = _group_by_speed(synthesize(direct, conditions, {}, params=truth, noise_hz=0.2,
                                          seed=args.seed))
        start = time.perf_counter()
        rn = reconcile(null, emulator, options=ReconcileOptions(seed=0))
        out["null"] = {"verdict": rn["verdict"], "effect": rn["effect"],
                       "smallest_p_holm": min((c["p_holm"] for c in rn["candidates"]),
                                              default=None),
                       "wall_s": time.perf_counter() - start,
                       "n_fe_runs": emulator.stats()["n_fe_runs"] - fe["n_fe_runs"]}
    out["time_s"]["total_wall"] = time.perf_counter() - t_all
    text = json.dumps(out, indent=2, default=float)
    print(text)
    if args.json:
        atomic_write_json(args.json, json.loads(text))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
