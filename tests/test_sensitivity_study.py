"""``sensitivity_study`` and ``chatter sensitivity`` on real study directories.

Studies are swept with the toy chatter evaluator (``studies.proposals.toy``: closed-form
index, linear in shoulder edge, friction and arm force) and with Ishigami, through the
sweep runner.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

import doe
from chatter import InvalidParameter, StudyError
from doe.analytic import ishigami as ishigami_point
from studies.proposals import toy
from studies.sensitivity import sensitivity_study

ROOT = Path(__file__).resolve().parents[1]
TOY_SPACE = """
[study]
name = "toy"
evaluator = "studies.proposals.toy:evaluate"

[parameters.neck_width_mm]
bounds = [0.5, 2.0]
[parameters.neck_height_mm]
bounds = [0.5, 1.5]
[parameters.shoulder_edge_mm]
bounds = [0.0, 0.4]
[parameters.friction_coefficient]
bounds = [0.2, 1.2]
[parameters.arm_force_n]
bounds = [6.0, 18.0]

[fixed]
speed_rad_s = 1.8
glass = "dry"
"""


def make_study(root: Path, space_text: str, evaluate, n: int, name: str) -> Path:
    space_file = root / f"{name}.toml"
    space_file.write_text(space_text, encoding="utf-8")
    space = doe.load_space(space_file)
    out = root / name
    doe.run_sweep(space, doe.design_lhs(space, n, seed=0), evaluate, out, backend="serial",
                  jobs=1, progress=False)
    return out


@pytest.fixture(scope="module")
def toy_study(tmp_path_factory) -> Path:
    return make_study(tmp_path_factory.mktemp("sens"), TOY_SPACE, toy.evaluate, 60, "toy")


@pytest.fixture(scope="module")
def toy_study_250(tmp_path_factory) -> Path:
    return make_study(tmp_path_factory.mktemp("sens250"), TOY_SPACE, toy.evaluate, 250, "toy")


def _moment(lo: float, hi: float, c: float, k: int) -> float:
    """E[(x - c)^k] for x uniform on [lo, hi]."""
    return ((hi - c) ** (k + 1) - (lo - c) ** (k + 1)) / ((k + 1) * (hi - lo))


def toy_first_order() -> dict[str, float]:
    """Exact S1 (= ST: the toy index is additive) from the closed-form variances."""
    def quad(lo, hi, c):  # Var[3 (x - c)^2]
        return 9 * (_moment(lo, hi, c, 4) - _moment(lo, hi, c, 2) ** 2)

    def lin(lo, hi, slope):
        return slope**2 * (hi - lo) ** 2 / 12

    v = {"neck_width_mm": quad(0.5, 2.0, 1.6), "neck_height_mm": quad(0.5, 1.5, 0.7),
         "shoulder_edge_mm": lin(0.0, 0.4, 0.2), "friction_coefficient": lin(0.2, 1.2, 0.5),
         "arm_force_n": lin(6.0, 18.0, 0.01)}
    total = sum(v.values())
    return {k: x / total for k, x in v.items()}


@pytest.fixture(scope="module")
def ishigami_study(tmp_path_factory) -> Path:
    text = (ROOT / "doe" / "examples" / "demo.toml").read_text(encoding="utf-8")
    return make_study(tmp_path_factory.mktemp("ish"), text, ishigami_point, 40, "ishigami")


class ExactIshigami:
    """A 'surrogate' that is the function itself, with a passed verdict."""

    validation_ = {"passed": True, "reasons": []}

    def predict(self, X: pd.DataFrame, return_std: bool = False):
        x1, x2, x3 = (X[c].to_numpy() for c in ("x1", "x2", "x3"))
        y = np.sin(x1) + 7 * np.sin(x2) ** 2 + 0.1 * x3**4 * np.sin(x1)
        return (y, np.zeros_like(y)) if return_std else y


class ExactToy:
    """The toy evaluator as a 'surrogate' (the GP fit is tested on the 60-point study)."""

    validation_ = {"passed": True, "reasons": []}

    def predict(self, X: pd.DataFrame, return_std: bool = False):
        y = np.array([toy.evaluate(**row)["instability_index"]
                      for row in X.to_dict(orient="records")])
        return (y, np.zeros_like(y)) if return_std else y


def test_ishigami_through_the_study_code_path(ishigami_study):
    from test_sensitivity_methods import ishigami_exact

    out = sensitivity_study(ishigami_study, method="sobol", target="y", model=ExactIshigami())
    s1, st = ishigami_exact()
    assert out["parameters"] == ["x1", "x2", "x3"]
    assert np.abs(np.array(out["S1"]) - s1).max() < 0.02
    assert np.abs(np.array(out["ST"]) - st).max() < 0.02
    assert out["problem"]["held"] == {"a": 7.0, "b": 0.1}
    stored = json.loads(Path(out["report"]["json"]).read_text())
    assert stored["ST"] == out["ST"] and stored["gate"]["passed"] is True
    csv = pd.read_csv(out["report"]["csv"])
    assert list(csv["parameter"]) == ["x1", "x2", "x3"]
    assert (ishigami_study / "reports" / "sensitivity-y.md").read_text().startswith("# Sens")


def test_sobol_refuses_a_surrogate_that_failed_its_gate(ishigami_study):
    # 40 Ishigami points are far too few for a GP: the fitted surrogate fails its gate
    with pytest.raises(StudyError, match="did not pass its validation gate .*q2_holdout"):
        sensitivity_study(ishigami_study, method="sobol", target="y", n=2**8)


def test_three_methods_on_the_toy_study_agree(toy_study):
    morris = sensitivity_study(toy_study, method="morris", n=8, backend="serial", jobs=1)
    # linear inputs: mu* = |slope| x range exactly (0.2 x 0.4, 0.5 x 1.0, 0.01 x 12)
    mu = dict(zip(morris["parameters"], morris["mu_star"], strict=True))
    assert mu["shoulder_edge_mm"] == pytest.approx(0.08)
    assert mu["friction_coefficient"] == pytest.approx(0.5)
    assert mu["arm_force_n"] == pytest.approx(0.12)
    assert morris["ranking"][:2] == ["neck_width_mm", "neck_height_mm"]
    sub = doe.open_study(morris["sub_study"])
    assert len(sub.results()) == 8 * 6
    again = sensitivity_study(toy_study, method="morris", n=8, backend="serial", jobs=1)
    assert again["mu_star"] == morris["mu_star"]  # resumed: same points, same numbers

    sobol = sensitivity_study(toy_study, method="sobol", n=2**10)
    assert sobol["gate"]["passed"] is True and sobol["surrogate"]["n_train"] == 60
    assert sobol["ranking"][:2] == ["neck_width_mm", "neck_height_mm"]
    assert sobol["diagnostics"]["converged"] is True

    exact = toy_first_order()
    st = dict(zip(sobol["parameters"], sobol["ST"], strict=True))
    for name, value in exact.items():  # the GP surrogate's indices against the closed form
        assert st[name] == pytest.approx(value, abs=0.03), name
    assert sensitivity_study(toy_study, method="delta", num_resamples=10)["ranking"][0] == (
        "neck_width_mm")  # 60 points: only the leader is clear, the report intervals are wide


def _untrusted_toy(**params):
    """The toy index, but marked untrusted (and corrupted) at the heaviest arm forces."""
    rec = toy.evaluate(**params)
    rec["converged"] = bool(params["arm_force_n"] < 16.8)
    if not rec["converged"]:
        rec["instability_index"] = 1e3
    return rec


def test_untrusted_points_break_their_morris_trajectory_and_leave_given_data(tmp_path):
    study = make_study(tmp_path, TOY_SPACE, _untrusted_toy, 60, "toy")
    morris = sensitivity_study(study, method="morris", n=8, backend="serial", jobs=1,
                               evaluator=_untrusted_toy)
    diag = morris["diagnostics"]
    assert 0 < diag["n_trajectories_dropped"] < 8
    mu = dict(zip(morris["parameters"], morris["mu_star"], strict=True))
    # the kept trajectories give the toy's exact linear effects, untouched by the 1e3 values
    assert mu["friction_coefficient"] == pytest.approx(0.5)
    assert mu["arm_force_n"] == pytest.approx(0.12)
    delta = sensitivity_study(study, method="delta", num_resamples=10)
    n_bad = int((~doe.load_study(study)["converged"].astype(bool)).sum())
    assert delta["n_untrusted"] == n_bad > 0


def test_given_data_on_the_sweep_and_agreement(toy_study_250):
    sobol = sensitivity_study(toy_study_250, method="sobol", n=2**9, model=ExactToy())
    rbd = sensitivity_study(toy_study_250, method="rbd_fast")
    exact = toy_first_order()
    for name, s1, conf in zip(rbd["parameters"], rbd["S1"], rbd["S1_conf"], strict=True):
        assert abs(s1 - exact[name]) <= conf + 0.02, (name, s1, conf, exact[name])
    assert rbd["ranking"][:2] == ["neck_width_mm", "neck_height_mm"]
    # the three weak inputs (exact S1 < 0.015) are not distinguishable from the noise floor
    # a dummy input measures on this sample; the dominant neck width is
    assert {"shoulder_edge_mm", "friction_coefficient", "arm_force_n"} <= set(
        rbd["not_distinguishable_from_0"])
    assert "neck_width_mm" not in rbd["not_distinguishable_from_0"]
    assert rbd["diagnostics"]["null_level"]["S1"] > 0
    agreement = json.loads(
        (toy_study_250 / "reports" / "sensitivity-instability_index-agreement.json").read_text()
    )
    assert sorted(agreement["methods"]) == ["rbd_fast", "sobol"]
    assert agreement["all_top_k_equal"] is True
    assert agreement["pairs"][0]["spearman"] is not None
    md = (toy_study_250 / "reports" / "sensitivity-instability_index.md").read_text()
    assert "## sobol" in md and "## rbd_fast" in md and "agree" in md
    assert sobol["ranking"][:2] == rbd["ranking"][:2]


def test_bad_method_and_target(toy_study):
    with pytest.raises(InvalidParameter, match="method"):
        sensitivity_study(toy_study, method="fast")
    with pytest.raises(InvalidParameter, match="target"):
        sensitivity_study(toy_study, method="delta", target="nope")
    with pytest.raises(InvalidParameter, match="power of two"):
        sensitivity_study(toy_study, method="sobol", n=1000)


def chatter(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "studies", *args], capture_output=True,
                          text=True, cwd=ROOT, timeout=300)


@pytest.mark.parametrize(
    "args, message",
    [
        (["--method", "fast"], "--method: expected one of"),
        (["--n", "1000"], "power of two"),
        (["--method", "morris", "--n", "1"], "--n"),
    ],
)
def test_cli_bad_input_exits_2_with_one_line(toy_study, args, message, capsys):
    from studies.cli import main

    # in-process (the exit-code mapping is the CLI's; one subprocess run per command below)
    assert main(["sensitivity", str(toy_study), *args]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and message in err
    assert "Traceback" not in err


def test_cli_gate_failure_exits_2(ishigami_study):
    proc = chatter("sensitivity", str(ishigami_study), "--target", "y", "--n", "256")
    assert proc.returncode == 2
    assert proc.stderr.count("\n") == 1 and "validation gate" in proc.stderr


def test_cli_morris_json(toy_study):
    proc = chatter("sensitivity", str(toy_study), "--method", "morris", "--n", "4",
                   "--backend", "serial", "--json")
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout)
    assert {"parameters", "mu_star", "sigma", "mu_star_conf"} <= set(out)
    assert math.isclose(out["mu_star"][3], 0.5)
