"""The operating point of an analysis: friction, arm force, speed, glass, stroke, band.

Validated once (a frozen dataclass), so the physics never sees a value outside its range.
``glass`` acts, for now, only through the default friction coefficient; the physics of the
water film is the reconciliation workflow's business (docs/reconcile.md).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any

from chatter import InvalidParameter
from fem.parameters import check_range

#: Default friction coefficient by glass state (used when ``friction_coefficient`` is not
#: given). Rubber on clean dry glass: 1-2; on wet glass 0.3-0.9 depending on speed (hydro-
#: dynamic lubrication); see docs/model-card.md. ``wet`` is the calibrated operating point.
GLASS_FRICTION = {"dry": 1.2, "wet": 0.9}
#: Default slope of the friction-velocity curve (s/m) by glass state: on wet glass friction
#: falls with speed at low speed (the Stribeck branch, mixed lubrication), on dry glass the
#: curve is taken flat. The wet value is within the range of rubber-on-wet-glass tribometer
#: data (model card); it is an assumption, not a fit.
GLASS_FRICTION_SLOPE_S_M = {"dry": 0.0, "wet": -0.2}
#: Arm force (N): typical blade loads of 15-20 gf per cm of blade, 600 mm blade.
DEFAULT_ARM_FORCE_N = 10.0
#: Arm angular speed (rad/s): the reference's slow wiping speed.
DEFAULT_SPEED_RAD_S = 1.8


@dataclass(frozen=True)
class OperatingPoint:
    """Where the wiper runs. ``stroke`` +1 = blade moving towards +y, -1 the return stroke."""

    friction_coefficient: float | None = None
    arm_force_n: float = DEFAULT_ARM_FORCE_N
    speed_rad_s: float = DEFAULT_SPEED_RAD_S
    glass: str = "wet"
    stroke: int = 1
    friction_slope_s_m: float | None = None
    transverse_damping: bool = True
    band_low_hz: float = 0.0
    band_high_hz: float = 500.0
    penalty_factor: float = 300.0

    def __post_init__(self) -> None:
        if self.glass not in GLASS_FRICTION:
            raise InvalidParameter(
                f"glass: accepted values are {', '.join(GLASS_FRICTION)}, got {self.glass!r}"
            )
        mu = self.friction_coefficient
        mu = GLASS_FRICTION[self.glass] if mu is None else mu
        object.__setattr__(
            self, "friction_coefficient", check_range("friction_coefficient", mu, 0.0, 3.0)
        )
        object.__setattr__(
            self, "arm_force_n", check_range("arm_force_n", self.arm_force_n, 0.5, 60.0, "N")
        )
        object.__setattr__(
            self, "speed_rad_s", check_range("speed_rad_s", self.speed_rad_s, 0.1, 10.0, "rad/s")
        )
        if self.stroke not in (1, -1):
            raise InvalidParameter(f"stroke: accepted values are 1 and -1, got {self.stroke!r}")
        slope = self.friction_slope_s_m
        slope = GLASS_FRICTION_SLOPE_S_M[self.glass] if slope is None else slope
        object.__setattr__(
            self, "friction_slope_s_m", check_range("friction_slope_s_m", slope, -5.0, 5.0, "s/m")
        )
        lo = check_range("band_low_hz", self.band_low_hz, 0.0, 5000.0, "Hz")
        hi = check_range("band_high_hz", self.band_high_hz, 1.0, 5000.0, "Hz")
        if not hi > lo:
            raise InvalidParameter(
                f"band_high_hz: must exceed band_low_hz ({lo:g} Hz), got {hi:g}: the band is empty"
            )
        check_range("penalty_factor", self.penalty_factor, 1.0, 10000.0)
        if not isinstance(self.transverse_damping, bool):
            raise InvalidParameter("transverse_damping: expected true or false")

    @property
    def band_hz(self) -> tuple[float, float]:
        return (self.band_low_hz, self.band_high_hz)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def is_number(x: Any) -> bool:
    return isinstance(x, int | float) and not isinstance(x, bool) and math.isfinite(x)
