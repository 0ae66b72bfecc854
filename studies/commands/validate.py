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
    from fem.validation import hammer_test_set_ups, validation_table

    p = design_parameters(args)
    res = modal_analysis(resolve_design(p), p["fidelity"])
    rows = validation_table(res)
    hammer = hammer_test_set_ups(res)
    out = {"fidelity": p["fidelity"], "parameters": res["parameters"], "rows": rows,
           "rubber_blade_consecutive_hz": res["components"]["rubber_blade"][:3],
           "rubber_blade_hammer_test": hammer}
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
    ok = [h for h in hammer if h["within_10_pct"]]
    print("\nsimulated hammer tests of the free blade whose first three peaks are within 10 % of "
          "the measured rubber-blade modes:")
    for h in ok or [None]:
        if h is None:
            print("  none")
            break
        peaks = ", ".join(f"{f:.1f}" for f in h["peaks_hz"])
        print(f"  {h['direction']}: drive {h['drive']}, response {h['response']}, band from "
              f"{h['band_low_hz']:g} Hz: {peaks} Hz")
    return 0
