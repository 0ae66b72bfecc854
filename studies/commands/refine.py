"""``chatter refine``: add FE runs where the sign of the instability index is uncertain.

AK-MCS refinement (surrogate.adaptive): batches of ``--batch`` points with the least
``U = |mean|/std`` are evaluated in parallel by the sweep runner and appended to the study,
until every candidate's sign is sure (min U >= ``--u-stop``) or ``--budget`` runs are spent.
The surrogate is then re-fitted and validated like ``chatter fit``.
"""

from __future__ import annotations

import argparse
import json

from studies.commands._backend_args import add_backend_arguments, backend_options, timeout_option

NAME = "refine"
HELP = "adaptively add study points near the stability boundary (AK-MCS)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("study", metavar="DIR", help="study directory (from chatter sweep)")
    parser.add_argument("--budget", type=int, required=True, help="most new evaluations")
    parser.add_argument("--batch", type=int, default=4, help="points per parallel batch")
    parser.add_argument("--target", default="instability_index",
                        help="signed output whose sign is refined (default instability_index)")
    parser.add_argument("--threshold", type=float, default=0.0, help="boundary level (default 0)")
    parser.add_argument("--u-stop", type=float, default=2.0,
                        help="stop when min U reaches this (default 2)")
    parser.add_argument("--candidates", type=int, default=10_000,
                        help="candidate points searched (default 10000)")
    parser.add_argument("--evaluator", default=None, metavar="fem|MODULE:FUNCTION",
                        help="evaluator (default: the space file's, else fem)")
    parser.add_argument("--seed", type=int, default=0, help="seed (default 0)")
    parser.add_argument("--json", action="store_true", help="print the summary as JSON")
    add_backend_arguments(parser)


def run(args: argparse.Namespace) -> int:
    import doe
    from surrogate.study import fit_study, refine_study

    where = backend_options(args)
    study = doe.open_study(args.study)
    spec = args.evaluator or study.space.evaluator or "fem"
    result = refine_study(
        args.study, budget=args.budget, batch_size=args.batch, evaluate=spec,
        target=args.target, threshold=args.threshold, u_stop=args.u_stop,
        n_candidates=args.candidates, seed=args.seed, **where,
        timeout_s=timeout_option(args, spec, study.space),
    )
    _, report = fit_study(args.study, args.target, threshold=args.threshold, seed=args.seed)
    summary = {
        "study": args.study,
        "n_initial": result.n_initial,
        "n_added": result.n_added,
        "n_failed": result.n_failed,
        "stopped": result.stopped,
        "min_u": result.history[-1]["min_u"],
        "frac_uncertain": result.history[-1]["frac_uncertain"],
        "history": result.history,
        "validation": {k: report.to_dict()[k] for k in
                       ("n_train", "q2_holdout", "q2_cv", "coverage_95",
                        "classification_accuracy", "passed")},
    }
    if args.json:
        print(json.dumps(summary, default=str))
    else:
        print(f"{args.study}: added {result.n_added} points ({result.n_failed} failed), "
              f"stopped by {result.stopped}, min U {summary['min_u']:.3g}, "
              f"{100 * summary['frac_uncertain']:.1f}% of candidates uncertain")
        v = summary["validation"]
        print(f"  refit: n_train {v['n_train']}, q2_cv {v['q2_cv']:.4g}, coverage_95 "
              f"{v['coverage_95']:.3g}, classification {v['classification_accuracy']}")
    return 0
