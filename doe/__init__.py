"""Parameter spaces, sampling designs, the sweep runner and the study store.

``doe`` knows nothing of physics: it evaluates any callable ``evaluate(**parameters) ->
mapping`` handed to it (the CLI hands it ``fem.evaluate`` by default). See docs/doe.md.
"""

from doe.designs import design_grid, design_lhs, design_quality, design_sobol, extend_design
from doe.evaluators import (
    MappingEvaluator,
    as_keyword_evaluator,
    check_evaluator,
    evaluator_spec,
    import_callable,
)
from doe.runner import add_points, run_sweep
from doe.space import Parameter, ParameterSpace, check_name, check_space, load_space
from doe.store import Study, load_study, open_study

__all__ = [
    "MappingEvaluator",
    "Parameter",
    "ParameterSpace",
    "Study",
    "add_points",
    "as_keyword_evaluator",
    "check_evaluator",
    "check_name",
    "check_space",
    "design_grid",
    "design_lhs",
    "design_quality",
    "design_sobol",
    "evaluator_spec",
    "extend_design",
    "import_callable",
    "load_space",
    "load_study",
    "open_study",
    "run_sweep",
]
