"""The whole-study page: the sweep, and after it every report the study folder holds.

One file to open in the morning: the sweep sections (:mod:`dashboards._sweep`), with the
per-mode sections of the designs stored under ``cea/`` (:mod:`dashboards._modes`: every
complex mode, the friction loci, the least stable mode shapes) right after the sweep's
stability maps, then the surrogate (``surrogates/<target>.validation.json`` and the
model), sensitivity (``reports/sensitivity-*.json``), proposals (``proposals*.json``) and
reconciliation (``reconcile*.json``) pages, each appended when its file exists and listed
as absent otherwise. Figure and section keys are prefixed by the part (``surrogate-slices``...) so
they stay unique on the page.
"""

from __future__ import annotations

import logging
import os
from pathlib import Path

from chatter import StudyError
from dashboards._load import find_reports, read_json
from dashboards._modes import load_cea, modes_page
from dashboards._page import Page
from dashboards._proposals import proposals_page
from dashboards._reconcile import reconcile_page
from dashboards._sensitivity import _as_reports, sensitivity_page
from dashboards._surrogate import surrogate_page
from dashboards._sweep import sweep_page

__all__ = ["build_study_page", "study_page"]

logger = logging.getLogger(__name__)


def _append(page: Page, part: Page, prefix: str, *, after: str | None = None) -> None:
    """Add ``part``'s sections, keys prefixed; at the end, or after the section ``after``."""
    at = next((i + 1 for i, s in enumerate(page.sections) if s.key == after),
              len(page.sections))
    for s in part.sections:
        s.key = f"{prefix}-{s.key}"
        s.title = f"{part.title}: {s.title}"
        s.blocks = [(kind, (f"{prefix}-{p[0]}", *p[1:]) if kind == "figure" else p)
                    for kind, p in s.blocks]
        page.sections.insert(at, s)
        at += 1


#: Surrogate targets the study page looks for first, in this order (then any other).
PREFERRED_TARGETS = ("instability_index", "chatter_index")


def surrogate_target(folder: Path) -> str:
    """The target whose surrogate the study page shows: the first of
    :data:`PREFERRED_TARGETS` that has a validation file, else the first other one found,
    else ``instability_index`` (then the section says it is absent)."""
    found = sorted(p.name[: -len(".validation.json")]
                   for p in (folder / "surrogates").glob("*.validation.json"))
    for name in (*PREFERRED_TARGETS, *found):
        if name in found:
            return name
    return PREFERRED_TARGETS[0]


def study_page(study_path: str | os.PathLike, *, target: str | None = None) -> Page:
    """The sweep page of ``study_path`` followed by the pages of the reports it holds.

    ``target`` picks the surrogate shown; None chooses one (:func:`surrogate_target`).
    """
    folder = Path(study_path)
    target = surrogate_target(folder) if target is None else target
    page = sweep_page(folder)
    page.kind = "study"
    page.title = page.title.replace("Sweep: ", "Study: ", 1)

    records, skipped = load_cea(folder)
    _append(page, modes_page(records, skipped=skipped), "cea", after="stability")

    validation = folder / "surrogates" / f"{target}.validation.json"
    if validation.is_file():
        model = space = training = None
        from surrogate.study import legacy_model_path, model_path

        model_file = model_path(folder, target)
        if model_file.is_file() or legacy_model_path(folder, target).is_file():
            import doe
            from surrogate.study import load_surrogate

            try:
                model = load_surrogate(model_file)
            except StudyError as exc:  # a corrupt model must not lose the rest of the page
                logger.warning("%s", exc)
            else:
                study = doe.open_study(folder)
                space = study.space
                res = study.results()
                training = res[res["status"] == "ok"] if len(res) else None
        _append(page, surrogate_page(read_json(validation), model=model, space=space,
                                     training=training, title="Surrogate"), "surrogate")
    else:
        page.absent("Surrogate", f"No surrogate of {target} ({validation.relative_to(folder)} "
                                 "missing; run 'chatter fit').", "surrogate")

    sens = [
        p for p in find_reports(folder, ("sensitivity-*.json",))
        if not p.name.endswith("-agreement.json")
    ]
    if sens:
        reps = [r for p in sens for r in _as_reports(read_json(p))]
        _append(page, sensitivity_page(reps, title="Sensitivity"), "sensitivity")
    else:
        page.absent("Sensitivity", "No sensitivity report (reports/sensitivity-*.json).",
                    "sensitivity")

    props = [p for p in find_reports(folder, ("proposals*.json", "proposal*.json"))
             if "trials" not in p.name]
    if props:
        _append(page, proposals_page(read_json(props[-1]), title="Proposals"), "proposals")
    else:
        page.absent("Proposals", "No design-proposal report (proposals*.json).", "proposals")

    rec = find_reports(folder, ("reconcile*.json", "reconciliation*.json"))
    if rec:
        _append(page, reconcile_page(read_json(rec[-1]), title="Reconciliation"), "reconcile")
    else:
        page.absent("Reconciliation", "No reconciliation report (reconcile*.json).",
                    "reconcile")
    return page


def build_study_page(study_path: str | os.PathLike, out_html: str | os.PathLike,
                     *, target: str | None = None) -> Path:
    """Write the whole-study page of ``study_path`` to ``out_html`` atomically."""
    return study_page(study_path, target=target).write(out_html)
