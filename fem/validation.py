"""The validation table: our component modes against the reference's modal tests and FE.

Rows come from ``component_modes.csv`` (measured and reference FE). The pairing of our modes
with the measured ones is stated, not searched for:

* rubber blade: ours are the free-free *vertical bending* modes in order (lateral bending and
  twist modes are left out: a vertical hammer test at the centre does not excite them). Under
  this pairing the first measured mode (61 Hz) is far above our first bending mode (10.8 Hz).
  A second pairing is reported beside it, not used for any fit: the measured modes against our
  3rd, 5th and 7th vertical bending modes (symmetric about the centre), which match
  61/153/286 Hz within 4 %. Which one the test saw is an open question (docs/model-card.md);
* levers, primary lever, windscreen: in frequency order.

:func:`hammer_test_set_ups` asks the pairing question the other way round: which simulated
impact tests of the free blade (``fem.hammer_test``) list the measured peaks.
"""

from __future__ import annotations

import csv
from importlib import resources
from typing import Any

import numpy as np


def reference_component_modes() -> list[dict[str, Any]]:
    text = resources.files("fem").joinpath("data/component_modes.csv").read_text(encoding="utf-8")
    rows = csv.DictReader(line for line in text.splitlines() if not line.startswith("#"))
    return [
        {"component": r["component"], "mode": int(r["mode"]),
         "measured_hz": float(r["measured_hz"]), "reference_fe_hz": float(r["reference_fe_hz"])}
        for r in rows
    ]


def vertical_bending(blade, modes, n: int = 8) -> list[tuple[float, bool]]:
    """(frequency, symmetric about the centre) of the free blade's vertical bending modes."""
    Phi = blade.basis.Phi
    r = blade.basis.r
    ops = blade.ops
    # vertical displacement of the vertebra centre line: mean u_z over the section's DOFs
    zdofs = np.arange(2, ops.n_dofs, 3)
    w_sec = Phi[zdofs].mean(axis=0)  # (r,)
    ydofs = np.arange(1, ops.n_dofs, 3)
    v_sec = Phi[ydofs].mean(axis=0)
    nodes = blade.line.n_nodes
    order = np.argsort(blade.line.basis.doflocs[0])
    out = []
    for f, phi in zip(modes.frequency_hz[modes.n_rigid:], modes.shapes[:, modes.n_rigid:].T,
                      strict=True):
        q = phi.reshape(nodes, r)
        w = (q @ w_sec)[order]
        v = (q @ v_sec)[order]
        if np.linalg.norm(w) < 2 * np.linalg.norm(v):
            continue  # not a vertical bending mode
        sym = np.linalg.norm(w + w[::-1]) > np.linalg.norm(w - w[::-1])
        out.append((float(f), bool(sym)))
        if len(out) == n:
            break
    return out


def validation_table(modal: dict[str, Any]) -> list[dict[str, Any]]:
    """Rows (component, mode, measured, reference FE, ours, our error %, reference error %)."""
    blade, bm = modal["_blade_modes"]
    vb = vertical_bending(blade, bm, 8)
    symmetric = [f for f, sym in vb if sym]
    alt = symmetric[1:4]
    ours = {
        "rubber_blade": [f for f, _ in vb],
        "primary_lever": modal["components"]["primary_lever"],
        "levers": modal["components"]["levers"],
        "windscreen": modal["components"]["windscreen"],
    }
    rows = []
    for ref in reference_component_modes():
        got = ours[ref["component"]]
        f = got[ref["mode"] - 1] if len(got) >= ref["mode"] else None
        m = ref["measured_hz"]
        rows.append({
            **ref,
            "ours_hz": f,
            "our_error_pct": None if f is None else 100 * (f - m) / m,
            "reference_fe_error_pct": 100 * (ref["reference_fe_hz"] - m) / m,
        })
        if ref["component"] == "rubber_blade":
            k = ref["mode"] - 1
            g = alt[k] if len(alt) > k else None
            rows[-1]["ours_symmetric_pairing_hz"] = g
            rows[-1]["symmetric_pairing_error_pct"] = None if g is None else 100 * (g - m) / m
    return rows


def hammer_test_set_ups(modal: dict[str, Any], *, band_high_hz: float = 400.0) -> list[dict]:
    """Simulated hammer tests of the free blade against the measured rubber-blade modes.

    Every direction (vertical ``z``, lateral ``y``) and drive/response pair of
    ``fem.hammer_test.STANDARD_PAIRS``, with the analysed band starting at 5 Hz and at 20 Hz
    (a test on a soft suspension with low coherence below 20 Hz would not list the first
    bending mode); rows of ``fem.hammer_test.set_up_table``.
    """
    from fem.hammer_test import STANDARD_PAIRS, set_up_table, standard_points_m
    from fem.pipeline import free_free_modes

    blade, _ = modal["_blade_modes"]
    n = 40
    while True:  # every mode up to 1.5 x the band's top, for the superposition
        modes = free_free_modes(blade.K, blade.M, n)
        if modes.frequency_hz.max() >= 1.5 * band_high_hz or n >= blade.n_dofs // 3:
            break
        n *= 2
    measured = [r["measured_hz"] for r in reference_component_modes()
                if r["component"] == "rubber_blade"]
    length = float(np.ptp(blade.line.basis.doflocs[0]))
    return set_up_table(blade, modes, measured, points_m=standard_points_m(length),
                        pairs=STANDARD_PAIRS, band_high_hz=band_high_hz)
