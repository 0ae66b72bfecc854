"""The time-domain run against the CEA over the five-parameter space (docs/simulate.md).

    OPENBLAS_NUM_THREADS=1 python benchmarks/study_simulate_agreement.py \
        --n 104 --out runs/agreement [--fidelity coarse] [--duration-s 1.5] [--jobs 2]
        [--perturbation-m-s V] [--summarise-only]

Sweeps ``doe/examples/wiper_simulate.toml`` (an optimised Latin hypercube, seed 0) through
``fem:evaluate_simulated`` with the platform's own resumable sweep runner (rerunning
continues), then compares, on the trusted points (converged preload, stable steady sliding):

* CEA-stable designs decay, CEA-unstable ones grow (the sign of ``growth_rate_1_s`` against
  the sign of the CEA's ``instability_index``) and the ``chatter`` verdict;
* the growth rate against the largest real part (relative error, its median and 90th
  percentile), and the share of designs within 5 %;
* runs that did not complete (the contact Newton failed) are counted and left out;
* which root wins the limit cycle: the CEA root nearest the simulated dominant frequency
  (full band), and whether it is the root with the largest real part, the nearest unstable
  root to the simulated peak (the reconcile pairing), or neither.

Writes ``docs/data/simulate_agreement.json`` (every point's figures and the summary) and
prints the summary as markdown for the docs page.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path

import numpy as np

from chatter.atomic import atomic_write_json

SPACE = Path(__file__).resolve().parents[1] / "doe" / "examples" / "wiper_simulate.toml"


def _list(v) -> list[float]:
    if isinstance(v, str):
        v = json.loads(v)
    return [float(x) for x in (v or [])]


def _float(v) -> float | None:
    return None if v is None or not math.isfinite(float(v)) else float(v)


def compare_row(row: dict) -> dict:
    """One design's CEA-versus-run figures (see the module docstring)."""
    f = np.array(_list(row["mode_frequencies_hz"]))
    r = np.array(_list(row["mode_real_parts"]))
    index = float(row["instability_index"])
    rate = row.get("growth_rate_1_s")
    rate = None if rate is None or not math.isfinite(float(rate)) else float(rate)
    out = {
        "instability_index": index,
        "growth_rate_1_s": rate,
        "cea_unstable": index > 0,
        "grows": None if rate is None else rate > 0,
        "chatter": bool(row["chatter"]),
        # None where the run stopped at the end of its linear phase (--stop-at-onset)
        "amplitude_m_s2": _float(row.get("amplitude_m_s2")),
        "stick_fraction": _float(row.get("stick_fraction")),
        "separation_fraction": _float(row.get("separation_fraction")),
        "stopped_at_onset": bool(row.get("stopped_at_onset", False)),
        "nonlinear_onset_s": _float(row.get("nonlinear_onset_s")),
        "relative_error": None if rate is None or index == 0 else (rate - index) / abs(index),
    }
    # the run integrates every root of the reduced model, also those above the CEA's band;
    # what its step lets a linear run grow at is the CEA's prediction for it
    out["unstable_above_band"] = int(row.get("cea_unstable_above_band") or 0)
    out["above_band_largest_real_part_1_s"] = _float(
        row.get("cea_above_band_largest_real_part_1_s"))
    out["above_band_largest_real_part_hz"] = _float(
        row.get("cea_above_band_largest_real_part_hz"))
    step = _float(row.get("cea_step_growth_1_s"))
    out["step_growth_1_s"] = step
    out["step_growth_hz"] = _float(row.get("cea_step_growth_hz"))
    out["relative_error_step_growth"] = (
        None if rate is None or step is None or step == 0 else (rate - step) / abs(step))
    fsim = _float(row.get("dominant_frequency_full_band_hz"))
    out["simulated_frequency_hz"] = fsim
    if fsim is None or not len(f) or not out["chatter"]:
        return out
    near = int(np.argmin(np.abs(f - fsim)))
    lead = int(np.argmax(r))
    unstable = np.flatnonzero(r > 0)
    out.update({
        "winning_root_hz": float(f[near]),
        "winning_root_real_part": float(r[near]),
        "winning_root_offset_hz": float(fsim - f[near]),
        "largest_real_part_root_hz": float(f[lead]),
        "winner_is_largest_real_part": near == lead,
        "winner_rank_by_real_part": int(np.sum(r > r[near])) + 1,
        "n_unstable_roots": int(len(unstable)),
    })
    if len(unstable):
        pair = unstable[np.argmin(np.abs(f[unstable] - fsim))]
        out["nearest_unstable_root_hz"] = float(f[pair])
        out["nearest_unstable_is_winner"] = int(pair) == near
    return out


def _pct(a, q) -> float | None:
    return None if not len(a) else float(np.percentile(a, q))


def summarise(points: list[dict]) -> dict:
    cea_u = [p for p in points if p["cea_unstable"] and p["grows"] is not None]
    cea_s = [p for p in points if not p["cea_unstable"] and p["grows"] is not None]
    err = np.array([p["relative_error"] for p in cea_u if p["relative_error"] is not None])
    chat = [p for p in points if p["chatter"] and "winning_root_hz" in p]
    inband = [p for p in cea_u if not p["unstable_above_band"]]
    above = [p for p in cea_u if p["unstable_above_band"]]
    err_in = np.array([p["relative_error"] for p in inband if p["relative_error"] is not None])
    err_step = np.array([p["relative_error_step_growth"] for p in cea_u
                         if p["relative_error_step_growth"] is not None])
    err_step_above = np.array([p["relative_error_step_growth"] for p in above
                               if p["relative_error_step_growth"] is not None])
    return {
        "n_points": len(points),
        "cea_unstable": len(cea_u),
        "cea_unstable_grow": sum(p["grows"] for p in cea_u),
        "cea_unstable_chatter": sum(p["chatter"] for p in cea_u),
        "cea_stable": len(cea_s),
        "cea_stable_decay": sum(not p["grows"] for p in cea_s),
        "cea_stable_chatter": sum(p["chatter"] for p in cea_s),
        "growth_relative_error_median": _pct(np.abs(err), 50),
        "growth_relative_error_p90": _pct(np.abs(err), 90),
        "growth_within_5_percent": float(np.mean(np.abs(err) <= 0.05)) if len(err) else None,
        "growth_bias_median": _pct(err, 50),
        "with_unstable_roots_above_band": len(above),
        "growth_relative_error_median_no_roots_above_band": _pct(np.abs(err_in), 50),
        "growth_relative_error_p90_no_roots_above_band": _pct(np.abs(err_in), 90),
        "growth_within_5_percent_no_roots_above_band":
            float(np.mean(np.abs(err_in) <= 0.05)) if len(err_in) else None,
        "growth_relative_error_median_step_growth": _pct(np.abs(err_step), 50),
        "growth_relative_error_p90_step_growth": _pct(np.abs(err_step), 90),
        "growth_within_5_percent_step_growth":
            float(np.mean(np.abs(err_step) <= 0.05)) if len(err_step) else None,
        "growth_relative_error_median_step_growth_roots_above_band":
            _pct(np.abs(err_step_above), 50),
        "limit_cycles": len(chat),
        "winner_is_largest_real_part": sum(p["winner_is_largest_real_part"] for p in chat),
        "winner_is_nearest_unstable": sum(p.get("nearest_unstable_is_winner", False)
                                          for p in chat),
        "winning_root_offset_hz_median": _pct([abs(p["winning_root_offset_hz"]) for p in chat],
                                             50),
        "winner_rank_counts": {str(k): sum(p["winner_rank_by_real_part"] == k for p in chat)
                               for k in sorted({p["winner_rank_by_real_part"] for p in chat})},
    }


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=128)
    ap.add_argument("--out", default="runs/agreement")
    ap.add_argument("--fidelity", default="coarse")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", default="docs/data/simulate_agreement.json")
    ap.add_argument("--duration-s", type=float, default=1.5)
    ap.add_argument("--perturbation-m-s", type=float, default=None,
                    help="the start's perturbation (default: fem.simulate's, 1 mm/s); 1e-5 "
                         "keeps a 0.3 s run in its linear phase (the growth-rate question)")
    ap.add_argument("--timeout-s", type=float, default=None,
                    help="a point's wall-clock limit (the sweep runner's): the violently "
                         "unstable designs (real parts of 1e3 1/s) spend minutes in their "
                         "nonlinear phase; timed-out points are counted as such")
    ap.add_argument("--stop-at-onset", action="store_true",
                    help="end each run at its first stick or lift-off (fem.simulate's "
                         "stop_at_onset): the growth rate is the full run's, the costly "
                         "nonlinear phase is skipped; no settled amplitude")
    ap.add_argument("--summarise-only", action="store_true",
                    help="no evaluation: summarise the points the study folder holds (e.g. "
                         "of a sweep stopped part way; rerunning without it continues)")
    ap.add_argument("--holder-tilt-tolerance-deg", type=float, default=0.0,
                    help="0 (default): the holder square to the glass, one contact point per "
                         "station; the tilted ends add lightly loaded corner nodes (docs)")
    args = ap.parse_args()
    import doe
    from fem.simulation import evaluate_simulated
    from surrogate.study import trusted_rows

    space = (doe.load_space(SPACE).with_fixed("fidelity", args.fidelity)
             .with_fixed("duration_s", args.duration_s)
             .with_fixed("holder_tilt_tolerance_deg", args.holder_tilt_tolerance_deg))
    if args.perturbation_m_s is not None:
        space = space.with_fixed("perturbation_m_s", args.perturbation_m_s)
    if args.stop_at_onset:
        space = space.with_fixed("stop_at_onset", True)
    design = doe.design_lhs(space, args.n, seed=args.seed)
    t0 = time.perf_counter()
    if args.summarise_only:
        study = doe.open_study(args.out)
    else:
        study = doe.run_sweep(space, design, evaluate_simulated, args.out, jobs=args.jobs,
                              resume=Path(args.out).exists(), timeout_s=args.timeout_s,
                              evaluator="fem:evaluate_simulated")
    wall = time.perf_counter() - t0
    res = study.results()
    ok = res[(res["status"].astype(str) == "ok")]
    trusted = ok[trusted_rows(ok)]
    done = trusted[trusted["completed"].astype(bool)] if "completed" in trusted else trusted
    points = [compare_row(r) for r in done.to_dict("records")]
    summary = summarise(points)
    incomplete = int((~trusted["completed"].astype(bool)).sum()) if "completed" in trusted else 0
    failed = res[res["status"].astype(str) != "ok"]
    summary.update({"n_requested": args.n, "n_evaluated": len(res), "n_ok": len(ok),
                    "n_failed": len(failed),
                    "failed_errors": sorted({str(e)[:80] for e in failed.get("error", [])}),
                    "n_trusted": len(trusted),
                    "n_trusted_incomplete_runs": incomplete,
                    "duration_s": args.duration_s, "perturbation_m_s": args.perturbation_m_s,
                    "stop_at_onset": args.stop_at_onset,
                    "stopped_at_onset": sum(p["stopped_at_onset"] for p in points),
                    "holder_tilt_tolerance_deg": args.holder_tilt_tolerance_deg,
                    "fidelity": args.fidelity, "wall_s_this_run": wall,
                    "median_time_simulate_s": float(ok["time_simulate_s"].median())})
    atomic_write_json(args.json, {"summary": summary, "points": points})
    for k, v in summary.items():
        print(f"| {k} | {v} |")


if __name__ == "__main__":
    main()
