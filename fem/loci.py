"""Eigenvalue loci against the friction coefficient: the mode-coupling picture.

The real modes of the frictionless system are computed once per friction value (the preload,
hence the tangent, changes with mu: the lip leans further) and the complex modes tracked by
frequency order. Written as JSON-ready dicts and as a long-format CSV.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

from chatter.atomic import atomic_write_text


def eigenvalue_loci(parameters: Mapping[str, Any], mus: Sequence[float]) -> dict[str, Any]:
    """Complex modes in the band at every friction coefficient of ``mus``."""
    from fem.pipeline import analyze

    rows = []
    critical = None
    for mu in mus:
        res = analyze({**parameters, "friction_coefficient": float(mu), "verify": False})
        for i, m in enumerate(res["modes"]):
            rows.append({"friction_coefficient": float(mu), "mode": i, **m})
        if critical is None and res["unstable_count"] > 0:
            critical = float(mu)
    return {"parameters": dict(parameters), "friction_coefficients": [float(m) for m in mus],
            "first_unstable_friction_coefficient": critical, "loci": rows}


def write_loci_csv(loci: Mapping[str, Any], path: str) -> None:
    cols = ["friction_coefficient", "mode", "frequency_hz", "real_part", "damping_ratio",
            "unstable", "noise_class"]
    lines = [",".join(cols)]
    for r in loci["loci"]:
        lines.append(",".join(str(r[c]) for c in cols))
    atomic_write_text(path, "\n".join(lines) + "\n")
