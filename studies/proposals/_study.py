"""``chatter propose DIR``: design proposals for a study, verified by the study's evaluator.

Wiring only: which inputs are design parameters and which are operating conditions (from
the space), the surrogate (fitted and gated, or given), the optuna storage in
``DIR/proposals/`` (or a URL), the verification runner (the sweep runner, so candidates run
in parallel and every finished point is kept in ``DIR/proposals/verify-<hash>/``), and the
reports in ``DIR/reports/`` (``proposals.json``, ``proposals.csv``, ``proposals.md``,
``proposals-verification.csv``), all written atomically.

Design parameters default to the blade geometry (``neck_width_mm``, ``neck_height_mm``,
``shoulder_edge_mm``) present as free continuous parameters; every other free parameter is an
operating condition the design must survive: a continuous one over its range (grid of
``levels`` values, ends included), a categorical one (``glass``) at each choice.
"""

from __future__ import annotations

import dataclasses
import hashlib
import io
import logging
import os
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from chatter import InvalidParameter
from chatter.atomic import atomic_write_json, atomic_write_text
from studies.proposals._objective import OutputConstraint, RobustObjective
from studies.proposals._operating import operating_points
from studies.proposals._presets import DEFAULT_PRESETS
from studies.proposals._propose import ProposalReport, propose_designs
from studies.proposals._search import journal_session, open_storage
from studies.proposals._trust import TRUST_OUTPUT, check_min_trust, fit_trust_classifier
from surrogate.study import TRUST_COLUMNS

__all__ = [
    "DEFAULT_DESIGN_NAMES",
    "propose_study",
    "split_space",
    "sweep_runner",
    "write_proposal_report",
]

log = logging.getLogger(__name__)

DEFAULT_DESIGN_NAMES = ("neck_width_mm", "neck_height_mm", "shoulder_edge_mm")
PROPOSALS_DIR = "proposals"
REPORTS_DIR = "reports"


def split_space(
    space: Any, design_names: Sequence[str] | None = None
) -> tuple[dict[str, tuple[float, float]], dict[str, tuple[float, float]], dict[str, list]]:
    """(design bounds, operating ranges, operating choices) of a ``doe.ParameterSpace``."""
    free = {p.name: p for p in space.free}
    if design_names is None:
        design_names = [n for n in DEFAULT_DESIGN_NAMES if n in free]
    else:
        unknown = [n for n in design_names if n not in free]
        if unknown:
            raise InvalidParameter(
                f"design: {unknown} are not free parameters of the space; free: {list(free)}"
            )
    design: dict[str, tuple[float, float]] = {}
    for n in design_names:
        if free[n].kind != "continuous":
            raise InvalidParameter(f"design: {n} must be a continuous parameter")
        design[n] = (float(free[n].low), float(free[n].high))
    if not design:
        raise InvalidParameter(
            f"design: none of {list(DEFAULT_DESIGN_NAMES)} is a free parameter of the space; "
            "name the design parameters (--design NAME,NAME)"
        )
    ranges: dict[str, tuple[float, float]] = {}
    choices: dict[str, list] = {}
    for n, p in free.items():
        if n in design:
            continue
        if p.kind == "categorical":
            choices[n] = list(p.choices)
        elif p.kind == "integer":
            choices[n] = list(range(int(p.low), int(p.high) + 1))
        else:
            ranges[n] = (float(p.low), float(p.high))
    return design, ranges, choices


def sweep_runner(
    study: Any,
    evaluate: Callable[..., Any],
    *,
    jobs: int = 2,
    backend: str = "loky",
    evaluator_spec: str | None = None,
    outputs: Sequence[str] = ("instability_index",),
    scheduler: str | None = None,
    timeout_s: float | None = None,
) -> Callable[[pd.DataFrame], pd.DataFrame]:
    """A verification runner: evaluate a table of full input rows through ``doe.run_sweep``.

    Each table is a sub-study ``DIR/proposals/verify-<hash of the table>/`` run with
    ``resume=True``, so repeating a verification re-uses its finished points. Its space is
    the study's with each free numeric bound widened to cover the table (a preset may lie
    outside the sweep's bounds; the evaluator's own ``parameter_ranges`` still apply).
    Returns one row per input row: ``status``, the trust flags (``converged``,
    ``steady_sliding_stable``) when the evaluator reports them, and ``outputs``.
    """
    import doe

    spec = evaluator_spec or doe.evaluator_spec(evaluate)

    def run(table: pd.DataFrame) -> pd.DataFrame:
        space = _covering_space(study.space, table)
        design = table[space.names].reset_index(drop=True)
        key = hashlib.sha1(
            pd.util.hash_pandas_object(design.astype(str), index=False).to_numpy().tobytes()
            + repr(sorted(space.fixed.items())).encode()
            + spec.encode()
        ).hexdigest()[:12]
        sub = Path(study.path) / PROPOSALS_DIR / f"verify-{key}"
        result = doe.run_sweep(
            space, design, evaluate, sub, jobs=jobs, backend=backend, scheduler=scheduler,
            timeout_s=timeout_s, resume=True, progress=False, evaluator=spec,
        ).results().set_index("point_id")
        out = pd.DataFrame(index=range(len(design)))
        out["status"] = result["status"].reindex(out.index).fillna("missing").astype(str)
        for col in (*outputs, *TRUST_COLUMNS):
            if col in result.columns:
                out[col] = result[col].reindex(out.index)
        return out

    return run


def _covering_space(space: Any, table: pd.DataFrame) -> Any:
    params = []
    for p in space.parameters:
        if not p.is_fixed and p.kind == "continuous" and p.name in table.columns:
            col = table[p.name].astype(float)
            p = dataclasses.replace(
                p, low=min(float(p.low), float(col.min())), high=max(float(p.high),
                                                                     float(col.max()))
            )
        params.append(p)
    return dataclasses.replace(space, parameters=tuple(params))


def propose_study(
    study_dir: str | os.PathLike,
    *,
    n_trials: int = 100,
    top_k: int = 5,
    storage: str | None = None,
    study_name: str = "proposals",
    seed: int = 0,
    target: str = "instability_index",
    design_names: Sequence[str] | None = None,
    levels: int = 3,
    kappa: float = 2.0,
    quantile: float | None = None,
    constraints: Sequence[tuple[str, float | None, float | None]] = (),
    min_distance: float = 0.1,
    force: bool = False,
    model: Any = None,
    constraint_models: Mapping[str, Any] | None = None,
    min_trust: float | None = 0.5,
    evaluator: str | Callable[..., Any] | None = None,
    jobs: int = 2,
    backend: str = "loky",
    scheduler: str | None = None,
    timeout_s: float | None = None,
    presets: Mapping[str, Mapping[str, float]] | None = DEFAULT_PRESETS,
    write: bool = True,
) -> ProposalReport:
    """Search, verify and report design proposals for the study in ``study_dir``.

    ``model``: the surrogate of ``target`` (default: fitted on the study and gated, refused
    unless it passed or ``force``). ``constraints``: ``(output, low, high)`` triples, each
    predicted by ``constraint_models[output]`` (default: a GP fitted on that column) and
    checked again on the verified outputs. ``min_trust``: the search keeps to designs whose
    predicted probability of a trusted FE result (``_trust.fit_trust_classifier``) is at
    least this at every operating point; None or 0 switches it off, and it is skipped (said
    so in ``settings["trust_constraint"]``) when the study has no untrusted point to learn
    from. ``evaluator``: spec or callable used for the verification (default: the
    study's, else ``fem:evaluate``, resolved lazily), run on ``jobs`` workers of
    ``backend`` (or the dask ``scheduler``), ``timeout_s`` per point. A journal storage is
    claimed for the run (:func:`~studies.proposals._search.journal_session`).
    """
    import doe

    # everything checkable is checked before the journal session writes its claim
    if isinstance(n_trials, bool) or not isinstance(n_trials, int | np.integer) or n_trials < 1:
        raise InvalidParameter(f"trials: expected an integer >= 1, got {n_trials!r}")
    if isinstance(top_k, bool) or not isinstance(top_k, int | np.integer) or top_k < 1:
        raise InvalidParameter(f"top: expected an integer >= 1, got {top_k!r}")
    doe.check_name(target, "--target")
    for output, _, _ in constraints:
        doe.check_name(output, "--keep")
    checked = doe.open_study(study_dir)
    root = Path(checked.path)
    split_space(checked.space, design_names)
    doe.store.check_writable(root)
    default_journal = root / PROPOSALS_DIR / "optuna.journal"
    with journal_session(storage, default_path=default_journal):
        return _propose_study(
            study_dir, n_trials=n_trials, top_k=top_k, storage=storage, study_name=study_name,
            seed=seed, target=target, design_names=design_names, levels=levels, kappa=kappa,
            quantile=quantile, constraints=constraints, min_distance=min_distance,
            force=force, model=model, constraint_models=constraint_models,
            min_trust=min_trust, evaluator=evaluator, jobs=jobs, backend=backend,
            scheduler=scheduler, timeout_s=timeout_s, presets=presets, write=write)


def _propose_study(study_dir, *, n_trials, top_k, storage, study_name, seed, target,
                   design_names, levels, kappa, quantile, constraints, min_distance, force,
                   model, constraint_models, min_trust, evaluator, jobs, backend, scheduler,
                   timeout_s, presets, write) -> ProposalReport:
    import doe
    from studies.sensitivity import fit_study_surrogate, require_validated, resolve_evaluator

    study = doe.open_study(study_dir)
    root = Path(study.path)
    doe.store.clean_temps(root)
    design, ranges, choices = split_space(study.space, design_names)
    if not ranges and not choices:
        raise InvalidParameter(
            "operating conditions: the space varies only design parameters; free the friction "
            "coefficient or the arm force to have an operating range"
        )
    # Open the storage first: an unreachable URL fails before any fitting.
    backend_storage = open_storage(storage, default_path=root / PROPOSALS_DIR / "optuna.journal")
    ops = operating_points(ranges, choices, levels=levels)
    if model is None:
        model = fit_study_surrogate(study, target, seed=seed)
    gate = require_validated(model, force=force, what=f"the surrogate of {target}")
    constraint_models = dict(constraint_models or {})
    cons = []
    for output, low, high in constraints:
        c_model = constraint_models.get(output)
        if c_model is None:
            c_model = fit_study_surrogate(study, output, seed=seed, validate=False)
        cons.append(OutputConstraint(output, _mean_std(c_model), low, high))
    results = study.results()
    trust_setting = _trust_constraint(results, study.space, check_min_trust(min_trust), seed,
                                      cons)
    objective = RobustObjective(
        predict=_mean_std(model), operating=ops, held=dict(study.space.fixed), kappa=kappa,
        quantile=quantile, constraints=tuple(cons),
    )
    seeds = results.loc[results["status"].astype(str) == "ok", list(design)]
    spec = evaluator if isinstance(evaluator, str) else None
    evaluate = evaluator if callable(evaluator) else resolve_evaluator(evaluator, study)
    run = sweep_runner(
        study, evaluate, jobs=jobs, backend=backend, evaluator_spec=spec,
        outputs=(target, *[c[0] for c in constraints]), scheduler=scheduler,
        timeout_s=timeout_s,
    )
    report = propose_designs(
        objective, design, run, n_trials=int(n_trials), top_k=int(top_k),
        min_distance=min_distance, storage=backend_storage, study_name=study_name, seed=seed,
        seed_designs=seeds, presets=presets, target=target,
        settings={"sampler": "optuna TPESampler(multivariate, constant_liar)"},
    )
    # not part of the stored search settings: the same storage may be named several ways
    report.settings["storage"] = storage or str(root / PROPOSALS_DIR / "optuna.journal")
    report.settings["gate"] = gate
    report.settings["trust_constraint"] = trust_setting
    if hasattr(model, "summary"):
        report.settings["surrogate"] = model.summary()
    if write:
        write_proposal_report(report, root / REPORTS_DIR)
    return report


def _trust_constraint(results: pd.DataFrame, space: Any, min_trust: float | None, seed: int,
                      cons: list) -> dict[str, Any]:
    """Append the trusted-region constraint to ``cons`` when there is a boundary to learn;
    return what was done, for the report."""
    if min_trust is None:
        return {"applied": False, "reason": "switched off (min_trust 0)"}
    from surrogate.encoding import InputEncoder

    trust = fit_trust_classifier(results, InputEncoder.from_space(space), seed=seed)
    if trust is None:
        return {"applied": False, "min_trust": min_trust,
                "reason": "no untrusted point in the study (or no trust flags): nothing to learn"}
    cons.append(OutputConstraint(TRUST_OUTPUT, _mean_std(trust), low=min_trust))
    return {"applied": True, "min_trust": min_trust, **trust.summary()}


def _mean_std(model: Any) -> Callable[[pd.DataFrame], tuple[Any, Any]]:
    def predict(X: pd.DataFrame) -> tuple[Any, Any]:
        return model.predict(X, return_std=True)

    return predict


def write_proposal_report(report: ProposalReport, reports_dir: str | os.PathLike) -> dict:
    """``proposals.json`` (everything), ``proposals.csv`` (one row per candidate and preset),
    ``proposals.md`` (readable summary) and ``proposals-verification.csv`` (every FE run)."""
    reports_dir = Path(reports_dir)
    paths = {
        "json": reports_dir / "proposals.json",
        "csv": reports_dir / "proposals.csv",
        "markdown": reports_dir / "proposals.md",
        "verification": reports_dir / "proposals-verification.csv",
    }
    atomic_write_json(paths["json"], report.to_dict())
    atomic_write_text(paths["csv"], _csv(report.table()))
    atomic_write_text(paths["markdown"], report.markdown())
    if report.verification is not None:
        atomic_write_text(paths["verification"], _csv(report.verification))
    return paths


def _csv(df: pd.DataFrame) -> str:
    buf = io.StringIO()
    df.to_csv(buf, index=False)
    return buf.getvalue()
