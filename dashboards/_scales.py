"""Axis scales shared by the pages."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

__all__ = ["symlog", "symlog_axis"]


def symlog(x: Any) -> np.ndarray:
    """``sign(x) log10(1 + |x|)``: real parts span 1e-1 to 1e5 1/s (a lip root can grow at
    thousands per second where the chatter roots grow at tens), so a linear axis squashes
    the stability boundary to a line; this one keeps 0 in the middle and every root in view.
    """
    x = np.asarray(x, dtype=float)
    return np.sign(x) * np.log10(1.0 + np.abs(x))


def symlog_axis(values: Sequence[float], title: str) -> dict[str, Any]:
    """Axis settings for :func:`symlog` data: ticks at 0, +-10, +-100, ... labelled in 1/s."""
    v = np.asarray([x for x in values if math.isfinite(x)], dtype=float)
    # tick k (k >= 2) sits at 10^(k-1): enough of them to pass the largest |value|
    top = int(math.ceil(math.log10(1.0 + float(np.abs(v).max())))) + 1 if v.size else 2
    lo = -top if v.size and v.min() < 0 else 0
    hi = top if v.size and v.max() > 0 else 0
    vals, text = [], []
    for k in range(lo, hi + 1):
        if abs(k) == 1:  # +-1 would crowd 0
            continue
        mag = 0.0 if k == 0 else 10.0 ** (abs(k) - 1)
        x = math.copysign(mag, k)
        vals.append(float(symlog(x)))
        text.append("0" if k == 0 else f"{x:g}")
    rng = ([float(symlog(v.min())) - 0.15, float(symlog(v.max())) + 0.15] if v.size
           else [-1.0, 1.0])
    return {"title": {"text": f"{title} [1/s], symmetric log scale"}, "tickvals": vals,
            "ticktext": text, "range": rng, "zeroline": True, "zerolinecolor": "black"}
