"""Shared flags of the FE commands (``modes``, ``analyze``, ``validate``).

Values are parsed as text and validated by ``fem`` itself, so the one-line error names the
field and its accepted range (argparse's own float parser would name neither range nor unit).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from typing import Any

from chatter import InvalidParameter
from fem.parameters import DESIGN_RANGES_MM, FIDELITIES, PRESETS


def number(name: str):
    def parse(text: str) -> float:
        try:
            x = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name}: expected a number, got {text!r}") from None
        if not math.isfinite(x):
            raise argparse.ArgumentTypeError(f"{name}: expected a finite number, got {text!r}")
        return x

    return parse


def add_design_arguments(parser: argparse.ArgumentParser) -> None:
    g = parser.add_argument_group("blade design (a preset, or the geometry; flags override)")
    g.add_argument("--design", default=None,
                   help=f"preset name: {', '.join(PRESETS)} (default baseline)")
    for name, (lo, hi) in DESIGN_RANGES_MM.items():
        g.add_argument(f"--{name.replace('_', '-')}", dest=name, type=number(name), default=None,
                       metavar="MM", help=f"{lo:g} to {hi:g} mm")
    parser.add_argument("--fidelity", default="default",
                        help=f"mesh fidelity: {', '.join(FIDELITIES)} (default: default)")
    parser.add_argument("--json", action="store_true", help="print one JSON object")


def design_parameters(args: argparse.Namespace) -> dict[str, Any]:
    out: dict[str, Any] = {"design": args.design, "fidelity": args.fidelity}
    for name in DESIGN_RANGES_MM:
        out[name] = getattr(args, name)
    if out["design"] is not None and out["design"] not in PRESETS:
        raise InvalidParameter(
            f"design: unknown design {out['design']!r}; accepted: {', '.join(PRESETS)}"
        )
    return out


def print_json(obj: Any) -> None:
    json.dump(obj, sys.stdout, indent=1, allow_nan=False, default=_default)
    sys.stdout.write("\n")


def _default(o: Any):
    import numpy as np

    if isinstance(o, np.integer):
        return int(o)
    if isinstance(o, np.floating):
        return float(o)
    if isinstance(o, np.ndarray):
        return o.tolist()
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")
