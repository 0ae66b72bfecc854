"""Morris elementary effects run on the expensive model itself: a screening that needs no surrogate.

``r`` one-at-a-time trajectories of ``D + 1`` points each (SALib's Morris design, seeded) are
handed to a *runner* - in the platform the sweep runner with the study's FE evaluator, so
the points are evaluated in parallel, stored and resumable like any sweep. ``mu_star`` (mean
absolute elementary effect, in output units per unit of the normalised range) ranks the
inputs; ``sigma`` flags non-linearity or interactions. A trajectory with a failed point has
no complete set of effects, so it is dropped whole (and counted in the diagnostics).
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from typing import Any

import numpy as np
import pandas as pd

from chatter import ConvergenceError, InvalidParameter
from studies.sensitivity._problem import SensitivityProblem
from studies.sensitivity._result import SensitivityResult
from studies.sensitivity._threads import one_blas_thread

__all__ = ["morris_design", "morris_indices", "morris_screening"]

log = logging.getLogger(__name__)

Runner = Callable[[pd.DataFrame], Any]


def morris_design(
    problem: SensitivityProblem,
    *,
    n_trajectories: int = 10,
    num_levels: int = 4,
    seed: int = 0,
) -> pd.DataFrame:
    """The Morris design as a full input table (varied columns plus held constants)."""
    from SALib.sample import morris as morris_sample

    if isinstance(n_trajectories, bool) or n_trajectories < 2:
        raise InvalidParameter(f"n_trajectories must be >= 2, got {n_trajectories}")
    if num_levels < 2 or num_levels % 2:
        raise InvalidParameter(f"num_levels must be even and >= 2, got {num_levels}")
    X = morris_sample.sample(
        problem.salib(), int(n_trajectories), num_levels=num_levels, seed=seed
    )
    return problem.frame(X)


def morris_indices(
    problem: SensitivityProblem,
    design: pd.DataFrame,
    y: Any,
    *,
    num_levels: int = 4,
    num_resamples: int = 100,
    conf_level: float = 0.95,
    seed: int = 0,
    target: str = "y",
    settings: dict | None = None,
) -> SensitivityResult:
    """Analyse outputs ``y`` of a Morris ``design`` (NaN = failed point; its trajectory dropped)."""
    from SALib.analyze import morris as morris_analyze

    D = problem.num_vars
    X = design[list(problem.names)].to_numpy(dtype=float)
    y = np.asarray(y, dtype=float).reshape(-1)
    if len(y) != len(X) or len(X) % (D + 1):
        raise InvalidParameter(
            f"Morris outputs: expected {len(X)} values in trajectories of {D + 1}, got {len(y)}"
        )
    n_traj = len(X) // (D + 1)
    ok = np.isfinite(y).reshape(n_traj, D + 1).all(axis=1)
    n_ok = int(ok.sum())
    estimator = "SALib.analyze.morris (mu_star with bootstrap interval, sigma)"
    steps_used = None
    if n_ok == n_traj:
        with one_blas_thread():
            res = morris_analyze.analyze(
                problem.salib(),
                X,
                y,
                num_resamples=num_resamples,
                conf_level=conf_level,
                print_to_console=False,
                num_levels=num_levels,
                seed=seed,
            )
        indices = {
            "mu_star": np.asarray(res["mu_star"], dtype=float),
            "mu_star_conf": np.asarray(res["mu_star_conf"], dtype=float),
            "sigma": np.asarray(res["sigma"], dtype=float),
            "mu": np.asarray(res["mu"], dtype=float),
        }
    else:
        log.warning(
            "Morris screening of %s: %d of %d trajectories have failed or untrusted points; "
            "using the elementary effects of every step whose two ends are evaluated",
            target, n_traj - n_ok, n_traj,
        )
        indices, steps_used = _stepwise_indices(
            problem, X, y, num_resamples=num_resamples, conf_level=conf_level, seed=seed,
            target=target,
        )
        estimator = ("elementary effects of the complete steps (a trajectory with a failed "
                     "point keeps its other steps), bootstrap interval of mu_star")
    all_settings = {
        "n_trajectories": n_traj,
        "num_levels": num_levels,
        "seed": seed,
        "num_resamples": num_resamples,
        "conf_level": conf_level,
        "sampler": "SALib.sample.morris",
        "estimator": estimator,
        **(settings or {}),
    }
    return SensitivityResult(
        method="morris",
        target=target,
        parameters=problem.names,
        indices=indices,
        rank_by="mu_star",
        settings=all_settings,
        problem=problem.describe(),
        diagnostics={
            "n_points": int(len(X)),
            "n_trajectories_used": n_ok,
            "n_trajectories_dropped": int(n_traj - n_ok),
            **({} if steps_used is None else {"n_steps_used": steps_used}),
        },
    )


def _stepwise_indices(
    problem: SensitivityProblem,
    X: np.ndarray,
    y: np.ndarray,
    *,
    num_resamples: int,
    conf_level: float,
    seed: int,
    target: str,
) -> tuple[dict[str, np.ndarray], dict[str, int]]:
    """Morris indices from the single steps of the trajectories whose two ends are evaluated.

    Why by hand: SALib's estimator needs every point of a trajectory, and on the FE model a
    third of the wiper space can be untrusted (divergent sliding states), which leaves almost
    no complete trajectory of six points. Each step of a trajectory moves one input by the
    Morris jump, so each step with both ends evaluated is one elementary effect
    ``(y2 - y1) / delta`` (delta in units of the input's range, as SALib scales it); mu*,
    mu and sigma are their mean absolute value, mean and standard deviation per input, and
    the interval of mu* is a seeded bootstrap over the effects, as SALib's. With complete
    trajectories this gives SALib's mu*, mu and sigma exactly (tested).
    """
    from scipy.stats import norm

    D = problem.num_vars
    bounds = np.asarray(problem.salib()["bounds"], dtype=float)
    U = (X - bounds[:, 0]) / (bounds[:, 1] - bounds[:, 0])
    n_traj = len(X) // (D + 1)
    effects: list[list[float]] = [[] for _ in range(D)]
    for t in range(n_traj):
        for i in range(t * (D + 1), (t + 1) * (D + 1) - 1):
            if not (np.isfinite(y[i]) and np.isfinite(y[i + 1])):
                continue
            d = U[i + 1] - U[i]
            j = int(np.argmax(np.abs(d)))
            effects[j].append((y[i + 1] - y[i]) / d[j])
    rng = np.random.default_rng(seed)
    z = norm.ppf(0.5 + conf_level / 2)
    out = {k: np.full(D, np.nan) for k in ("mu_star", "mu_star_conf", "sigma", "mu")}
    for j, ee in enumerate(effects):
        if len(ee) < 2:
            raise ConvergenceError(
                f"Morris screening of {target}: {problem.names[j]} has {len(ee)} evaluated "
                "steps; at least 2 are needed (check the failed points of the sub-study)"
            )
        ee_arr = np.abs(np.asarray(ee))
        out["mu_star"][j] = ee_arr.mean()
        out["mu"][j] = float(np.mean(ee))
        out["sigma"][j] = float(np.std(ee, ddof=1))
        boot = rng.choice(ee_arr, size=(num_resamples, len(ee_arr))).mean(axis=1)
        out["mu_star_conf"][j] = z * boot.std(ddof=1)
    return out, {name: len(ee) for name, ee in zip(problem.names, effects, strict=True)}


def morris_screening(
    problem: SensitivityProblem,
    run: Runner,
    *,
    n_trajectories: int = 10,
    num_levels: int = 4,
    seed: int = 0,
    num_resamples: int = 100,
    conf_level: float = 0.95,
    target: str = "y",
) -> SensitivityResult:
    """Morris screening: build the design, hand it to ``run``, analyse what comes back.

    ``run(design: DataFrame) -> array (n,)`` evaluates every row (NaN for a failed point);
    the platform passes the sweep runner with the study's evaluator, the tests an analytic
    function through the same runner.
    """
    design = morris_design(
        problem, n_trajectories=n_trajectories, num_levels=num_levels, seed=seed
    )
    y = run(design)
    return morris_indices(
        problem,
        design,
        y,
        num_levels=num_levels,
        num_resamples=num_resamples,
        conf_level=conf_level,
        seed=seed,
        target=target,
    )
