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
    if n_ok < 2:
        raise ConvergenceError(
            f"Morris screening of {target}: only {n_ok} of {n_traj} trajectories have every "
            "point evaluated; at least 2 are needed (check the failed points of the sub-study)"
        )
    if n_ok < n_traj:
        log.warning(
            "Morris screening of %s: dropped %d of %d trajectories with failed points",
            target,
            n_traj - n_ok,
            n_traj,
        )
    keep = np.repeat(ok, D + 1)
    with one_blas_thread():
        res = morris_analyze.analyze(
            problem.salib(),
            X[keep],
            y[keep],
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
    all_settings = {
        "n_trajectories": n_traj,
        "num_levels": num_levels,
        "seed": seed,
        "num_resamples": num_resamples,
        "conf_level": conf_level,
        "sampler": "SALib.sample.morris",
        "estimator": "SALib.analyze.morris (mu_star with bootstrap interval, sigma)",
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
        },
    )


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
