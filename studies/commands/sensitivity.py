"""``chatter sensitivity DIR``: which parameters drive the target, with intervals.

Parses flags and calls :func:`studies.sensitivity.sensitivity_study`; reports go to
``DIR/reports/``. Exit status 0, or 2 with one line for bad input (unknown method, N not a
power of two, a surrogate that failed its validation gate without ``--force``).
"""

from __future__ import annotations

import argparse
import json

from studies.commands._backend_args import (
    add_backend_arguments,
    backend_options,
    study_timeout_option,
)

NAME = "sensitivity"
HELP = "sensitivity indices of a study: Sobol' on its surrogate, Morris on the model, delta"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("dir", metavar="DIR", help="study directory")
    parser.add_argument("--method", default="sobol", metavar="sobol|morris|delta|rbd_fast",
                        help="sobol: on the validated surrogate (default); morris: on the "
                        "evaluator through the sweep runner; delta/rbd_fast: on the sweep's points")
    parser.add_argument("--n", type=int, default=None,
                        help="sobol: base sample size N = 2^k (default 8192); morris: number "
                        "of trajectories (default 10)")
    parser.add_argument("--target", default="instability_index", help="output column")
    parser.add_argument("--seed", type=int, default=0, help="seed (default 0)")
    parser.add_argument("--resamples", type=int, default=None,
                        help="bootstrap resamples (default 100; 50 for delta)")
    parser.add_argument("--paths", type=int, default=64,
                        help="sobol: GP posterior sample paths the indices are computed on, "
                        "so the intervals carry the surrogate's error (default 64; 0 = the "
                        "mean predictor only)")
    parser.add_argument("--force", action="store_true",
                        help="analyse the surrogate even if it failed its validation gate")
    parser.add_argument("--evaluator", default=None, metavar="fem|MODULE:FUNCTION",
                        help="morris: evaluator (default: the study's, else fem)")
    parser.add_argument("--json", action="store_true", help="print the report as JSON")
    add_backend_arguments(parser)  # morris: where the evaluator runs


def run(args: argparse.Namespace) -> int:
    from chatter import InvalidParameter
    from studies.sensitivity import METHODS, sensitivity_study

    if args.method not in METHODS:
        raise InvalidParameter(
            f"--method: expected one of {', '.join(METHODS)}, got {args.method!r}"
        )
    if args.n is not None and args.n < 2:
        raise InvalidParameter(f"--n: expected an integer >= 2, got {args.n}")
    where = backend_options(args)
    if args.resamples is not None and args.resamples < 1:
        raise InvalidParameter(f"--resamples: expected a positive integer, got {args.resamples}")
    out = sensitivity_study(
        args.dir, method=args.method, target=args.target, n=args.n, seed=args.seed,
        force=args.force, evaluator=args.evaluator, **where, num_resamples=args.resamples,
        timeout_s=study_timeout_option(args, args.dir) if args.method == "morris" else None,
        n_paths=args.paths,
    )
    if args.json:
        print(json.dumps(out, default=str))
        return 0
    print(f"{args.method} indices of {args.target} ({out['report']['csv']}):")
    for row in out["table"]:
        key = out["rank_by"]
        conf = row.get(f"{key}_conf")
        ci = "" if conf is None else f" +- {conf:.3g}"
        flag = ("" if row.get(f"{key}_distinguishable_from_0", True)
                else "  (not distinguishable from 0)")
        print(f"  {row['rank']}. {row['parameter']}: {key} = {row[key]:.3g}{ci}{flag}")
    for pair in out["agreement"].get("pairs", []):
        verdict = "agree" if pair["top_k_equal"] else "disagree"
        print(f"  {pair['methods'][0]} vs {pair['methods'][1]}: top {pair['top_k']} {verdict}")
    return 0
