"""The 3D check of the extruded-section model (docs/model-card.md, section 6): the tables.

    python benchmarks/run_segment_check.py [--fidelity coarse] [--mus 0,0.6,1.2]
        [--tilts 0,-3] [--roots 20] [--length-mm 50] [--elements 4]
        [--out docs/data/segment_check_coarse.json] [--assembly]

Prints markdown tables: per condition (friction coefficient, holder tilt; ``reference``
setting, baseline) the largest frequency and real-part differences of the extruded-section
models against the 3D solid over the solid's lowest roots, matched by MAC, and the
unstable roots side by side; then the frictionless real modes. ``--assembly`` adds the
full wiper's roots below 500 Hz with the platform's section basis and with the basis plus
the contact candidates' constraint modes (a what-if: ``fem.pipeline.build_blade`` is
swapped for one run, in this process only).
"""

from __future__ import annotations

import argparse
import contextlib
import time

import numpy as np

from chatter.atomic import atomic_write_json
from fem.parameters import preset
from fem.segment_check import CaseResult, compare_case, compare_holds

OTHERS = ("extruded", "reduced", "enriched")


def _fmt(f: np.ndarray, re: np.ndarray) -> str:
    return ", ".join(f"{a:.0f} ({b:+.0f})" for a, b in zip(f, re, strict=True))


def _roots(r: CaseResult, model: str) -> str:
    u = r.unstable(model)
    return _fmt(r.frequency_hz[model][u], r.real_part[model][u]) if u.any() else "none"


def _partner_roots(r: CaseResult, model: str) -> str:
    """The partners of the solid's unstable roots in ``model``."""
    u = r.unstable("solid3d")
    return _fmt(r.frequency_hz[model][u], r.real_part[model][u]) if u.any() else "-"


def case_table(results: list[CaseResult]) -> str:
    head = ("| mu | tilt deg | lean deg | contact pts | solid: lowest Hz | max df/f: extruded "
            "/ reduced / enriched | max dlambda/lambda: extruded / reduced / enriched | "
            "unstable roots Hz (Re 1/s): solid | their partners: reduced | enriched | "
            "unstable count solid / extr / red / enr |")
    lines = [head, "|" + "---|" * 11]
    for r in results:
        df = " / ".join(f"{100 * r.max_frequency_error(m):.2g} %" for m in OTHERS)
        dl = " / ".join(f"{100 * r.max_root_error(m):.2g} %" for m in OTHERS)
        parts = " | ".join(_partner_roots(r, m) for m in OTHERS[1:])
        counts = " / ".join(str(int(r.unstable(m).sum())) for m in ("solid3d", *OTHERS))
        f = r.frequency_hz["solid3d"]
        lines.append(f"| {r.friction_coefficient:g} | {r.holder_tilt_deg:g} | "
                     f"{r.attack_angle_deg:.1f} | {r.n_contact_points} | "
                     f"{f[f > 0].min():.1f} | {df} | {dl} | {_roots(r, 'solid3d')} | "
                     f"{parts} | {counts} |")
    return "\n".join(lines)


def detail_table(r: CaseResult, n: int = 10) -> str:
    lines = ["| # | solid Hz (Re) | extruded Hz (Re) | reduced Hz (Re) | MAC | enriched Hz (Re) "
             "| MAC |", "|---|---|---|---|---|---|---|"]
    for i in range(min(n, len(r.frequency_hz["solid3d"]))):
        cells = [f"{r.frequency_hz[m][i]:.1f} ({r.real_part[m][i]:+.1f})"
                 for m in ("solid3d", "extruded", "reduced")]
        cells.append(f"{r.mac['reduced'][i]:.3f}")
        cells.append(f"{r.frequency_hz['enriched'][i]:.1f} ({r.real_part['enriched'][i]:+.1f})")
        cells.append(f"{r.mac['enriched'][i]:.3f}")
        lines.append(f"| {i + 1} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def real_table(results: list[CaseResult]) -> str:
    lines = ["| tilt deg | solid: modes 1-5 Hz | max df/f extruded | reduced | enriched | "
             "reduced, modes 1-5 | enriched, modes 1-5 |", "|---|---|---|---|---|---|---|"]
    def five(r, m):
        return ", ".join(f"{f:.0f}" for f in r.frequency_hz[m][:5])

    for r in results:
        df = " | ".join(f"{100 * r.max_frequency_error(m):.3g} %" for m in OTHERS)
        lines.append(f"| {r.holder_tilt_deg:g} | {five(r, 'solid3d')} | {df} | "
                     f"{five(r, 'reduced')} | {five(r, 'enriched')} |")
    return "\n".join(lines)


def _record(r: CaseResult) -> dict:
    return {"friction_coefficient": r.friction_coefficient,
            "holder_tilt_deg": r.holder_tilt_deg, "attack_angle_deg": r.attack_angle_deg,
            "n_contact_points": r.n_contact_points, "n_dofs": r.n_dofs,
            "frequency_hz": {m: v.tolist() for m, v in r.frequency_hz.items()},
            "real_part": {m: v.tolist() for m, v in r.real_part.items()},
            "mac": {m: v.tolist() for m, v in r.mac.items()}}


@contextlib.contextmanager
def _enriched_pipeline_basis():
    """The pipeline's section basis with every contact candidate's constraint modes
    (``fem.section_basis.CONTACT_POINT_MODES`` on, for the duration)."""
    import fem.section_basis as section_basis

    original = section_basis.CONTACT_POINT_MODES
    section_basis.CONTACT_POINT_MODES = True
    try:
        yield
    finally:
        section_basis.CONTACT_POINT_MODES = original


def assembly_table(fidelity: str, mus: list[float], tilts: list[float]) -> str:
    from fem.pipeline import analyze

    lines = ["| mu | tilt deg | unstable roots, platform basis Hz (Re) | with the contact "
             "constraint modes | max df/f, roots below 500 Hz in order |", "|---|---|---|---|---|"]
    for mu in mus:
        for tilt in tilts:
            kw = dict(design="baseline", fidelity=fidelity, setting="reference",
                      friction_coefficient=mu, holder_tilt_deg=tilt)
            a = analyze(**kw)
            with _enriched_pipeline_basis():
                b = analyze(**kw)

            def uns(r):
                u = [f"{m['frequency_hz']:.1f} ({m['real_part']:+.1f})"
                     for m in r["modes"] if m["unstable"]]
                return ", ".join(u) or "none"
            fa = np.array([m["frequency_hz"] for m in a["modes"]])
            fb = np.array([m["frequency_hz"] for m in b["modes"]])
            n = min(len(fa), len(fb))
            df = np.max(np.abs(fa[:n] / fb[:n] - 1)) if n else float("nan")
            note = "" if len(fa) == len(fb) else f" ({len(fa)} vs {len(fb)} roots)"
            lines.append(f"| {mu:g} | {tilt:g} | {uns(a)} | {uns(b)} | {100 * df:.2g} %{note} |")
            print(lines[-1], flush=True)
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--fidelity", default="coarse")
    ap.add_argument("--mus", default="0,0.6,1.2")
    ap.add_argument("--tilts", default="0,-3")
    ap.add_argument("--roots", type=int, default=20)
    ap.add_argument("--length-mm", type=float, default=50.0)
    ap.add_argument("--elements", type=int, default=4)
    ap.add_argument("--out", default=None)
    ap.add_argument("--assembly", action="store_true")
    ap.add_argument("--detail", default="0.6,0", help="mu,tilt of the root-by-root table")
    args = ap.parse_args()
    mus = [float(x) for x in args.mus.split(",")]
    tilts = [float(x) for x in args.tilts.split(",")]
    design = preset("baseline")
    kw = dict(length_m=args.length_mm * 1e-3, n_elements=args.elements, n_roots=args.roots)
    t0 = time.perf_counter()
    cases = []
    for mu in mus:
        for tilt in tilts:
            t = time.perf_counter()
            cases.append(compare_case(design, args.fidelity, friction_coefficient=mu,
                                      holder_tilt_deg=tilt, **kw))
            print(f"mu {mu:g} tilt {tilt:g}: {time.perf_counter() - t:.1f} s", flush=True)
    reals = [compare_case(design, args.fidelity, friction_coefficient=0.0,
                          holder_tilt_deg=tilt, real=True, **kw) for tilt in tilts]
    hold = compare_holds(design, args.fidelity, length_m=kw["length_m"],
                         n_elements=args.elements)
    print(f"\n{args.fidelity}: segment {args.length_mm:g} mm, {args.elements} elements, lowest "
          f"{args.roots} roots of the solid; DOFs {cases[0].n_dofs}; "
          f"{time.perf_counter() - t0:.0f} s\n")
    print(case_table(cases), "\n")
    dmu, dtilt = (float(x) for x in args.detail.split(","))
    detail = [r for r in cases if (r.friction_coefficient, r.holder_tilt_deg) == (dmu, dtilt)]
    print(detail_table(detail[0] if detail else cases[0]), "\n")
    print(real_table(reals), "\n")
    print(f"clamp vs rigid hold of the vertebra strips (unreduced, mu 0): {hold:.2g}\n")
    if args.assembly:
        print(assembly_table(args.fidelity, [m for m in mus if m > 0], tilts))
    if args.out:
        atomic_write_json(args.out, {"fidelity": args.fidelity, "length_mm": args.length_mm,
                                     "elements": args.elements,
                                     "cases": [_record(r) for r in cases],
                                     "real": [_record(r) for r in reals],
                                     "hold_difference": hold})


if __name__ == "__main__":
    main()
