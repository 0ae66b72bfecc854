"""Surrogates of study directories: fit, persist, predict, refine, and the CLI."""

import io
import json
import subprocess
import sys

import numpy as np
import pandas as pd
import pytest

import doe
from chatter import InvalidParameter, StudyError
from surrogate import test_functions as tf
from surrogate.study import fit_study, load_surrogate, model_path, refine_study, validation_path

FLUTTER_TOML = """
[study]
name = "flutter"
evaluator = "surrogate.test_functions:flutter_evaluator"
[parameters.k2]
bounds = [0.5, 1.5]
[parameters.mu]
bounds = [0.0, 0.08]
[parameters.c]
bounds = [0.02, 0.3]
"""


def _flaky(*, k2, mu, c):
    if k2 > 1.4:
        raise RuntimeError("solver diverged")
    return tf.flutter_evaluator(k2=k2, mu=mu, c=c)


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    root = tmp_path_factory.mktemp("flutter")
    (root / "space.toml").write_text(FLUTTER_TOML)
    space = doe.load_space(root / "space.toml")
    design = doe.design_lhs(space, 40, seed=0)
    design = pd.concat([design, design.iloc[:3]], ignore_index=True)  # 3 duplicates
    doe.run_sweep(space, design, _flaky, root / "s", backend="serial", progress=False)
    return root / "s"


def test_fit_excludes_failed_and_duplicate_points_and_persists(study):
    res = doe.load_study(study)
    n_failed = int((res["status"] != "ok").sum())
    assert n_failed > 0
    sur, rep = fit_study(study, "flutter_margin", n_restarts=1)
    assert sur.info["n_failed"] == n_failed
    assert sur.info["n_duplicates"] == 3
    assert rep.n_train == len(res) - n_failed - 3
    assert rep.q2_holdout > 0.99 and rep.passed
    loaded = load_surrogate(model_path(study, "flutter_margin"))
    assert loaded.info["data_hash"] == sur.info["data_hash"]
    assert loaded.space == doe.open_study(study).space.to_dict()
    pts = pd.DataFrame({"k2": [0.6, 1.0], "mu": [0.0, 0.07], "c": [0.2, 0.03]})
    pd.testing.assert_frame_equal(loaded.predict(pts), sur.predict(pts))
    saved = json.loads(validation_path(study, "flutter_margin").read_text())
    assert saved["context"]["n_failed"] == n_failed


def _half_trusted(*, k2, mu, c):
    """The flutter margin, but results with mu > 0.06 are marked untrusted and corrupted."""
    rec = tf.flutter_evaluator(k2=k2, mu=mu, c=c)
    rec["converged"] = bool(mu <= 0.06)
    if not rec["converged"]:
        rec["flutter_margin"] = 1e3  # what an unconverged solve might return: garbage
    return rec


def test_untrusted_rows_are_left_out_and_counted(tmp_path):
    (tmp_path / "space.toml").write_text(FLUTTER_TOML)
    space = doe.load_space(tmp_path / "space.toml")
    design = doe.design_lhs(space, 40, seed=1)
    doe.run_sweep(space, design, _half_trusted, tmp_path / "s", backend="serial",
                  progress=False)
    res = doe.load_study(tmp_path / "s")
    n_bad = int((~res["converged"].astype(bool)).sum())
    assert 0 < n_bad < 20
    sur, rep = fit_study(tmp_path / "s", "flutter_margin", n_restarts=1, write=False)
    assert sur.info["n_untrusted"] == n_bad and rep.n_train == 40 - n_bad
    assert rep.q2_holdout > 0.95
    # kept on request: the corrupted values then ruin the fit
    sur_all, rep_all = fit_study(tmp_path / "s", "flutter_margin", n_restarts=1,
                                 write=False, trust_column=None)
    assert sur_all.info["n_untrusted"] == 0 and rep_all.n_train == 40
    assert rep_all.q2_cv < rep.q2_cv


def test_index_predictions_and_probability_of_instability(study):
    sur, rep = fit_study(study, n_restarts=1, write=False)
    assert rep.classification_accuracy is not None and rep.confusion_matrix["matrix"]
    pts = pd.DataFrame({"k2": [1.0, 0.5], "mu": [0.08, 0.0], "c": [0.02, 0.3]})
    out = sur.predict(pts)
    truth = tf.flutter_index(pts.to_numpy())
    assert out["p_unstable"].iloc[0] > 0.9 and out["p_unstable"].iloc[1] < 0.1
    assert np.all(out["instability_index_lower_95"] <= truth)
    assert np.all(truth <= out["instability_index_upper_95"])


def test_bad_inputs_raise_one_line(study, tmp_path):
    with pytest.raises(InvalidParameter, match="unknown column 'nope'"):
        fit_study(study, "nope", write=False)
    bad = tmp_path / "m.model.json"
    bad.write_bytes(b"not a model at all")
    with pytest.raises(StudyError, match="corrupt"):
        load_surrogate(bad)
    with pytest.raises(StudyError, match="pickles are never loaded"):
        load_surrogate(tmp_path / "m.joblib")
    sur, _ = fit_study(study, "flutter_margin", n_restarts=0, run_validation=False, write=False)
    with pytest.raises(InvalidParameter, match="mu must be in"):
        sur.predict(pd.DataFrame({"k2": [1.0], "mu": [0.5], "c": [0.1]}))


def test_refine_adds_points_to_the_study_through_the_runner(tmp_path):
    (tmp_path / "space.toml").write_text(FLUTTER_TOML)
    space = doe.load_space(tmp_path / "space.toml")
    doe.run_sweep(space, doe.design_lhs(space, 12, seed=1), tf.flutter_evaluator,
                  tmp_path / "s", backend="serial", progress=False)
    res = refine_study(tmp_path / "s", budget=6, batch_size=3, evaluate=tf.flutter_evaluator,
                       target="flutter_margin", n_candidates=500, backend="serial")
    table = doe.load_study(tmp_path / "s")
    assert res.n_added == 6 and len(table) == 18 and (table["status"] == "ok").all()
    added = table.sort_values("point_id").iloc[12:]
    np.testing.assert_allclose(added["flutter_margin"],
                               tf.flutter_margin(added[["k2", "mu", "c"]].to_numpy()))


def _chatter(*args):
    """A real subprocess run of the console command."""
    return subprocess.run([sys.executable, "-m", "studies", *map(str, args)],
                          capture_output=True, text=True, timeout=300)


def _main(capsys, *args):
    """The same CLI in-process (a subprocess costs ~3 s of imports per call)."""
    from studies.cli import main

    rc = main([str(a) for a in args])
    out = capsys.readouterr()
    return subprocess.CompletedProcess(args, rc, out.out, out.err)


def test_cli_fit_predict_refine_and_errors(tmp_path, capsys):
    (tmp_path / "fb.toml").write_text(
        '[study]\nevaluator = "surrogate.test_functions:four_branch_evaluator"\n'
        "[parameters.x1]\nbounds = [-6.0, 6.0]\n[parameters.x2]\nbounds = [-6.0, 6.0]\n"
    )
    s = tmp_path / "s"
    r = _main(capsys, "sweep", tmp_path / "fb.toml", "--n", 30, "--out", s, "--backend",
              "serial", "--no-progress")
    assert r.returncode == 0, r.stderr
    r = _chatter("fit", s, "--json", "--restarts", 1)
    assert r.returncode in (0, 1), r.stderr
    out = json.loads(r.stdout)
    for key in ("q2_holdout", "q2_cv", "coverage_95", "n_train", "classification_accuracy"):
        assert key in out
    assert out["n_train"] == 30 and r.returncode == (0 if out["passed"] else 1)
    (tmp_path / "p.csv").write_text("x1,x2\n0,0\n5.5,-5.5\n")
    r = _main(capsys, "predict", s, tmp_path / "p.csv")
    assert r.returncode == 0, r.stderr
    pred = pd.read_csv(io.StringIO(r.stdout))
    assert list(pred.columns[-1:]) == ["p_unstable"] and len(pred) == 2
    assert pred["p_unstable"][0] < 0.5 < pred["p_unstable"][1]
    r = _main(capsys, "refine", s, "--budget", 4, "--batch", 2, "--backend", "serial",
              "--candidates", 300, "--json")
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["n_added"] == 4
    # bad input: exit 2, one line
    small = tmp_path / "small"
    _main(capsys, "sweep", tmp_path / "fb.toml", "--n", 2, "--out", small, "--backend",
          "serial", "--no-progress")
    (tmp_path / "q.csv").write_text("x1,zz\n0,0\n")
    cases = [
        (("fit", s, "--target", "nope"), "unknown column 'nope'"),
        (("fit", small), "need at least"),
        (("predict", s, tmp_path / "q.csv"), "unknown column 'zz'"),
        (("refine", s, "--budget", -1), "budget"),
    ]
    for args, text in cases:
        r = _main(capsys, *args)
        assert r.returncode == 2, (args, r.stderr)
        assert text in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr
    model_path(s).write_bytes(b"garbage")
    r = _chatter("predict", s, tmp_path / "p.csv")
    assert r.returncode == 2 and "corrupt" in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1, r.stderr


def _glass_flutter(*, k2, mu, c, glass):
    """Wet glass lowers the friction seen by the model: a categorical that shifts the boundary."""
    return tf.flutter_evaluator(k2=k2, mu=mu * (0.5 if glass == "wet" else 1.0), c=c)


def test_categorical_input_and_space_filling_subset(tmp_path):
    (tmp_path / "space.toml").write_text(
        FLUTTER_TOML + '[parameters.glass]\nkind = "categorical"\nchoices = ["dry", "wet"]\n'
    )
    space = doe.load_space(tmp_path / "space.toml")
    doe.run_sweep(space, doe.design_lhs(space, 40, seed=0), _glass_flutter, tmp_path / "s",
                  backend="serial", progress=False)
    sur, rep = fit_study(tmp_path / "s", "flutter_margin", n_restarts=1, n_max=30, n_hyper=20,
                         write=False)
    assert sur.info["n_hyper"] == 20 and not sur.info["hyperparameters_refit_per_fold"]
    assert sur.encoder.feature_names == ["k2", "mu", "c", "glass=dry", "glass=wet"]
    assert sur.info["n_train"] == 30 and sur.info["n_left_out"] == 10
    assert rep.extra_holdout["n"] == 10 and rep.extra_holdout["q2"] > 0.95
    pts = pd.DataFrame({"k2": [1.0, 1.0], "mu": [0.06, 0.06], "c": [0.1, 0.1],
                        "glass": ["dry", "wet"]})
    truth = [_glass_flutter(**r)["flutter_margin"] for r in pts.to_dict("records")]
    np.testing.assert_allclose(sur.predict(pts)["flutter_margin_mean"], truth, atol=5e-3)


def test_trusted_rows_is_one_rule_for_booleans_numbers_and_csv_strings():
    from surrogate.study import trusted_rows

    flags = pd.DataFrame({"converged": [True, False, 1, 0, 1.0, np.nan, "True", "false",
                                        "yes", None, np.True_, "maybe"]})
    assert trusted_rows(flags, ("converged",)).tolist() == [
        True, False, True, False, True, False, True, False, True, False, True, False]
    assert trusted_rows(flags, None).all()
    assert trusted_rows(flags, ("absent",)).all()  # a study without the flag trusts all
