"""An analytic stand-in for ``fem.evaluate`` with a known quiet region, for tests and demos.

``instability_index = 0.5 (mu - 0.2) + 3 r^2 - 0.8 + 0.01 F - 0.2 e`` with
``r^2 = (w - 1.6)^2 + (h - 0.7)^2`` (neck width ``w`` and height ``h`` in mm, shoulder
edge ``e`` in mm, friction ``mu``, arm force ``F`` in N). It rises with friction and arm
force, as mode-coupling chatter does, so the worst operating point is the driest glass and the
strongest arm: at ``mu = 1.2, F = 18`` the design is quiet exactly when
``3 r^2 < 0.12 + 0.2 e``, a disc around ``w = 1.6, h = 0.7`` of radius
``sqrt((0.12 + 0.2 e) / 3)`` (0.2 mm without an edge, 0.28 mm at ``e = 0.4``). Every preset
(baseline, NBM1..NBM5) lies outside it. :func:`worst_case_index` is the closed form the
tests check the proposals against.
"""

from __future__ import annotations

import math
from typing import Any

__all__ = ["SPRAG_NECK_WIDTH_MM", "evaluate", "evaluate_with_sprag", "quiet_radius_mm",
           "worst_case_index"]


def evaluate(
    *,
    neck_width_mm: float,
    neck_height_mm: float,
    shoulder_edge_mm: float = 0.0,
    friction_coefficient: float,
    arm_force_n: float,
    **_options: Any,
) -> dict[str, Any]:
    """The toy chatter record: signed index, a contact force, and the FE record's flags."""
    r2 = (neck_width_mm - 1.6) ** 2 + (neck_height_mm - 0.7) ** 2
    index = (
        0.5 * (friction_coefficient - 0.2)
        + 3.0 * r2
        - 0.8
        + 0.01 * arm_force_n
        - 0.2 * shoulder_edge_mm
    )
    return {
        "instability_index": float(index),
        # its one root sits at 11 Hz, in the chatter band: the chatter index is the index
        "chatter_index": float(index),
        "unstable_count": int(index > 0),
        "dominant_frequency_hz": 11.0 if index > 0 else None,
        "contact_force_n": float(arm_force_n * (0.9 + 0.1 * neck_width_mm)),
        "converged": True,
    }


def worst_case_index(
    neck_width_mm: float,
    neck_height_mm: float,
    shoulder_edge_mm: float = 0.0,
    *,
    friction_max: float = 1.2,
    arm_force_max_n: float = 18.0,
) -> float:
    """Closed-form worst case of the toy index over the operating box (its upper corner)."""
    return evaluate(
        neck_width_mm=neck_width_mm,
        neck_height_mm=neck_height_mm,
        shoulder_edge_mm=shoulder_edge_mm,
        friction_coefficient=friction_max,
        arm_force_n=arm_force_max_n,
    )["instability_index"]


def quiet_radius_mm(shoulder_edge_mm: float = 0.0) -> float:
    """Radius of the quiet disc around (1.6, 0.7) mm at the default operating box."""
    return math.sqrt((0.12 + 0.2 * shoulder_edge_mm) / 3.0)


#: Necks at least this wide "sprag" in :func:`evaluate_with_sprag` (the FE model's divergent
#: sliding states sit at wide necks too, docs/model-card.md section 10).
SPRAG_NECK_WIDTH_MM = 1.4


def evaluate_with_sprag(**parameters: Any) -> dict[str, Any]:
    """:func:`evaluate` with an untrusted region: ``steady_sliding_stable`` is false for
    necks at least :data:`SPRAG_NECK_WIDTH_MM` wide, which covers most of the quiet disc, so a
    search that follows the surrogate alone ends where no result can be trusted."""
    record = evaluate(**parameters)
    record["steady_sliding_stable"] = bool(parameters["neck_width_mm"] < SPRAG_NECK_WIDTH_MM)
    return record
