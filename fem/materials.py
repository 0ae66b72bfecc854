"""Material data: the reference model's table (``materials.csv``) plus the vertebra steel.

Values are the reference FE model's, after its authors tuned E and density to their modal
tests (so the lever moduli are not handbook steel). The vertebrae (spring-steel strips) are
not in the table; handbook spring steel is used. Any value can be overridden by building a
:class:`Material` directly.
"""

from __future__ import annotations

import csv
from dataclasses import dataclass
from importlib import resources


@dataclass(frozen=True)
class Material:
    """An isotropic linear-elastic material (SI units)."""

    name: str
    density_kg_m3: float
    youngs_modulus_pa: float
    poisson_ratio: float

    @property
    def lame(self) -> tuple[float, float]:
        """Lamé's (lambda, mu)."""
        E, nu = self.youngs_modulus_pa, self.poisson_ratio
        return E * nu / ((1 + nu) * (1 - 2 * nu)), E / (2 * (1 + nu))

    @property
    def shear_modulus_pa(self) -> float:
        return self.lame[1]


def _load() -> dict[str, Material]:
    text = resources.files("fem").joinpath("data/materials.csv").read_text(encoding="utf-8")
    rows = csv.DictReader(line for line in text.splitlines() if not line.startswith("#"))
    return {
        r["component"]: Material(
            r["component"],
            float(r["density_kg_m3"]),
            float(r["youngs_modulus_pa"]),
            float(r["poisson_ratio"]),
        )
        for r in rows
    }


#: The reference model's materials, by component name.
REFERENCE_MATERIALS: dict[str, Material] = _load()

RUBBER = REFERENCE_MATERIALS["rubber_blade"]
#: Spring steel (e.g. EN 10132 / C75S): handbook values.
VERTEBRA_STEEL = Material("vertebra_steel", 7850.0, 206e9, 0.30)
