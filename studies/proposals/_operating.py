"""The operating conditions a proposed blade must survive, as a table of points.

A design is only quiet if it is quiet at every operating point: from wet to dry glass
(friction), over the arm-force range, for each glass state. The worst case over a small set
of points stands in for the worst case over the range, so the set must include the extremes:
the default is a full-factorial grid with ``levels`` values per numeric condition (the two
ends and evenly spaced values between) crossed with every choice of each categorical one.
A seeded Latin hypercube of ``n_points`` (crossed with the choices) is the alternative when
there are many conditions; it does not contain the corners.
"""

from __future__ import annotations

import itertools
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import pandas as pd

from chatter import InvalidParameter

__all__ = ["operating_points"]

OPERATING_METHODS = ("grid", "lhs")


def operating_points(
    ranges: Mapping[str, tuple[float, float]],
    choices: Mapping[str, Sequence[Any]] | None = None,
    *,
    method: str = "grid",
    levels: int = 3,
    n_points: int = 8,
    seed: int = 0,
) -> pd.DataFrame:
    """Operating points over numeric ``ranges`` and categorical ``choices``.

    ``grid``: ``levels ** len(ranges)`` points (``levels >= 2``, ends included); ``lhs``:
    ``n_points`` points of a Latin hypercube (seeded). Either is crossed with every
    combination of ``choices``. Columns: the range names, then the choice names.
    """
    choices = dict(choices or {})
    if method not in OPERATING_METHODS:
        raise InvalidParameter(
            f"operating method must be one of {list(OPERATING_METHODS)}, got {method!r}"
        )
    if not ranges and not choices:
        raise InvalidParameter("operating points: no operating condition to vary")
    for name, (lo, hi) in ranges.items():
        if not (np.isfinite(lo) and np.isfinite(hi) and lo <= hi):
            raise InvalidParameter(
                f"operating range of {name} must be finite with low <= high, got ({lo}, {hi})"
            )
    for name, values in choices.items():
        if len(values) == 0:
            raise InvalidParameter(f"operating choices of {name}: empty list")
    names = list(ranges)
    if not names:
        numeric = np.empty((1, 0))
    elif method == "grid":
        if isinstance(levels, bool) or levels < 2:
            raise InvalidParameter(f"operating levels must be >= 2, got {levels}")
        axes = [np.linspace(lo, hi, int(levels)) for lo, hi in ranges.values()]
        numeric = np.array(list(itertools.product(*axes)), dtype=float)
    else:
        from scipy.stats import qmc

        if isinstance(n_points, bool) or n_points < 1:
            raise InvalidParameter(f"operating n_points must be >= 1, got {n_points}")
        u = qmc.LatinHypercube(d=len(names), seed=np.random.default_rng(seed)).random(n_points)
        lows = np.array([lo for lo, _ in ranges.values()], dtype=float)
        highs = np.array([hi for _, hi in ranges.values()], dtype=float)
        numeric = lows + u * (highs - lows)
    rows = []
    cat_names = list(choices)
    for combo in itertools.product(*[list(v) for v in choices.values()]) if choices else [()]:
        for x in numeric:
            row = dict(zip(names, (float(v) for v in x), strict=True))
            row.update(dict(zip(cat_names, combo, strict=True)))
            rows.append(row)
    out = pd.DataFrame(rows, columns=names + cat_names)
    return out.drop_duplicates(ignore_index=True)
