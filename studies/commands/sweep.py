"""``chatter sweep``: sample a parameter space and evaluate it into a resumable study folder.

Parses flags, loads the space, resolves the evaluator (``fem`` = the FE pipeline, resolved
lazily here because choosing the physics belongs to the wiring layer), builds the design and
hands everything to :func:`doe.run_sweep`. Exit status: 0 when the sweep completed (failed
points are recorded, not fatal), 1 when every point failed, 2 for bad input.
"""

from __future__ import annotations

import argparse
import importlib
import json
import time
from typing import Any

from chatter import InvalidParameter, StudyError
from studies.commands._backend_args import (
    FEM_SPECS,
    add_backend_arguments,
    backend_options,
    timeout_option,
)

NAME = "sweep"
HELP = "sample a parameter space and evaluate every point into a resumable study directory"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("space", metavar="SPACE.toml", help="parameter space file")
    parser.add_argument(
        "--n", type=int, default=None,
        help="number of points (lhs, sobol: a power of two); levels per continuous parameter "
        "for grid",
    )
    parser.add_argument("--out", required=True, metavar="DIR", help="study directory")
    parser.add_argument("--design", choices=("lhs", "sobol", "grid"), default=None,
                        help="sampling design (default lhs)")
    parser.add_argument("--optimization", choices=("random-cd", "lloyd", "none"),
                        default=None, help="Latin hypercube optimisation (default random-cd)")
    parser.add_argument("--seed", type=int, default=None, help="design seed (default 0)")
    parser.add_argument("--fidelity", default=None,
                        help="fix the 'fidelity' parameter passed to the evaluator")
    parser.add_argument("--evaluator", default=None, metavar="fem|MODULE:FUNCTION",
                        help="evaluator (default: the space file's, else fem:evaluate, the FE "
                        "pipeline)")
    parser.add_argument("--resume", action="store_true",
                        help="continue the study in --out: evaluate only missing or failed points")
    parser.add_argument("--retries", type=int, default=0, metavar="R",
                        help="extra attempts for a failing point (default 0)")
    parser.add_argument("--chunk-size", type=int, default=None,
                        help="points per results file (default: about one file per second)")
    parser.add_argument("--no-progress", action="store_true", help="no progress display")
    parser.add_argument("--json", action="store_true", help="print the summary as JSON")
    add_backend_arguments(parser)


FEM_EVALUATOR = "fem:evaluate"
#: What every FE point must return (a point without it is a failed row, with the reason).
FEM_OUTPUTS = ("instability_index",)


def resolve_evaluator(spec: str):
    """``"fem"`` or ``"fem:evaluate"`` -> the FE pipeline (imported lazily, only when asked);
    any other ``MODULE:FUNCTION`` -> that callable. Mapping-style callables such as
    ``fem.evaluate(parameters)`` are adapted by :func:`doe.run_sweep`."""
    import doe

    if spec == "fem":
        spec = FEM_EVALUATOR
    if spec == FEM_EVALUATOR:
        try:
            importlib.import_module("fem")
        except ImportError as exc:
            raise StudyError(f"evaluator 'fem': cannot import the FE pipeline ({exc})") from None
    return doe.import_callable(spec)


def _check_args(args: argparse.Namespace) -> None:
    from doe.designs import MAX_POINTS

    if args.n is not None and args.n < 1:
        raise InvalidParameter(f"--n: expected a positive integer, got {args.n}")
    if args.n is not None and args.n > MAX_POINTS:
        raise InvalidParameter(f"--n: expected at most {MAX_POINTS} points, got {args.n}")
    if args.retries < 0:
        raise InvalidParameter(f"--retries: expected an integer >= 0, got {args.retries}")
    if args.chunk_size is not None and args.chunk_size < 1:
        raise InvalidParameter(f"--chunk-size: expected a positive integer, got {args.chunk_size}")


def _stored_design_args(out: str) -> dict[str, Any]:
    """Design settings recorded by an existing study (for ``--resume`` without flags)."""
    import doe

    try:
        quality = (doe.open_study(out).manifest.get("design") or {}).get("quality") or {}
    except StudyError:
        return {}
    method = quality.get("design")
    stored = {"design": method, "seed": quality.get("seed"),
              "optimization": quality.get("optimization")}
    stored["n"] = quality.get("levels") if method == "grid" else quality.get("n")
    return {k: v for k, v in stored.items() if v is not None}


def _design(args: argparse.Namespace, space, stored: dict[str, Any]):
    import doe

    method = args.design or stored.get("design", "lhs")
    n = args.n if args.n is not None else stored.get("n")
    seed = args.seed if args.seed is not None else stored.get("seed", 0)
    if n is None:
        raise InvalidParameter("--n: required (number of points, or levels for --design grid)")
    if method == "lhs":
        opt = args.optimization or stored.get("optimization", "random-cd")
        return doe.design_lhs(space, n, seed=seed, optimization=None if opt == "none" else opt)
    if args.optimization is not None:
        raise InvalidParameter("--optimization: only used with --design lhs")
    if method == "sobol":
        return doe.design_sobol(space, n, seed=seed)
    return doe.design_grid(space, n)


def _interrupt_on_sigterm() -> None:
    """SIGTERM (a shutdown, a batch scheduler) stops the sweep like Ctrl-C: the finished
    points are flushed and the run is marked interrupted instead of vanishing mid-chunk."""
    import signal
    import threading

    if threading.current_thread() is threading.main_thread():

        def _raise(signum, frame):
            raise KeyboardInterrupt

        signal.signal(signal.SIGTERM, _raise)


def run(args: argparse.Namespace) -> int:
    import doe

    _check_args(args)
    where = backend_options(args)
    space = doe.load_space(args.space)
    if args.fidelity is not None:
        space = space.with_fixed("fidelity", args.fidelity)
    spec = args.evaluator or space.evaluator or FEM_EVALUATOR
    evaluate = resolve_evaluator(spec)
    stored = _stored_design_args(args.out) if args.resume else {}
    design = _design(args, space, stored)
    t0 = time.monotonic()
    _interrupt_on_sigterm()
    study = doe.run_sweep(
        space, design, evaluate, args.out, **where,
        timeout_s=timeout_option(args, spec, space), retries=args.retries,
        chunk_size=args.chunk_size, seed=design.attrs.get("quality", {}).get("seed"),
        resume=args.resume, progress=not args.no_progress and not args.json, evaluator=spec,
        outputs=FEM_OUTPUTS if spec in FEM_SPECS else None,
    )
    status = study.status()
    summary = {
        "path": str(study.path),
        "evaluator": spec,
        "n_points": status["total"],
        "done": status["done"],
        "failed": status["failed"],
        "pending": status["pending"],
        "wall_s": round(time.monotonic() - t0, 3),
        "design_quality": design.attrs.get("quality"),
    }
    if args.json:
        print(json.dumps(summary, default=str))
    else:
        print(
            f"{summary['path']}: {summary['done']} ok, {summary['failed']} failed, "
            f"{summary['pending']} pending of {summary['n_points']} points "
            f"in {summary['wall_s']:.1f} s"
        )
        if status["failed"]:
            print(f"  failures: see the 'error' column and {study.path / 'logs/failures.log'}")
    return 1 if status["failed"] and not status["done"] else 0
