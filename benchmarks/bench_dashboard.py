"""Size and open time of the study page of a 500-point, five-parameter study (issue 8).

The study is synthetic: a made-up stability margin over the five wiper parameters (neck width
and height, shoulder edge, friction, arm force) with a failing corner, run through the real
sweep runner (serial), and the platform's GP surrogate fitted and validated on it, so the page
holds every part whose size grows with the number of points (the pairwise map of every design
point, the timings, the surrogate's leave-one-out plot and its slices with the training
points). The page is ``dashboards.build_study_page``; each run opens it in a fresh headless
Chromium (``dashboards._browser.open_page``) and takes the browser's own time from navigation
start until every plotly figure has drawn, and the CPU its processes used meanwhile (on a
shared machine the first includes waiting for a core, the second does not). Reports the
median of ``--repeats`` runs, and the same for a page holding one tiny figure (the floor:
reading plotly.js, 4.8 MB, alone).
Targets: under 3 s and under 10 MB. Run as a script::

    OPENBLAS_NUM_THREADS=1 python benchmarks/bench_dashboard.py [--repeats 5] [--json]

(also collected by pytest under the ``benchmark`` marker, with one run).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import tempfile
from pathlib import Path

import pytest

import dashboards
import doe
from dashboards._browser import chromium_path, open_page
from doe.space import ParameterSpace

TARGET_OPEN_S = 3.0
TARGET_SIZE_MB = 10.0


def margin(*, neck_width_mm: float, neck_height_mm: float, shoulder_edge_mm: float,
           friction_coefficient: float, arm_force_n: float) -> dict:
    """A made-up stability margin (unstable when friction beats the neck's stiffness),
    failing above friction 1.1 as a stiff preload would."""
    if friction_coefficient > 1.1:
        raise RuntimeError("synthetic solver: Newton did not converge")
    index = (friction_coefficient - 0.5 * neck_width_mm + 0.1 * neck_height_mm
             - 0.5 * shoulder_edge_mm + 0.01 * arm_force_n)
    return {"instability_index": index, "unstable_count": int(index > 0),
            "dominant_frequency_hz": 8.0 + 4.0 * neck_height_mm if index > 0 else None,
            "converged": True}


def build_study(path: Path, n: int = 500, seed: int = 2) -> Path:
    """The synthetic study (sweep + fitted surrogate) in ``path``; returns ``path``."""
    from surrogate.study import fit_study

    space = ParameterSpace.from_dict({"study": {"name": f"synthetic-{n}"}, "parameters": {
        "neck_width_mm": {"bounds": [0.5, 2.0], "unit": "mm"},
        "neck_height_mm": {"bounds": [0.5, 1.5], "unit": "mm"},
        "shoulder_edge_mm": {"bounds": [0.0, 0.4], "unit": "mm"},
        "friction_coefficient": {"bounds": [0.2, 1.2]},
        "arm_force_n": {"bounds": [6.0, 18.0], "unit": "N"}}})
    doe.run_sweep(space, doe.design_lhs(space, n, seed=seed, optimization=None), margin, path,
                  backend="serial", jobs=1, progress=False, evaluator="bench_dashboard:margin")
    fit_study(path, n_restarts=0, seed=seed)
    return path


def measure(n: int = 500, repeats: int = 5, workdir: str | os.PathLike | None = None) -> dict:
    """Page size (MB) and open times (s): the study page and the one-figure floor page."""
    import plotly.graph_objects as go

    with tempfile.TemporaryDirectory(dir=workdir) as tmp:
        tmp = Path(tmp)
        study = build_study(tmp / "study", n=n)
        page = dashboards.build_study_page(study, tmp / "study.html")
        floor = dashboards.Page("floor", "test")
        floor.section("one figure").figure("one", "one", go.Figure(go.Scatter(x=[0, 1],
                                                                               y=[0, 1])))
        floor_path = floor.write(tmp / "floor.html")
        n_figures = len(dashboards.study_page(study).figures)
        runs, cpu, floor_runs, floor_cpu, errors = [], [], [], [], []
        for _ in range(repeats):
            rep = open_page(page)
            if rep.drawn != {p["id"] for p in rep.plots} or len(rep.plots) != n_figures:
                raise RuntimeError(f"not every figure drew: {len(rep.drawn)} of {n_figures}")
            errors += rep.errors
            runs.append(rep.open_s)
            cpu.append(rep.cpu_s)
            rep = open_page(floor_path)
            floor_runs.append(rep.open_s)
            floor_cpu.append(rep.cpu_s)
        return {
            "n_points": n, "n_figures": n_figures,
            "size_mb": page.stat().st_size / 1e6,
            "open_s_median": statistics.median(runs), "open_s_runs": runs,
            "browser_cpu_s_median": (statistics.median(cpu) if None not in cpu else None),
            "floor_open_s_median": statistics.median(floor_runs), "floor_open_s_runs": floor_runs,
            "floor_browser_cpu_s_median": (statistics.median(floor_cpu) if None not in floor_cpu
                                           else None),
            "floor_size_mb": floor_path.stat().st_size / 1e6,
            "errors": sorted(set(errors)),
            "load_average": os.getloadavg(),
        }


@pytest.mark.benchmark
def test_bench_dashboard_open_time():
    if chromium_path() is None:
        pytest.skip("no Chromium (apt-get install chromium)")
    pytest.importorskip("playwright.sync_api")
    res = measure(n=100, repeats=1)
    assert res["errors"] == [] and res["open_s_median"] > 0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=500)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args()
    res = measure(n=a.n, repeats=a.repeats)
    if a.json:
        print(json.dumps(res))
        return
    print(f"{res['n_points']}-point study page: {res['size_mb']:.2f} MB, {res['n_figures']} "
          f"figures (target < {TARGET_SIZE_MB:g} MB)")
    print(f"open until every figure drew: median {res['open_s_median']:.2f} s of "
          f"{len(res['open_s_runs'])} runs {[round(x, 2) for x in res['open_s_runs']]} "
          f"(target < {TARGET_OPEN_S:g} s)")
    if res["browser_cpu_s_median"] is not None:
        print(f"CPU used by the browser meanwhile: median {res['browser_cpu_s_median']:.2f} s "
              "(all its processes; waiting for a shared core is not in it)")
    print(f"floor (one tiny figure, {res['floor_size_mb']:.2f} MB): median "
          f"{res['floor_open_s_median']:.2f} s {[round(x, 2) for x in res['floor_open_s_runs']]}"
          + (f", browser CPU {res['floor_browser_cpu_s_median']:.2f} s"
             if res["floor_browser_cpu_s_median"] is not None else ""))
    print(f"console/page errors: {res['errors'] or 'none'}; load average "
          f"{', '.join(f'{x:.1f}' for x in res['load_average'])}")


if __name__ == "__main__":
    main()
