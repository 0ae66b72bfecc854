"""Sweep runner benchmarks: speedup of 2 jobs over 1, and the runner's own cost per point.

Run as a script (not collected by pytest)::

    python benchmarks/bench_sweep.py                      # CPU-bound stand-in (doe.analytic:busy)
    python benchmarks/bench_sweep.py --evaluator fem:evaluate --space doe/examples/wiper.toml

1. **Parallel speedup**: the same design evaluated with ``jobs=1`` and ``jobs=2`` (loky, one
   BLAS thread per worker), ``--repeats`` times each, interleaved; the speedup is the ratio of
   the median wall times measured in the same run. A warm-up sweep starts the worker pool
   first, so both sides pay the same start-up cost (none).
2. **Runner overhead**: a do-nothing evaluator (``doe.analytic:nothing``) swept serially and on
   loky; the wall time per point is what the runner costs (design checks, records, atomic
   Parquet parts, manifest, progress), against a bare Python loop calling the same function.

Prints a JSON summary (and writes it to ``--json PATH`` if given). The numbers depend on the
machine and its load: on a shared machine run it when nothing else is busy.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

import doe
from doe.space import ParameterSpace

DEMO = ParameterSpace.from_dict(
    {"parameters": {f"x{i}": {"bounds": [0.0, 1.0]} for i in range(5)}}
)


def _sweep(space, design, evaluate, jobs: int, backend: str = "loky", chunk_size=None) -> float:
    with tempfile.TemporaryDirectory(prefix="bench-sweep-") as tmp:
        t0 = time.perf_counter()
        study = doe.run_sweep(space, design, evaluate, Path(tmp) / "s", jobs=jobs,
                              backend=backend, progress=False, chunk_size=chunk_size)
        wall = time.perf_counter() - t0
        status = study.status()
        if status["done"] != len(design):
            raise SystemExit(f"benchmark sweep failed: {status}")
        per_point = study.results()["elapsed_s"].median()
    return wall, float(per_point)


def bench_speedup(space, evaluate, n: int, repeats: int, seed: int) -> dict:
    design = doe.design_lhs(space, n, seed=seed)
    _sweep(space, design.head(4), evaluate, jobs=2)  # warm-up: start the loky workers
    walls: dict[int, list[float]] = {1: [], 2: []}
    point_s: dict[int, list[float]] = {1: [], 2: []}
    for _ in range(repeats):
        for jobs in (1, 2):
            wall, per_point = _sweep(space, design, evaluate, jobs=jobs)
            walls[jobs].append(wall)
            point_s[jobs].append(per_point)
    t1, t2 = statistics.median(walls[1]), statistics.median(walls[2])
    return {
        "n_points": n,
        "repeats": repeats,
        # per-point time rising from 1 to 2 jobs means the cores are shared with other work
        "per_point_s_median_1_job": statistics.median(point_s[1]),
        "per_point_s_median_2_jobs": statistics.median(point_s[2]),
        "wall_s_1_job": walls[1],
        "wall_s_2_jobs": walls[2],
        "median_wall_s_1_job": t1,
        "median_wall_s_2_jobs": t2,
        "speedup_2_over_1": t1 / t2,
    }


def bench_overhead(n: int, repeats: int) -> dict:
    from doe.analytic import nothing

    design = doe.design_lhs(DEMO, n, seed=0, optimization=None)
    rows = design.to_dict("records")
    t0 = time.perf_counter()
    for _ in range(repeats):
        for row in rows:
            nothing(**row)
    bare = (time.perf_counter() - t0) / (repeats * n)
    out = {"n_points": n, "bare_call_s": bare}
    for backend, jobs in (("serial", 1), ("loky", 2)):
        walls = [_sweep(DEMO, design, nothing, jobs=jobs, backend=backend)[0]
                 for _ in range(repeats)]
        out[f"{backend}_per_point_s"] = statistics.median(walls) / n
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--evaluator", default="doe.analytic:busy", help="MODULE:FUNCTION")
    parser.add_argument("--space", default=None, help="space file (default: 5-d unit cube)")
    parser.add_argument("--n", type=int, default=24, help="points per speedup sweep")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--wait-n", type=int, default=20, help="points of the wait-bound sweep")
    parser.add_argument("--overhead-n", type=int, default=200)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json", default=None, help="also write the summary here")
    args = parser.parse_args(argv)
    space = doe.load_space(args.space) if args.space else DEMO
    evaluate = doe.import_callable(args.evaluator)
    result = {
        "evaluator": args.evaluator,
        "cpu_count": os.cpu_count(),
        "load_average_1min": os.getloadavg()[0],
        "speedup": bench_speedup(space, evaluate, args.n, args.repeats, args.seed),
        # the same comparison with an evaluator that waits instead of computing: the runner's
        # parallelism apart from core contention
        "speedup_wait_bound": bench_speedup(DEMO, doe.import_callable("doe.analytic:pause"),
                                            args.wait_n, args.repeats, args.seed),
        "overhead": bench_overhead(args.overhead_n, args.repeats),
    }
    text = json.dumps(result, indent=2)
    print(text)
    if args.json:
        Path(args.json).write_text(text + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
