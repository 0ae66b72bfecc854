"""The surrogate model file is data: rebuilt on load, never unpickled (issue 17)."""

import json
import os
import pickle

import numpy as np
import pandas as pd
import pytest
from scipy.stats import qmc

import doe
from chatter import StudyError
from surrogate import test_functions as tf
from surrogate.gp import GPSurrogate
from surrogate.model_file import gp_from_dict, gp_to_dict, kernel_from_dict
from surrogate.study import fit_study, load_surrogate, model_path

T = "instability_index"  # the target the dashboards show by default
TOML = """
[study]
name = "branin"
[parameters.x1]
bounds = [-5.0, 10.0]
[parameters.x2]
bounds = [0.0, 15.0]
[parameters.glass]
kind = "categorical"
choices = ["dry", "wet"]
"""


def _branin(*, x1, x2, glass):
    shift = 5.0 if glass == "wet" else 0.0
    return {"instability_index": float(tf.branin(np.array([[x1, x2]]))[0]) + shift}


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    root = tmp_path_factory.mktemp("mf")
    (root / "space.toml").write_text(TOML)
    space = doe.load_space(root / "space.toml")
    doe.run_sweep(space, doe.design_lhs(space, 30, seed=0), _branin, root / "s",
                  backend="serial", progress=False)
    fit_study(root / "s", T, n_restarts=1)
    return root / "s"


class _Payload:
    """What an attacker would put in a model file: unpickling it creates ``marker``."""

    def __init__(self, marker):
        self.marker = str(marker)

    def __reduce__(self):
        return (os.mkdir, (self.marker,))


def _main(capsys, *args):
    from studies.cli import main

    rc = main([str(a) for a in args])
    out = capsys.readouterr()
    return rc, out.out, out.err


def test_a_crafted_pickle_where_a_model_is_expected_is_never_unpickled(study, tmp_path, capsys):
    marker = tmp_path / "pwned"
    evil = pickle.dumps({"format": "chatter-surrogate/1", "surrogate": _Payload(marker)})
    folder = study / "surrogates"
    saved = {p: p.read_bytes() for p in folder.iterdir()}
    (tmp_path / "p.csv").write_text("x1,x2,glass\n0,5,dry\n")
    commands = (("predict", study, tmp_path / "p.csv", "--target", T),
                ("dashboard", "surrogate", study, "--out", tmp_path / "a.html"),
                ("dashboard", "study", study, "--out", tmp_path / "b.html"))
    try:
        # where older versions stored the model (and read it with joblib.load)
        for p in folder.glob(f"{T}.*"):
            if not p.name.endswith(".validation.json"):
                p.unlink()
        (folder / f"{T}.joblib").write_bytes(evil)
        for args in commands:
            rc, _, err = _main(capsys, *args)
            assert not marker.exists(), args
            if args[0] == "predict":
                assert rc == 2 and "refit" in err and len(err.strip().splitlines()) == 1
        # where this version stores it
        model_path(study, T).write_bytes(evil)
        for args in commands:
            rc, _, err = _main(capsys, *args)
            assert not marker.exists(), args
            if args[1] != "study":  # the study page shows the rest and logs the refusal
                assert rc == 2 and "pickles are never loaded" in err, err
        with pytest.raises(StudyError, match="pickles are never loaded"):
            load_surrogate(model_path(study, T))
        assert not marker.exists()
    finally:
        for p in folder.iterdir():
            p.unlink()
        for p, data in saved.items():
            p.write_bytes(data)


def test_model_file_round_trip_reproduces_predictions(study):
    sur = load_surrogate(model_path(study, T))
    data = json.loads(model_path(study, T).read_text())
    assert data["model"]["kind"] == "gp" and "X" in data["model"]
    pts = pd.DataFrame({"x1": [0.0, 9.5, -4.0], "x2": [5.0, 1.0, 14.0],
                        "glass": ["dry", "wet", "wet"]})
    again, _ = fit_study(study, T, n_restarts=1, run_validation=False, write=False)
    np.testing.assert_allclose(sur.predict(pts).iloc[:, 3:], again.predict(pts).iloc[:, 3:],
                               rtol=1e-9, atol=1e-9)
    assert sur.model.hyperparameters() == again.model.hyperparameters()


@pytest.mark.parametrize("family, trend, transform", [
    ("matern32", "constant", "none"), ("matern52", "linear", "asinh"), ("rbf", "linear", "none"),
])
def test_every_kernel_family_and_trend_round_trips(family, trend, transform):
    B = np.array(tf.BRANIN_BOUNDS)
    X = qmc.scale(qmc.LatinHypercube(d=2, seed=3).random(25), *B.T)
    m = GPSurrogate(bounds=B, kernel_family=family, trend=trend, target_transform=transform,
                    n_restarts_optimizer=0).fit(X, tf.branin(X) - 50.0)
    back = gp_from_dict(json.loads(json.dumps(gp_to_dict(m))))
    Xt = qmc.scale(qmc.LatinHypercube(d=2, seed=4).random(200), *B.T)
    for a, b in zip(m.predict(Xt, return_std=True), back.predict(Xt, return_std=True),
                    strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-10, atol=1e-10 * np.ptp(a))
    assert back.kernel_family_ == family and back.trend_ == trend
    assert back.get_params()["kernel_family"] == family and back.optimizer == "fmin_l_bfgs_b"


def test_only_allow_listed_kernels_and_matching_data_are_rebuilt(study, tmp_path):
    with pytest.raises(StudyError, match="not an allowed kernel"):
        kernel_from_dict({"kernel": "posix.system", "params": {"command": "true"}})
    with pytest.raises(StudyError, match="not an allowed kernel"):
        kernel_from_dict({"kernel": "Sum", "k1": {"kernel": "ExpSineSquared"},
                          "k2": {"kernel": "WhiteKernel"}})
    data = json.loads(model_path(study, T).read_text())
    data["model"]["y"][0] += 1.0  # edited training data: the recorded hash no longer matches
    bad = tmp_path / f"{T}.model.json"
    bad.write_text(json.dumps(data))
    with pytest.raises(StudyError, match="hash"):
        load_surrogate(bad)
