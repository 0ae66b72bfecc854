"""Slow FE checks at default and fine fidelity (run with ``pytest -m slow``)."""

from __future__ import annotations

import numpy as np
import pytest

from fem.pipeline import analyze, modal_analysis

pytestmark = pytest.mark.slow


def test_assembly_modes_converge_from_default_to_fine():
    """Mesh convergence: assembly modes below 500 Hz within 1 % from default to fine.

    Measured 0.56 % (the 366 Hz lateral blade-lever mode); the sequence over finer section
    meshes and the contact modes' caveat are in docs/model-card.md, section 6.
    """
    d = np.array(modal_analysis("baseline", "default")["assembly_hz"])
    f = np.array(modal_analysis("baseline", "fine")["assembly_hz"])
    n = min(len(d), len(f))
    assert n >= 10
    err = np.abs(d[:n] / f[:n] - 1)
    assert err.max() < 0.01, np.round(100 * err, 2)


def test_baseline_chatter_calibration():
    """The calibrated baseline has an unstable mode within 1 Hz of the measured 11.54 Hz."""
    res = analyze(fidelity="default", verify=True)
    unstable = [m["frequency_hz"] for m in res["modes"] if m["unstable"]]
    assert min(abs(f - 11.54) for f in unstable) < 1.0
    for v in res["verification"]:
        assert abs(v["frequency_hz_projected"] / v["frequency_hz_full"] - 1) < 0.005


def test_projection_with_contact_vectors_matches_the_full_solve():
    """Issue 3: the projected CEA alone (no confirmation) on the baseline at default fidelity,
    basis = real modes to 1.5 kHz + K^-1 C phi + the static responses to every contact row:
    every unstable root in 0-500 Hz is within 0.5 % in frequency and 5 % in real part of the
    nearest root of the full unsymmetric solve, which is unstable too (no spurious root), and
    a scan of the band with the full solve finds no unstable root the projection misses."""
    from fem.cea import complex_modes_full, complex_modes_projected, verify_unstable
    from fem.pipeline import build_wiper, projection_basis, split_parameters

    design, op, fidelity, _ = split_parameters({"fidelity": "default"})
    model = build_wiper(design, op, fidelity)
    A = model.assembly
    cm = complex_modes_projected(A.M, A.C, A.K, projection_basis(model), band_hz=op.band_hz,
                                 return_shapes=False)
    ver = verify_unstable(A.M, A.C, A.K, cm)
    assert len(ver) >= 3  # the chatter root near 11.5 Hz and the 36 / 77 Hz roots
    for v in ver:
        assert v["unstable_full"], v
        assert v["frequency_rel_diff"] < 0.005, v
        assert v["real_part_rel_diff"] < 0.05, v
    full_unstable = set()
    for centre_hz in range(25, 500, 50):
        full = complex_modes_full(A.M, A.C, A.K, near_hz=centre_hz, n=8, shift_real_part=20.0,
                                  return_shapes=False)
        full_unstable |= {round(float(f), 3) for f, u in zip(full.frequency_hz, full.unstable,
                                                             strict=True) if u and f <= 500}
    projected = sorted(v["frequency_hz_full"] for v in ver)
    for f in full_unstable:
        assert min(abs(f - p) for p in projected) < 1e-3 * f, (f, projected)
