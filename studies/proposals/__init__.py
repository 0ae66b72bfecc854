"""Design proposals: blade designs quiet over the whole operating range, verified by the FE model.

- :func:`operating_points` - the friction x arm-force (x glass) points a design must survive;
- :class:`RobustObjective` - worst case (or quantile) of the surrogate's upper bound
  ``mean + kappa * std`` of the instability index over those points, with output constraints;
- :func:`design_search` - the optuna search (TPE, journal-file or RDB storage, resumable,
  several worker processes on one storage);
- :func:`select_diverse` - top-k candidates a minimum normalised distance apart;
- :func:`verify_designs` - every candidate and preset re-run by the expensive model;
- :func:`propose_designs` - all of it; only verified-quiet candidates are proposed.

:func:`propose_study` wires it to a study directory (the ``chatter propose`` command).
"""

from studies.proposals._objective import OutputConstraint, RobustObjective
from studies.proposals._operating import OPERATING_METHODS, operating_points
from studies.proposals._presets import DEFAULT_PRESETS, PENDING_PRESET_VALUES
from studies.proposals._propose import (
    ProposalReport,
    compare_with_presets,
    preset_designs,
    propose_designs,
)
from studies.proposals._search import design_search, open_storage, trials_frame
from studies.proposals._select import normalised_distance, select_diverse
from studies.proposals._study import (
    DEFAULT_DESIGN_NAMES,
    propose_study,
    split_space,
    sweep_runner,
    write_proposal_report,
)
from studies.proposals._verify import (
    Runner,
    summarize_verification,
    verification_table,
    verify_designs,
)

__all__ = [
    "DEFAULT_DESIGN_NAMES",
    "DEFAULT_PRESETS",
    "compare_with_presets",
    "propose_study",
    "split_space",
    "sweep_runner",
    "write_proposal_report",
    "OPERATING_METHODS",
    "PENDING_PRESET_VALUES",
    "OutputConstraint",
    "ProposalReport",
    "RobustObjective",
    "Runner",
    "design_search",
    "normalised_distance",
    "open_storage",
    "operating_points",
    "preset_designs",
    "propose_designs",
    "select_diverse",
    "summarize_verification",
    "trials_frame",
    "verification_table",
    "verify_designs",
]
