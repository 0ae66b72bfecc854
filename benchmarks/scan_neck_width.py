"""The chatter index along one design line (neck width), to see where it is rough and why.

    OPENBLAS_NUM_THREADS=1 python benchmarks/scan_neck_width.py --holder-tilt-deg -3

Why: a GP surrogate of the chatter index fails its gate when the index has kinks. This
prints, along the neck width at the baseline otherwise, the index, the dominant root's
frequency and the contact zone, so a kink can be told apart as a switch of the dominant root
(frequency jumps, contact smooth) or as the contact's active set changing (zone jumps).
"""

from __future__ import annotations

import argparse
import json

import numpy as np

import fem

KEYS = ("chatter_index", "dominant_frequency_hz", "contact_zone_y_min_mm",
        "contact_zone_y_max_mm", "attack_angle_deg", "steady_sliding_stable")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--fidelity", default="coarse")
    ap.add_argument("--holder-tilt-deg", type=float, default=-3.0)
    ap.add_argument("--widths-mm", default="0.7:1.6:19", help="start:stop:count")
    ap.add_argument("--out", default=None, help="JSON file of the rows (optional)")
    args = ap.parse_args()
    start, stop, count = args.widths_mm.split(":")
    rows = []
    for width in np.linspace(float(start), float(stop), int(count)):
        rec = fem.evaluate(fidelity=args.fidelity, holder_tilt_deg=args.holder_tilt_deg,
                           neck_width_mm=float(width))
        rows.append({"neck_width_mm": float(width), **{k: rec[k] for k in KEYS}})
        print(json.dumps(rows[-1]), flush=True)
    if args.out:
        from chatter.atomic import atomic_write_json

        atomic_write_json(args.out, rows)


if __name__ == "__main__":
    main()
