"""Toy evaluators for the doe tests: fast, slow, raising, hanging, crashing, flaky.

Importable by name (``tests.doe_evaluators:NAME`` with the repository root on ``sys.path``,
or ``doe_evaluators:NAME`` with ``tests/`` on it), so CLI subprocesses and loky/dask workers
find them. All are deterministic functions of their inputs; the misbehaviour is triggered by
parameter values, so a test chooses exactly which points misbehave.
"""

from __future__ import annotations

import math
import os
import signal
import time
from pathlib import Path


def smooth(*, x: float, y: float, k: int = 1, glass: str = "dry", **_: object) -> dict:
    """A closed form: ``f = sin(3x) + y^2 + k`` (+1 on wet glass)."""
    f = math.sin(3.0 * x) + y**2 + k + (1.0 if glass == "wet" else 0.0)
    return {"f": f, "label": f"k{k}-{glass}", "pid": os.getpid()}


def slow(*, x: float, y: float, delay_s: float = 0.1, **rest: object) -> dict:
    """``smooth`` after sleeping ``delay_s`` (sleeps, so it costs no CPU on shared cores)."""
    time.sleep(delay_s)
    out = smooth(x=x, y=y, **rest)
    out.pop("pid")
    return out


def misbehaving(*, x: float, y: float, **_: object) -> dict:
    """Raises ValueError for 0.2 <= x < 0.4, hangs (sleeps an hour) for x >= 0.9, else ok."""
    if 0.2 <= x < 0.4:
        raise ValueError(f"toy model diverged at x={x:.3f}")
    if x >= 0.9:
        time.sleep(3600)
    return {"f": x + y}


def crashing(*, x: float, y: float, **_: object) -> dict:
    """Kills its own process (as a segfault or the OOM killer would) for x >= 0.9."""
    if x >= 0.9:
        os.kill(os.getpid(), signal.SIGKILL)
    return {"f": x + y}


def flaky(*, x: float, y: float, marker_dir: str, **_: object) -> dict:
    """Fails the first attempt at each point (a marker file remembers it), then succeeds."""
    marker = Path(marker_dir) / f"{x!r}-{y!r}"
    if not marker.exists():
        marker.touch()
        raise RuntimeError("transient licence-server hiccup")
    return {"f": x + y}


def bad_return(*, x: float, y: float, **_: object):
    """Returns a list instead of a mapping for x < 0.5."""
    return [x, y] if x < 0.5 else {"f": x}


def by_mapping(parameters):
    """The ``fem.evaluate(parameters: Mapping)`` calling style."""
    return {"f": parameters["x"] + parameters["y"], "n_inputs": len(parameters)}


by_mapping.parameter_ranges = {"x": (0.0, 1.0), "y": (-1.0, 1.0), "k": (0, 5)}


#: A small space for the toy evaluators: two continuous inputs, an integer and a categorical.
TOY_SPACE = {
    "study": {"name": "toy", "evaluator": "doe_evaluators:smooth"},
    "parameters": {
        "x": {"unit": "1", "bounds": [0.0, 1.0]},
        "y": {"unit": "1", "bounds": [-1.0, 1.0]},
        "k": {"kind": "integer", "bounds": [0, 3]},
        "glass": {"choices": ["dry", "wet"]},
    },
}


def blas_threads(*, x: float, y: float, **_: object) -> dict:
    """How many BLAS/OpenMP threads this worker may use (threadpoolctl), and its pid."""
    from threadpoolctl import threadpool_info

    pools = threadpool_info()
    return {"max_threads": max((p["num_threads"] for p in pools), default=1),
            "n_pools": len(pools), "pid": os.getpid()}


def logged(*, x: float, y: float, log_dir: str, delay_s: float = 0.0, **_: object) -> dict:
    """Appends ``x pid`` to ``log_dir/starts.log`` when a call starts (so a test sees which
    process ran which point, and which points were started twice), sleeps, returns x + y."""
    with open(Path(log_dir) / "starts.log", "a") as fh:
        fh.write(f"{x!r} {os.getpid()}\n")
    time.sleep(delay_s)
    return {"f": x + y}


def non_finite(*, x: float, y: float, **_: object) -> dict:
    """NaN for x < 0.3, +inf for 0.3 <= x < 0.6, the declared output missing (None) for
    0.6 <= x < 0.8, else a number. Declares ``outputs = ("f",)``."""
    if x < 0.3:
        return {"f": math.nan}
    if x < 0.6:
        return {"f": math.inf}
    if x < 0.8:
        return {"f": None}
    return {"f": x + y}


non_finite.outputs = ("f",)


def traversal(*, x: float, y: float, **_: object) -> dict:
    """Returns an output whose name is a path out of the study (``../../../x``)."""
    return {"f": x + y, "../../../x": x}


def interrupting(*, x: float, y: float, **_: object) -> dict:
    """Raises KeyboardInterrupt itself (as a library that maps a signal would) for x < 0.5."""
    if x < 0.5:
        raise KeyboardInterrupt("raised by the model")
    return {"f": x + y}


def fe_like_record(parameters) -> dict:
    """A record with the FE keys the reconciliation's emulator reads (two complex modes, a
    closed form in friction and speed) and the process that made it."""
    mu, v = parameters["friction_coefficient"], parameters["speed_rad_s"]
    f = [11.0 + 0.8 * mu, 37.0 + 3.0 * mu**2 - 0.5 * v]
    r = [12.0 * (mu - 0.6) - 0.8 * v, 9.0 * (mu - 0.8)]
    k = 0 if r[0] >= r[1] else 1
    return {"instability_index": r[k], "dominant_frequency_hz": f[k] if r[k] > 0 else None,
            "least_stable_frequency_hz": f[k],
            "unstable_frequencies_hz": [a for a, b in zip(f, r, strict=True) if b > 0],
            "mode_frequencies_hz": f, "mode_real_parts": r, "pid": os.getpid()}
