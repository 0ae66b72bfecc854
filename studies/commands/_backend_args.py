"""Shared flags of the commands that evaluate points (``sweep``, ``refine``, ``propose``,
``sensitivity --method morris``, ``reconcile``): where the points run and how long one may
take.

``--scheduler ADDRESS|FILE`` reaches a running dask scheduler (an address ``tcp://host:8786``
or the scheduler file of ``dask scheduler --scheduler-file``/dask-jobqueue) and implies
``--backend dask``. ``--timeout-s`` is the per-point time limit; by default it is set at the
scale of the evaluator: for the FE model by fidelity (:data:`FEM_TIME_LIMIT_S`, far above
one point's time, so only a hung point reaches it), :data:`OTHER_TIME_LIMIT_S` for any other
evaluator; ``none`` switches it off.
"""

from __future__ import annotations

import argparse
import math
from typing import Any

from chatter import InvalidParameter

#: Default per-point time limit (s) of the FE model by fidelity. One evaluation takes about
#: 5-15 s at coarse and 22 s at default fidelity (README; 0.8 s at coarse on 18 Dec), fine
#: about twice default: only a hung point reaches these.
FEM_TIME_LIMIT_S = {"coarse": 600.0, "default": 1200.0, "fine": 2400.0}
#: Default per-point time limit (s) of an evaluator other than the FE model.
OTHER_TIME_LIMIT_S = 3600.0
FEM_SPECS = ("fem", "fem:evaluate")


class _Auto:
    """The default of ``--timeout-s`` (not a string: argparse would parse it)."""

    def __repr__(self) -> str:
        return "auto"


AUTO = _Auto()


def _timeout(text: str) -> float | None:
    if text.strip().lower() in ("none", "off"):
        return None
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected a positive number of seconds or 'none', got {text!r}") from None
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(
            f"expected a positive number of seconds or 'none', got {text!r}")
    return value


def add_backend_arguments(parser: argparse.ArgumentParser, *, timeout: bool = True,
                          backend: bool = True) -> None:
    """``--jobs``, ``--backend``, ``--scheduler`` and (``timeout``) ``--timeout-s``."""
    parser.add_argument("--jobs", type=int, default=2,
                        help="parallel workers on this machine (default 2)")
    if backend:
        parser.add_argument("--backend", choices=("loky", "dask", "serial"), default=None,
                            help="loky: local processes (default); dask: a dask.distributed "
                            "cluster (a LocalCluster of --jobs workers unless --scheduler)")
    parser.add_argument("--scheduler", metavar="ADDRESS|FILE", default=None,
                        help="a running dask scheduler: tcp://host:8786 or a scheduler file "
                        "(implies --backend dask)")
    if timeout:
        parser.add_argument("--timeout-s", type=_timeout, default=AUTO, metavar="T|none",
                            help="per-point time limit in seconds (default: by the "
                            "evaluator's scale; FE: coarse 600, default 1200, fine 2400; "
                            "others 3600); 'none' for no limit")


def backend_options(args: argparse.Namespace) -> dict[str, Any]:
    """``jobs``, ``backend`` and ``scheduler`` for the library call, checked."""
    if args.jobs < 1:
        raise InvalidParameter(f"--jobs: expected a positive integer, got {args.jobs}")
    backend = getattr(args, "backend", None)
    if args.scheduler is not None:
        if backend not in (None, "dask"):
            raise InvalidParameter(f"--scheduler: only used with --backend dask, got {backend}")
        backend = "dask"
    return {"jobs": args.jobs, "backend": backend or "loky", "scheduler": args.scheduler}


def default_timeout_s(spec: str | None, space: Any = None) -> float:
    """The per-point time limit at the evaluator's scale (see the module docstring)."""
    if spec not in FEM_SPECS:
        return OTHER_TIME_LIMIT_S
    fidelity: Any = "default"
    if space is not None and "fidelity" in space:
        p = space["fidelity"]
        fidelity = p.value if p.is_fixed else max(
            p.choices, key=lambda f: FEM_TIME_LIMIT_S.get(f, 0.0))
    return FEM_TIME_LIMIT_S.get(fidelity, max(FEM_TIME_LIMIT_S.values()))


def timeout_option(args: argparse.Namespace, spec: str | None, space: Any = None
                   ) -> float | None:
    """``--timeout-s`` as given, or the default at the evaluator's scale."""
    value = getattr(args, "timeout_s", AUTO)
    return default_timeout_s(spec, space) if value is AUTO else value


def study_timeout_option(args: argparse.Namespace, study_dir: str) -> float | None:
    """``--timeout-s`` for a command evaluating on a study's behalf (refine, propose,
    sensitivity): the flag, else the default at the scale of the evaluator (``--evaluator``,
    else the study's: manifest, then space file, else fem) and the study's space."""
    import doe

    value = getattr(args, "timeout_s", AUTO)
    if value is not AUTO:
        return value
    study = doe.open_study(study_dir)
    spec = (getattr(args, "evaluator", None) or study.manifest.get("evaluator")
            or study.space.evaluator or "fem")
    return default_timeout_s(spec, study.space)
