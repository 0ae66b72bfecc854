"""Validated parameter objects: the blade design and the operating point.

Each is a frozen dataclass, validated once when it is built, so the physics below never sees
a value outside its accepted range. Lengths given by users are in millimetres (as on a
drawing: ``neck_width_mm``); the physics converts to SI.
"""

from __future__ import annotations

import csv
import math
from dataclasses import asdict, dataclass, fields, replace
from importlib import resources
from typing import Any

from chatter import InvalidParameter

#: Edge height, in mm, that ``shoulder_edges = 1`` of the reference's design table means.
#: The reference gives no size; 0.25 mm is half the 0.5 mm neck height of NBM5, so the edge
#: halves the gap between shoulder and head that limits the lip's rotation (model card).
SHOULDER_EDGE_PRESET_MM = 0.25

#: Accepted ranges of the design parameters (inclusive), in mm.
DESIGN_RANGES_MM = {
    "neck_width_mm": (0.3, 2.5),
    "neck_height_mm": (0.3, 2.0),
    "shoulder_edge_mm": (0.0, 1.0),
}

#: Smallest clearance, in mm, left between the top of a shoulder edge and the head.
MIN_EDGE_CLEARANCE_MM = 0.1

FIDELITIES = ("coarse", "default", "fine")


def _number(name: str, value: Any) -> float:
    if isinstance(value, bool):
        raise InvalidParameter(f"{name}: expected a number, got {value!r}")
    try:
        out = float(value)
    except (TypeError, ValueError):
        raise InvalidParameter(f"{name}: expected a number, got {value!r}") from None
    if not math.isfinite(out):
        raise InvalidParameter(f"{name}: expected a finite number, got {value!r}")
    return out


def check_range(name: str, value: Any, low: float, high: float, unit: str = "") -> float:
    """Return ``value`` as float, or raise :class:`InvalidParameter` naming field and range."""
    x = _number(name, value)
    if not (low <= x <= high):
        u = f" {unit}" if unit else ""
        raise InvalidParameter(f"{name}: accepted range is {low:g} to {high:g}{u}, got {x:g}")
    return x


@dataclass(frozen=True)
class BladeDesign:
    """The three design parameters of the rubber blade's cross-section (mm).

    ``shoulder_edge_mm`` is the height of an edge (ridge) on both sides of the shoulder's top
    surface, facing the underside of the head; 0 means no edge (the baseline).
    """

    neck_width_mm: float = 1.0
    neck_height_mm: float = 1.0
    shoulder_edge_mm: float = 0.0

    def __post_init__(self) -> None:
        for name, (lo, hi) in DESIGN_RANGES_MM.items():
            object.__setattr__(self, name, check_range(name, getattr(self, name), lo, hi, "mm"))
        max_edge = self.neck_height_mm - MIN_EDGE_CLEARANCE_MM
        if self.shoulder_edge_mm > max_edge + 1e-12:
            raise InvalidParameter(
                f"shoulder_edge_mm: must leave {MIN_EDGE_CLEARANCE_MM:g} mm below the head, so "
                f"at most {max_edge:g} mm for neck_height_mm={self.neck_height_mm:g}; "
                f"got {self.shoulder_edge_mm:g}"
            )

    def to_dict(self) -> dict[str, float]:
        return asdict(self)

    def with_(self, **changes: float) -> BladeDesign:
        """A copy with some parameters changed (validated again)."""
        return replace(self, **changes)


def _load_presets() -> dict[str, BladeDesign]:
    text = resources.files("fem").joinpath("data/blade_designs.csv").read_text(encoding="utf-8")
    rows = csv.DictReader(line for line in text.splitlines() if not line.startswith("#"))
    out = {}
    for row in rows:
        edge = SHOULDER_EDGE_PRESET_MM if int(row["shoulder_edges"]) else 0.0
        out[row["design"]] = BladeDesign(
            neck_width_mm=float(row["neck_width_mm"]),
            neck_height_mm=float(row["neck_height_mm"]),
            shoulder_edge_mm=edge,
        )
    return out


#: The six designs of the reference study (``blade_designs.csv``).
PRESETS: dict[str, BladeDesign] = _load_presets()


def preset(name: str) -> BladeDesign:
    """The named reference design (``baseline``, ``NBM1`` … ``NBM5``)."""
    try:
        return PRESETS[name]
    except KeyError:
        raise InvalidParameter(
            f"design: unknown design {name!r}; accepted: {', '.join(PRESETS)}"
        ) from None


def check_fidelity(fidelity: str) -> str:
    if fidelity not in FIDELITIES:
        raise InvalidParameter(
            f"fidelity: accepted values are {', '.join(FIDELITIES)}, got {fidelity!r}"
        )
    return fidelity


def field_names(cls) -> list[str]:
    return [f.name for f in fields(cls)]
