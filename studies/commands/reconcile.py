"""``chatter reconcile``: where the model and the measurements disagree, and which effect fits.

Parses arguments, reads the measurements, resolves the model by name and calls
:func:`studies.reconcile.reconcile`; the report is written atomically. No science here.
"""

from __future__ import annotations

import argparse
import sys

NAME = "reconcile"
HELP = ("compare a model with measured chatter data, test candidate effects, name the one "
        "the data support and show the gap before and after")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("measured", metavar="MEASURED",
                        help="measurements CSV (the schema of docs/reconcile.md, or the "
                        "reference chatter_measurements layout), or a reference directory")
    parser.add_argument("--effects", default="all",
                        help="candidate effects: 'all' or NAME,NAME,... (default all)")
    parser.add_argument("--model", default="fem:evaluate",
                        help="'toy' (analytic toy wiper) or module:function evaluator "
                        "(default fem:evaluate)")
    parser.add_argument("--json", action="store_true", help="print the JSON report on stdout")
    parser.add_argument("--out", metavar="DIR", default=None,
                        help="write reconcile.json/.md/.html into DIR")
    parser.add_argument("--seed", type=int, default=0, help="seed of starts and bootstrap")
    parser.add_argument("--n-bootstrap", type=int, default=0,
                        help="parametric-bootstrap replicates for the leading candidate")
    parser.add_argument("--alpha", type=float, default=0.01,
                        help="family-wise level of the candidate tests (default 0.01)")


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from studies.reconcile import (
        ReconcileOptions,
        convert_reference,
        read_measurements,
        reconcile,
        render_markdown,
        resolve_model,
        to_json,
        write_report,
    )

    path = Path(args.measured)
    data = convert_reference(path) if path.is_dir() else read_measurements(path)
    model = resolve_model(args.model)
    effects = None if args.effects.strip() == "all" else [
        e.strip() for e in args.effects.split(",") if e.strip()]
    options = ReconcileOptions(alpha=args.alpha, seed=args.seed, n_bootstrap=args.n_bootstrap)
    result = reconcile(data, model, effects=effects, options=options)
    if args.out:
        write_report(result, args.out)
    if args.json:
        sys.stdout.write(to_json(result))
    else:
        sys.stdout.write(render_markdown(result))
    return 0
