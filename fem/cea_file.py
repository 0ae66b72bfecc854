"""Per-mode results of one design for the dashboards: every complex mode, the loci against
friction and the shapes of the least stable modes, as one JSON file (``chatter-cea/1``).

A sweep stores one flat record per design (the instability index and a few scalars), which is
what surrogates and sensitivity need. People reading a stability problem want more: every
complex mode as frequency against real part, how the roots move as friction rises, and what
the least stable modes look like on the section and along the blade. That costs a few FE
analyses per design, so it is done for a few chosen designs only (``chatter demo``: the
baseline and the best design found) and stored next to the study, where the dashboards read
it without importing ``fem``.

:func:`cea_record` computes the record (pure: parameters in, a JSON-ready dict out);
:func:`write_cea_file` writes it atomically. The format is documented in docs/dashboards.md:

``format``
    ``"chatter-cea/1"``;
``label``, ``parameters``, ``friction_coefficient``
    the design's label, its resolved parameters (as :func:`fem.analyze` reports them) and
    the friction coefficient of the map and the shapes;
``summary``
    ``instability_index``, ``unstable_count``, ``dominant_frequency_hz``, ``max_real_root``,
    ``steady_sliding_stable``, ``converged`` (of :func:`fem.analyze`) and ``n_modes`` at
    that friction coefficient;
``modes``
    every complex mode in the band there (the records of :func:`fem.analyze`);
``loci``
    ``friction_coefficients``, ``first_unstable_friction_coefficient`` and ``records`` (the
    rows of :func:`fem.loci.eigenvalue_loci`: one per mode and friction value, modes numbered
    in frequency order);
``shapes``
    ``section_mesh`` (vertex ``y_mm``, ``z_mm``, counter-clockwise ``quads``, ``steel`` per
    quad, ``lip_tip_nodes``) and ``modes``: for each of the least stable modes its root,
    the root of the full solve its shape comes from, the kinetic-energy fractions in blade,
    levers and glass, the displacement of every section vertex at the station where the
    section moves most (``section``), and along the blade (``along``: ``x_mm``, lip tip and
    back, lateral ``u_y`` and vertical ``u_z``). Displacements are complex, given as ``re``
    and ``im`` lists, scaled so that the largest blade displacement has modulus 1 and rotated
    so that the real part is the instant of largest motion (a mode's amplitude is arbitrary).
    Absent when no shape was asked for; ``shapes_absent`` then may say why;
``timings_s``
    wall time of the loci, the map's analysis and the shapes.
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from chatter import InvalidParameter
from chatter.atomic import atomic_write_json

__all__ = ["FORMAT", "cea_record", "mode_shapes", "write_cea_file"]

#: Format tag of the file; a reader refuses other tags.
FORMAT = "chatter-cea/1"
#: Least stable modes whose shapes are stored by default.
DEFAULT_N_SHAPES = 3
#: Roots the full solve returns near each mode; the nearest one gives the shape.
_FULL_ROOTS = 4


def _check_frictions(values: Sequence[float]) -> list[float]:
    try:
        mus = sorted({float(v) for v in values})
    except (TypeError, ValueError):
        raise InvalidParameter(
            f"friction_coefficients: expected numbers in [0, 3], got {values!r}") from None
    if not mus or not all(math.isfinite(m) and 0.0 <= m <= 3.0 for m in mus):
        raise InvalidParameter(
            f"friction_coefficients: expected one or more numbers in [0, 3], got {values!r}")
    return mus


def cea_record(
    parameters: Mapping[str, Any],
    *,
    friction_coefficients: Sequence[float],
    label: str = "design",
    n_shapes: int = DEFAULT_N_SHAPES,
) -> dict[str, Any]:
    """Complex modes, friction loci and least-stable mode shapes of one design (see module).

    ``parameters``: as :func:`fem.analyze` takes them. The loci run one analysis per value of
    ``friction_coefficients`` (:func:`fem.loci.eigenvalue_loci`, preload re-solved at each).
    The map and the shapes are at ``parameters["friction_coefficient"]`` when given (added
    to the loci), otherwise at the loci's value with the largest instability index: the
    worst of the operating points looked at. The map is :func:`fem.analyze` there (its
    modes, scalars and resolved parameters, unchanged). ``n_shapes``: how many of the least
    stable modes get their shape (0: none); shapes are of the base model, so with an active
    effect of ``fem.effects`` they are left out and the record says why.
    """
    from fem.loci import eigenvalue_loci
    from fem.pipeline import analyze, build_wiper, split_parameters

    if isinstance(n_shapes, bool) or not isinstance(n_shapes, int) or n_shapes < 0:
        raise InvalidParameter(f"n_shapes: expected an integer >= 0, got {n_shapes!r}")
    params = {k: v for k, v in parameters.items() if k not in ("verify", "confirm")}
    chosen = params.pop("friction_coefficient", None)
    mus = _check_frictions([*friction_coefficients, *([] if chosen is None else [chosen])])
    split_parameters(params)  # refuse bad names and values before any solve

    t0 = time.perf_counter()
    loci = eigenvalue_loci(params, mus)
    t_loci = time.perf_counter() - t0
    rows = loci["loci"]

    def index_at(mu: float) -> float:
        re = [r["real_part"] for r in rows if r["friction_coefficient"] == mu]
        return max(re) if re else -math.inf

    mu_map = float(chosen) if chosen is not None else max(mus, key=index_at)
    t0 = time.perf_counter()
    at = {**params, "friction_coefficient": mu_map}
    res = analyze(at)
    t_map = time.perf_counter() - t0
    modes = res["modes"]
    record: dict[str, Any] = {
        "format": FORMAT,
        "label": str(label),
        "parameters": res["parameters"],
        "friction_coefficient": mu_map,
        "summary": {"instability_index": res["instability_index"],
                    "unstable_count": res["unstable_count"],
                    "dominant_frequency_hz": res["dominant_frequency_hz"],
                    "n_modes": len(modes),
                    **{k: res[k] for k in ("max_real_root", "steady_sliding_stable",
                                           "converged") if k in res}},
        "modes": modes,
        "loci": {"friction_coefficients": mus,
                 "first_unstable_friction_coefficient":
                     loci["first_unstable_friction_coefficient"],
                 "records": rows},
    }
    t0 = time.perf_counter()
    if n_shapes and modes and res["parameters"].get("effects"):
        record["shapes_absent"] = ("mode shapes are computed on the base model; not with the "
                                   f"effects {res['parameters']['effects']}")
    elif n_shapes and modes:
        least = sorted(modes, key=lambda m: m["real_part"], reverse=True)[:n_shapes]
        design, op, fidelity, _ = split_parameters(at)
        model = build_wiper(design, op, fidelity)
        roots = [complex(m["real_part"], 2 * math.pi * m["frequency_hz"]) for m in least]
        record["shapes"] = mode_shapes(model, roots, least)
    record["timings_s"] = {"loci_s": round(t_loci, 3), "map_s": round(t_map, 3),
                           "shapes_s": round(time.perf_counter() - t0, 3)}
    return record


def _complex(a: np.ndarray) -> dict[str, list[float]]:
    return {"re": [float(x) for x in np.real(a)], "im": [float(x) for x in np.imag(a)]}


def mode_shapes(model: Any, roots: Sequence[complex],
                modes: Sequence[Mapping[str, Any]] | None = None) -> dict[str, Any]:
    """Shapes of the modes at ``roots`` (complex, 1/s) of an assembled wiper model.

    Each shape comes from the full unsymmetric solve near its root (the projected solve the
    analysis uses replaces unstable roots by full roots, whose shapes it does not keep); the
    root the shape belongs to is recorded, with its relative distance to the requested one.
    ``modes``: the mode records to copy next to each shape (frequency, real part...).
    """
    from fem.cea import complex_modes_full
    from fem.section_mesh import STEEL

    A = model.assembly
    blade = model.blade
    smesh = blade.smesh
    r = blade.basis.r
    vertex_dofs = blade.ops.basis.nodal_dofs.T.ravel()  # (n_vertices * 3,): x, y, z per vertex
    phi = blade.basis.Phi[vertex_dofs]  # (n_vertices * 3, r)
    xs_all = blade.line.basis.doflocs[0]
    order = np.argsort(xs_all)
    xs = xs_all[order]
    nv = smesh.mesh.p.shape[1]
    tip = list(smesh.lip_axis_nodes[2:])  # the two corners of the lip's tip edge
    back = np.unique(smesh.vertebra_nodes)
    out_modes = []
    for k, lam in enumerate(roots):
        lam = complex(lam)
        full = complex_modes_full(A.M, A.C, A.K, near_hz=lam.imag / (2 * math.pi),
                                  n=_FULL_ROOTS, shift_real_part=lam.real, return_shapes=True)
        if not len(full):
            continue
        j = int(np.argmin(np.abs(full.eigenvalues - lam)))
        v = full.shapes[:, j]
        energy = {}
        for part, sl in A.slices.items():
            vs = v[sl]
            energy[part] = float(np.real(np.conj(vs) @ (A.M[sl, sl] @ vs)))
        total = sum(energy.values()) or 1.0
        q = v[A.slices["blade"]].reshape(-1, r)[order]  # (n_stations, r)
        u = (q @ phi.T).reshape(len(xs), nv, 3)  # (station, vertex, x/y/z)
        scale = float(np.abs(u).max()) or 1.0
        # rotate so that the real part is the instant of largest motion, then scale to 1
        u = u * np.exp(-0.5j * np.angle(np.sum(u * u))) / scale
        station = int(np.argmax(np.abs(u[:, :, 1:]).max(axis=(1, 2))))
        lip = u[:, tip, :].mean(axis=1)
        bk = u[:, back, :].mean(axis=1)
        rec = dict(modes[k]) if modes is not None else {}
        rec.update({
            "root": [lam.real, lam.imag],
            "shape_root": [float(full.eigenvalues[j].real), float(full.eigenvalues[j].imag)],
            "root_mismatch": float(abs(full.eigenvalues[j] - lam) / abs(lam)),
            "energy_fraction": {p: e / total for p, e in energy.items()},
            "section": {"station_mm": float(xs[station] * 1e3),
                        "u_x": _complex(u[station, :, 0]), "u_y": _complex(u[station, :, 1]),
                        "u_z": _complex(u[station, :, 2])},
            "along": {"x_mm": [float(x * 1e3) for x in xs],
                      "lip_tip": {"u_y": _complex(lip[:, 1]), "u_z": _complex(lip[:, 2])},
                      "back": {"u_y": _complex(bk[:, 1]), "u_z": _complex(bk[:, 2])}},
        })
        out_modes.append(rec)
    p = smesh.mesh.p
    return {
        "section_mesh": {
            "y_mm": [float(y * 1e3) for y in p[0]],
            "z_mm": [float(z * 1e3) for z in p[1]],
            "quads": smesh.mesh.t.T.astype(int).tolist(),
            "steel": [bool(m == STEEL) for m in smesh.material],
            "lip_tip_nodes": [int(i) for i in tip],
        },
        "modes": out_modes,
    }


def write_cea_file(record: Mapping[str, Any], path: str | os.PathLike) -> Path:
    """Write a :func:`cea_record` atomically as JSON (refuses a record of another format)."""
    if record.get("format") != FORMAT:
        raise InvalidParameter(
            f"record.format: expected {FORMAT!r}, got {record.get('format')!r}")
    return atomic_write_json(path, record)
