"""The sweep runner: results against closed forms, backends agree, failures and hangs are
recorded, retries, crash isolation, resume, atomic parts, the manifest."""

from __future__ import annotations

import io
import json
import math
import os
from concurrent.futures import ThreadPoolExecutor

import doe_evaluators as ev
import numpy as np
import pandas as pd
import pytest
from doe_evaluators import TOY_SPACE

import doe
from chatter import InvalidParameter, StudyError
from doe import store
from doe.progress import Progress
from doe.space import ParameterSpace

SPACE = ParameterSpace.from_dict(TOY_SPACE)
XY = ParameterSpace.from_dict(
    {"parameters": {"x": {"bounds": [0.0, 1.0]}, "y": {"bounds": [-1.0, 1.0]}}}
)
LINE = pd.DataFrame({"x": np.linspace(0.05, 0.95, 10), "y": np.linspace(-0.5, 0.5, 10)})


def _closed_form(df: pd.DataFrame) -> np.ndarray:
    return np.sin(3 * df["x"]) + df["y"] ** 2 + df["k"] + (df["glass"] == "wet")


def _comparable(df: pd.DataFrame) -> pd.DataFrame:
    return df.drop(columns=[c for c in ("elapsed_s", "pid") if c in df.columns])


def test_serial_sweep_matches_the_closed_form_and_writes_a_manifest(tmp_path):
    design = doe.design_lhs(SPACE, 24, seed=3)
    study = doe.run_sweep(SPACE, design, ev.smooth, tmp_path / "s", backend="serial",
                          progress=False)
    res = doe.load_study(study.path)
    assert res["point_id"].tolist() == list(range(24))
    assert (res["status"] == "ok").all() and res["error"].isna().all()
    np.testing.assert_allclose(res["f"], _closed_form(res), rtol=0, atol=1e-12)
    labels = [f"k{k}-{g}" for k, g in zip(res["k"], res["glass"], strict=True)]
    assert res["label"].tolist() == labels
    m = study.manifest
    assert m["seed"] == 3 and m["design"]["quality"]["design"] == "lhs"
    assert m["evaluator"] == "doe_evaluators:smooth"
    assert m["environment"]["versions"]["numpy"] == np.__version__
    assert {"git_revision", "host", "cpu_count"} <= set(m["environment"])
    assert m["started_at"] and m["ended_at"] and m["runs"][-1]["state"] == "finished"
    assert set(m["timings"]["per_point_s"]) == {str(i) for i in range(24)}
    assert len(list((study.path / "results").glob("part-*.parquet"))) == 1  # compacted
    assert study.status() | {"rate_per_s": None} == {
        "path": str(study.path), "total": 24, "done": 24, "failed": 0, "pending": 0,
        "state": "finished", "rate_per_s": None, "eta_s": None, "idle_s": None}


def test_loky_on_two_cores_gives_the_serial_results_with_one_blas_thread(tmp_path):
    design = doe.design_lhs(SPACE, 16, seed=11)
    serial = doe.run_sweep(SPACE, design, ev.smooth, tmp_path / "a", backend="serial",
                           progress=False).results()
    loky = doe.run_sweep(SPACE, design, ev.smooth, tmp_path / "b", jobs=2, chunk_size=3,
                         progress=False).results()
    pd.testing.assert_frame_equal(_comparable(serial), _comparable(loky))
    assert set(serial["pid"]) == {os.getpid()} and os.getpid() not in set(loky["pid"])
    threads = doe.run_sweep(XY, LINE, ev.blas_threads, tmp_path / "c", jobs=2,
                            progress=False).results()
    assert (threads["max_threads"] == 1).all() and threads["pid"].nunique() <= 2


def test_joblib_parallel_on_loky_still_works_after_a_loky_sweep(tmp_path):
    # The loky pool is one per process: the demo runs its CEA stage with joblib.Parallel
    # right after its sweep, and a pool the sweep made with loky's own factory made that
    # call fail ('_ReusablePoolExecutor' object has no attribute '_temp_folder_manager').
    from joblib import Parallel, delayed

    doe.run_sweep(XY, LINE, ev.smooth, tmp_path / "a", jobs=2, progress=False)
    assert Parallel(n_jobs=2, backend="loky")(delayed(abs)(-k) for k in range(4)) == [0, 1, 2, 3]
    again = doe.run_sweep(XY, LINE, ev.smooth, tmp_path / "b", jobs=2, progress=False).results()
    assert (again["status"] == "ok").all()


def test_raising_and_hanging_points_are_recorded_and_the_rest_complete(tmp_path):
    study = doe.run_sweep(XY, LINE, ev.misbehaving, tmp_path / "s", jobs=2, timeout_s=1.0,
                          progress=False)
    res = study.results(include_meta=True)
    raising = res["x"].between(0.2, 0.4, inclusive="left")
    hanging = res["x"] >= 0.9
    assert raising.sum() == 2 and hanging.sum() == 1
    assert (res.loc[raising, "status"] == "failed").all()
    assert res.loc[raising, "error"].str.startswith("ValueError: toy model diverged").all()
    assert res.loc[hanging, "error"].str.contains("PointTimeout: exceeded the time limit").all()
    ok = ~(raising | hanging)
    assert (res.loc[ok, "status"] == "ok").all()
    np.testing.assert_allclose(res.loc[ok, "f"], res.loc[ok, "x"] + res.loc[ok, "y"])
    log = (study.path / store.LOG_FILE).read_text()
    assert log.count("ValueError: toy model diverged") == 2 and "PointTimeout" in log
    assert 'misbehaving\n    raise ValueError' in log  # the traceback, not only the message
    assert study.status()["failed"] == 3 and study.pending_ids() == res.loc[
        ~ok, "point_id"].tolist()
    # resume evaluates only the failed points; the finished ones are not repeated
    doe.run_sweep(XY, LINE, ev.smooth, study.path, backend="serial", resume=True,
                  progress=False)
    again = study.results(include_meta=True)
    assert (again["status"] == "ok").all()
    assert (again.loc[ok, "_run"] == 1).all() and (again.loc[~ok, "_run"] == 2).all()
    assert (again.loc[~ok, "attempts"] == 2).all() and (again.loc[ok, "attempts"] == 1).all()
    pd.testing.assert_frame_equal(again.loc[ok, res.columns], res.loc[ok])


def test_retries_recover_transient_failures(tmp_path):
    space = XY.with_fixed("marker_dir", str(tmp_path))
    res = doe.run_sweep(space, LINE.head(4), ev.flaky, tmp_path / "r", backend="serial",
                        retries=1, progress=False).results()
    assert (res["status"] == "ok").all() and (res["attempts"] == 2).all()
    space2 = XY.with_fixed("marker_dir", str(tmp_path / "m2"))
    (tmp_path / "m2").mkdir()
    res = doe.run_sweep(space2, LINE.head(4), ev.flaky, tmp_path / "r2", backend="serial",
                        progress=False).results()
    assert (res["status"] == "failed").all()
    assert (res["error"] == "RuntimeError: transient licence-server hiccup").all()


def test_a_point_that_kills_its_worker_fails_alone(tmp_path):
    res = doe.run_sweep(XY, LINE, ev.crashing, tmp_path / "s", jobs=2, progress=False).results()
    crashed = res["x"] >= 0.9
    assert res.loc[crashed, "error"].str.contains("EvaluatorCrashed.*SIGKILL").all()
    assert (res.loc[~crashed, "status"] == "ok").all() and len(res) == 10


def test_wrong_return_type_is_a_recorded_failure(tmp_path):
    res = doe.run_sweep(XY, LINE, ev.bad_return, tmp_path / "s", backend="serial",
                        progress=False).results()
    low = res["x"] < 0.5
    assert res.loc[low, "error"].str.contains("TypeError: evaluator returned list").all()
    assert (res.loc[~low, "status"] == "ok").all()


def test_mapping_style_evaluator_and_injected_executor(tmp_path):
    """fem.evaluate(parameters) style callables are adapted; ranges are checked first."""
    space = XY.with_fixed("k", 2)
    with ThreadPoolExecutor(2) as pool:
        res = doe.run_sweep(space, LINE, ev.by_mapping, tmp_path / "s", executor=pool,
                            progress=False).results()
    np.testing.assert_allclose(res["f"], res["x"] + res["y"])
    assert (res["n_inputs"] == 3).all()
    wide = ParameterSpace.from_dict({"parameters": {"x": {"bounds": [0.0, 2.0]}}})
    with pytest.raises(InvalidParameter, match=r"x: bounds \[0.0, 2.0\] outside"):
        doe.run_sweep(wide, pd.DataFrame({"x": [1.0]}), ev.by_mapping, tmp_path / "w")
    assert not (tmp_path / "w").exists()


def test_dask_local_cluster_gives_the_loky_results(tmp_path):
    pytest.importorskip("distributed")
    design = doe.design_lhs(SPACE, 12, seed=5)
    loky = doe.run_sweep(SPACE, design, ev.smooth, tmp_path / "l", jobs=2, progress=False)
    dask = doe.run_sweep(SPACE, design, ev.smooth, tmp_path / "d", jobs=2, backend="dask",
                         progress=False)
    pd.testing.assert_frame_equal(_comparable(loky.results()), _comparable(dask.results()))
    run = dask.manifest["runs"][-1]
    assert run["backend"] == "dask" and run["n_workers"] == 2 and run["local_cluster"]


def test_resume_refuses_a_different_design_and_an_existing_study(tmp_path):
    design = doe.design_lhs(XY, 6, seed=0)
    study = doe.run_sweep(XY, design, ev.smooth, tmp_path / "s", backend="serial",
                          progress=False)
    before = {p.name: p.stat().st_mtime_ns for p in study.path.rglob("*") if p.is_file()}
    with pytest.raises(StudyError, match="already exists; pass --resume"):
        doe.run_sweep(XY, design, ev.smooth, study.path, backend="serial")
    with pytest.raises(StudyError, match="resume: the design differs"):
        doe.run_sweep(XY, doe.design_lhs(XY, 6, seed=1), ev.smooth, study.path,
                      backend="serial", resume=True)
    with pytest.raises(StudyError, match="resume: the space differs"):
        doe.run_sweep(XY.with_fixed("k", 1), design, ev.smooth, study.path,
                      backend="serial", resume=True)
    assert before == {p.name: p.stat().st_mtime_ns for p in study.path.rglob("*") if p.is_file()}
    # a resume of a complete study evaluates nothing
    doe.run_sweep(XY, design, ev.misbehaving, study.path, backend="serial", resume=True,
                  progress=False)
    assert (study.results()["status"] == "ok").all() and study.manifest["runs"][-1][
        "n_planned"] == 0


def test_a_crash_while_writing_a_part_leaves_the_last_good_state(tmp_path, monkeypatch):
    design = doe.design_lhs(XY, 8, seed=0)
    study = doe.run_sweep(XY, design.head(4), ev.smooth, tmp_path / "s", backend="serial",
                          progress=False)
    good = study.results()
    parts = sorted(p.name for p in (study.path / "results").iterdir())

    def broken(self, path, **kw):  # write half a file, then die
        with open(path, "wb") as fh:
            fh.write(b"PAR1 half a parquet file")
        raise OSError("disk full")

    monkeypatch.setattr(pd.DataFrame, "to_parquet", broken)
    with pytest.raises(OSError, match="disk full"):
        store.write_part(study.path, good.assign(point_id=good["point_id"] + 100))
    monkeypatch.undo()
    assert sorted(p.name for p in (study.path / "results").iterdir()) == parts
    pd.testing.assert_frame_equal(study.results(), good)
    # stray temporary files of a SIGKILLed writer are ignored
    (study.path / "results" / ".part-000003.parquet.x.tmp").write_bytes(b"junk")
    pd.testing.assert_frame_equal(study.results(), good)


def test_add_points_extends_the_study(tmp_path):
    design = doe.design_lhs(XY, 8, seed=0)
    study = doe.run_sweep(XY, design, ev.smooth, tmp_path / "s", backend="serial",
                          progress=False)
    new = doe.extend_design(XY, study.design(), 4, seed=1)
    doe.add_points(study, new, ev.smooth, backend="serial", progress=False)
    res = study.results()
    assert res["point_id"].tolist() == list(range(12)) and (res["status"] == "ok").all()
    np.testing.assert_allclose(res["x"].iloc[8:], new["x"])
    assert study.manifest["design"]["n_points"] == 12


@pytest.mark.parametrize("kwargs, fragment", [
    ({"jobs": 0}, "jobs: expected a positive integer"),
    ({"backend": "mpi"}, "backend: expected one of"),
    ({"timeout_s": -1}, "timeout_s: expected a positive number"),
    ({"retries": -1}, "retries: expected an integer >= 0"),
    ({"chunk_size": 0}, "chunk_size: expected a positive integer"),
    ({"scheduler": "tcp://x:1"}, "scheduler: only used with backend 'dask'"),
])
def test_bad_runner_options_fail_before_anything_is_written(tmp_path, kwargs, fragment):
    with pytest.raises(InvalidParameter, match=fragment):
        doe.run_sweep(XY, LINE, ev.smooth, tmp_path / "s", **kwargs)
    assert not (tmp_path / "s").exists()


def test_progress_prints_rate_and_eta_lines_when_not_on_a_terminal():
    buf = io.StringIO()
    bar = Progress(3, stream=buf, label="sweep t", line_interval_s=0.0)
    for status in ("ok", "failed", "ok"):
        bar.update(status)
    bar.close()
    lines = buf.getvalue().splitlines()
    assert len(lines) == 4 and "\r" not in buf.getvalue()
    assert lines[-1].startswith("sweep t: 3/3 (ok 2, failed 1) ")
    assert "pt/" in lines[-1] and "ETA 0:00" in lines[-1]


def test_non_scalar_outputs_are_stored_as_json(tmp_path):
    def vector(*, x, y):
        return {"modes_hz": np.array([x, y]), "n": np.int64(2), "ok": True, "none": None}

    res = doe.run_sweep(XY, LINE.head(3), vector, tmp_path / "s", backend="serial",
                        progress=False).results()
    assert json.loads(res["modes_hz"].iloc[0]) == pytest.approx([LINE.x[0], LINE.y[0]])
    assert res["n"].tolist() == [2, 2, 2] and res["ok"].all()
    assert math.isnan(float("nan"))


def test_ishigami_through_the_pipeline_matches_its_closed_form_moments(tmp_path):
    """The demo space swept by the CLI's path (load_space -> design -> run_sweep -> load)."""
    from doe.analytic import ishigami, ishigami_moments

    space = doe.load_space(os.path.join(os.path.dirname(doe.__file__), "examples", "demo.toml"))
    design = doe.design_sobol(space, 1024, seed=0)
    res = doe.run_sweep(space, design, doe.import_callable(space.evaluator), tmp_path / "s",
                        backend="serial", progress=False).results()
    mean, var = ishigami_moments()
    assert res["y"].mean() == pytest.approx(mean, abs=0.05)
    assert res["y"].var() == pytest.approx(var, rel=0.03)
    row = res.iloc[7]
    assert row["y"] == ishigami(x1=row["x1"], x2=row["x2"], x3=row["x3"])["y"]


def test_busy_benchmark_evaluator_converges_to_the_dominant_eigenvalue():
    from doe.analytic import busy, busy_matrix

    params = {"x": 0.3, "y": -0.2}
    out = busy(size=48, n_iter=100, **params)
    assert out["lambda_max"] == pytest.approx(np.linalg.eigvalsh(busy_matrix(params, 48)[0])[-1],
                                              rel=1e-10)
    assert busy(size=48, n_iter=100, **params)["lambda_max"] == out["lambda_max"]


def test_dask_scheduler_address_path(tmp_path):
    distributed = pytest.importorskip("distributed")
    design = doe.design_lhs(XY, 6, seed=2)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=False,
                                  dashboard_address=None) as cluster:
        study = doe.run_sweep(XY, design, ev.smooth, tmp_path / "d", backend="dask",
                              scheduler=cluster.scheduler_address, timeout_s=30,
                              progress=False)
    res = study.results()
    np.testing.assert_allclose(res["f"], np.sin(3 * res["x"]) + res["y"] ** 2 + 1)
    run = study.manifest["runs"][-1]
    assert run["scheduler"] == cluster.scheduler_address and not run["local_cluster"]


def test_a_study_being_run_elsewhere_is_not_touched(tmp_path):
    design = doe.design_lhs(XY, 4, seed=0)
    study = doe.run_sweep(XY, design, ev.smooth, tmp_path / "s", backend="serial",
                          progress=False)
    with store.locked(study.path):
        with pytest.raises(StudyError, match="being run by another process"):
            doe.run_sweep(XY, design, ev.smooth, study.path, backend="serial", resume=True)
