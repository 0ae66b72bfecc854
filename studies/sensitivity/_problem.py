"""The SALib problem: which parameters vary, over which bounds, and what the others are held at.

SALib only handles independent continuous inputs. A categorical parameter (``glass`` =
dry/wet) or a fixed one cannot enter the problem, so it is *excluded* and held at one value
(its declared ``value``, else its first choice). The exclusions and the held values are kept
with the problem, written into every report, and used to complete each input table handed
to a predictor or an evaluator, which usually want every column of the space.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pandas as pd

from chatter import InvalidParameter

__all__ = ["SensitivityProblem", "problem_from_bounds", "problem_from_space"]

@dataclass(frozen=True)
class SensitivityProblem:
    """Inputs of a sensitivity analysis: varied names and bounds, plus held (excluded) inputs.

    Attributes
    ----------
    names, bounds
        Varied inputs, in order, and their ``(low, high)`` ranges.
    held
        Values of the inputs that are not varied (fixed or categorical), added as constant
        columns to every input table.
    excluded
        Why each held input is not varied (one sentence each), reported with the indices.
    """

    names: tuple[str, ...]
    bounds: tuple[tuple[float, float], ...]
    held: Mapping[str, Any] = field(default_factory=dict)
    excluded: Mapping[str, str] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if len(self.names) == 0:
            raise InvalidParameter(
                "sensitivity problem: no continuous free parameter to vary "
                f"(excluded: {dict(self.excluded) or 'none'})"
            )
        if len(self.names) != len(self.bounds):
            raise InvalidParameter(
                f"sensitivity problem: {len(self.names)} names but {len(self.bounds)} bounds"
            )
        if len(set(self.names)) != len(self.names):
            raise InvalidParameter(f"sensitivity problem: duplicate names in {self.names}")
        for name, (low, high) in zip(self.names, self.bounds, strict=True):
            if not (np.isfinite(low) and np.isfinite(high) and low < high):
                raise InvalidParameter(
                    f"sensitivity problem: bounds of {name} must be finite with low < high, "
                    f"got ({low}, {high})"
                )

    @property
    def num_vars(self) -> int:
        """Number of varied inputs ``D``."""
        return len(self.names)

    def salib(self) -> dict[str, Any]:
        """The problem as the dict SALib's samplers and analysers take."""
        return {
            "num_vars": self.num_vars,
            "names": list(self.names),
            "bounds": [list(b) for b in self.bounds],
        }

    def frame(self, X: np.ndarray) -> pd.DataFrame:
        """Input table for an ``(n, D)`` sample: the varied columns plus the held constants."""
        X = np.asarray(X, dtype=float)
        if X.ndim != 2 or X.shape[1] != self.num_vars:
            raise InvalidParameter(
                f"sample must have shape (n, {self.num_vars}), got {X.shape}"
            )
        df = pd.DataFrame(X, columns=list(self.names))
        for name, value in self.held.items():
            df[name] = value
        return df

    def describe(self) -> dict[str, Any]:
        """JSON-ready description, written into reports."""
        return {
            "parameters": list(self.names),
            "bounds": {n: list(b) for n, b in zip(self.names, self.bounds, strict=True)},
            "held": dict(self.held),
            "excluded": dict(self.excluded),
        }


def problem_from_bounds(
    bounds: Mapping[str, tuple[float, float]],
    *,
    held: Mapping[str, Any] | None = None,
    excluded: Mapping[str, str] | None = None,
) -> SensitivityProblem:
    """A problem from a ``name -> (low, high)`` mapping (analytic functions, tests)."""
    held = dict(held or {})
    excluded = dict(excluded or {})
    for name in held:
        excluded.setdefault(name, f"held at {held[name]!r}")
    return SensitivityProblem(
        names=tuple(bounds),
        bounds=tuple((float(lo), float(hi)) for lo, hi in bounds.values()),
        held=held,
        excluded=excluded,
    )


def problem_from_space(
    space: Any,
    *,
    include: Iterable[str] | None = None,
    held: Mapping[str, Any] | None = None,
) -> SensitivityProblem:
    """The problem over a ``doe.ParameterSpace``: its free continuous parameters.

    Excluded and held (each with its reason in ``excluded``):

    - fixed parameters, at their value;
    - free categorical ones (``glass``), at ``held[name]`` or their first choice;
    - free integer ones, at ``held[name]`` or the middle level: SALib's designs are
      continuous and the evaluator would reject a fractional level;
    - with ``include``, every free continuous parameter not listed, at ``held[name]`` or the
      middle of its range.
    """
    held_in = dict(held or {})
    include_set = None if include is None else set(include)
    names: list[str] = []
    bounds: list[tuple[float, float]] = []
    held_out: dict[str, Any] = {}
    excluded: dict[str, str] = {}
    for p in space.parameters:
        kind = str(getattr(p, "kind", "continuous")).lower()
        value = getattr(p, "value", None)
        choices = getattr(p, "choices", None)
        if getattr(p, "is_fixed", value is not None):
            held_out[p.name] = held_in.get(p.name, value)
            excluded[p.name] = f"fixed at {held_out[p.name]!r} in the space"
        elif kind == "categorical":
            held_out[p.name] = held_in.get(p.name, list(choices)[0])
            excluded[p.name] = (
                f"categorical (SALib needs continuous inputs); held at {held_out[p.name]!r}"
            )
        elif kind == "integer":
            held_out[p.name] = held_in.get(p.name, int(round(0.5 * (p.low + p.high))))
            excluded[p.name] = (
                f"integer (SALib designs are continuous); held at {held_out[p.name]!r}"
            )
        elif include_set is not None and p.name not in include_set:
            held_out[p.name] = held_in.get(p.name, 0.5 * (float(p.low) + float(p.high)))
            excluded[p.name] = f"not requested; held at {held_out[p.name]!r}"
        else:
            names.append(p.name)
            bounds.append((float(p.low), float(p.high)))
    if include_set is not None:
        unknown = include_set - set(names) - set(held_out)
        if unknown:
            raise InvalidParameter(
                f"sensitivity: unknown parameter(s) {sorted(unknown)}; "
                f"the space has {[p.name for p in space.parameters]}"
            )
    return SensitivityProblem(tuple(names), tuple(bounds), held_out, excluded)
