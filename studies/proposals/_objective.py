"""The robust objective: how loud a design could be at its worst operating point.

For a design ``x`` and operating points ``o_1..o_m`` the surrogate of the instability index
gives a mean ``mu(x, o_j)`` and a standard deviation ``s(x, o_j)``. The objective is the
*upper confidence bound* ``mu + kappa * s`` aggregated over the operating points by its
maximum (worst case, the default) or a high quantile. ``kappa`` trades trust in the
surrogate for caution: with a Gaussian predictive distribution ``kappa = 2`` puts the bound
at the one-sided 97.7 % level per point, so a design scores quiet only where the surrogate is
both quiet and sure; ``kappa = 0`` optimises the mean alone and lets the optimiser chase the
surrogate's errors. The index is signed (> 0 unstable), so an objective < 0 means predicted
quiet with that margin.

Output constraints (keep the contact force or the attack angle in a range) use the
predicted *mean* of their own surrogates and must hold at every operating point; a value
``<= 0`` is feasible (optuna's convention).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pandas as pd
from scipy.stats import norm

from chatter import InvalidParameter

__all__ = ["OutputConstraint", "RobustObjective"]

#: ``predict(X: DataFrame) -> (mean, std)``, arrays of shape (n,).
PredictMeanStd = Callable[[pd.DataFrame], tuple[Any, Any]]


@dataclass(frozen=True)
class OutputConstraint:
    """Keep ``output`` (predicted mean) within ``[low, high]`` at every operating point."""

    output: str
    predict: PredictMeanStd
    low: float | None = None
    high: float | None = None

    def __post_init__(self) -> None:
        if self.low is None and self.high is None:
            raise InvalidParameter(f"constraint on {self.output}: give a low or a high bound")
        if self.low is not None and self.high is not None and self.low > self.high:
            raise InvalidParameter(
                f"constraint on {self.output}: low {self.low} > high {self.high}"
            )

    def violation(self, mean: np.ndarray) -> np.ndarray:
        """Per point: how far outside the range (<= 0 inside)."""
        v = np.full(mean.shape, -np.inf)
        if self.low is not None:
            v = np.maximum(v, self.low - mean)
        if self.high is not None:
            v = np.maximum(v, mean - self.high)
        return v


@dataclass(frozen=True)
class RobustObjective:
    """Worst-case (or quantile) upper confidence bound of the index over operating points.

    Parameters
    ----------
    predict
        ``predict(X) -> (mean, std)`` of the instability index; ``X`` has the design
        columns, the operating columns and the held (fixed) columns.
    operating
        One row per operating point (see :func:`operating_points`).
    held
        Values of every other input (fixed parameters of the space).
    kappa
        UCB multiplier (>= 0), see the module docstring.
    quantile
        ``None``: maximum over the operating points; a number in (0, 1]: that quantile of
        the UCB over them (``1`` equals the maximum).
    constraints
        Output constraints, evaluated on the same points.
    """

    predict: PredictMeanStd
    operating: pd.DataFrame
    held: Mapping[str, Any] = field(default_factory=dict)
    kappa: float = 2.0
    quantile: float | None = None
    constraints: tuple[OutputConstraint, ...] = ()

    def __post_init__(self) -> None:
        if not np.isfinite(self.kappa) or self.kappa < 0:
            raise InvalidParameter(f"kappa must be a finite number >= 0, got {self.kappa}")
        if self.quantile is not None and not 0.0 < self.quantile <= 1.0:
            raise InvalidParameter(f"quantile must be in (0, 1], got {self.quantile}")
        if len(self.operating) == 0:
            raise InvalidParameter("robust objective: no operating point")
        object.__setattr__(self, "constraints", tuple(self.constraints))

    @property
    def constraint_names(self) -> list[str]:
        return [f"constraint_{c.output}" for c in self.constraints]

    def frame(self, designs: pd.DataFrame) -> pd.DataFrame:
        """Every design crossed with every operating point, held columns filled in.

        Columns present in ``designs`` override held values (a preset with its own
        ``shoulder_edge_mm``); the order is design-major (design 0's points first).
        """
        designs = designs.reset_index(drop=True)
        m = len(self.operating)
        rep = designs.loc[designs.index.repeat(m)].reset_index(drop=True)
        ops = pd.concat([self.operating] * len(designs), ignore_index=True)
        overlap = [c for c in ops.columns if c in rep.columns]
        if overlap:
            raise InvalidParameter(
                f"design columns {overlap} are also operating conditions; a parameter is "
                "either a design parameter or an operating condition"
            )
        out = pd.concat([rep, ops], axis=1)
        for name, value in self.held.items():
            if name not in out.columns:
                out[name] = value
            else:
                out[name] = out[name].where(out[name].notna(), value)
        return out

    def score(self, designs: pd.DataFrame) -> pd.DataFrame:
        """Per design: ``objective`` and the figures behind it (one predictor call).

        Columns: ``objective`` (aggregated UCB), ``worst_ucb``, ``worst_mean``, ``max_std``,
        ``p_unstable_max`` (largest ``P(index > 0)`` under the Gaussian prediction),
        ``constraint_<output>`` (largest violation) and ``feasible``.
        """
        X = self.frame(designs)
        m = len(self.operating)
        n = len(designs)
        mean, std = self.predict(X)
        mean = np.asarray(mean, dtype=float).reshape(n, m)
        std = np.asarray(std, dtype=float).reshape(n, m)
        if not (np.isfinite(mean).all() and np.isfinite(std).all()) or (std < 0).any():
            raise InvalidParameter(
                "predict returned non-finite means or negative/non-finite std; "
                "the robust objective needs a finite prediction at every operating point"
            )
        ucb = mean + self.kappa * std
        if self.quantile is None:
            objective = ucb.max(axis=1)
        else:
            objective = np.quantile(ucb, self.quantile, axis=1)
        safe = np.where(std > 0, std, 1.0)
        p = np.where(std > 0, norm.cdf(mean / safe), (mean > 0).astype(float))
        out = pd.DataFrame(
            {
                "objective": objective,
                "worst_ucb": ucb.max(axis=1),
                "worst_mean": mean.max(axis=1),
                "max_std": std.max(axis=1),
                "p_unstable_max": p.max(axis=1),
            }
        )
        feasible = np.ones(n, dtype=bool)
        for c in self.constraints:
            c_mean, _ = c.predict(X)
            c_mean = np.asarray(c_mean, dtype=float).reshape(n, m)
            v = c.violation(c_mean).max(axis=1)
            out[f"constraint_{c.output}"] = v
            feasible &= v <= 0
        out["feasible"] = feasible
        return out

    def score_one(self, design: Mapping[str, Any]) -> dict[str, Any]:
        """:meth:`score` of a single design, as a dict."""
        row = self.score(pd.DataFrame([dict(design)])).iloc[0]
        return {k: (bool(v) if k == "feasible" else float(v)) for k, v in row.items()}

    def describe(self) -> dict[str, Any]:
        """Settings written into reports and used to check a resumed search matches."""
        return {
            "kappa": float(self.kappa),
            "aggregate": "max" if self.quantile is None else f"quantile {self.quantile}",
            "n_operating_points": int(len(self.operating)),
            "operating_points": self.operating.to_dict(orient="list"),
            "held": dict(self.held),
            "constraints": [
                {"output": c.output, "low": c.low, "high": c.high} for c in self.constraints
            ],
        }
