"""Offline HTML dashboards built from stored study results (never trigger a solve).

One page per study kind, each one self-contained HTML file (plotly.js embedded, so it opens
offline and can be forwarded by mail), written atomically:

- :func:`build_study_page` - a study directory: the sweep and every report it holds;
- :func:`build_sweep_page` - a study directory (through :func:`doe.open_study`);
- :func:`build_surrogate_page` - a surrogate validation report;
- :func:`build_sensitivity_page` - sensitivity reports;
- :func:`build_proposals_page` - a design-proposal report;
- :func:`build_reconcile_page` - a reconciliation report;
- :func:`build_modes_page` - the per-mode results stored under a study's ``cea/`` (every
  complex mode, friction loci, mode shapes; also part of the study page).

The ``*_page`` functions take plain dicts (the JSON the studies write) and return a
:class:`Page`, so they can be tested on small fixtures; ``build_*`` also read the files and
write the HTML. plotly (the ``dashboards`` extra) is imported lazily. See docs/dashboards.md.
"""

from dashboards._modes import build_modes_page, load_cea, modes_page
from dashboards._page import Page, Section
from dashboards._proposals import build_proposals_page, proposals_page
from dashboards._reconcile import build_reconcile_page, reconcile_page
from dashboards._sensitivity import build_sensitivity_page, sensitivity_page
from dashboards._study import build_study_page, study_page
from dashboards._surrogate import build_surrogate_page, surrogate_page
from dashboards._sweep import build_sweep_page, sweep_page

#: page kind -> builder ``(source, out_html) -> Path`` (the ``chatter dashboard`` KIND).
BUILDERS = {
    "study": build_study_page,
    "sweep": build_sweep_page,
    "surrogate": build_surrogate_page,
    "sensitivity": build_sensitivity_page,
    "proposals": build_proposals_page,
    "reconcile": build_reconcile_page,
}

__all__ = [
    "BUILDERS",
    "Page",
    "Section",
    "build_modes_page",
    "build_proposals_page",
    "build_reconcile_page",
    "build_sensitivity_page",
    "build_study_page",
    "build_surrogate_page",
    "build_sweep_page",
    "load_cea",
    "modes_page",
    "proposals_page",
    "reconcile_page",
    "sensitivity_page",
    "study_page",
    "surrogate_page",
    "sweep_page",
]
