"""Fit time of the GP surrogate against the number of training points (n = 100, 300, 1000).

Friedman #1 on its 5 active inputs (smooth, 5-D like the wiper space), Latin hypercube
points, the platform's GP (Matern 5/2 ARD + white noise, ``--restarts`` restarts). Reports the
median of ``--repeats`` fits per n and the ratio to the smallest n measured in the same run,
with the O(n^3) prediction next to it. Run as a script::

    /tmp/venv/bin/python benchmarks/bench_surrogate.py [--repeats 3] [--restarts 2] [--json]
    /tmp/venv/bin/python benchmarks/bench_surrogate.py --n 100 300 1000 2000 --n-hyper 300

(also collected by pytest under the ``benchmark`` marker, with a single small repeat).
"""

from __future__ import annotations

import argparse
import json
import statistics
import time

import numpy as np
import pytest
from scipy.stats import qmc

from surrogate import test_functions as tf
from surrogate.gp import GPSurrogate
from surrogate.subset import fit_hyper_subset


def measure(ns=(100, 300, 1000), repeats: int = 3, restarts: int = 2, seed: int = 0,
            n_hyper: int | None = None) -> list[dict]:
    """Median fit seconds per n (same data for every repeat) and the ratio to ns[0].

    ``n_hyper=None``: full marginal-likelihood optimisation on all n points; a number: the
    platform's large-study strategy (hyperparameters on a farthest-point subset of
    ``n_hyper`` points, then one conditioning on all n; :func:`surrogate.subset.fit_hyper_subset`),
    with the hold-out RMSE on 2000 fresh points to show what the shortcut costs.
    """
    rows = []
    X_test = qmc.LatinHypercube(d=5, seed=seed + 1).random(2000)
    for n in ns:
        X = qmc.LatinHypercube(d=5, seed=seed).random(n)
        y = tf.friedman5(X)
        times = []
        for _ in range(repeats):
            # one kernel (Matern 5/2 + white, as measured in docs/surrogate.md), not the
            # evidence-based choice: this benchmark is about the cost of one fit against n
            est = GPSurrogate(bounds=tf.FRIEDMAN5_BOUNDS, n_restarts_optimizer=restarts,
                              kernel_family="matern52", trend="constant", random_state=seed)
            t0 = time.perf_counter()
            if n_hyper is None:
                model = est.fit(X, y)
            else:
                model, _ = fit_hyper_subset(est, X, y, n_hyper, seed=seed)
            times.append(time.perf_counter() - t0)
        rmse = float(np.sqrt(np.mean((model.predict(X_test) - tf.friedman5(X_test)) ** 2)))
        rows.append({"n": n, "median_s": statistics.median(times), "runs_s": times,
                     "rmse_test": rmse, "n_hyper": n_hyper})
    base = rows[0]
    for r in rows:
        r["ratio"] = r["median_s"] / base["median_s"]
        r["cubic_ratio"] = (r["n"] / base["n"]) ** 3
    return rows


@pytest.mark.benchmark
def test_bench_fit_time():
    rows = measure(ns=(100, 300), repeats=1, restarts=0)
    assert all(np.isfinite(r["median_s"]) for r in rows)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--restarts", type=int, default=2)
    ap.add_argument("--n", type=int, nargs="+", default=[100, 300, 1000])
    ap.add_argument("--n-hyper", type=int, default=None,
                    help="use the subset-hyperparameter strategy with this many points")
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args()
    rows = measure(ns=tuple(a.n), repeats=a.repeats, restarts=a.restarts, n_hyper=a.n_hyper)
    if a.json:
        print(json.dumps(rows))
        return
    print(f"{'n':>6} {'median fit s':>13} {'ratio':>8} {'n^3 ratio':>10} {'test rmse':>10}")
    for r in rows:
        print(f"{r['n']:>6} {r['median_s']:>13.3f} {r['ratio']:>8.1f} {r['cubic_ratio']:>10.0f}"
              f" {r['rmse_test']:>10.4f}")


if __name__ == "__main__":
    main()
