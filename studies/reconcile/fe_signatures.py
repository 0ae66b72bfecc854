"""FE records with mode-shape signatures, so that the emulator tracks modes by shape (MAC).

Why: ``fem.evaluate`` reports each complex mode's frequency and real part only; tracking
modes across an emulator's friction x strength grid by the nearest eigenvalue swaps the
labels of two modes that cross in frequency between two nodes, and drops a mode that moves
far (the 38 Hz mode lost just above a Stribeck strength node, docs/reconcile.md). Tracking
by shape needs shapes on coordinates that every grid node of one operating condition
shares, and the FE model's reduced blade coordinates are not (the section basis is built on
each preload's tangent). What is shared: the lever frame's and the windscreen's degrees of
freedom, and the blade's six *rigid* section fields (axial, lateral, vertical, twist and the
two bending rotations) at each line node: the section basis' first six shapes are the rigid
motions of the section, the same for every preload (``tests/test_reconcile_emulator.py``
checks it on two frictions). The **signature** of a mode is its shape there, each degree of
freedom scaled by the square root of its mass-matrix diagonal (so translations and rotations
weigh by their inertia), normalised to a largest entry of 1 and rounded to 4 digits
(about 7 kB per mode in the cache).

How: :func:`evaluate_with_signatures` runs ``fem.evaluate`` (the record is unchanged, the
authority on every root), then builds the same wiper again (the preload from the in-process
cache) and solves the projected problem with shapes (``fem.cea.complex_modes_reduced``, the
pipeline's own basis and projection, as ``fem.cea_file`` and ``benchmarks/run_presets.py``
do); each of the record's modes up to :data:`SIGNATURE_BAND_HZ` gets the shape of the
projected root nearest to it (within 5 % relative: a viscoelastic record's roots are
iterated on their own frequency, the projected ones are at the reference operators).
Cost: a second assembly and projection, about 60 % of a coarse evaluation.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

__all__ = ["SIGNATURE_BAND_HZ", "evaluate_with_signatures", "mode_signatures"]

#: Modes up to this frequency (Hz) get a signature (the emulator tracks modes up to 1.5 x the
#: 100 Hz chatter band).
SIGNATURE_BAND_HZ = 150.0
#: A record's root and the projected root it takes its shape from differ by at most this,
#: relative to the root's modulus.
MATCH_RTOL = 0.05
_N_RIGID = 6


def signature_dofs(model) -> tuple[np.ndarray, np.ndarray]:
    """Indices of the shared coordinates of a :class:`fem.pipeline.WiperModel` and the
    square roots of their mass diagonal (module docstring)."""
    A = model.assembly
    sb, sf, sg = A.slices["blade"], A.slices["frame"], A.slices["glass"]
    r = model.blade.basis.r
    n_nodes = (sb.stop - sb.start) // r
    rigid = (sb.start + np.arange(n_nodes)[:, None] * r + np.arange(_N_RIGID)[None, :]).ravel()
    dofs = np.concatenate([rigid, np.arange(sf.start, sf.stop), np.arange(sg.start, sg.stop)])
    weight = np.sqrt(np.abs(A.M.diagonal()[dofs]))
    return dofs, weight


def _pack(v: np.ndarray) -> list[list[float]]:
    scale = float(np.max(np.abs(v))) or 1.0
    v = v / scale
    return [np.round(v.real, 4).tolist(), np.round(v.imag, 4).tolist()]


def mode_signatures(parameters: Mapping[str, Any], record: Mapping[str, Any]) -> list:
    """Signatures (``[re, im]`` lists, or None) aligned with ``record["mode_frequencies_hz"]``
    for the record computed at ``parameters`` (module docstring)."""
    from scipy.optimize import linear_sum_assignment

    from fem.cea import complex_modes_reduced
    from fem.pipeline import (
        build_wiper,
        project_assembly,
        projection_basis,
        resolve_effects,
        split_parameters,
    )

    params = {k: v for k, v in parameters.items()
              if k not in ("verify", "confirm", "reuse_preload")}
    design, op, fidelity, _ = split_parameters(params)
    model = build_wiper(design, op, fidelity, effects=resolve_effects(params),
                        reuse_preload=True)
    basis = projection_basis(model)
    cm = complex_modes_reduced(*project_assembly(model.assembly, basis), basis,
                               band_hz=(0.0, SIGNATURE_BAND_HZ * (1 + MATCH_RTOL)),
                               return_shapes=True)
    keep = cm.damping_ratio <= 1.0
    lam = cm.eigenvalues[keep]
    shapes = cm.shapes[:, keep]
    f = np.asarray(record.get("mode_frequencies_hz") or [], float)
    re = np.asarray(record.get("mode_real_parts") or [], float)
    out: list = [None] * f.size
    want = np.flatnonzero(f <= SIGNATURE_BAND_HZ)
    if want.size == 0 or lam.size == 0:
        return out
    target = re[want] + 2j * np.pi * f[want]
    dist = np.abs(target[:, None] - lam[None, :]) / np.abs(target)[:, None]
    rows, cols = linear_sum_assignment(np.where(dist <= MATCH_RTOL, dist, 1e6))
    dofs, weight = signature_dofs(model)
    for a, b in zip(rows, cols, strict=True):
        if dist[a, b] <= MATCH_RTOL:
            out[int(want[a])] = _pack(shapes[dofs, b] * weight)
    return out


def evaluate_with_signatures(parameters: Mapping[str, Any] | None = None,
                             **kwargs: Any) -> dict[str, Any]:
    """``fem.evaluate`` plus ``mode_signatures`` (module docstring); picklable, deterministic."""
    from fem import evaluate

    params = {**(parameters or {}), **kwargs}
    record = dict(evaluate(dict(params)))
    record["mode_signatures"] = mode_signatures(params, record)
    return record
