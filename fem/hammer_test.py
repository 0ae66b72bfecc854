"""A simulated impact-hammer test of the free blade: which modes an accelerometer sees.

Why: the measured rubber-blade modes (61 / 153 / 286 Hz, ``component_modes.csv``) do not
follow the free-free beam ratios from their first mode (1 : 2.51 : 4.69 against 1 : 2.76 :
5.40), but they do follow the 3rd, 5th and 7th modes (1 : 2.47 : 4.59). A modal test does
not list modes; it lists the peaks of a frequency response function, and which modes give a
peak depends on where the hammer strikes, where the accelerometer sits, in which direction,
and on the lower end of the band that was analysed. This module computes that response
from the FE model's own free-free modes, so the pairing question of the validation table
(docs/model-card.md, section 8) can be asked as "which test set-up gives these peaks".

Model: accelerance by modal superposition over the free blade's modes (rigid-body modes
included: they set the mass line), ``A(w) = sum_j -w^2 a_j b_j / (w_j^2 - w^2 + i eta w_j^2)``
with ``a_j``, ``b_j`` the mode's displacement at the response and drive points: the
section-mean displacement in the chosen direction (vertical ``z`` or lateral ``y``), as the
validation's mode classification uses it. Damping is hysteretic with the documented rubber
loss factor (0.1, the same for every mode): the model's Rayleigh form is exact only at its
50 Hz reference and would damp a 286 Hz mode three times too much for peak picking. Peaks
are local maxima of ``20 log10 |A|`` with a prominence of at least ``PROMINENCE_DB``.

Hand-written because it is a few lines of modal superposition on the model's modes; the
peak picking is scipy's ``find_peaks``.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from scipy.signal import find_peaks

from chatter.errors import InvalidParameter
from fem.real_modes import RealModes

__all__ = [
    "PROMINENCE_DB",
    "STANDARD_PAIRS",
    "accelerance",
    "peaks_hz",
    "point_displacements",
    "set_up_table",
    "standard_points_m",
]

PROMINENCE_DB = 3.0
"""Smallest prominence of a peak of ``20 log10 |A|`` that a test would list (3 dB)."""

_DIRECTIONS = {"y": 1, "z": 2}

#: (drive, response) pairs of :func:`standard_points_m` that a test lab would use: the
#: driving point at the end, the centre, a quarter point and the node of the first bending
#: mode, and the accelerometer at the centre (where the primary lever holds the blade).
STANDARD_PAIRS: tuple[tuple[str, str], ...] = (
    ("end", "end"), ("centre", "centre"), ("end", "centre"), ("quarter", "centre"),
    ("node1", "centre"), ("quarter", "quarter"), ("node1", "node1"),
)


def standard_points_m(length_m: float) -> dict[str, float]:
    """Named stations along a blade centred at 0: the centre, a quarter point, 5 mm from the
    end, and the node of the free-free beam's first bending mode (0.2242 L from the end)."""
    return {"centre": 0.0, "quarter": -length_m / 4, "end": -length_m / 2 + 0.005,
            "node1": -(0.5 - 0.2242) * length_m}


def point_displacements(
    blade, modes: RealModes, x_m: Sequence[float], direction: str
) -> np.ndarray:
    """(len(x_m), n_modes): each mode's section-mean displacement in ``direction`` at ``x_m``."""
    if direction not in _DIRECTIONS:
        raise InvalidParameter(f"direction: expected one of y, z, got {direction!r}")
    x = np.asarray(x_m, dtype=float).reshape(-1)
    half = 0.5 * float(np.ptp(blade.line.basis.doflocs[0]))
    if np.any(np.abs(x) > half + 1e-12):
        raise InvalidParameter(f"x_m: expected positions within +-{half:g} m, got {x.tolist()}")
    comp = _DIRECTIONS[direction]
    dofs = np.arange(comp, blade.ops.n_dofs, 3)
    mean_shape = blade.basis.Phi[dofs].mean(axis=0)  # (r,)
    r = blade.basis.r
    Lx = blade.line.shape_values(x).toarray()  # (nx, n_nodes)
    q = modes.shapes.reshape(blade.line.n_nodes, r, -1)  # node-major coordinates
    return np.einsum("xn,nrm,r->xm", Lx, q, mean_shape)


def accelerance(
    blade,
    modes: RealModes,
    *,
    drive_x_m: float,
    response_x_m: float,
    direction: str,
    frequencies_hz: np.ndarray,
    loss_factor: float = 0.1,
) -> np.ndarray:
    """Complex accelerance (m/s^2 per N) between the drive and response points."""
    if not (np.isfinite(loss_factor) and 0 < loss_factor < 1):
        raise InvalidParameter(f"loss_factor: accepted range 0 to 1 (exclusive), got {loss_factor}")
    ab = point_displacements(blade, modes, [response_x_m, drive_x_m], direction)
    residue = ab[0] * ab[1]  # (n_modes,)
    w = 2 * np.pi * np.asarray(frequencies_hz, dtype=float)[:, None]
    wj2 = (2 * np.pi * modes.frequency_hz[None, :]) ** 2
    wj2[:, : modes.n_rigid] = 0.0
    return (-(w**2) * residue / (wj2 - w**2 + 1j * loss_factor * wj2)).sum(axis=1)


def peaks_hz(frequencies_hz: np.ndarray, frf: np.ndarray,
             prominence_db: float = PROMINENCE_DB) -> list[float]:
    """Frequencies of the peaks of ``20 log10 |frf|`` at least ``prominence_db`` prominent."""
    level = 20 * np.log10(np.maximum(np.abs(frf), 1e-300))
    idx, _ = find_peaks(level, prominence=prominence_db)
    return [float(frequencies_hz[i]) for i in idx]


def set_up_table(
    blade,
    modes: RealModes,
    measured_hz: Sequence[float],
    *,
    points_m: dict[str, float],
    pairs: Sequence[tuple[str, str]],
    band_lows_hz: Sequence[float] = (5.0, 20.0),
    band_high_hz: float = 400.0,
    resolution_hz: float = 0.25,
    loss_factor: float = 0.1,
) -> list[dict[str, Any]]:
    """First peaks of every (direction, drive, response, band) set-up against ``measured_hz``.

    Rows: ``direction``, ``drive``, ``response``, ``band_low_hz``, ``peaks_hz`` (the first
    ``len(measured_hz)`` peaks), ``errors_pct`` and ``within_10_pct`` (all of them).
    """
    f = np.arange(min(band_lows_hz), band_high_hz + resolution_hz, resolution_hz)
    rows = []
    for direction in ("z", "y"):
        for drive, response in pairs:
            frf = accelerance(blade, modes, drive_x_m=points_m[drive],
                              response_x_m=points_m[response], direction=direction,
                              frequencies_hz=f, loss_factor=loss_factor)
            found = peaks_hz(f, frf)
            for lo in band_lows_hz:
                first = [p for p in found if p >= lo][: len(measured_hz)]
                err = [100 * (p - m) / m for p, m in zip(first, measured_hz, strict=False)]
                rows.append({
                    "direction": direction, "drive": drive, "response": response,
                    "band_low_hz": float(lo), "peaks_hz": first, "errors_pct": err,
                    "within_10_pct": len(err) == len(measured_hz)
                    and all(abs(e) <= 10 for e in err),
                })
    return rows
