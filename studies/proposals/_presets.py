"""The named blade designs of the reference study, ranked next to every proposal.

Taken from ``fem.parameters.PRESETS`` (``blade_designs.csv``; NBM5's edge is the model card's
``SHOULDER_EDGE_PRESET_MM``, an assumption recorded there, since the reference gives the edge
only as present/absent).
"""

from __future__ import annotations

from collections.abc import Mapping
from types import MappingProxyType

from fem.parameters import PRESETS

__all__ = ["DEFAULT_PRESETS", "PENDING_PRESET_VALUES"]

DEFAULT_PRESETS: Mapping[str, Mapping[str, float]] = MappingProxyType(
    {name: d.to_dict() for name, d in PRESETS.items()}
)

#: (preset, parameter) pairs whose values are assumptions, flagged in every report.
PENDING_PRESET_VALUES: tuple[tuple[str, str], ...] = (("NBM5", "shoulder_edge_mm"),)
