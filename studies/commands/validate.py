"""``chatter validate``: our component modes beside the reference's modal tests and FE."""

from __future__ import annotations

import argparse

from studies.commands._fem_args import add_design_arguments, design_parameters, print_json

NAME = "validate"
HELP = "validation table: component modes against the measured modal tests"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_design_arguments(parser)


def run(args: argparse.Namespace) -> int:
    from fem.pipeline import modal_analysis, resolve_design
    from fem.validation import validation_table

    p = design_parameters(args)
    res = modal_analysis(resolve_design(p), p["fidelity"])
    rows = validation_table(res)
    out = {"fidelity": p["fidelity"], "parameters": res["parameters"], "rows": rows,
           "rubber_blade_consecutive_hz": res["components"]["rubber_blade"][:3]}
    if args.json:
        print_json(out)
        return 0
    print(f"{'component':14s} {'mode':>4s} {'measured':>9s} {'ref FE':>8s} {'ours':>8s} "
          f"{'ours %':>7s} {'ref %':>7s}")
    for r in rows:
        ours = "-" if r["ours_hz"] is None else f"{r['ours_hz']:8.1f}"
        err = "-" if r["our_error_pct"] is None else f"{r['our_error_pct']:+7.1f}"
        ref_err = r["reference_fe_error_pct"]
        print(f"{r['component']:14s} {r['mode']:4d} {r['measured_hz']:9.1f} "
              f"{r['reference_fe_hz']:8.1f} {ours:>8s} {err:>7s} {ref_err:+7.1f}")
    return 0
