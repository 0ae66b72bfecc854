"""``chatter modes``: component, windscreen and assembly natural frequencies of one design."""

from __future__ import annotations

import argparse

from studies.commands._fem_args import add_design_arguments, design_parameters, print_json

NAME = "modes"
HELP = "natural frequencies of the blade, levers, windscreen and the assembly on the glass"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_design_arguments(parser)
    parser.add_argument("--vtu", default=None, metavar="FILE.vtu",
                        help="write the assembly's mode shapes (blade and levers) for ParaView")
    parser.add_argument("--n-shapes", type=int, default=10, help="mode shapes to write (10)")


def run(args: argparse.Namespace) -> int:
    from fem.pipeline import modal_analysis, resolve_design

    p = design_parameters(args)
    design = resolve_design(p)
    res = modal_analysis(design, p["fidelity"])
    if args.vtu:
        from fem.mode_shapes import write_mode_shapes

        write_mode_shapes(res["_model"], res["_assembly_modes"], args.vtu, n_modes=args.n_shapes)
    out = {k: v for k, v in res.items() if not k.startswith("_")}
    if args.json:
        print_json(out)
        return 0
    print(f"design {out['parameters']}  fidelity {out['fidelity']}  dofs {out['dofs']}")
    for comp, f in out["components"].items():
        print(f"  {comp:14s} " + "  ".join(f"{x:8.1f}" for x in f) + "  Hz")
    print("  assembly       " + "  ".join(f"{x:.1f}" for x in out["assembly_hz"]) + "  Hz")
    print("  timings: " + ", ".join(f"{k} {v:.2f}" for k, v in out["timings_s"].items()))
    return 0
