"""Parameter spaces: what a sweep varies, what it holds fixed, and how both map to the unit cube.

A space is validated once, when it is built (from a TOML file, a dict or in code); everything
downstream (designs, the runner, the store) trusts it. Every problem is reported as one line
naming the field, the accepted range and the value received.

Unit-cube mapping (used by every design, so all of them treat the kinds alike):

- ``continuous`` ``[low, high]``: ``x = low + u * (high - low)``.
- ``integer`` ``low..high`` (both included, ``k = high - low + 1`` levels): the unit interval is
  cut into ``k`` equal cells and cell ``i`` maps to ``low + i``; ``to_unit`` returns the centre
  of the cell, ``(i + 0.5) / k``. A Latin hypercube of ``n`` points is therefore balanced over
  the levels when ``n`` is a multiple of ``k``.
- ``categorical`` with ``m`` choices: the same with cells mapping to ``choices[i]``.
"""

from __future__ import annotations

import math
import re
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from chatter import InvalidParameter, StudyError

KINDS = ("continuous", "integer", "categorical")
Scalar = str | int | float | bool

_NAME = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")
NAME_PATTERN = _NAME
"""Parameter and output names: letters, digits and ``_``, not starting with a digit (they
become table columns and, for a fitted target, file names)."""
_PARAM_KEYS = {"unit", "kind", "bounds", "low", "high", "choices", "value", "description"}
_TOP_KEYS = {"study", "parameters", "fixed"}
_STUDY_KEYS = {"name", "description", "evaluator"}


def _is_number(x: Any) -> bool:
    return isinstance(x, int | float | np.integer | np.floating) and not isinstance(x, bool)


def _is_scalar(x: Any) -> bool:
    return isinstance(x, str | bool) or _is_number(x)


def _native(x: Any) -> Any:
    """numpy scalars -> Python scalars, so evaluators and TOML see plain values."""
    return x.item() if isinstance(x, np.generic) else x


@dataclass(frozen=True)
class Parameter:
    """One named input of the evaluator.

    A free parameter has ``low``/``high`` (``continuous``, ``integer``) or ``choices``
    (``categorical``); a fixed one has ``value`` set and is passed unchanged to every point.
    """

    name: str
    unit: str = ""
    kind: str = "continuous"
    low: float | int | None = None
    high: float | int | None = None
    choices: tuple[Scalar, ...] | None = None
    value: Scalar | None = None
    description: str = ""

    def __post_init__(self) -> None:
        _check_parameter(self)

    @property
    def is_fixed(self) -> bool:
        return self.value is not None

    @property
    def n_levels(self) -> int | None:
        """Number of distinct values of a free integer or categorical parameter."""
        if self.kind == "integer":
            return int(self.high) - int(self.low) + 1
        if self.kind == "categorical":
            return len(self.choices)
        return None

    def from_unit(self, u: np.ndarray) -> np.ndarray:
        """Map unit-interval coordinates to values of this parameter (see module docstring)."""
        u = np.asarray(u, dtype=float)
        if self.kind == "continuous":
            return self.low + u * (self.high - self.low)
        idx = np.minimum((u * self.n_levels).astype(int), self.n_levels - 1)
        if self.kind == "integer":
            return (int(self.low) + idx).astype(np.int64)
        return np.array([self.choices[i] for i in idx], dtype=object)

    def to_unit(self, values: Iterable[Any]) -> np.ndarray:
        """Map values to the unit interval; raise InvalidParameter for a value out of range."""
        vals = list(values)
        if self.kind == "categorical":
            index = {c: i for i, c in enumerate(self.choices)}
            out = []
            for v in vals:
                v = _native(v)
                if v not in index or isinstance(v, bool) != isinstance(self.choices[0], bool):
                    raise InvalidParameter(
                        f"{self.name}: value {v!r} is not one of {list(self.choices)}"
                    )
                out.append((index[v] + 0.5) / self.n_levels)
            return np.array(out, dtype=float)
        arr = np.empty(len(vals), dtype=float)
        for i, v in enumerate(vals):
            v = _native(v)
            if not _is_number(v) or not math.isfinite(v):
                raise InvalidParameter(f"{self.name}: expected a number, got {v!r}")
            if not self.low <= v <= self.high:
                raise InvalidParameter(
                    f"{self.name}: value {v!r} outside [{self.low}, {self.high}]"
                )
            if self.kind == "integer" and v != int(v):
                raise InvalidParameter(f"{self.name}: expected an integer, got {v!r}")
            arr[i] = v
        if self.kind == "integer":
            return (arr - self.low + 0.5) / self.n_levels
        return (arr - self.low) / (self.high - self.low)

    def to_dict(self) -> dict[str, Any]:
        """The TOML table of this parameter (without its name)."""
        d: dict[str, Any] = {}
        if self.unit:
            d["unit"] = self.unit
        d["kind"] = self.kind
        if self.low is not None:
            d["bounds"] = [self.low, self.high]
        if self.choices is not None:
            d["choices"] = list(self.choices)
        if self.value is not None:
            d["value"] = self.value
        if self.description:
            d["description"] = self.description
        return d


def _check_parameter(p: Parameter) -> None:
    where = f"parameters.{p.name}"
    if not isinstance(p.name, str) or not _NAME.match(p.name):
        raise StudyError(
            f"parameter name {p.name!r} is not a valid identifier (letters, digits, _)"
        )
    if not isinstance(p.unit, str):
        raise StudyError(f"{where}.unit: expected a string, got {p.unit!r}")
    if p.kind not in KINDS:
        raise StudyError(f"{where}.kind: expected one of {', '.join(KINDS)}, got {p.kind!r}")
    if p.value is not None and not _is_scalar(p.value):
        raise StudyError(f"{where}.value: expected a string, number or boolean, got {p.value!r}")
    if p.kind == "categorical":
        if p.low is not None or p.high is not None:
            raise StudyError(f"{where}: a categorical parameter takes choices, not bounds")
        if p.choices is None:
            if p.value is None:
                raise StudyError(f"{where}.choices: missing; list the allowed values")
            return
        if not isinstance(p.choices, tuple) or not p.choices:
            raise StudyError(f"{where}.choices: expected a non-empty list, got {p.choices!r}")
        if not all(_is_scalar(c) for c in p.choices):
            raise StudyError(f"{where}.choices: expected strings, numbers or booleans")
        if len(set(p.choices)) != len(p.choices):
            raise StudyError(f"{where}.choices: duplicate values in {list(p.choices)}")
        if p.value is None and len(p.choices) < 2:
            raise StudyError(
                f"{where}.choices: a free categorical needs at least 2 choices; "
                "use value = ... to fix it"
            )
        if p.value is not None and p.value not in p.choices:
            raise InvalidParameter(f"{where}.value: {p.value!r} is not one of {list(p.choices)}")
        return
    if p.choices is not None:
        raise StudyError(f"{where}: a {p.kind} parameter takes bounds, not choices")
    if p.low is None and p.high is None:
        if p.value is None:
            raise StudyError(f"{where}.bounds: missing; give bounds = [low, high] or a value")
        if not _is_number(p.value):
            raise StudyError(f"{where}.value: expected a number for kind {p.kind}, got {p.value!r}")
        return
    for label, b in (("low", p.low), ("high", p.high)):
        if not _is_number(b):
            raise StudyError(f"{where}.bounds: {label} must be a number, got {b!r}")
        if not math.isfinite(b):
            raise StudyError(f"{where}.bounds: {label} must be finite, got {b!r}")
        if p.kind == "integer" and b != int(b):
            raise StudyError(f"{where}.bounds: integer bounds must be whole numbers, got {b!r}")
    if p.low > p.high:
        raise StudyError(
            f"{where}.bounds: reversed bounds [{p.low}, {p.high}]; expected low < high"
        )
    if p.low == p.high and p.value is None:
        raise StudyError(
            f"{where}.bounds: empty range [{p.low}, {p.high}]; use value = {p.low} to fix it"
        )
    if p.value is not None:
        if not _is_number(p.value) or not p.low <= p.value <= p.high:
            raise InvalidParameter(
                f"{where}.value: {p.value!r} outside the bounds [{p.low}, {p.high}]"
            )


@dataclass(frozen=True)
class ParameterSpace:
    """An ordered, validated set of parameters (free and fixed) plus study-level metadata.

    ``evaluator`` is an optional evaluator spec named by the space file (``"fem"`` or
    ``"module:function"``); doe never resolves ``"fem"`` itself.
    """

    parameters: tuple[Parameter, ...]
    name: str = ""
    description: str = ""
    evaluator: str | None = None
    _by_name: dict = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        params = tuple(self.parameters)
        object.__setattr__(self, "parameters", params)
        seen: dict[str, Parameter] = {}
        for p in params:
            if not isinstance(p, Parameter):
                raise StudyError(f"parameters: expected Parameter objects, got {p!r}")
            if p.name in seen:
                raise StudyError(f"parameters.{p.name}: defined twice")
            seen[p.name] = p
        object.__setattr__(self, "_by_name", seen)
        if not any(not p.is_fixed for p in params):
            raise StudyError("parameters: no free parameter; give at least one bounds or choices")
        if self.evaluator is not None and not isinstance(self.evaluator, str):
            raise StudyError(f"study.evaluator: expected a string, got {self.evaluator!r}")

    # -- views -------------------------------------------------------------------------------
    @property
    def free(self) -> tuple[Parameter, ...]:
        """The varying parameters, in file order."""
        return tuple(p for p in self.parameters if not p.is_fixed)

    @property
    def fixed(self) -> dict[str, Scalar]:
        """Fixed parameters and operating conditions: name -> value."""
        return {p.name: p.value for p in self.parameters if p.is_fixed}

    @property
    def names(self) -> list[str]:
        """Names of the free parameters, in order (the columns of a design)."""
        return [p.name for p in self.free]

    @property
    def bounds(self) -> dict[str, tuple[float, float]]:
        """(low, high) of each free numeric (continuous or integer) parameter."""
        return {p.name: (p.low, p.high) for p in self.free if p.kind != "categorical"}

    @property
    def dim(self) -> int:
        return len(self.free)

    def __getitem__(self, name: str) -> Parameter:
        try:
            return self._by_name[name]
        except KeyError:
            raise StudyError(
                f"unknown parameter {name!r}; the space has {', '.join(self._by_name)}"
            ) from None

    def __contains__(self, name: object) -> bool:
        return name in self._by_name

    def with_fixed(self, name: str, value: Scalar) -> ParameterSpace:
        """A copy with ``name`` fixed to ``value`` (added as a fixed parameter if absent)."""
        if name in self:
            p = self[name]
            if not p.is_fixed:
                raise InvalidParameter(
                    f"{name}: is a free parameter of the space; cannot also fix it to {value!r}"
                )
            new = replace(p, value=value)
            params = tuple(new if q.name == name else q for q in self.parameters)
        else:
            params = (*self.parameters, _fixed_parameter(name, value, "fixed"))
        return replace(self, parameters=params)

    # -- unit cube ---------------------------------------------------------------------------
    def from_unit(self, array: np.ndarray) -> pd.DataFrame:
        """Map points of the unit cube, shape (n, dim), to a DataFrame of free values."""
        u = np.asarray(array, dtype=float)
        if u.ndim != 2 or u.shape[1] != self.dim:
            raise InvalidParameter(
                f"unit-cube array: expected shape (n, {self.dim}), got {u.shape}"
            )
        if u.size and (not np.all(np.isfinite(u)) or u.min() < 0.0 or u.max() > 1.0):
            raise InvalidParameter("unit-cube array: values must lie in [0, 1]")
        return pd.DataFrame({p.name: p.from_unit(u[:, j]) for j, p in enumerate(self.free)})

    def to_unit(self, df: pd.DataFrame) -> np.ndarray:
        """Map a DataFrame of free values (extra columns ignored) to the unit cube, (n, dim)."""
        missing = [n for n in self.names if n not in df.columns]
        if missing:
            raise InvalidParameter(f"design table: missing column(s) {', '.join(missing)}")
        if not self.dim:
            return np.empty((len(df), 0))
        return np.column_stack([p.to_unit(df[p.name].tolist()) for p in self.free])

    # -- serialisation -----------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        study = {k: v for k, v in (("name", self.name), ("description", self.description),
                                   ("evaluator", self.evaluator)) if v}
        d: dict[str, Any] = {}
        if study:
            d["study"] = study
        d["parameters"] = {p.name: p.to_dict() for p in self.parameters}
        return d

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> ParameterSpace:
        """Build and validate a space from the structure of a space file (see docs/doe.md)."""
        if not isinstance(d, Mapping):
            raise StudyError(f"space: expected a table, got {type(d).__name__}")
        unknown = set(d) - _TOP_KEYS
        if unknown:
            raise StudyError(
                f"unknown section(s) {', '.join(sorted(unknown))}; expected "
                f"{', '.join(sorted(_TOP_KEYS))}"
            )
        study = d.get("study", {})
        if not isinstance(study, Mapping):
            raise StudyError("study: expected a table")
        bad = set(study) - _STUDY_KEYS
        if bad:
            raise StudyError(
                f"study: unknown key(s) {', '.join(sorted(bad))}; expected "
                f"{', '.join(sorted(_STUDY_KEYS))}"
            )
        for key in _STUDY_KEYS & set(study):
            if not isinstance(study[key], str):
                raise StudyError(f"study.{key}: expected a string, got {study[key]!r}")
        params_d = d.get("parameters")
        if not isinstance(params_d, Mapping) or not params_d:
            raise StudyError("parameters: missing or empty; define at least one [parameters.NAME]")
        params = [_parameter_from_dict(name, spec) for name, spec in params_d.items()]
        fixed_d = d.get("fixed", {})
        if not isinstance(fixed_d, Mapping):
            raise StudyError("fixed: expected a table of name = value")
        for name, value in fixed_d.items():
            if name in params_d:
                raise StudyError(f"fixed.{name}: already defined under [parameters.{name}]")
            params.append(_fixed_parameter(name, value, "fixed"))
        return cls(
            parameters=tuple(params),
            name=study.get("name", ""),
            description=study.get("description", ""),
            evaluator=study.get("evaluator"),
        )

    @classmethod
    def from_toml(cls, path: str | Path) -> ParameterSpace:
        """Read and validate a space file; errors are prefixed with the file name."""
        import tomllib

        path = Path(path)
        try:
            data = tomllib.loads(path.read_text(encoding="utf-8"))
        except FileNotFoundError:
            raise StudyError(f"space file {path}: not found") from None
        except IsADirectoryError:
            raise StudyError(f"space file {path}: is a directory, expected a TOML file") from None
        except UnicodeDecodeError as exc:
            raise StudyError(f"space file {path}: not UTF-8 text ({exc.reason})") from None
        except tomllib.TOMLDecodeError as exc:
            raise StudyError(f"space file {path}: invalid TOML: {exc}") from None
        try:
            return cls.from_dict(data)
        except StudyError as exc:
            raise StudyError(f"{path.name}: {exc}") from None
        except InvalidParameter as exc:
            raise InvalidParameter(f"{path.name}: {exc}") from None

    def to_toml(self) -> str:
        """TOML text that :meth:`from_toml` reads back into an equal space."""
        from doe._toml import dumps

        return dumps(self.to_dict())


def _fixed_parameter(name: str, value: Any, where: str) -> Parameter:
    if not isinstance(name, str) or not _NAME.match(name):
        raise StudyError(f"{where}: name {name!r} is not a valid identifier")
    if not _is_scalar(value):
        raise StudyError(f"{where}.{name}: expected a string, number or boolean, got {value!r}")
    kind = "categorical" if isinstance(value, str | bool) else (
        "integer" if isinstance(value, int) else "continuous")
    return Parameter(name=name, kind=kind, value=_native(value))


def _parameter_from_dict(name: str, spec: Any) -> Parameter:
    where = f"parameters.{name}"
    if not isinstance(spec, Mapping):
        raise StudyError(f"{where}: expected a table (unit, kind, bounds, choices or value)")
    unknown = set(spec) - _PARAM_KEYS
    if unknown:
        raise StudyError(
            f"{where}: unknown key(s) {', '.join(sorted(unknown))}; expected "
            f"{', '.join(sorted(_PARAM_KEYS))}"
        )
    low, high = spec.get("low"), spec.get("high")
    if "bounds" in spec:
        if "low" in spec or "high" in spec:
            raise StudyError(f"{where}: give either bounds or low/high, not both")
        b = spec["bounds"]
        if not isinstance(b, list | tuple) or len(b) != 2:
            raise StudyError(f"{where}.bounds: expected [low, high], got {b!r}")
        low, high = b
    elif ("low" in spec) != ("high" in spec):
        raise StudyError(f"{where}: give both low and high")
    choices = spec.get("choices")
    if choices is not None:
        if not isinstance(choices, list | tuple):
            raise StudyError(f"{where}.choices: expected a list, got {choices!r}")
        choices = tuple(choices)
    kind = spec.get("kind")
    if kind is None:
        if choices is not None:
            kind = "categorical"
        elif "value" in spec and low is None and isinstance(spec["value"], str | bool):
            kind = "categorical"
        elif "value" in spec and low is None and isinstance(spec["value"], int):
            kind = "integer"
        else:
            kind = "continuous"
    return Parameter(
        name=name,
        unit=spec.get("unit", ""),
        kind=kind,
        low=low,
        high=high,
        choices=choices,
        value=spec.get("value"),
        description=spec.get("description", ""),
    )


def check_name(name: Any, what: str) -> str:
    """``name`` if it is a valid parameter/output name (:data:`NAME_PATTERN`), else a
    one-line InvalidParameter naming ``what``."""
    if not isinstance(name, str) or not _NAME.match(name):
        raise InvalidParameter(
            f"{what}: {name!r} is not a column name (letters, digits and _, not starting "
            "with a digit)"
        )
    return name


def load_space(path: str | Path) -> ParameterSpace:
    """Read a space file (TOML); see docs/doe.md for the format."""
    return ParameterSpace.from_toml(path)


def check_space(space: ParameterSpace, parameter_ranges: Mapping[str, Any] | None) -> None:
    """Check a space against what an evaluator accepts (its ``parameter_ranges`` attribute).

    ``parameter_ranges`` maps each accepted name to a closed numeric interval ``(lo, hi)`` or a
    tuple of allowed choices. Raises InvalidParameter for an unknown name, a bound or fixed
    value outside the accepted range, or a kind that does not fit (numbers vs choices).
    """
    if parameter_ranges is None:
        return
    accepted = ", ".join(parameter_ranges)
    for p in space.parameters:
        if p.name not in parameter_ranges:
            raise InvalidParameter(
                f"{p.name}: unknown parameter; the evaluator accepts {accepted}"
            )
        rng = tuple(parameter_ranges[p.name])
        numeric = len(rng) == 2 and all(_is_number(x) for x in rng)
        if numeric:
            lo, hi = rng
            if p.kind == "categorical" or (p.is_fixed and not _is_number(p.value)):
                raise InvalidParameter(
                    f"{p.name}: expected numbers in [{lo}, {hi}], got "
                    f"{list(p.choices) if p.choices else p.value!r}"
                )
            if p.is_fixed:
                if not lo <= p.value <= hi:
                    raise InvalidParameter(
                        f"{p.name}: value {p.value} outside the accepted range [{lo}, {hi}]"
                    )
            elif p.low < lo or p.high > hi:
                raise InvalidParameter(
                    f"{p.name}: bounds [{p.low}, {p.high}] outside the accepted range [{lo}, {hi}]"
                )
        else:
            allowed = list(rng)
            values = [p.value] if p.is_fixed else (list(p.choices) if p.choices else None)
            if values is None:
                raise InvalidParameter(
                    f"{p.name}: expected one of {allowed}, got numeric bounds [{p.low}, {p.high}]"
                )
            bad = [v for v in values if v not in allowed]
            if bad:
                raise InvalidParameter(
                    f"{p.name}: {bad[0]!r} is not accepted; expected one of {allowed}"
                )
