"""Encode table rows of named parameters as GP inputs in the unit cube, and back.

:class:`InputEncoder` is the one place that knows how a parameter space becomes GP
features:

- **fixed parameters are dropped** (they do not vary, so they carry no information; a point
  given for prediction may omit them, and they are filled from the space);
- **continuous and integer parameters** are scaled to ``[0, 1]`` from the space's bounds
  (integers are treated as continuous by the GP and rounded when decoded);
- **categorical parameters are one-hot columns in {0, 1}**, one per choice, each with its own
  Matern length scale. Why one-hot rather than one GP per category: the platform's
  categoricals (``glass`` = dry/wet, ``fidelity``) change the response smoothly in most of the
  space, so one GP shares the trend across categories and needs far fewer points than one
  GP per category would; the fitted length scale of a one-hot column says how different the
  categories are (long = alike). The cost is that all categories of one parameter are
  equally far apart, which is exact for two choices.

It validates points at the boundary (unknown or missing columns, values out of bounds,
unknown choices, a fixed parameter given a different value) with one-line
:class:`chatter.InvalidParameter` errors naming the field and the accepted range.

It works without :mod:`doe`: :meth:`InputEncoder.from_bounds` builds one from plain
``name -> (low, high)`` bounds; :meth:`InputEncoder.from_space` reads a
``doe.ParameterSpace`` (duck-typed: ``.free``, parameters with ``name``, ``kind``, ``low``,
``high``, ``choices``, and ``.fixed`` mapping name -> value).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from chatter import InvalidParameter

KINDS = ("continuous", "integer", "categorical")
_TOL = 1e-9


@dataclass(frozen=True)
class InputSpec:
    """One free input: a numeric range or a list of choices."""

    name: str
    kind: str = "continuous"
    low: float | None = None
    high: float | None = None
    choices: tuple = ()

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise InvalidParameter(
                f"parameter {self.name!r}: kind must be one of {', '.join(KINDS)}; "
                f"got {self.kind!r}"
            )
        if self.kind == "categorical":
            if len(self.choices) < 1:
                raise InvalidParameter(f"parameter {self.name!r}: categorical needs choices")
        elif not (
            self.low is not None
            and self.high is not None
            and np.isfinite(self.low)
            and np.isfinite(self.high)
            and self.high > self.low
        ):
            raise InvalidParameter(
                f"parameter {self.name!r}: needs finite bounds low < high; "
                f"got ({self.low}, {self.high})"
            )

    @property
    def feature_names(self) -> list[str]:
        """Encoded column names: the name, or ``name=choice`` per one-hot column."""
        if self.kind == "categorical":
            return [f"{self.name}={c}" for c in self.choices]
        return [self.name]


@dataclass(frozen=True)
class InputEncoder:
    """Free inputs (in order) plus the fixed parameters' values."""

    inputs: tuple[InputSpec, ...]
    fixed: Mapping[str, object] = field(default_factory=dict)

    def __post_init__(self) -> None:
        names = [s.name for s in self.inputs]
        if len(set(names)) != len(names):
            raise InvalidParameter(f"duplicate parameter names in {names}")
        if not names:
            raise InvalidParameter("the parameter space has no free parameter to fit on")
        both = set(names) & set(self.fixed)
        if both:
            raise InvalidParameter(f"parameters both free and fixed: {sorted(both)}")

    # ---------------------------------------------------------------- builders
    @classmethod
    def from_bounds(
        cls, bounds: Mapping[str, tuple[float, float]], fixed: Mapping[str, object] | None = None
    ) -> InputEncoder:
        """Continuous inputs from ``name -> (low, high)``, in the mapping's order."""
        specs = tuple(
            InputSpec(n, "continuous", float(lo), float(hi)) for n, (lo, hi) in bounds.items()
        )
        return cls(specs, dict(fixed or {}))

    @classmethod
    def from_space(cls, space) -> InputEncoder:
        """From a ``doe.ParameterSpace`` (free parameters in the space's order)."""
        specs = []
        for p in space.free:
            if p.kind == "categorical":
                specs.append(InputSpec(p.name, "categorical", choices=tuple(p.choices)))
            else:
                specs.append(InputSpec(p.name, p.kind, float(p.low), float(p.high)))
        fixed = space.fixed
        if not isinstance(fixed, Mapping):  # a sequence of fixed Parameter objects
            fixed = {p.name: p.value for p in fixed}
        return cls(tuple(specs), dict(fixed))

    @classmethod
    def from_dict(cls, data: Mapping) -> InputEncoder:
        """Rebuild from :meth:`to_dict` (model files); InvalidParameter on a malformed one."""
        try:
            specs = tuple(
                InputSpec(
                    str(s["name"]), str(s["kind"]),
                    None if s.get("low") is None else float(s["low"]),
                    None if s.get("high") is None else float(s["high"]),
                    tuple(s.get("choices") or ()),
                )
                for s in data["inputs"]
            )
            fixed = dict(data.get("fixed") or {})
        except (KeyError, TypeError, ValueError) as exc:
            raise InvalidParameter(f"encoder: malformed description ({exc})") from None
        return cls(specs, fixed)

    # -------------------------------------------------------------- properties
    @property
    def names(self) -> list[str]:
        """Free input names, in order."""
        return [s.name for s in self.inputs]

    @property
    def feature_names(self) -> list[str]:
        """Encoded GP feature names, in order."""
        return [f for s in self.inputs for f in s.feature_names]

    @property
    def n_features(self) -> int:
        """Number of GP input columns (one-hot columns counted)."""
        return len(self.feature_names)

    @property
    def n_inputs(self) -> int:
        """Number of free parameters."""
        return len(self.inputs)

    # -------------------------------------------------------------- validation
    def check_frame(self, frame: pd.DataFrame, *, passthrough: Iterable[str] = ()) -> pd.DataFrame:
        """Validated free-input columns of ``frame`` (in order); one-line errors otherwise.

        Columns may be the free inputs, the fixed parameters (which must then equal their
        fixed value) and any of ``passthrough`` (ignored here). Anything else is an unknown
        column.
        """
        passthrough = set(passthrough)
        known = set(self.names) | set(self.fixed) | passthrough
        unknown = [c for c in frame.columns if c not in known]
        if unknown:
            accepted = ", ".join(self.names + list(self.fixed))
            raise InvalidParameter(f"unknown column {unknown[0]!r}; accepted: {accepted}")
        missing = [n for n in self.names if n not in frame.columns]
        if missing:
            raise InvalidParameter(
                f"missing column {missing[0]!r} (a free parameter); needed: {', '.join(self.names)}"
            )
        for name, value in self.fixed.items():
            if name in frame.columns and not _all_equal(frame[name], value):
                raise InvalidParameter(
                    f"{name} is fixed at {value!r} in this space; got other values"
                )
        for spec in self.inputs:
            _check_column(spec, frame[spec.name])
        return frame[self.names].reset_index(drop=True)

    # -------------------------------------------------------------- transforms
    def transform(self, frame: pd.DataFrame) -> np.ndarray:
        """Validated rows -> GP features in ``[0, 1]``, shape (n, n_features)."""
        frame = self.check_frame(
            frame, passthrough=frame.columns.difference(self.names + list(self.fixed))
        )
        cols = []
        for spec in self.inputs:
            col = frame[spec.name]
            if spec.kind == "categorical":
                keys = col.map(str).to_numpy()
                for choice in spec.choices:
                    cols.append((keys == str(choice)).astype(float))
            else:
                cols.append((col.to_numpy(dtype=float) - spec.low) / (spec.high - spec.low))
        return np.clip(np.column_stack(cols), 0.0, 1.0)

    def inverse_transform(self, z: np.ndarray, *, with_fixed: bool = False) -> pd.DataFrame:
        """GP features -> a table of parameters (integers rounded, argmax for categoricals)."""
        z = np.asarray(z, dtype=float)
        if z.ndim != 2 or z.shape[1] != self.n_features:
            raise InvalidParameter(
                f"expected an array of shape (n, {self.n_features}); got {z.shape}"
            )
        out: dict[str, object] = {}
        j = 0
        for spec in self.inputs:
            if spec.kind == "categorical":
                block = z[:, j : j + len(spec.choices)]
                out[spec.name] = [spec.choices[i] for i in np.argmax(block, axis=1)]
                j += len(spec.choices)
            else:
                v = spec.low + np.clip(z[:, j], 0.0, 1.0) * (spec.high - spec.low)
                out[spec.name] = np.round(v).astype(int) if spec.kind == "integer" else v
                j += 1
        frame = pd.DataFrame(out)
        if with_fixed:
            for name, value in self.fixed.items():
                frame[name] = value
        return frame

    def sample_unit(self, n: int, rng: np.random.Generator) -> np.ndarray:
        """``n`` uniformly random valid points, encoded (integers on the grid, one-hot exact)."""
        cols = []
        for spec in self.inputs:
            if spec.kind == "categorical":
                pick = rng.integers(len(spec.choices), size=n)
                cols.append(np.eye(len(spec.choices))[pick])
            elif spec.kind == "integer":
                lo, hi = int(np.ceil(spec.low)), int(np.floor(spec.high))
                v = rng.integers(lo, hi + 1, size=n)
                cols.append(((v - spec.low) / (spec.high - spec.low))[:, None])
            else:
                cols.append(rng.random(n)[:, None])
        return np.hstack(cols)

    def to_dict(self) -> dict[str, object]:
        """A JSON-friendly description (for validation reports)."""
        return {
            "inputs": [
                {
                    "name": s.name,
                    "kind": s.kind,
                    "low": s.low,
                    "high": s.high,
                    "choices": list(s.choices),
                }
                for s in self.inputs
            ],
            "fixed": {k: v for k, v in self.fixed.items()},
            "feature_names": self.feature_names,
        }


def _all_equal(col: pd.Series, value: object) -> bool:
    if isinstance(value, int | float | np.number) and not isinstance(value, bool):
        vals = pd.to_numeric(col, errors="coerce").to_numpy(dtype=float)
        return bool(np.all(np.isclose(vals, float(value), rtol=1e-12, atol=0.0)))
    return bool(np.all(col.map(str).to_numpy() == str(value)))


def _check_column(spec: InputSpec, col: pd.Series) -> None:
    if spec.kind == "categorical":
        allowed = {str(c) for c in spec.choices}
        bad = [v for v in col.map(str) if v not in allowed]
        if bad:
            raise InvalidParameter(
                f"{spec.name} must be one of {', '.join(map(str, spec.choices))}; got {bad[0]!r}"
            )
        return
    vals = pd.to_numeric(col, errors="coerce").to_numpy(dtype=float)
    if not np.all(np.isfinite(vals)):
        i = int(np.flatnonzero(~np.isfinite(vals))[0])
        raise InvalidParameter(f"{spec.name} must be a number; got {col.iloc[i]!r} in row {i}")
    tol = _TOL * (spec.high - spec.low)
    out = (vals < spec.low - tol) | (vals > spec.high + tol)
    if np.any(out):
        i = int(np.flatnonzero(out)[0])
        raise InvalidParameter(
            f"{spec.name} must be in [{spec.low:g}, {spec.high:g}]; got {vals[i]:g} in row {i}"
        )
    if spec.kind == "integer" and not np.allclose(vals, np.round(vals)):
        i = int(np.flatnonzero(~np.isclose(vals, np.round(vals)))[0])
        raise InvalidParameter(f"{spec.name} must be an integer; got {vals[i]:g} in row {i}")
