"""``chatter propose DIR``: blade designs quiet over the operating range, verified by the model.

Parses flags and calls :func:`studies.proposals.propose_study`; reports go to
``DIR/reports/proposals.*``, the optuna storage to ``DIR/proposals/optuna.journal`` unless
``--storage`` names another. Exit status 0 (also when nothing could be verified quiet: the
report says so), 2 with one line for bad input (trials <= 0, an unreachable storage, a
surrogate that failed its gate without ``--force``).
"""

from __future__ import annotations

import argparse
import json
import logging

from studies.commands._backend_args import (
    add_backend_arguments,
    backend_options,
    study_timeout_option,
)

NAME = "propose"
HELP = "optuna search for quiet blade designs on the surrogate, each verified by the model"


def _constraint(text: str) -> tuple[str, float | None, float | None]:
    """``OUTPUT=LOW:HIGH`` (either side may be empty) -> (output, low, high)."""
    from chatter import InvalidParameter

    try:
        name, rng = text.split("=", 1)
        low, high = rng.split(":", 1)
        out = (name.strip(), float(low) if low.strip() else None,
               float(high) if high.strip() else None)
    except ValueError:
        raise InvalidParameter(
            f"--keep: expected OUTPUT=LOW:HIGH (e.g. contact_force_n=5:20), got {text!r}"
        ) from None
    if not out[0] or (out[1] is None and out[2] is None):
        raise InvalidParameter(f"--keep: give an output and at least one bound, got {text!r}")
    return out


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("dir", metavar="DIR", help="study directory")
    parser.add_argument("--trials", type=int, default=100,
                        help="total completed optuna trials wanted (resumes a stored study)")
    parser.add_argument("--top", type=int, default=5, help="diverse candidates to verify")
    parser.add_argument("--storage", default=None, metavar="URL|PATH",
                        help="optuna storage: an RDB URL or a journal file (default "
                        "DIR/proposals/optuna.journal)")
    parser.add_argument("--study-name", default="proposals", help="optuna study name")
    parser.add_argument("--seed", type=int, default=0, help="seed (default 0)")
    parser.add_argument("--target", default="instability_index", help="output to keep < 0")
    parser.add_argument("--design", default=None, metavar="NAME,NAME",
                        help="design parameters (default: the blade geometry in the space)")
    parser.add_argument("--levels", type=int, default=3,
                        help="grid levels per operating range, ends included (default 3)")
    parser.add_argument("--kappa", type=float, default=2.0,
                        help="objective = worst case of mean + kappa * std (default 2)")
    parser.add_argument("--quantile", type=float, default=None,
                        help="use this quantile over the operating points instead of the max")
    parser.add_argument("--keep", action="append", default=[], metavar="OUTPUT=LOW:HIGH",
                        help="output constraint, e.g. contact_force_n=5:20 (repeatable)")
    parser.add_argument("--force", action="store_true",
                        help="use the surrogate even if it failed its validation gate")
    parser.add_argument("--min-trust", type=float, default=0.5, metavar="P",
                        help="keep the search where the predicted probability of a trusted "
                             "FE result is at least P at every operating point (0: off; "
                             "default 0.5, the classifier's decision boundary)")
    parser.add_argument("--evaluator", default=None, metavar="fem|MODULE:FUNCTION",
                        help="verification evaluator (default: the study's, else fem)")
    parser.add_argument("--json", action="store_true", help="print the report as JSON")
    add_backend_arguments(parser)  # of the verification sweep


def run(args: argparse.Namespace) -> int:
    from chatter import InvalidParameter
    from studies.proposals import propose_study

    if args.trials < 1:
        raise InvalidParameter(f"--trials: expected an integer >= 1, got {args.trials}")
    if args.top < 1:
        raise InvalidParameter(f"--top: expected an integer >= 1, got {args.top}")
    where = backend_options(args)
    if args.levels < 2:
        raise InvalidParameter(f"--levels: expected an integer >= 2, got {args.levels}")
    constraints = [_constraint(t) for t in args.keep]
    design = None if args.design is None else [n.strip() for n in args.design.split(",") if n]
    if args.verbose == 0:
        logging.getLogger("optuna").setLevel(logging.WARNING)
        import optuna

        optuna.logging.set_verbosity(optuna.logging.WARNING)
    report = propose_study(
        args.dir, n_trials=args.trials, top_k=args.top, storage=args.storage,
        study_name=args.study_name, seed=args.seed, target=args.target, design_names=design,
        levels=args.levels, kappa=args.kappa, quantile=args.quantile, constraints=constraints,
        force=args.force, evaluator=args.evaluator, **where, min_trust=args.min_trust,
        timeout_s=study_timeout_option(args, args.dir),
    )
    if args.json:
        print(json.dumps(report.to_dict(), default=str))
        return 0
    print(report.comparison.get("summary", ""))
    for e in report.candidates + report.presets:
        pred = "n/a" if e["predicted"] is None else f"{e['predicted']:.3g}"
        ver = "n/a" if e["verified"] is None else f"{e['verified']:.3g}"
        tag = "QUIET" if e["verified_quiet"] else ("contradicted" if e["contradicted"] else "loud")
        params = ", ".join(f"{k}={v:.3g}" if isinstance(v, float) else f"{k}={v}"
                           for k, v in e["parameters"].items())
        print(f"  {e['label']}: predicted {pred}, verified {ver} [{tag}]  {params}")
    return 0
