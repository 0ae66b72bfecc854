"""The preload's line search: nonmonotone (the default) against monotone, over a design.

Run as a script (not collected by pytest)::

    OPENBLAS_NUM_THREADS=1 python benchmarks/bench_preload.py --n 100 --fidelity coarse \
        --csv docs/data/bench_preload_coarse.csv

Why a design and not one point: the two searches differ most where the lip leans far
(narrow necks, high friction and load), so a Latin hypercube over the five-parameter space
(``doe/examples/wiper.toml``, seeded) shows the spread. For every design point the preload
is solved with ``residual_growth = 1`` (monotone: each damped Newton step must lower the
residual) and with the default (:data:`fem.preload.RESIDUAL_GROWTH`), in the same process,
one after the other. Reported: time and Newton iterations (median and total), how many
converge with each, and, where both converge, the largest relative difference of the
displacements and of the attack angle (the two must reach the same state). The time ratio is
of totals measured in the same run. Prints a JSON summary (``--json PATH`` writes it too).
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

import numpy as np

import doe
from doe.space import ParameterSpace
from fem import layout as L
from fem.blade import blade_section
from fem.pipeline import split_parameters
from fem.preload import solve_preload

SPACE = Path(__file__).resolve().parents[1] / "doe" / "examples" / "wiper.toml"
GEOMETRY = ("neck_width_mm", "neck_height_mm", "shoulder_edge_mm")


def compare_point(parameters: dict, fidelity: str) -> dict:
    """Both searches on one design point: times, iterations, convergence, differences."""
    design, op, fid, _ = split_parameters({**parameters, "fidelity": fidelity})
    smesh = blade_section(design, fid)
    line_load = op.arm_force_n / L.BLADE_LENGTH_M
    row = dict(parameters)
    states = {}
    for tag, growth in (("monotone", 1.0), ("nonmonotone", None)):
        kwargs = {} if growth is None else {"residual_growth": growth}
        t0 = time.perf_counter()
        pre = solve_preload(smesh, line_load, op.friction_coefficient,
                            sliding_sign=-op.stroke, **kwargs)
        row[f"{tag}_s"] = time.perf_counter() - t0
        row[f"{tag}_iterations"] = pre.newton_iterations
        row[f"{tag}_converged"] = pre.converged
        row[f"{tag}_load_fraction"] = pre.load_fraction
        row[f"{tag}_attack_angle_deg"] = pre.attack_angle_deg
        states[tag] = pre.u
    scale = max(float(np.abs(states["monotone"]).max()), 1e-30)
    row["u_max_rel_diff"] = float(np.abs(states["monotone"] - states["nonmonotone"]).max()
                                  / scale)
    return row


def summarise(rows: list[dict]) -> dict:
    both = [r for r in rows if r["monotone_converged"] and r["nonmonotone_converged"]]
    out: dict = {"n": len(rows)}
    for tag in ("monotone", "nonmonotone"):
        out[tag] = {
            "median_s": statistics.median(r[f"{tag}_s"] for r in rows),
            "total_s": sum(r[f"{tag}_s"] for r in rows),
            "median_iterations": statistics.median(r[f"{tag}_iterations"] for r in rows),
            "converged": sum(bool(r[f"{tag}_converged"]) for r in rows),
        }
    out["total_time_ratio"] = out["monotone"]["total_s"] / out["nonmonotone"]["total_s"]
    out["both_converged"] = len(both)
    out["u_max_rel_diff_where_both_converge"] = max((r["u_max_rel_diff"] for r in both),
                                                    default=None)
    out["attack_angle_max_diff_deg_where_both_converge"] = max(
        (abs(r["monotone_attack_angle_deg"] - r["nonmonotone_attack_angle_deg"]) for r in both),
        default=None)
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=20, help="design points (default 20)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--fidelity", default="coarse", choices=("coarse", "default", "fine"))
    ap.add_argument("--csv", default=None, help="per-point table")
    ap.add_argument("--json", default=None, help="summary")
    args = ap.parse_args(argv)
    space = ParameterSpace.from_toml(SPACE)
    design = doe.design_lhs(space, args.n, seed=args.seed)
    rows = []
    for i, point in enumerate(design.to_dict("records")):
        params = {k: float(v) for k, v in point.items() if k in space.names}
        row = {"point_id": i, **compare_point(params, args.fidelity)}
        rows.append(row)
        print(f"{i:3d} monotone {row['monotone_s']:6.2f} s ({row['monotone_iterations']} its, "
              f"converged {row['monotone_converged']})  nonmonotone {row['nonmonotone_s']:5.2f} s "
              f"({row['nonmonotone_iterations']} its, {row['nonmonotone_converged']})",
              file=sys.stderr, flush=True)
    summary = {"fidelity": args.fidelity, "seed": args.seed, **summarise(rows)}
    if args.csv:
        import pandas as pd

        from chatter.atomic import atomic_write_text

        atomic_write_text(args.csv, pd.DataFrame(rows).to_csv(index=False))
    text = json.dumps(summary, indent=2)
    if args.json:
        from chatter.atomic import atomic_write_text

        atomic_write_text(args.json, text + "\n")
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
