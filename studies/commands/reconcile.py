"""``chatter reconcile``: where the model and the measurements disagree, and which effect fits.

Parses arguments, reads the measurements, resolves the model by name and calls
:func:`studies.reconcile.reconcile`; the report is written atomically. No science here.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

NAME = "reconcile"
HELP = ("compare a model with measured chatter data, test candidate effects, name the one "
        "the data support and show the gap before and after")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("measured", metavar="MEASURED",
                        help="measurements CSV (the schema of docs/reconcile.md, or the "
                        "reference chatter_measurements layout), or a reference directory")
    parser.add_argument("--effects", default="all",
                        help="candidate effects: 'all' or NAME,NAME,... (default all)")
    parser.add_argument("--model", default="fem:emulator",
                        help="'fem:emulator' (FE records on per-condition grids, "
                        "interpolated; the default), 'fem:evaluate' (direct FE: far too slow "
                        "here), 'toy' (analytic toy wiper) or module:function evaluator")
    parser.add_argument("--grid-friction", type=int, default=None, metavar="N",
                        help="fem:emulator: initial friction nodes per condition, 3-9 "
                        "(default 4; refined where the decision needs it)")
    parser.add_argument("--grid-strength", type=int, default=None, metavar="N",
                        help="fem:emulator: initial strength nodes per effect incl. 0, 3-7 "
                        "(default 3)")
    parser.add_argument("--tolerance-hz", type=float, default=None, metavar="HZ",
                        help="fem:emulator: refine the grid where a chatter-band mode's "
                        "estimated error exceeds this (default 0.1 Hz)")
    parser.add_argument("--quiet", action="store_true",
                        help="no FE progress on stderr (none with --json either)")
    parser.add_argument("--cache", metavar="DIR", default=None,
                        help="fem:emulator: FE record cache, resumable (default "
                        "DIR/fe-cache with --out, else none)")
    parser.add_argument("--jobs", type=int, default=None,
                        help="fem:emulator: FE worker processes (default 2)")
    parser.add_argument("--scheduler", metavar="ADDRESS|FILE", default=None,
                        help="fem:emulator: run the FE grid on a running dask scheduler "
                        "(tcp://host:8786 or a scheduler file; the cache folder must be "
                        "shared with the workers)")
    parser.add_argument("--json", action="store_true", help="print the JSON report on stdout")
    parser.add_argument("--out", metavar="DIR", default=None,
                        help="write reconcile.json, .md and the dashboard page reconcile.html "
                        "into DIR")
    parser.add_argument("--seed", type=int, default=0, help="seed of starts and bootstrap")
    parser.add_argument("--n-bootstrap", type=int, default=0,
                        help="parametric-bootstrap replicates for the leading candidate")
    parser.add_argument("--alpha", type=float, default=0.01,
                        help="family-wise level of the candidate tests (default 0.01)")


def run(args: argparse.Namespace) -> int:
    from chatter import InvalidParameter

    if args.out is not None and Path(args.out).exists() and not Path(args.out).is_dir():
        raise InvalidParameter(f"--out {args.out}: is a file; expected a folder for the report")
    if args.scheduler is None:
        return _run(args, None)
    if args.model != "fem:emulator":
        raise InvalidParameter(
            f"--scheduler: an option of --model fem:emulator only, got --model {args.model!r}")
    from doe.backends import dask_client, dask_map

    with dask_client(scheduler=args.scheduler) as (client, _):
        return _run(args, dask_map(client))


def _run(args: argparse.Namespace, fe_map) -> int:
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
    emulated = args.model == "fem:emulator"
    cache = args.cache
    if cache is None and emulated and args.out:
        cache = str(Path(args.out) / "fe-cache")
    model = resolve_model(args.model, n_friction=args.grid_friction,
                          n_strength=args.grid_strength, cache_dir=cache, jobs=args.jobs,
                          tolerance_hz=args.tolerance_hz, fe_map=fe_map,
                          progress=emulated and not (args.quiet or args.json))
    effects = None if args.effects.strip() == "all" else [
        e.strip() for e in args.effects.split(",") if e.strip()]
    options = ReconcileOptions(alpha=args.alpha, seed=args.seed, n_bootstrap=args.n_bootstrap)
    result = reconcile(data, model, effects=effects, options=options)
    paths = write_report(result, args.out) if args.out else {}
    if args.json:
        sys.stdout.write(to_json(result))
    else:
        sys.stdout.write(render_markdown(result))
        if paths:
            print(f"\nReport: {paths['html']} (page), {paths['json']}, {paths['markdown']}")
    return 0
