"""Any per-point evaluator (the FE pipeline ``fem.evaluate``) as a reconciliation model.

Why an adapter: the workflow speaks tables (:class:`studies.reconcile.model.ForwardModel`),
the FE pipeline speaks one design point at a time (``evaluate(parameters) -> record``). The
adapter builds each row's parameter mapping, evaluates each distinct point once (through
an injected ``map``, so serial, joblib and dask share one path) and reads the record.

Effects (name -> EffectSpec) reach the evaluator as ``parameters["effects"] = {name:
strength}`` and only when non-zero, so strength 0 is the base model exactly. For
``fem:evaluate`` the candidates are the FE effect library (``fem.effects.LIBRARY``,
:func:`fem_effect_specs`); the record's ``unstable_frequencies_hz`` (every unstable mode)
is what measured peaks are paired with, and ``mode_frequencies_hz`` / ``least_stable_
frequency_hz`` are passed on when present.
"""

from __future__ import annotations

import importlib
import math
from collections.abc import Callable, Iterable, Mapping

import numpy as np
import pandas as pd

from chatter import InvalidParameter
from studies.reconcile.model import (
    EffectSpec,
    ForwardModel,
    check_effects,
    check_params,
    condition_kinds,
    empty_prediction,
)

__all__ = ["MODEL_NAMES", "EvaluatorModel", "fem_effect_specs", "resolve_model"]

Record = Mapping[str, object]


def fem_effect_specs() -> dict[str, EffectSpec]:
    """The FE effect library as reconciliation candidates (imports ``fem.effects`` only)."""
    from fem.effects import LIBRARY

    return {e.name: EffectSpec(e.name, e.max_strength, e.description, e.unit, e.signature)
            for e in LIBRARY.values()}


def condition_point(row: Mapping, default_arm_force_n: float,
                    fixed: Mapping[str, object]) -> dict:
    """The evaluator parameters of a measured row's operating condition, friction and
    effects aside: geometry (baseline where not given), arm force (``default_arm_force_n``
    where unknown), speed, glass, and the model's ``fixed`` settings. One place for the FE
    model and its emulator, so both evaluate the same point for the same row."""
    force = row.get("arm_force_n")
    if force is None or not np.isfinite(force):
        force = default_arm_force_n
    return {
        "neck_width_mm": float(row.get("neck_width_mm", 1.0)),
        "neck_height_mm": float(row.get("neck_height_mm", 1.0)),
        "shoulder_edge_mm": float(row.get("shoulder_edge_mm", 0.0)),
        "arm_force_n": float(force),
        "speed_rad_s": float(row.get("speed_rad_s", 2.0)),
        "glass": str(row.get("glass") or "dry"),
        **fixed,
    }


def _unstable_from_record(record: Record) -> tuple[float, ...]:
    if record.get("unstable_frequencies_hz") is not None:
        return tuple(float(f) for f in record["unstable_frequencies_hz"])
    modes = record.get("modes")
    if isinstance(modes, Iterable) and not isinstance(modes, str | bytes):
        out = []
        for m in modes:
            if isinstance(m, Mapping) and m.get("unstable"):
                out.append(float(m.get("frequency_hz", math.nan)))
        return tuple(out)
    return ()


class EvaluatorModel:
    """A :class:`ForwardModel` over ``evaluate(parameters: Mapping) -> record``.

    ``calibration_parameters`` default: the friction coefficient on dry and on wet glass
    (used on rows whose ``friction_coefficient`` is unknown). ``fixed`` is merged into every
    call (e.g. ``{"fidelity": "coarse"}``); ``default_arm_force_n`` fills unknown arm forces.
    Modal-test rows return ``component_modes(component, mode, row)`` (``row``: the
    conditions row as a mapping) when given, else NaN (the workflow then ignores them).
    With ``band_hz`` the predictions read the record's modes (``mode_frequencies_hz``,
    ``mode_real_parts``) in that band only, as the emulator does.
    """

    instability_scale_per_s = 5.0

    def __init__(
        self,
        evaluate: Callable[[Mapping], Record],
        effects: Mapping[str, EffectSpec] | None = None,
        calibration_parameters: Mapping[str, tuple[float, float, float]] | None = None,
        fixed: Mapping[str, object] | None = None,
        default_arm_force_n: float = 10.0,
        component_modes: Callable[[str, int, Mapping], float] | None = None,
        map: Callable = map,  # noqa: A002 - the builtin is the serial default
        name: str = "evaluator",
        band_hz: tuple[float, float] | None = None,
    ) -> None:
        if not (math.isfinite(default_arm_force_n) and default_arm_force_n > 0):
            raise InvalidParameter(
                f"default_arm_force_n: expected a finite value > 0, got {default_arm_force_n}"
            )
        self.evaluate = evaluate
        self.effects = dict(effects or {})
        self.calibration_parameters = dict(
            calibration_parameters
            or {"friction_dry": (0.3, 1.5, 0.9), "friction_wet": (0.05, 1.0, 0.45)}
        )
        self.fixed = dict(fixed or {})
        self.default_arm_force_n = float(default_arm_force_n)
        self.component_modes = component_modes
        self.map = map
        self.name = name
        if band_hz is not None:
            from studies.reconcile.emulator import check_band

            band_hz = check_band(band_hz)
        self.band_hz = band_hz

    def _point(self, row: Mapping, params: Mapping[str, float],
               strengths: Mapping[str, float]) -> dict:
        glass = str(row.get("glass") or "dry")
        mu = row.get("friction_coefficient")
        if mu is None or not np.isfinite(mu):
            mu = params.get(f"friction_{glass}", params.get("friction_dry", 0.9))
        point = {**condition_point(row, self.default_arm_force_n, self.fixed),
                 "friction_coefficient": float(mu)}
        if strengths:
            point["effects"] = dict(sorted(strengths.items()))
        return point

    def predict(
        self,
        conditions: pd.DataFrame,
        params: Mapping[str, float],
        effects: Mapping[str, float],
    ) -> pd.DataFrame:
        """One evaluator call per distinct operating point; columns as in the protocol."""
        params = check_params(self, params)
        strengths = check_effects(self, effects)
        n = len(conditions)
        kind = condition_kinds(conditions)
        records = conditions.to_dict("records")
        points, keys, index = [], [], {}
        for i, row in enumerate(records):
            if kind[i] == "modal_test":
                keys.append(None)
                continue
            point = self._point(row, params, strengths)
            key = repr(sorted(point.items()))
            if key not in index:
                index[key] = len(points)
                points.append(point)
            keys.append(index[key])
        results = list(self.map(self.evaluate, points))
        out = empty_prediction(n)
        for i, k in enumerate(keys):
            if k is None:
                if self.component_modes is not None:
                    out["frequency_hz"][i] = self.component_modes(
                        str(records[i].get("component")), int(records[i].get("mode")),
                        records[i])
                continue
            rec = results[k]
            if self.band_hz is not None:  # the record's modes in the chatter band only
                from studies.reconcile.emulator import band_summary

                (out["dominant_frequency_hz"][i], out["instability_index"][i],
                 out["unstable_frequencies_hz"][i], out["mode_frequencies_hz"][i],
                 out["least_stable_frequency_hz"][i]) = band_summary(
                    rec.get("mode_frequencies_hz") or [], rec.get("mode_real_parts") or [],
                    self.band_hz)
                continue
            f = rec.get("dominant_frequency_hz")
            out["dominant_frequency_hz"][i] = np.nan if f is None else float(f)
            out["instability_index"][i] = float(rec.get("instability_index", np.nan))
            out["unstable_frequencies_hz"][i] = _unstable_from_record(rec)
            modes = rec.get("mode_frequencies_hz")
            if modes is not None:
                out["mode_frequencies_hz"][i] = tuple(float(f) for f in modes)
            least = rec.get("least_stable_frequency_hz")
            out["least_stable_frequency_hz"][i] = np.nan if least is None else float(least)
        return pd.DataFrame(out, index=conditions.index)


#: Model names of the CLI besides ``module:function``.
MODEL_NAMES = ("toy", "fem:emulator", "fem:evaluate")


def resolve_model(
    spec: str,
    *,
    n_friction: int | None = None,
    n_strength: int | None = None,
    cache_dir: str | None = None,
    jobs: int | None = None,
    tolerance_hz: float | None = None,
    progress: bool = False,
    fe_map: Callable | None = None,
) -> ForwardModel:
    """A model from its CLI name.

    ``toy``: the analytic toy wiper. ``fem:emulator``: the FE emulator
    (:func:`studies.reconcile.emulator.fe_emulator`; grid sizes ``n_friction`` x
    ``n_strength``, records cached in ``cache_dir``, ``jobs`` FE workers, default 2, or
    ``fe_map``, a ``map(func, items)`` such as ``doe.backends.dask_map(client)``; the grid
    refined where a chatter-band mode's estimated error exceeds ``tolerance_hz``; FE
    progress on stderr with ``progress``).
    ``fem:evaluate``: direct FE (one FE run per operating point and prediction: the
    emulator's reference, too slow for a reconciliation, used by ``chatter synthesize``),
    at the emulator's settings and with its component modes. Any other ``module:function``:
    that evaluator, imported only now, wrapped in :class:`EvaluatorModel`. The emulator
    options are accepted with ``fem:emulator`` only.
    """
    options = {"n_friction": n_friction, "n_strength": n_strength, "cache_dir": cache_dir,
               "jobs": jobs, "tolerance_hz": tolerance_hz, "scheduler": fe_map}
    given = [k for k, v in options.items() if v is not None]
    if given and spec != "fem:emulator":
        raise InvalidParameter(
            f"{given[0]}: an option of --model fem:emulator only, got --model {spec!r}")
    if spec == "toy":
        from studies.reconcile.toy import ToyWiperModel

        return ToyWiperModel()
    if spec == "fem:emulator":
        from studies.reconcile.emulator import fe_emulator, joblib_map

        n_jobs = 2 if jobs is None else jobs
        if isinstance(n_jobs, bool) or not isinstance(n_jobs, int) or n_jobs < 1:
            raise InvalidParameter(f"jobs: expected a positive integer, got {jobs!r}")
        extra = {} if tolerance_hz is None else {"tolerance_hz": tolerance_hz}
        return fe_emulator(n_friction=4 if n_friction is None else n_friction,
                           n_strength=3 if n_strength is None else n_strength,
                           cache_dir=cache_dir, map=fe_map if fe_map is not None
                           else map if n_jobs == 1 else joblib_map(n_jobs),
                           progress=progress, **extra)
    module, _, attr = spec.partition(":")
    if not module or not attr:
        raise InvalidParameter(
            f"model: expected one of {', '.join(MODEL_NAMES)} or 'module:function', "
            f"got {spec!r}")
    try:
        evaluate = getattr(importlib.import_module(module), attr)
    except (ImportError, AttributeError) as exc:
        raise InvalidParameter(
            f"model {spec!r}: cannot be imported ({type(exc).__name__}: {exc}); "
            "try --model toy"
        ) from exc
    if spec == "fem:evaluate":  # the FE effect library at the emulator's settings
        from studies.reconcile.emulator import FE_CHATTER_BAND_HZ, FE_FIXED, FEComponentModes

        return EvaluatorModel(evaluate, effects=fem_effect_specs(), fixed=FE_FIXED,
                              component_modes=FEComponentModes("coarse"),
                              band_hz=FE_CHATTER_BAND_HZ, name=spec)
    return EvaluatorModel(evaluate, fixed={"fidelity": "coarse"}, name=spec)
