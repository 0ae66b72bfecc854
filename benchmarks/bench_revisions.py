"""One evaluation at two revisions of the code, alternated in one run: a speed-up as a ratio.

    OPENBLAS_NUM_THREADS=1 python benchmarks/bench_revisions.py --baseline 337f51f [--repeats 5]

Why: a speed-up measured against a number from another day is a comparison of two machine
loads. This script checks the baseline revision out into a temporary git worktree and times
``fem.pipeline.analyze`` (default fidelity, the baseline blade at the calibrated operating
point) in fresh subprocesses, one per revision and repeat, alternating baseline and
working tree so that both see the same load. Each subprocess imports its own tree, runs one
warm-up evaluation (imports, caches) and then the timed one, on one BLAS thread. The medians,
their ratio, the stage breakdown and the results (so that a faster wrong answer shows) go to
``--out``.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

from chatter.atomic import atomic_write_json

ROOT = Path(__file__).resolve().parents[1]

_CHILD = """
import json, time
from threadpoolctl import threadpool_limits
from fem.pipeline import analyze
with threadpool_limits(1):
    analyze(fidelity={fidelity!r})
    t = time.perf_counter()
    r = analyze(fidelity={fidelity!r})
    dt = time.perf_counter() - t
print(json.dumps({{"s": dt, "stages": r["timings_s"], "index": r["instability_index"],
                  "unstable_hz": [m["frequency_hz"] for m in r["modes"] if m["unstable"]],
                  "n_projection_modes": r.get("n_projection_modes")}}))
"""


def _time_once(tree: Path, fidelity: str) -> dict:
    env = {**os.environ, "PYTHONPATH": str(tree), "OPENBLAS_NUM_THREADS": "1",
           "OMP_NUM_THREADS": "1"}
    out = subprocess.run([sys.executable, "-c", _CHILD.format(fidelity=fidelity)], cwd=tree,
                         env=env, check=True, capture_output=True, text=True).stdout
    return json.loads(out.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--baseline", required=True, help="git revision to compare against")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--fidelity", default="default")
    ap.add_argument("--out", default="docs/data/bench_revisions.json")
    args = ap.parse_args()
    sha = subprocess.run(["git", "rev-parse", args.baseline], cwd=ROOT, check=True,
                         capture_output=True, text=True).stdout.strip()
    with tempfile.TemporaryDirectory() as tmp:
        base = Path(tmp) / "baseline"
        subprocess.run(["git", "worktree", "add", "--detach", str(base), sha], cwd=ROOT,
                       check=True, capture_output=True)
        try:
            runs: dict[str, list[dict]] = {"baseline": [], "current": []}
            for i in range(args.repeats):
                for name, tree in (("baseline", base), ("current", ROOT)):
                    r = _time_once(tree, args.fidelity)
                    runs[name].append(r)
                    print(f"{i} {name:8s} {r['s']:.2f} s  index {r['index']:.6f}", flush=True)
        finally:
            subprocess.run(["git", "worktree", "remove", "--force", str(base)], cwd=ROOT,
                           check=False, capture_output=True)
    med = {k: statistics.median(r["s"] for r in v) for k, v in runs.items()}
    stages = {k: {s: statistics.median(r["stages"][s] for r in v) for s in v[0]["stages"]}
              for k, v in runs.items()}
    res = {
        "baseline_revision": sha,
        "fidelity": args.fidelity,
        "repeats": args.repeats,
        "median_s": med,
        "baseline_over_current": med["baseline"] / med["current"],
        "stages_median_s": stages,
        "result": {k: {key: v[-1][key] for key in ("index", "unstable_hz", "n_projection_modes")}
                   for k, v in runs.items()},
    }
    atomic_write_json(ROOT / args.out, res)
    print(json.dumps({"median_s": med, "ratio": res["baseline_over_current"]}, indent=1))


if __name__ == "__main__":
    main()
