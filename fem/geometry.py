"""The rubber blade's cross-section: fixed profile dimensions and the three design parameters.

Coordinates of the section plane: ``y`` lateral (the wiping direction), ``z`` up from the
glass, with ``z = 0`` at the lip tip of the undeformed blade. From the glass up the profile
is: the **lip** (a tapered strip whose tip slides on the glass), the **shoulder** (a wider
block the lip hangs from), the **neck** (the narrow hinge, ``neck_width_mm`` ×
``neck_height_mm``) and the **head**, which carries the two steel **vertebrae** in grooves on
its sides. The shoulder's top faces the head's underside across a gap equal to the neck
height; an edge on the shoulder (``shoulder_edge_mm``) narrows that gap and so limits how far
the lip can rotate before shoulder and head touch (the neck–shoulder self contact of the
reference).

The reference report gives the neck (1 mm × 1 mm baseline) but not the rest of the profile;
the fixed dimensions below are typical of passenger-car uni-blades and are recorded in the
model card as assumptions. The vertebra thickness (0.9 mm) was chosen in the first session so
that the blade's centre-symmetric vertical bending modes 3/5/7 fall on the measured
61/153/286 Hz: a fit under a pairing hypothesis the model card discusses, not a confirmed
calibration.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from fem.parameters import BladeDesign

#: Lip length from tip to shoulder (mm). A first choice of 4.0 mm with a 0.3 mm tip put the lip
#: at 65 % of its Euler buckling load under the 17 N/m line load (the preload then crawled
#: through thousands of Newton steps); 2.5 mm with a 0.5 mm tip is a typical profile and
#: well-posed (model card).
LIP_LENGTH_MM = 2.5
#: Lip width at the tip and at the root (mm).
LIP_TIP_WIDTH_MM = 0.5
LIP_ROOT_WIDTH_MM = 1.2
#: Shoulder width and height (mm).
SHOULDER_WIDTH_MM = 3.0
SHOULDER_HEIGHT_MM = 1.6
#: Head width and height (mm); the vertebra grooves sit ``GROOVE_BOTTOM_MM`` above its underside.
HEAD_WIDTH_MM = 4.0
HEAD_HEIGHT_MM = 2.8
GROOVE_BOTTOM_MM = 0.8
#: How deep each vertebra sits in its groove, and how far it stands out of the head (mm).
VERTEBRA_INSERT_MM = 0.5
VERTEBRA_OUTSIDE_MM = 2.0
#: Vertebra (spring-steel strip) thickness (mm): calibrated, see docs/model-card.md.
VERTEBRA_THICKNESS_MM = 0.9


@dataclass(frozen=True)
class SectionGeometry:
    """All dimensions of one cross-section (mm): the design plus the fixed profile."""

    design: BladeDesign = field(default_factory=BladeDesign)
    vertebra_thickness_mm: float = VERTEBRA_THICKNESS_MM
    lip_length_mm: float = LIP_LENGTH_MM
    lip_tip_width_mm: float = LIP_TIP_WIDTH_MM
    lip_root_width_mm: float = LIP_ROOT_WIDTH_MM
    shoulder_width_mm: float = SHOULDER_WIDTH_MM
    shoulder_height_mm: float = SHOULDER_HEIGHT_MM
    head_width_mm: float = HEAD_WIDTH_MM
    head_height_mm: float = HEAD_HEIGHT_MM
    groove_bottom_mm: float = GROOVE_BOTTOM_MM
    vertebra_insert_mm: float = VERTEBRA_INSERT_MM
    vertebra_outside_mm: float = VERTEBRA_OUTSIDE_MM

    def __post_init__(self) -> None:
        from chatter import InvalidParameter

        d = self.design
        if d.neck_width_mm >= self.shoulder_width_mm - 0.2:
            raise InvalidParameter(
                f"neck_width_mm: must be narrower than the shoulder "
                f"({self.shoulder_width_mm:g} mm) by 0.2 mm, got {d.neck_width_mm:g}"
            )
        if d.neck_width_mm >= self.head_width_mm - 2 * self.vertebra_insert_mm:
            raise InvalidParameter(
                f"neck_width_mm: must be narrower than the head between the vertebrae "
                f"({self.head_width_mm - 2 * self.vertebra_insert_mm:g} mm), "
                f"got {d.neck_width_mm:g}"
            )
        upper = self.head_height_mm - self.groove_bottom_mm - self.vertebra_thickness_mm
        if upper < 0.2:
            raise InvalidParameter(
                f"vertebra_thickness_mm: at most "
                f"{self.head_height_mm - self.groove_bottom_mm - 0.2:g} mm fits in the head, "
                f"got {self.vertebra_thickness_mm:g}"
            )

    # heights of the horizontal lines that bound the bands, from the tip up (mm)
    @property
    def z_lines_mm(self) -> tuple[float, ...]:
        z1 = self.lip_length_mm
        z2 = z1 + self.shoulder_height_mm
        z3 = z2 + self.design.neck_height_mm
        z4 = z3 + self.groove_bottom_mm
        z5 = z4 + self.vertebra_thickness_mm
        z6 = z3 + self.head_height_mm
        return (0.0, z1, z2, z3, z4, z5, z6)

    @property
    def total_height_mm(self) -> float:
        return self.z_lines_mm[-1]
