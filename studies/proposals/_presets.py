"""The named blade designs of the reference study, ranked next to every proposal.

Values from the reference study's ``blade_designs.csv`` (neck width and height in mm). The
shoulder edge is given there only as present/absent; the FE model's edge dimension is the
lead's to fix (it will come from ``fem``). Until then NBM5's ``shoulder_edge_mm = 0.25`` is a
PLACEHOLDER - pending the value from ``fem`` - and callers may pass their own table.
"""

from __future__ import annotations

from collections.abc import Mapping
from types import MappingProxyType

__all__ = ["DEFAULT_PRESETS", "PENDING_PRESET_VALUES"]

DEFAULT_PRESETS: Mapping[str, Mapping[str, float]] = MappingProxyType(
    {
        "baseline": {"neck_width_mm": 1.0, "neck_height_mm": 1.0, "shoulder_edge_mm": 0.0},
        "NBM1": {"neck_width_mm": 2.0, "neck_height_mm": 1.0, "shoulder_edge_mm": 0.0},
        "NBM2": {"neck_width_mm": 0.5, "neck_height_mm": 1.0, "shoulder_edge_mm": 0.0},
        "NBM3": {"neck_width_mm": 1.0, "neck_height_mm": 0.5, "shoulder_edge_mm": 0.0},
        "NBM4": {"neck_width_mm": 1.0, "neck_height_mm": 1.5, "shoulder_edge_mm": 0.0},
        # PENDING: the edge size is fixed by the lead in fem; 0.25 mm is a placeholder.
        "NBM5": {"neck_width_mm": 1.0, "neck_height_mm": 0.5, "shoulder_edge_mm": 0.25},
    }
)

#: (preset, parameter) pairs whose values are placeholders, flagged in every report.
PENDING_PRESET_VALUES: tuple[tuple[str, str], ...] = (("NBM5", "shoulder_edge_mm"),)
