"""The surrogate model file: plain JSON, rebuilt on load, never unpickled.

Why not pickle/joblib: study folders are copied between people and machines, and
unpickling a file runs whatever its ``__reduce__`` says (a crafted
``surrogates/<target>.joblib`` ran ``os.system`` in ``chatter predict``). A GP is fully
described by data: its constructor parameters, the fitted kernel's hyperparameters and the
training inputs and outputs. So the file holds exactly that, and loading *refits* the GP with
the optimiser off on the stored hyperparameters (one Cholesky factorisation), which
reproduces the saved model's predictions to round-off (tested). JSON writes every float64
by its shortest round-trip repr, so nothing is lost in the numbers.

The kernel is a tree of allow-listed scikit-learn kernel classes (:data:`KERNELS`) with
their parameters; anything else in a file is refused with a one-line
:class:`chatter.StudyError`. Model kinds are registered in :data:`MODEL_KINDS`
(``"gp"``: :class:`surrogate.gp.GPSurrogate`; ``"family_max"``:
:class:`surrogate.families.FamilyMaxSurrogate`, a tree of GPs).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np
from sklearn.gaussian_process.kernels import (
    RBF,
    ConstantKernel,
    DotProduct,
    Kernel,
    Matern,
    Product,
    Sum,
    WhiteKernel,
)

from chatter import StudyError

KERNELS: dict[str, type] = {
    "Sum": Sum,
    "Product": Product,
    "ConstantKernel": ConstantKernel,
    "Matern": Matern,
    "RBF": RBF,
    "WhiteKernel": WhiteKernel,
    "DotProduct": DotProduct,
}
"""Kernel classes a model file may name (nothing else is ever instantiated)."""

_LEAF_PARAMS = {
    "ConstantKernel": ("constant_value", "constant_value_bounds"),
    "Matern": ("length_scale", "length_scale_bounds", "nu"),
    "RBF": ("length_scale", "length_scale_bounds"),
    "WhiteKernel": ("noise_level", "noise_level_bounds"),
    "DotProduct": ("sigma_0", "sigma_0_bounds"),
}

GP_PARAMS = (
    "bounds", "kernel_family", "trend", "noise", "n_restarts_optimizer", "target_transform",
    "target_transform_scale", "length_scale_bounds", "amplitude_bounds", "noise_bounds",
    "optimizer", "random_state",
)
"""Constructor parameters of GPSurrogate stored in a file (``kernel`` is stored fitted)."""


def _plain(value: Any) -> Any:
    """numpy scalars/arrays and tuples as JSON-able Python values."""
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, tuple | list):
        return [_plain(v) for v in value]
    return value


def kernel_to_dict(kernel: Kernel) -> dict:
    """A JSON-able tree of ``kernel`` (allow-listed classes only)."""
    name = type(kernel).__name__
    if name not in KERNELS or type(kernel) is not KERNELS[name]:
        raise StudyError(f"kernel {name} cannot be stored (allowed: {', '.join(KERNELS)})")
    if name in ("Sum", "Product"):
        return {"kernel": name, "k1": kernel_to_dict(kernel.k1), "k2": kernel_to_dict(kernel.k2)}
    params = kernel.get_params(deep=False)
    return {"kernel": name, "params": {k: _plain(params[k]) for k in _LEAF_PARAMS[name]}}


def kernel_from_dict(tree: Any, where: str = "kernel") -> Kernel:
    """Rebuild a kernel from :func:`kernel_to_dict`'s tree; StudyError on anything else."""
    if not isinstance(tree, Mapping) or tree.get("kernel") not in KERNELS:
        got = tree.get("kernel") if isinstance(tree, Mapping) else type(tree).__name__
        raise StudyError(f"{where}: not an allowed kernel ({got!r}; allowed: "
                         f"{', '.join(KERNELS)}); refit the model")
    name = tree["kernel"]
    if name in ("Sum", "Product"):
        return KERNELS[name](kernel_from_dict(tree.get("k1"), where + ".k1"),
                             kernel_from_dict(tree.get("k2"), where + ".k2"))
    params = tree.get("params")
    if not isinstance(params, Mapping) or set(params) != set(_LEAF_PARAMS[name]):
        raise StudyError(f"{where}: {name} needs parameters {', '.join(_LEAF_PARAMS[name])}; "
                         "refit the model")
    kwargs = {}
    for key, value in params.items():
        if key.endswith("_bounds"):
            kwargs[key] = value if value == "fixed" else tuple(_floats(value, f"{where}.{key}"))
        elif key == "nu":
            kwargs[key] = _float(value, f"{where}.nu")
        else:
            v = _floats(value, f"{where}.{key}") if isinstance(value, list) else _float(
                value, f"{where}.{key}")
            kwargs[key] = np.asarray(v, dtype=float) if isinstance(value, list) else v
    return KERNELS[name](**kwargs)


def _float(value: Any, where: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise StudyError(f"{where}: expected a number, got {type(value).__name__}; refit")
    return float(value)


def _floats(value: Any, where: str) -> list[float]:
    if not isinstance(value, list):
        raise StudyError(f"{where}: expected a list of numbers; refit the model")
    return [_float(v, where) for v in value]


def _array(value: Any, where: str, ndim: int) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise StudyError(f"{where}: expected a numeric array; refit the model") from None
    if arr.ndim != ndim or not np.all(np.isfinite(arr)):
        raise StudyError(f"{where}: expected a finite {ndim}-D array; refit the model")
    return arr


# ------------------------------------------------------------------------- GP models
def gp_to_dict(model) -> dict:
    """A fitted :class:`~surrogate.gp.GPSurrogate` as data (parameters, kernel, training set)."""
    params = model.get_params(deep=False)
    stored = {k: _plain(params[k]) for k in GP_PARAMS}
    if not (stored["random_state"] is None or isinstance(stored["random_state"], int)):
        stored["random_state"] = None  # a RandomState object: not data
    return {
        "kind": "gp",
        "params": stored,
        "kernel": kernel_to_dict(model.kernel_),
        "bounds_": _plain(model.bounds_),
        "transform_scale_": float(model.transform_scale_),
        "X": _plain(model.X_train_raw_),
        "y": _plain(model.y_train_raw_),
        "selection_": _plain(list(getattr(model, "selection_", []))),
        "log_marginal_likelihood_": float(model.log_marginal_likelihood_),
    }


def gp_from_dict(data: Mapping, where: str = "model"):
    """Rebuild a GPSurrogate: refit with the optimiser off on the stored hyperparameters."""
    from surrogate.gp import GPSurrogate

    params = data.get("params")
    if not isinstance(params, Mapping) or set(params) != set(GP_PARAMS):
        raise StudyError(f"{where}: GP parameters missing or unknown; refit the model")
    kwargs = dict(params)
    for key in ("length_scale_bounds", "amplitude_bounds", "noise_bounds"):
        kwargs[key] = tuple(_floats(kwargs[key], f"{where}.{key}"))
    if kwargs["optimizer"] not in (None, "fmin_l_bfgs_b"):
        raise StudyError(f"{where}: optimizer must be fmin_l_bfgs_b or null; refit the model")
    X = _array(data.get("X"), f"{where}.X", 2)
    y = _array(data.get("y"), f"{where}.y", 1)
    if len(X) != len(y):
        raise StudyError(f"{where}: {len(X)} inputs but {len(y)} targets; refit the model")
    kernel = kernel_from_dict(data.get("kernel"), f"{where}.kernel")
    bounds_ = _array(data.get("bounds_"), f"{where}.bounds_", 2)
    frozen = GPSurrogate(**{
        **kwargs, "bounds": bounds_, "kernel": kernel, "optimizer": None,
        "n_restarts_optimizer": 0,
        "target_transform_scale": _float(data.get("transform_scale_"), f"{where}.scale"),
    })
    try:
        model = frozen.fit(X, y)
    except Exception as exc:  # a file that does not describe a GP
        raise StudyError(f"{where}: cannot rebuild the GP ({exc}); refit the model") from None
    # the stored constructor parameters, not the frozen ones, describe how it was fitted
    model.set_params(**{k: v for k, v in kwargs.items() if k != "bounds"},
                     bounds=kwargs["bounds"])
    model.kernel = None
    model.selection_ = list(data.get("selection_") or [])
    saved_lml = data.get("log_marginal_likelihood_")
    if isinstance(saved_lml, int | float) and math.isfinite(saved_lml):
        model.saved_log_marginal_likelihood_ = float(saved_lml)
    return model


MODEL_KINDS: dict[str, tuple[Callable, Callable]] = {}
"""``kind -> (to_dict, from_dict)`` of every model a file can hold."""


def register(kind: str, to_dict: Callable, from_dict: Callable) -> None:
    """Make a model kind storable (its from_dict must only rebuild from data)."""
    MODEL_KINDS[kind] = (to_dict, from_dict)


register("gp", gp_to_dict, gp_from_dict)


def model_to_dict(model) -> dict:
    """Any registered model as data (its own ``model_kind_`` or ``"gp"``)."""
    kind = getattr(model, "model_kind_", "gp")
    if kind not in MODEL_KINDS:
        raise StudyError(f"model kind {kind!r} cannot be stored")
    return MODEL_KINDS[kind][0](model)


def model_from_dict(data: Any, where: str = "model"):
    """Rebuild a model stored by :func:`model_to_dict`."""
    if not isinstance(data, Mapping) or data.get("kind") not in MODEL_KINDS:
        if "family_max" not in MODEL_KINDS:  # registered on import of its module
            import surrogate.families  # noqa: F401
        if not isinstance(data, Mapping) or data.get("kind") not in MODEL_KINDS:
            got = data.get("kind") if isinstance(data, Mapping) else type(data).__name__
            raise StudyError(f"{where}: unknown model kind {got!r}; refit the model")
    return MODEL_KINDS[data["kind"]][1](data, where)
