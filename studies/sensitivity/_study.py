"""``chatter sensitivity DIR``: one method on one study, reports in ``DIR/reports/``.

- ``sobol``: fit (or take) the surrogate of the target, refuse it unless it passed its
  validation gate (or ``force``), then Sobol' indices on it;
- ``morris``: the Morris design evaluated by the study's evaluator through the sweep runner,
  as a resumable sub-study ``DIR/sensitivity/morris-r<R>-l<L>-s<SEED>-<evaluator hash>/``
  (re-running the command re-uses every finished point);
- ``delta`` / ``rbd_fast``: given-data indices on the sweep's own ``ok`` points.

After each method the agreement of every stored report on the same target is recomputed and
written next to them (``sensitivity-<target>-agreement.json``) together with a markdown
summary of all methods (``sensitivity-<target>.md``).
"""

from __future__ import annotations

import hashlib
import logging
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from chatter import InvalidParameter, StudyError
from chatter.atomic import atomic_write_json, atomic_write_text
from studies.sensitivity._gate import require_validated
from studies.sensitivity._given_data import GIVEN_DATA_METHODS, given_data_indices
from studies.sensitivity._morris import morris_design, morris_indices
from studies.sensitivity._problem import problem_from_space
from studies.sensitivity._report import load_reports, method_agreement, write_report
from studies.sensitivity._result import SensitivityResult
from studies.sensitivity._sobol import check_power_of_two, sobol_indices

__all__ = ["METHODS", "resolve_evaluator", "sensitivity_study"]

log = logging.getLogger(__name__)

METHODS = ("sobol", "morris", *GIVEN_DATA_METHODS)
REPORTS_DIR = "reports"


def resolve_evaluator(spec: str | None, study: Any = None) -> Callable[..., Any]:
    """The evaluator named by ``spec`` (else the study's), imported lazily.

    ``"fem"`` and ``"fem:evaluate"`` mean the FE pipeline; any ``MODULE:FUNCTION`` works.
    """
    import doe

    if spec is None and study is not None:
        spec = study.manifest.get("evaluator") or study.space.evaluator
    spec = spec or "fem"
    if spec == "fem":
        spec = "fem:evaluate"
    return doe.import_callable(spec)


def sensitivity_study(
    study_dir: str | os.PathLike,
    *,
    method: str = "sobol",
    target: str = "instability_index",
    n: int | None = None,
    seed: int = 0,
    force: bool = False,
    model: Any = None,
    evaluator: str | Callable[..., Any] | None = None,
    jobs: int = 2,
    backend: str = "loky",
    num_resamples: int | None = None,
    conf_level: float = 0.95,
    num_levels: int = 4,
    scheduler: str | None = None,
    timeout_s: float | None = None,
    n_paths: int = 64,
) -> dict[str, Any]:
    """Run one method on a study, write its report and the agreement; return the JSON dict.

    ``n``: Sobol' base size (a power of two, default 2^13) or Morris trajectories (default
    10); ignored by the given-data methods. ``model``: a surrogate to use instead of fitting
    one (anything with ``predict(X, return_std=...)`` and ``validation_``). ``evaluator``:
    Morris only; a spec or a callable (default: the study's, else ``fem:evaluate``), run on
    ``jobs`` workers of ``backend`` (or the dask ``scheduler``), ``timeout_s`` per point.
    ``n_paths``: Sobol' only; GP posterior sample paths the indices are computed on, so the
    intervals carry the surrogate's error (0: indices of the mean predictor, Monte Carlo
    intervals only; also when the model cannot draw paths).
    """
    import doe

    if method not in METHODS:
        raise InvalidParameter(f"method: expected one of {', '.join(METHODS)}, got {method!r}")
    if not 0.0 < conf_level < 1.0:
        raise InvalidParameter(f"conf_level: expected a number in (0, 1), got {conf_level}")
    doe.check_name(target, "--target")  # it names the report files
    study = doe.open_study(study_dir)
    problem = problem_from_space(study.space)
    reports = Path(study.path) / REPORTS_DIR
    doe.store.check_writable(study.path)
    doe.store.clean_temps(study.path)
    extra: dict[str, Any] = {"study": str(study.path)}
    if method == "sobol":
        n = check_power_of_two(2**13 if n is None else n, "n")
        if model is None:
            from studies.sensitivity._surrogate import fit_study_surrogate

            model = fit_study_surrogate(study, target, seed=seed)
        extra["gate"] = require_validated(model, force=force, what=f"the surrogate of {target}")
        if hasattr(model, "summary"):
            extra["surrogate"] = model.summary()
        if not isinstance(n_paths, int) or n_paths < 0 or n_paths == 1:
            raise InvalidParameter(f"paths: expected 0 or an integer >= 2, got {n_paths!r}")
        paths = (model.sample_paths(n_paths, seed=seed)
                 if n_paths and hasattr(model, "sample_paths") else None)
        result = sobol_indices(
            problem, lambda X: model.predict(X), n=n, seed=seed, target=target,
            num_resamples=num_resamples or 100, conf_level=conf_level,
            n_min=min(2**8, n), paths=paths,
        )
    elif method == "morris":
        r = 10 if n is None else n
        result, sub = _morris_on_study(
            study, problem, target=target, n_trajectories=r, num_levels=num_levels, seed=seed,
            evaluator=evaluator, jobs=jobs, backend=backend, scheduler=scheduler,
            timeout_s=timeout_s, num_resamples=num_resamples or 100, conf_level=conf_level,
        )
        extra["sub_study"] = str(sub)
    else:
        results = study.results()
        if target not in results.columns:
            raise InvalidParameter(f"target: {target!r} is not an output of {study.path}")
        done = results["status"].astype(str) == "ok"
        trusted = _trusted(results)
        ok = results[done & trusted]
        extra["n_untrusted"] = int((done & ~trusted).sum())
        result = given_data_indices(
            problem, ok, pd.to_numeric(ok[target], errors="coerce"), method=method,
            seed=seed, num_resamples=num_resamples or 50, conf_level=conf_level, target=target,
        )
    paths = write_report(result, reports, extra=extra)
    agreement = _write_agreement(reports, target)
    out = result.to_dict()
    out.update(extra)
    out["report"] = {k: str(v) for k, v in paths.items()}
    out["agreement"] = agreement
    return out


def _morris_on_study(
    study: Any,
    problem: Any,
    *,
    target: str,
    n_trajectories: int,
    num_levels: int,
    seed: int,
    evaluator: Any,
    jobs: int,
    backend: str,
    num_resamples: int,
    conf_level: float,
    scheduler: str | None = None,
    timeout_s: float | None = None,
) -> tuple[SensitivityResult, Path]:
    """Evaluate the Morris design as a resumable sub-study of ``study``; analyse it."""
    import doe

    design = morris_design(
        problem, n_trajectories=n_trajectories, num_levels=num_levels, seed=seed
    )
    evaluate = evaluator if callable(evaluator) else resolve_evaluator(evaluator, study)
    spec = evaluator if isinstance(evaluator, str) else doe.evaluator_spec(evaluate)
    tag = hashlib.sha1(spec.encode()).hexdigest()[:6]  # another evaluator, another sub-study
    sub = (Path(study.path) / "sensitivity"
           / f"morris-r{n_trajectories}-l{num_levels}-s{seed}-{tag}")
    table = design[study.space.names]
    sub_study = doe.run_sweep(
        study.space, table, evaluate, sub, jobs=jobs, backend=backend, scheduler=scheduler,
        timeout_s=timeout_s, seed=seed, resume=True, progress=False, evaluator=spec,
    )
    res = sub_study.results().set_index("point_id")
    y = pd.Series(np.nan, index=range(len(design)))
    if target in res.columns:
        # an untrusted point (FE preload short of the full load) breaks its trajectory
        # like a failed one: its elementary effects would compare two different loads
        good = res[(res["status"].astype(str) == "ok") & _trusted(res)]
        y.loc[good.index] = pd.to_numeric(good[target], errors="coerce")
    elif len(res) and (res["status"] == "ok").any():
        raise InvalidParameter(f"target: {target!r} is not an output of the evaluator")
    result = morris_indices(
        problem, design, y.to_numpy(dtype=float), num_levels=num_levels,
        num_resamples=num_resamples, conf_level=conf_level, seed=seed, target=target,
        settings={"runner": "doe.run_sweep", "sub_study": str(sub)},
    )
    return result, sub


def _trusted(results: pd.DataFrame) -> pd.Series:
    """Rows the evaluator stands behind (``surrogate.study.TRUST_COLUMNS``; absent = true)."""
    from surrogate.study import trusted_rows

    return pd.Series(trusted_rows(results), index=results.index)


def _write_agreement(reports: Path, target: str) -> dict[str, Any]:
    stored = load_reports(reports, target)
    results = list(stored.values())
    agreement = method_agreement(results) if len(results) >= 2 else {
        "methods": [r.method for r in results], "pairs": [], "all_top_k_equal": None}
    atomic_write_json(reports / f"sensitivity-{target}-agreement.json", agreement)
    atomic_write_text(reports / f"sensitivity-{target}.md", summary_markdown(results, agreement))
    return agreement


def summary_markdown(results: list[SensitivityResult], agreement: dict[str, Any]) -> str:
    """A human-readable page: one ranked table per method, then the agreement."""
    if not results:
        raise StudyError("no sensitivity result to summarise")
    target = results[0].target
    lines = [f"# Sensitivity of `{target}`", ""]
    for r in results:
        lines += [f"## {r.method} (ranked by {r.rank_by})", ""]
        table = r.table()
        cols = [c for c in table.columns if not c.endswith(("_low", "_high"))]
        lines.append("| " + " | ".join(cols) + " |")
        lines.append("|" + "---|" * len(cols))
        for row in table[cols].itertuples(index=False):
            lines.append("| " + " | ".join(_cell(v) for v in row) + " |")
        nd = r.not_distinguishable()
        if nd:
            lines.append("")
            lines.append(f"Not distinguishable from 0: {', '.join(nd)}.")
        conv = r.diagnostics.get("converged")
        if conv is not None:
            lines.append(f"Converged against N: {conv} (max change over the last doubling "
                         f"{r.diagnostics.get('max_change_last_doubling'):.3g}).")
        lines.append("")
    lines += ["## Agreement", ""]
    for p in agreement.get("pairs", []):
        rho = "n/a" if p["spearman"] is None else f"{p['spearman']:.2f}"
        lines.append(
            f"- {p['methods'][0]} vs {p['methods'][1]}: top {p['top_k']} "
            f"{p['top_k_a']} vs {p['top_k_b']} ({'agree' if p['top_k_equal'] else 'DISAGREE'}),"
            f" Spearman {rho}"
        )
    if not agreement.get("pairs"):
        lines.append("- one method only; run another to compare")
    return "\n".join(lines) + "\n"


def _cell(v: Any) -> str:
    if isinstance(v, float | np.floating):
        return "nan" if not np.isfinite(v) else f"{v:.4g}"
    return str(v)
