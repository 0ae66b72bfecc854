"""Print the figures of docs/model-card.md's lip-on-belt subsection (fem.lip_on_belt).

1. the baseline-like parameter set (``fem.lip_on_belt.baseline_like``);
2. the closed-form first instability over lean x belt tilt, forward stroke (``s = -1``);
3. the FE code path against the closed form: the relative differences of the boundaries
   found by ``fem.cea.stability_boundary`` on ``fe_modes_projected`` / ``fe_modes_full``.

Run (a few seconds)::

    OPENBLAS_NUM_THREADS=1 python docs/lip_on_belt_table.py
"""

from __future__ import annotations

import math

from fem import lip_on_belt as lb
from fem.cea import stability_boundary

LEANS_DEG = (-25.0, -20.0, -16.0, -12.6, -8.0, -5.0, 0.0, 5.0)
TILTS_DEG = (-10.0, -5.0, -2.0, 0.0, 2.0, 5.0, 10.0, 15.0)
#: (belt tilt deg, lean deg, sliding sign, damping 1/s, support_y override or None)
FE_CASES = (
    (2.0, -12.6, -1, 0.0, None),
    (5.0, -12.6, -1, 0.0, None),
    (10.0, -12.6, -1, 0.0, None),
    (5.0, -20.0, -1, 0.0, None),
    (5.0, -25.0, -1, 0.0, None),
    (5.0, -12.6, -1, 600.0, None),
    (10.0, -16.0, -1, 500.0, None),
    (0.0, -12.6, 1, 0.0, None),
    (5.0, -12.6, 1, 0.0, None),
    (-5.0, -12.6, 1, 0.0, None),
    (0.0, -25.0, 1, 0.0, None),
    (5.0, -12.6, -1, 0.0, 5e3),
    (10.0, -12.6, -1, 0.0, 5e3),
)


def model(tilt_deg: float, lean_deg: float, s: int, support_y: float | None = None):
    m = lb.baseline_like(lean_rad=math.radians(lean_deg), belt_tilt_rad=math.radians(tilt_deg),
                         sliding_sign=s)
    if support_y is not None:
        import dataclasses

        m = dataclasses.replace(m, support_y_n_m2=support_y)
    return m


def cell(b: lb.LipBoundaries) -> str:
    if b.kind == "flutter":
        return f"F {b.flutter:.2f} ({b.flutter_frequency_hz:.0f} Hz)"
    if b.kind == "divergence":
        return f"D {b.divergence:.2f}"
    return "-"


def main() -> None:
    base = lb.baseline_like()
    print("baseline-like:", base)
    print(f"kappa(0) = {lb.effective_contact_stiffness_n_m2(base, 0.0):.4g} N/m2, "
          f"kappa(0.9) = {lb.effective_contact_stiffness_n_m2(base, 0.9):.4g} N/m2")
    print("\nfirst instability, forward stroke (s = -1); rows lean (deg), columns tilt (deg)")
    print("| lean \\ tilt | " + " | ".join(f"{t:+g}" for t in TILTS_DEG) + " |")
    print("|---" * (len(TILTS_DEG) + 1) + "|")
    for lean in LEANS_DEG:
        row = [cell(lb.stability_boundaries(model(t, lean, -1))) for t in TILTS_DEG]
        print(f"| {lean:g} | " + " | ".join(row) + " |")
    print("\nFE path vs closed form (relative difference of the boundary)")
    worst = 0.0
    for tilt, lean, s, damping, ky in FE_CASES:
        m = model(tilt, lean, s, ky)
        b = lb.stability_boundaries(m, damping)
        target = b.critical
        hi = 1.5 * target if b.kind == "divergence" or not math.isfinite(b.flutter_end) else \
            0.5 * (b.flutter + min(b.flutter_end, 1.1 * b.flutter))
        if b.kind == "flutter":
            hi = min(hi, 1.05 * b.flutter)
        out = [f"tilt {tilt:+g} lean {lean:g} s {s:+d} alpha {damping:g}"
               + (f" k_y {ky:g}" if ky else "") + f": {b.kind} {target:.6g}"]
        paths = {"projected": lb.fe_modes_projected(m, damping)}
        if b.kind == "flutter":
            paths["full"] = lb.fe_modes_full(m, b.flutter_frequency_hz, damping)
        for name, modes_at in paths.items():
            mu = stability_boundary(modes_at, 0.0, hi, rtol=1e-12)
            rel = abs(mu / target - 1)
            worst = max(worst, rel)
            out.append(f"{name} {rel:.1e}")
        print("  " + ", ".join(out))
    print(f"largest relative difference: {worst:.1e}")


if __name__ == "__main__":
    main()
