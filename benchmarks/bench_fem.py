"""FE benchmarks: modal analysis by fidelity, one full evaluation by stage, projected vs full CEA.

    OPENBLAS_NUM_THREADS=1 python benchmarks/bench_fem.py [--repeats 5]

Times are medians of ``--repeats`` runs in this process (one core: BLAS limited to one
thread); peak memory is tracemalloc's peak of the Python heap (numpy buffers included) during
one run. Ratios are against a baseline measured in the same run, so they survive a busy
machine better than absolute times. Results go to docs/benchmarks.md by hand.
"""

from __future__ import annotations

import argparse
import statistics
import time
import tracemalloc

import numpy as np
from threadpoolctl import threadpool_limits

from chatter.atomic import atomic_write_json


def _measure(fn, repeats: int):
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t)
    tracemalloc.start()
    fn()
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    return statistics.median(times), peak / 2**20, out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--out", default="docs/data/bench_fem.json")
    ap.add_argument("--fidelities", default="coarse,default,fine")
    args = ap.parse_args()
    from fem.cea import complex_modes_full, complex_modes_reduced
    from fem.pipeline import (
        analyze,
        build_wiper,
        modal_analysis,
        project_assembly,
        projection_basis,
        split_parameters,
    )

    res: dict = {"modal": {}, "evaluate": {}, "cea": {}}
    with threadpool_limits(1):
        for fid in args.fidelities.split(","):
            t, mem, out = _measure(lambda f=fid: modal_analysis("baseline", f), args.repeats)
            res["modal"][fid] = {"median_s": t, "peak_mib": mem, "dofs": out["dofs"]}
            print("modal", fid, f"{t:.2f} s", f"{mem:.0f} MiB", out["dofs"], "dofs", flush=True)
        t, mem, out = _measure(lambda: analyze(fidelity="default"), args.repeats)
        res["evaluate"] = {"median_s": t, "peak_mib": mem, "stages_s": out["timings_s"],
                           "n_projection_modes": out["n_projection_modes"]}
        print("evaluate default", f"{t:.2f} s", out["timings_s"], flush=True)
        d, op, fid, _ = split_parameters({"fidelity": "default"})
        model = build_wiper(d, op, fid)
        A = model.assembly

        def projected():
            b = projection_basis(model)  # what fem.analyze does: basis, projection, dense solve
            return complex_modes_reduced(*project_assembly(A, b), b, band_hz=op.band_hz,
                                         return_shapes=False)

        tp, _, cm = _measure(projected, args.repeats)
        n_band = len(cm)

        def full():
            return complex_modes_full(A.M, A.C, A.K, near_hz=250.0, n=n_band + 10,
                                      return_shapes=False)

        tf, _, fm = _measure(full, max(1, args.repeats // 2))
        res["cea"] = {"projected_s": tp, "full_s": tf, "full_over_projected": tf / tp,
                      "n_modes_in_band": n_band, "n_full_roots": len(fm)}
        print("cea projected", f"{tp:.2f} s", "full", f"{tf:.2f} s", "ratio", f"{tf / tp:.1f}")
    res["numpy"] = np.__version__
    atomic_write_json(args.out, res)


if __name__ == "__main__":
    main()
