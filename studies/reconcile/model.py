"""The forward-model protocol the reconciliation workflow runs against, and a caching wrapper.

The workflow never knows which physics sits behind a prediction: it calls
``model.predict(conditions, params, effects)`` and reads a few named columns. The analytic
toy wiper (:mod:`studies.reconcile.toy`) and the FE model (through
:class:`studies.reconcile.fe_model.EvaluatorModel`) both satisfy :class:`ForwardModel`, so
every statistic is tested on the cheap model and runs unchanged on the expensive one.

Contract of :meth:`ForwardModel.predict`
----------------------------------------
``conditions``
    one row per observation, with the condition columns of
    :mod:`studies.reconcile.measurements` (``design``, ``neck_width_mm``, ``neck_height_mm``,
    ``shoulder_edge_mm``, ``glass``,
    ``speed_rad_s``, ``arm_force_n``, ``friction_coefficient`` (NaN when unknown)) and the
    observation columns ``kind`` (``chatter_peak``, ``no_chatter``, ``modal_test`` or
    ``operating``), ``component`` and ``mode`` (modal tests only).
``params``
    values of (a subset of) :attr:`ForwardModel.calibration_parameters`; missing names take
    their defaults.
``effects``
    strengths of (a subset of) :attr:`ForwardModel.effects`; missing names are 0, and strength
    0 reproduces the base model exactly.

It returns a DataFrame with the same index and, per row:

``dominant_frequency_hz``
    frequency of the least stable mode when it is unstable, NaN when predicted stable;
``instability_index``
    signed growth rate in 1/s: the largest real part in the band, > 0 unstable;
``unstable_frequencies_hz``
    tuple of the frequencies of every unstable mode in the band (measured peaks are paired
    with the nearest of these, not with the least stable one);
``mode_frequencies_hz``
    tuple of every mode frequency in the band (used to pair a peak the model calls stable);
``mode_real_parts``
    tuple of the real parts (1/s) of those modes, aligned with ``mode_frequencies_hz``: with
    it a peak pairs with the mode at its frequency whose stability agrees best
    (:mod:`studies.reconcile._likelihood`);
``mode_frequency_errors_hz``, ``mode_real_part_errors_per_s``, ``instability_error_per_s``
    an emulator's estimated error of each mode's frequency and real part and of the
    instability index (0 where exact); the likelihood adds them to the measurement's
    uncertainty;
``least_stable_frequency_hz``
    frequency of the least stable mode, stable or not (used to simulate data);
``frequency_hz``
    modal-test rows: frequency of the requested component mode (NaN on other rows, or when
    the model does not know the component).

Only the first two columns and ``frequency_hz`` are required; the tuple columns, the errors
and ``least_stable_frequency_hz`` are optional and improve pairing and simulation when
present.

Optional members the workflow uses when a model has them: ``refine(data, fits) -> int``
(an emulator adds grid nodes where its estimated error is large at the fitted points and
returns how many FE runs it made; the workflow then clears its cache and decides again),
``direct_predict(conditions, params, effects)`` (the exact model behind an emulator, used to
confirm the final fit), ``expensive_conditions`` (a new operating condition costs FE runs).
"""

from __future__ import annotations

import logging
import math
import time
from collections import OrderedDict
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

import numpy as np
import pandas as pd

from chatter import InvalidParameter

logger = logging.getLogger(__name__)

__all__ = [
    "PREDICTION_COLUMNS",
    "CachedModel",
    "EffectSpec",
    "ForwardModel",
    "check_effects",
    "check_params",
    "condition_kinds",
    "empty_prediction",
]

#: Columns every prediction must contain.
PREDICTION_COLUMNS = ("dominant_frequency_hz", "instability_index", "frequency_hz")


def condition_kinds(conditions: pd.DataFrame) -> np.ndarray:
    """The ``kind`` of every condition row as strings (``operating`` when the column is absent:
    a table of operating conditions only)."""
    if "kind" in conditions.columns:
        return conditions["kind"].astype(str).to_numpy()
    return np.full(len(conditions), "operating")


def empty_prediction(n: int) -> dict[str, Any]:
    """The prediction columns of ``n`` rows, not yet filled: NaN scalars, empty mode tuples
    (the required columns plus the optional ones every model here returns)."""
    return {
        "dominant_frequency_hz": np.full(n, np.nan),
        "instability_index": np.full(n, np.nan),
        "unstable_frequencies_hz": [()] * n,
        "mode_frequencies_hz": [()] * n,
        "mode_real_parts": [()] * n,
        "least_stable_frequency_hz": np.full(n, np.nan),
        "frequency_hz": np.full(n, np.nan),
    }


@dataclass(frozen=True)
class EffectSpec:
    """One candidate physical effect the base model leaves out.

    ``max_strength`` bounds the strength from above (the lower bound is always 0, the base
    model). ``signature`` says in words where in the operating space the effect shows (which
    conditions, which direction), so that a user can judge an ambiguous verdict.
    """

    name: str
    max_strength: float
    description: str
    unit: str
    signature: str

    def __post_init__(self) -> None:
        if not self.name or not self.name.replace("_", "").isalnum():
            raise InvalidParameter(f"effect name: expected an identifier, got {self.name!r}")
        if not (math.isfinite(self.max_strength) and self.max_strength > 0):
            raise InvalidParameter(
                f"effect {self.name}: max_strength must be a finite number > 0, "
                f"got {self.max_strength!r}"
            )

    @property
    def bounds(self) -> tuple[float, float]:
        """``(0, max_strength)``."""
        return (0.0, float(self.max_strength))


@runtime_checkable
class ForwardModel(Protocol):
    """What the reconciliation workflow needs of a model (see the module docstring).

    ``calibration_parameters`` maps each uncertain base-model parameter to
    ``(low, high, default)``; ``effects`` maps each candidate effect's name to its
    :class:`EffectSpec`. A model may also define ``name`` (str) and
    ``instability_scale_per_s`` (float, the probit scale of "no chatter" observations).
    """

    calibration_parameters: Mapping[str, tuple[float, float, float]]
    effects: Mapping[str, EffectSpec]

    def predict(
        self,
        conditions: pd.DataFrame,
        params: Mapping[str, float],
        effects: Mapping[str, float],
    ) -> pd.DataFrame: ...


def check_params(model: ForwardModel, params: Mapping[str, float]) -> dict[str, float]:
    """All calibration parameters, defaults filled in; raise on unknown or out-of-range."""
    spec = model.calibration_parameters
    unknown = sorted(set(params) - set(spec))
    if unknown:
        raise InvalidParameter(
            f"calibration parameter {unknown[0]!r} unknown; accepted: {', '.join(spec)}"
        )
    out = {}
    for name, (low, high, default) in spec.items():
        value = float(params.get(name, default))
        if not (low <= value <= high):
            raise InvalidParameter(
                f"calibration parameter {name}: expected {low} <= value <= {high}, got {value}"
            )
        out[name] = value
    return out


def check_effects(model: ForwardModel, effects: Mapping[str, float]) -> dict[str, float]:
    """Strengths of the named effects (zero ones dropped); raise on unknown or out of bounds."""
    out = {}
    for name, strength in effects.items():
        if name not in model.effects:
            raise InvalidParameter(
                f"effect {name!r} unknown; accepted: {', '.join(model.effects) or 'none'}"
            )
        value = float(strength)
        high = model.effects[name].max_strength
        # a hair above the bound is tolerated: optimisers step onto bounds in floating point
        if not (0.0 <= value <= high * (1 + 1e-9)) or not math.isfinite(value):
            raise InvalidParameter(
                f"effect {name} strength: expected 0 <= strength <= {high}, got {value}"
            )
        if value > 0:
            out[name] = min(value, high)
    return out


def _conditions_key(conditions: pd.DataFrame) -> int:
    """A content hash of a conditions table (index, columns and values)."""
    hashed = pd.util.hash_pandas_object(conditions, index=True)
    return hash((tuple(conditions.columns), hashed.to_numpy().tobytes()))


class CachedModel:
    """A :class:`ForwardModel` that memoises another one and times it.

    Predictions are keyed by the content of the conditions table and the exact parameter and
    strength values (defaults filled in, zero strengths dropped, so ``{}`` and
    ``{"x": 0.0}`` share an entry). ``n_calls``, ``n_hits`` and ``model_time_s`` (time spent
    inside the wrapped model; ``model_fe_time_s`` the part of it a model reporting
    ``fe_time_s``, an emulator, spent in FE runs) feed the benchmark's time split. The cache
    keeps the most recent ``maxsize`` entries. A returned prediction is the cached frame
    itself (a fit reads thousands of them; copying each cost more than the toy model):
    callers must not modify it.
    """

    def __init__(self, model: ForwardModel, maxsize: int = 20000) -> None:
        if isinstance(model, CachedModel):
            model = model.model
        self.model = model
        self.maxsize = int(maxsize)
        self.calibration_parameters = model.calibration_parameters
        self.effects = model.effects
        self.name = getattr(model, "name", type(model).__name__)
        scale = getattr(model, "instability_scale_per_s", None)
        if scale is not None:
            self.instability_scale_per_s = scale
        self._cache: OrderedDict = OrderedDict()
        self._cond_keys: dict[int, tuple[pd.DataFrame, tuple[int, int], int]] = {}
        self.n_calls = 0
        self.n_hits = 0
        self.model_time_s = 0.0
        self.model_fe_time_s = 0.0

    def predict(
        self,
        conditions: pd.DataFrame,
        params: Mapping[str, float],
        effects: Mapping[str, float],
    ) -> pd.DataFrame:
        """The wrapped model's prediction, from the cache when seen before."""
        self.n_calls += 1
        full_params = check_params(self.model, params)
        strengths = check_effects(self.model, effects)
        key = (
            self._key_of(conditions),
            tuple(full_params.items()),
            tuple(sorted(strengths.items())),
        )
        hit = self._cache.get(key)
        if hit is not None:
            self.n_hits += 1
            self._cache.move_to_end(key)
            return hit  # shared: callers must not modify a prediction
        fe_before = getattr(self.model, "fe_time_s", None)
        start = time.perf_counter()
        result = self.model.predict(conditions, full_params, strengths)
        self.model_time_s += time.perf_counter() - start
        if fe_before is not None:  # FE runs a prediction made (grids built lazily)
            self.model_fe_time_s += self.model.fe_time_s - fe_before
        missing = [c for c in PREDICTION_COLUMNS if c not in result.columns]
        if missing:
            raise InvalidParameter(
                f"forward model {self.name}: prediction lacks column {missing[0]!r}; "
                f"required: {', '.join(PREDICTION_COLUMNS)}"
            )
        if len(result) != len(conditions):
            raise InvalidParameter(
                f"forward model {self.name}: returned {len(result)} rows for "
                f"{len(conditions)} conditions"
            )
        self._cache[key] = result
        if len(self._cache) > self.maxsize:
            self._cache.popitem(last=False)
        return result

    def clear(self) -> None:
        """Forget every memoised prediction (after the wrapped model changed, e.g. an emulator
        refined its grid)."""
        self._cache.clear()

    def _key_of(self, conditions: pd.DataFrame) -> int:
        """Content hash of a table, memoised per table object: the workflow passes the same
        table hundreds of times. Tables must not be modified in place between calls."""
        hit = self._cond_keys.get(id(conditions))
        if hit is not None and hit[0] is conditions and hit[1] == conditions.shape:
            return hit[2]
        key = _conditions_key(conditions)
        if len(self._cond_keys) >= 256:
            self._cond_keys.pop(next(iter(self._cond_keys)))
        self._cond_keys[id(conditions)] = (conditions, conditions.shape, key)
        return key

    def stats(self) -> dict[str, float]:
        """Counters: calls, cache hits, model evaluations and time inside the model."""
        return {
            "n_calls": self.n_calls,
            "n_hits": self.n_hits,
            "n_evaluations": self.n_calls - self.n_hits,
            "model_time_s": self.model_time_s,
            "model_fe_time_s": self.model_fe_time_s,
        }
