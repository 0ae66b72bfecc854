"""Run the six reference designs at the calibrated operating point; write a JSON table.

    python benchmarks/run_presets.py [--fidelity default] [--out docs/data/presets.json]

Used for docs/model-card.md (the preset table and the baseline beside the reference CEA).
"""

from __future__ import annotations

import argparse
import json
import time

from chatter.atomic import atomic_write_json
from fem.parameters import PRESETS
from fem.pipeline import analyze


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--fidelity", default="default")
    ap.add_argument("--out", default="docs/data/presets.json")
    ap.add_argument("--speeds", default="1.8,2.5")
    ap.add_argument("--designs", default=",".join(PRESETS))
    args = ap.parse_args()
    out = []
    for name in args.designs.split(","):
        for w in [float(x) for x in args.speeds.split(",")]:
            t = time.perf_counter()
            r = analyze(design=name, fidelity=args.fidelity, speed_rad_s=w,
                        verify=(name == "baseline"))
            r["wall_s"] = time.perf_counter() - t
            r["design"] = name
            out.append(r)
            uns = [(round(m["frequency_hz"], 2), round(m["real_part"], 2))
                   for m in r["modes"] if m["unstable"]]
            print(name, w, f"{r['wall_s']:.1f}s", f"angle {r['attack_angle_deg']:.1f}", uns,
                  "converged", r["converged"], flush=True)
    atomic_write_json(args.out, out)
    json.dumps(out)


if __name__ == "__main__":
    main()
