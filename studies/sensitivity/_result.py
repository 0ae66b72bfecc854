"""One result type for every sensitivity method: indices with intervals, ranked, serialisable.

Each method fills a few named index arrays (``S1``, ``ST`` for Sobol; ``mu_star``, ``sigma``
for Morris; ``delta``, ``S1`` for the delta method) and, where the method has them, their
bootstrap half-widths ``<index>_conf``. SALib reports a confidence interval as
``index ± conf``; an index whose interval contains 0 is flagged *not distinguishable from 0*
rather than ranked as if it mattered.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pandas as pd

__all__ = ["SensitivityResult"]


@dataclass(frozen=True)
class SensitivityResult:
    """Indices of one method on one target.

    Attributes
    ----------
    method
        ``"sobol"``, ``"morris"``, ``"delta"`` or ``"rbd_fast"``.
    target
        Output column analysed (``instability_index``).
    parameters
        Varied inputs, in problem order.
    indices
        ``name -> array (D,)``: the indices and their ``<name>_conf`` half-widths.
    rank_by
        The index the ranking uses (``ST``, ``mu_star``, ``delta``, ``S1``).
    settings
        Everything needed to reproduce the numbers (N, seed, resamples, conf level...).
    problem
        The problem description (bounds, held inputs and why they were excluded).
    diagnostics
        Method-specific checks (Sobol convergence against N, dropped Morris trajectories).
    """

    method: str
    target: str
    parameters: tuple[str, ...]
    indices: Mapping[str, np.ndarray]
    rank_by: str
    settings: Mapping[str, Any] = field(default_factory=dict)
    problem: Mapping[str, Any] = field(default_factory=dict)
    diagnostics: Mapping[str, Any] = field(default_factory=dict)

    def index_names(self) -> list[str]:
        """The index names (without the ``_conf`` companions), in insertion order."""
        return [k for k in self.indices if not k.endswith("_conf")]

    def ranking(self) -> list[str]:
        """Parameters from most to least influential by ``rank_by`` (ties: problem order)."""
        score = np.asarray(self.indices[self.rank_by], dtype=float)
        order = sorted(range(len(self.parameters)), key=lambda i: (-_nan_low(score[i]), i))
        return [self.parameters[i] for i in order]

    def distinguishable(self, name: str) -> np.ndarray | None:
        """Per parameter: does the interval ``index ± conf`` exclude 0? None without a conf.

        Where the method measured a noise floor (``diagnostics["null_level"][name]``: the
        upper bound of a dummy input's index, for the given-data estimators), the interval
        must clear that floor instead of 0.
        """
        conf = self.indices.get(f"{name}_conf")
        if conf is None:
            return None
        floor = float((self.diagnostics.get("null_level") or {}).get(name, 0.0))
        value = np.asarray(self.indices[name], dtype=float)
        conf = np.asarray(conf, dtype=float)
        return (value - conf > floor) | (value + conf < -floor)

    def table(self) -> pd.DataFrame:
        """The ranked table: one row per parameter, each index with its interval and verdict."""
        rows = {"parameter": list(self.parameters)}
        for name in self.index_names():
            value = np.asarray(self.indices[name], dtype=float)
            rows[name] = value
            conf = self.indices.get(f"{name}_conf")
            if conf is not None:
                conf = np.asarray(conf, dtype=float)
                rows[f"{name}_conf"] = conf
                rows[f"{name}_low"] = value - conf
                rows[f"{name}_high"] = value + conf
                rows[f"{name}_distinguishable_from_0"] = self.distinguishable(name)
        df = pd.DataFrame(rows)
        order = [self.parameters.index(p) for p in self.ranking()]
        df = df.iloc[order].reset_index(drop=True)
        df.insert(0, "rank", np.arange(1, len(df) + 1))
        return df

    def not_distinguishable(self) -> list[str]:
        """Parameters whose ranking index is not distinguishable from 0."""
        mask = self.distinguishable(self.rank_by)
        if mask is None:
            return []
        return [p for p, ok in zip(self.parameters, mask, strict=True) if not ok]

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready: flat index lists keyed by name (``S1``, ``S1_conf``...), plus the table."""
        out: dict[str, Any] = {
            "method": self.method,
            "target": self.target,
            "parameters": list(self.parameters),
        }
        for key, value in self.indices.items():
            out[key] = [_json_float(v) for v in np.asarray(value, dtype=float)]
        out["index_keys"] = list(self.indices)
        out["rank_by"] = self.rank_by
        out["ranking"] = self.ranking()
        out["not_distinguishable_from_0"] = self.not_distinguishable()
        out["table"] = [
            {k: _json_value(v) for k, v in row.items()}
            for row in self.table().to_dict(orient="records")
        ]
        out["settings"] = dict(self.settings)
        out["problem"] = dict(self.problem)
        out["diagnostics"] = _jsonable(dict(self.diagnostics))
        return out

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> SensitivityResult:
        """Rebuild a result from :meth:`to_dict` output (a stored report)."""
        indices = {
            k: np.array([np.nan if v is None else v for v in data[k]], dtype=float)
            for k in data["index_keys"]
        }
        return cls(
            method=data["method"],
            target=data["target"],
            parameters=tuple(data["parameters"]),
            indices=indices,
            rank_by=data["rank_by"],
            settings=data.get("settings", {}),
            problem=data.get("problem", {}),
            diagnostics=data.get("diagnostics", {}),
        )


def _nan_low(x: float) -> float:
    return -np.inf if not np.isfinite(x) else float(x)


def _json_float(x: float) -> float | None:
    return float(x) if np.isfinite(x) else None


def _json_value(v: Any) -> Any:
    if isinstance(v, (bool, np.bool_)):
        return bool(v)
    if isinstance(v, (int, np.integer)):
        return int(v)
    if isinstance(v, (float, np.floating)):
        return _json_float(float(v))
    return v


def _jsonable(obj: Any) -> Any:
    if isinstance(obj, Mapping):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return [_jsonable(v) for v in obj.tolist()]
    return _json_value(obj)
