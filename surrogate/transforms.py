"""Monotone target transforms: fit the GP to ``z = T(y)`` and map its predictions back.

Why: the instability index spans orders of magnitude on its stable side (strongly damped
designs have very negative real parts) while only its sign and the neighbourhood of zero
matter. A stationary GP fitted to the raw values spends its amplitude on the far stable
side; an odd, sign-preserving compression (``T(0) = 0``) keeps the boundary where it is
and evens out the scale.

Every transform here is odd and strictly increasing, so

- ``P(y > t) = P(z > T(t)) = Phi((mu_z - T(t)) / sd_z)`` exactly,
- quantiles map exactly: the 95 % interval of ``y`` is ``T^-1`` of that of ``z``,
- the reported "mean" of ``y`` is ``T^-1(mu_z)``, the predictive **median** (for ``none`` it
  is also the mean), and the reported std is the delta-method ``|dT^-1/dz| * sd_z``.

The scale ``s`` is learned at fit time as the median of ``|y|`` unless given.

Transforms:

``none``
    ``z = y``.
``signed_log``
    ``z = sign(y) log(1 + |y|/s)``; continuous slope ``1/s`` at zero.
``asinh``
    ``z = asinh(y/s)``; the smooth (infinitely differentiable) signed log.
"""

from __future__ import annotations

import numpy as np

from chatter import InvalidParameter

TRANSFORMS: tuple[str, ...] = ("none", "signed_log", "asinh")
"""Names accepted by ``transform=``."""


def check_transform(name: str) -> str:
    """Return ``name`` if it is a known transform, else raise a one-line InvalidParameter."""
    if name not in TRANSFORMS:
        raise InvalidParameter(f"transform must be one of {', '.join(TRANSFORMS)}; got {name!r}")
    return name


def default_scale(y: np.ndarray) -> float:
    """Median of ``|y|`` (the transform's knee), or 1 when that is zero or not finite."""
    s = float(np.median(np.abs(np.asarray(y, dtype=float))))
    return s if np.isfinite(s) and s > 0 else 1.0


def forward(name: str, y: np.ndarray, scale: float) -> np.ndarray:
    """``z = T(y)``."""
    y = np.asarray(y, dtype=float)
    if name == "none":
        return y
    if name == "signed_log":
        return np.sign(y) * np.log1p(np.abs(y) / scale)
    if name == "asinh":
        return np.arcsinh(y / scale)
    raise InvalidParameter(f"transform must be one of {', '.join(TRANSFORMS)}; got {name!r}")


def inverse(name: str, z: np.ndarray, scale: float) -> np.ndarray:
    """``y = T^-1(z)``."""
    z = np.asarray(z, dtype=float)
    if name == "none":
        return z
    if name == "signed_log":
        return np.sign(z) * scale * np.expm1(np.abs(z))
    if name == "asinh":
        return scale * np.sinh(z)
    raise InvalidParameter(f"transform must be one of {', '.join(TRANSFORMS)}; got {name!r}")


def inverse_slope(name: str, z: np.ndarray, scale: float) -> np.ndarray:
    """``dT^-1/dz`` at ``z`` (positive), for the delta-method standard deviation."""
    z = np.asarray(z, dtype=float)
    if name == "none":
        return np.ones_like(z)
    if name == "signed_log":
        return scale * np.exp(np.abs(z))
    if name == "asinh":
        return scale * np.cosh(z)
    raise InvalidParameter(f"transform must be one of {', '.join(TRANSFORMS)}; got {name!r}")
