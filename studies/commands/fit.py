"""``chatter fit``: fit and validate a GP surrogate of one output of a study.

Writes ``DIR/surrogates/<target>.model.json`` (the model as data, the space, a hash of the
training data and the versions) and ``<target>.validation.json``; prints the headline
figures, or the whole validation with ``--json``. Exit status: 0 when the validation gates
pass, 1 when they do not (the model is still written, the reasons are printed), 2 for bad
input.
"""

from __future__ import annotations

import argparse
import json

NAME = "fit"
HELP = "fit a Gaussian-process surrogate to a study output and validate it"

_HEADLINE = (
    "n_train", "q2_holdout", "q2_cv", "q2_loo", "coverage_95", "coverage_95_holdout",
    "classification_accuracy",
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("study", metavar="DIR", help="study directory (from chatter sweep)")
    parser.add_argument("--target", default="instability_index",
                        help="output column to fit (default instability_index)")
    parser.add_argument("--threshold", type=float, default=None,
                        help="stable/unstable threshold of the target (default 0 for the index)")
    parser.add_argument("--transform", choices=("none", "signed_log", "asinh"), default="none",
                        help="monotone target transform (default none)")
    parser.add_argument("--restarts", type=int, default=5,
                        help="optimiser restarts (default 5)")
    parser.add_argument("--seed", type=int, default=0, help="seed (default 0)")
    parser.add_argument("--n-max", type=int, default=2000,
                        help="most points fitted; a space-filling subset beyond (default 2000)")
    parser.add_argument("--n-hyper", type=int, default=500,
                        help="most points the hyperparameters are optimised on; frozen and "
                        "conditioned on all points beyond (default 500)")
    parser.add_argument("--include-untrusted", action="store_true",
                        help="also fit rows the evaluator marks untrusted (FE: converged "
                        "false, the preload stopped short of the full arm force; "
                        "steady_sliding_stable false, the sliding state diverges); left out "
                        "and counted by default")
    parser.add_argument("--families", choices=("off", "on"), default="off",
                        help="on: one GP per root family and their maximum, for a band-maximum "
                        "target (chatter_index; docs/surrogate.md); default off")
    parser.add_argument("--kernel", choices=("auto", "matern32", "matern52", "rbf"),
                        default="auto", help="stationary kernel family (auto: chosen by "
                        "evidence; docs/surrogate.md)")
    parser.add_argument("--json", action="store_true", help="print the validation as JSON")


def run(args: argparse.Namespace) -> int:
    from chatter import InvalidParameter
    from surrogate.study import fit_study, model_path, validation_path

    if args.restarts < 0:
        raise InvalidParameter(f"--restarts: expected an integer >= 0, got {args.restarts}")
    surrogate, report = fit_study(
        args.study, args.target, threshold=args.threshold, transform=args.transform,
        n_restarts=args.restarts, seed=args.seed, n_max=args.n_max,
        n_hyper=args.n_hyper, **({"trust_column": None} if args.include_untrusted else {}),
        families=args.families == "on",
        kernel_family=args.kernel,
    )
    out = report.to_dict()
    if args.json:
        print(json.dumps(out, default=str))
    else:
        print(f"{model_path(args.study, args.target)} (validation: "
              f"{validation_path(args.study, args.target)})")
        ctx = out["context"]
        print(f"  points: {ctx['n_rows']} rows, {ctx['n_failed']} failed, "
              f"{ctx.get('n_untrusted', 0)} untrusted, {ctx['n_duplicates']} duplicates, "
              f"{ctx['n_train']} fitted")
        for key in _HEADLINE:
            if out.get(key) is not None:
                print(f"  {key}: {out[key]:.4g}" if isinstance(out[key], float)
                      else f"  {key}: {out[key]}")
        print("  verdict: " + ("PASS" if out["passed"] else "FAIL: " + "; ".join(out["reasons"])))
        for note in out["notes"]:
            print(f"  note: {note}")
    return 0 if out["passed"] else 1
