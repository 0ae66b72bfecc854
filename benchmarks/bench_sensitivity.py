"""Sobol' indices on a GP surrogate at N = 2^13 (target: under 30 s), and one proposal round.

Both on the toy chatter index (``studies.proposals.toy``, the 5-D wiper space), with a
:class:`surrogate.gp.GPSurrogate` fitted on ``--n-train`` Latin-hypercube points. Each timing
is the median of ``--repeats`` runs; the baseline in the same run is the same computation
with the exact toy function as the predictor, so ``ratio`` is the price of the surrogate.
Run as a script::

    /tmp/venv/bin/python benchmarks/bench_sensitivity.py [--repeats 3] [--json PATH]
"""

from __future__ import annotations

import argparse
import json
import statistics
import time

import numpy as np
import pandas as pd
from scipy.stats import qmc

from studies.proposals import RobustObjective, operating_points, propose_designs, toy
from studies.sensitivity import problem_from_bounds, sobol_indices
from surrogate.encoding import InputEncoder
from surrogate.gp import GPSurrogate

BOUNDS = {"neck_width_mm": (0.5, 2.0), "neck_height_mm": (0.5, 1.5),
          "shoulder_edge_mm": (0.0, 0.4), "friction_coefficient": (0.2, 1.2),
          "arm_force_n": (6.0, 18.0)}
DESIGN = {k: BOUNDS[k] for k in ("neck_width_mm", "neck_height_mm", "shoulder_edge_mm")}


def exact(X: pd.DataFrame) -> np.ndarray:
    x = {k: X[k].to_numpy() for k in BOUNDS}
    r2 = (x["neck_width_mm"] - 1.6) ** 2 + (x["neck_height_mm"] - 0.7) ** 2
    return (0.5 * (x["friction_coefficient"] - 0.2) + 3 * r2 - 0.8
            + 0.01 * x["arm_force_n"] - 0.2 * x["shoulder_edge_mm"])


def fit(n_train: int, seed: int = 0):
    enc = InputEncoder.from_bounds(BOUNDS)
    lows = np.array([lo for lo, _ in BOUNDS.values()])
    highs = np.array([hi for _, hi in BOUNDS.values()])
    u = qmc.LatinHypercube(d=5, seed=seed).random(n_train)
    X = pd.DataFrame(lows + u * (highs - lows), columns=list(BOUNDS))
    # the kernel of the measurement in docs/benchmarks.md (Matern 5/2); the cost of a
    # prediction does not depend on which family the evidence would choose
    gp = GPSurrogate(bounds=np.tile([0.0, 1.0], (5, 1)), n_restarts_optimizer=2,
                     kernel_family="matern52", trend="constant",
                     random_state=seed).fit(enc.transform(X), exact(X))

    def predict(df: pd.DataFrame, return_std: bool = False):
        return gp.predict(enc.transform(df[list(BOUNDS)]), return_std=return_std)

    return predict


def _median(fn, repeats: int) -> tuple[float, list[float]]:
    runs = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        runs.append(time.perf_counter() - t0)
    return statistics.median(runs), runs


def measure(repeats: int = 3, n_train: int = 150, n: int = 2**13, trials: int = 100) -> dict:
    problem = problem_from_bounds(BOUNDS)
    gp_predict = fit(n_train)
    out: dict = {"n": n, "n_train": n_train, "n_evaluations": n * 7}
    base, _ = _median(lambda: sobol_indices(problem, exact, n=n), repeats)
    gp_t, runs = _median(lambda: sobol_indices(problem, gp_predict, n=n), repeats)
    out["sobol"] = {"median_s": gp_t, "runs_s": runs, "baseline_exact_s": base,
                    "ratio": gp_t / base, "target_s": 30.0, "within_target": gp_t < 30.0}

    ops = operating_points({"friction_coefficient": (0.2, 1.2), "arm_force_n": (6.0, 18.0)})

    def runner(table):
        return pd.DataFrame([toy.evaluate(**r) for r in table.to_dict("records")])

    def round_with(predict):
        obj = RobustObjective(predict=lambda X: predict(X, return_std=True), operating=ops)
        return propose_designs(obj, DESIGN, runner, n_trials=trials, top_k=5)

    def exact_ms(X, return_std=True):
        y = exact(X)
        return y, np.zeros_like(y)

    base, _ = _median(lambda: round_with(exact_ms), repeats)
    gp_t, runs = _median(lambda: round_with(gp_predict), repeats)
    out["proposal_round"] = {"trials": trials, "median_s": gp_t, "runs_s": runs,
                             "baseline_exact_s": base, "ratio": gp_t / base}
    return out


def main() -> None:
    import optuna

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--n-train", type=int, default=150)
    p.add_argument("--json", default=None, metavar="PATH")
    args = p.parse_args()
    result = measure(repeats=args.repeats, n_train=args.n_train)
    text = json.dumps(result, indent=2)
    print(text)
    if args.json:
        from chatter.atomic import atomic_write_text

        atomic_write_text(args.json, text + "\n")


if __name__ == "__main__":
    main()
