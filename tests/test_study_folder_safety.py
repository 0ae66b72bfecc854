"""A study folder is safe to hand around and to resume (issue 17): parts carry their
study's identity, bad outputs are failed rows with the reason, leftovers of killed runs are
removed by the next run, and every bad input is one line with exit status 2.

Each test reproduces one finding of the issue with the analytic test evaluators."""

from __future__ import annotations

import ctypes
import json
import logging
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import doe_evaluators as ev
import pandas as pd
import pytest

import doe
from chatter import StudyError
from chatter.atomic import host_tag
from doe import store
from doe._environment import pid_alive
from doe.space import ParameterSpace
from studies.cli import main
from studies.commands._backend_args import FEM_TIME_LIMIT_S, default_timeout_s

TESTS = Path(__file__).resolve().parent
CHATTER = [sys.executable, "-m", "studies"]
ENV = {**os.environ, "PYTHONPATH": os.pathsep.join([str(TESTS), os.environ.get("PYTHONPATH", "")])}
XY = ParameterSpace.from_dict(
    {"parameters": {"x": {"bounds": [0.0, 1.0]}, "y": {"bounds": [-1.0, 1.0]}}}
)
SPACE_TOML = """
[study]
evaluator = "doe_evaluators:smooth"
[parameters.x]
bounds = [0.0, 1.0]
[parameters.y]
bounds = [-1.0, 1.0]
"""


def _sweep(path: Path, evaluate=ev.smooth, n: int = 12, seed: int = 0, space=XY, **kw):
    return doe.run_sweep(space, doe.design_lhs(space, n, seed=seed), evaluate, path,
                         backend="serial", progress=False, **kw)


def _files(root: Path) -> dict[Path, bytes]:
    return {p: p.read_bytes() for p in root.rglob("*") if p.is_file()}


def _cli(capsys, *args) -> tuple[int, str, str]:
    try:
        rc = main([str(a) for a in args])
    except SystemExit as exc:  # argparse usage errors
        rc = exc.code
    out, err = capsys.readouterr()
    return rc, out, err


def _one_line(rc: int, err: str, fragment: str) -> None:
    assert rc == 2, err
    assert err.count("\n") == 1 and err.startswith("chatter") and fragment in err, err
    assert "Traceback" not in err


# -- study identity -----------------------------------------------------------------------
def test_a_part_copied_in_from_another_study_is_named_and_never_used(tmp_path, caplog):
    a = _sweep(tmp_path / "a")
    mine = a.results()
    # same space, same design, another evaluator: only the study identity tells them apart
    b = _sweep(tmp_path / "b", evaluate=ev.by_mapping)
    # another design (seed): foreign parameters under the same point ids
    c = _sweep(tmp_path / "c", seed=7)
    for i, other in enumerate((b, c)):
        (part,) = (other.path / "results").glob("part-*.parquet")
        shutil.copy(part, a.path / "results" / f"part-00009{i}.parquet")
    with caplog.at_level(logging.WARNING, logger="doe.store"):
        pd.testing.assert_frame_equal(doe.load_study(a.path), mine)
    (line,) = [r.getMessage() for r in caplog.records]
    assert "2 results part(s) not used" in line and "written by another study" in line
    assert "part-000090.parquet" in line and "part-000091.parquet" in line
    assert a.status()["done"] == 12 and a.pending_ids() == []
    # a resume holds the lock: it sets them aside, evaluates nothing, keeps 12 own points
    again = doe.run_sweep(XY, doe.design_lhs(XY, 12, seed=0), ev.smooth, a.path,
                          backend="serial", resume=True, progress=False)
    assert sorted(p.name for p in (a.path / "rejected").iterdir()) == [
        "part-000090.parquet", "part-000091.parquet"]
    assert again.manifest["runs"][-1]["n_planned"] == 0
    pd.testing.assert_frame_equal(again.results(), mine)


def test_a_part_of_a_study_without_identity_is_checked_on_its_values(tmp_path, caplog):
    """Studies made before parts had an identity: a foreign part is still caught by its
    parameter values (13 of 30 rows carried foreign parameters, issue 17)."""
    a = _sweep(tmp_path / "a", n=30)
    c = _sweep(tmp_path / "c", n=13, seed=3)
    for study in (a, c):  # make both "old": no study id in the manifest or the parts
        manifest = study.manifest
        del manifest["study_id"]
        store.write_manifest(study.path, manifest)
        for part in (study.path / "results").glob("part-*.parquet"):
            df = pd.read_parquet(part)
            df.attrs = {}
            df.to_parquet(part, index=False)
    mine = a.results()
    (part,) = (c.path / "results").glob("part-*.parquet")
    shutil.copy(part, a.path / "results" / "part-000099.parquet")
    with caplog.at_level(logging.WARNING, logger="doe.store"):
        pd.testing.assert_frame_equal(doe.load_study(a.path), mine)
    assert "foreign parameters" in caplog.text


@pytest.mark.parametrize("damage", ["garbage", "truncated", "empty"])
def test_a_damaged_part_is_set_aside_and_its_points_run_again(tmp_path, damage, caplog):
    study = _sweep(tmp_path / "s", chunk_size=4)
    study = doe.run_sweep(XY, doe.design_lhs(XY, 12, seed=0), ev.smooth, study.path,
                          backend="serial", resume=True, progress=False)
    (part,) = (study.path / "results").glob("part-*.parquet")
    data = part.read_bytes()
    part.write_bytes({"garbage": b"PAR1 not a parquet file", "truncated": data[: len(data) // 2],
                      "empty": b""}[damage])
    with caplog.at_level(logging.WARNING, logger="doe.store"):
        assert len(doe.load_study(study.path)) == 0
        assert study.status()["pending"] == 12
    assert "unreadable Parquet" in caplog.text
    again = doe.run_sweep(XY, doe.design_lhs(XY, 12, seed=0), ev.smooth, study.path,
                          backend="serial", resume=True, progress=False)
    assert again.results()["point_id"].tolist() == list(range(12))
    assert [p.name for p in (study.path / "rejected").iterdir()] == [part.name]


@pytest.mark.parametrize("damage", ["garbage", "truncated", "empty"])
def test_a_damaged_design_is_one_line_for_every_reader(tmp_path, capsys, damage):
    study = _sweep(tmp_path / "s")
    design = study.path / store.DESIGN_FILE
    data = design.read_bytes()
    design.write_bytes({"garbage": b"PAR1 junk", "truncated": data[: len(data) // 2],
                        "empty": b""}[damage])
    with pytest.raises(StudyError, match="design.parquet: unreadable"):
        doe.load_study(study.path)
    before = _files(study.path)
    for args in (("status", study.path), ("fit", study.path, "--target", "f"),
                 ("dashboard", "sweep", study.path, "--out", tmp_path / "d.html")):
        rc, _, err = _cli(capsys, *args)
        _one_line(rc, err, "design.parquet: unreadable")
    assert _files(study.path) == before and not (tmp_path / "d.html").exists()


# -- outputs ------------------------------------------------------------------------------
def test_nan_inf_and_missing_outputs_are_failed_rows_with_the_reason(tmp_path):
    design = pd.DataFrame({"x": [0.1, 0.4, 0.7, 0.9], "y": [0.0, 0.0, 0.0, 0.5]})
    res = doe.run_sweep(XY, design, ev.non_finite, tmp_path / "s", backend="serial",
                        progress=False).results()
    assert res["status"].tolist() == ["failed", "failed", "failed", "ok"]
    assert res["error"].tolist()[:3] == [
        "InvalidOutput: output 'f' is nan, not a finite number",
        "InvalidOutput: output 'f' is inf, not a finite number",
        "InvalidOutput: output 'f' missing or None (the evaluator declares f)",
    ]
    # an evaluator that does not declare its outputs can still be told what is required
    res = doe.run_sweep(XY, design.tail(1), ev.smooth, tmp_path / "t", backend="serial",
                        progress=False, outputs=("f", "g")).results()
    assert res["error"].iloc[0] == (
        "InvalidOutput: output 'g' missing or None (the evaluator declares f, g)")


def test_an_output_named_like_a_path_fails_and_fit_writes_only_inside_the_study(
        tmp_path, capsys):
    study = _sweep(tmp_path / "deep" / "er" / "s", evaluate=ev.traversal)
    res = study.results()
    assert (res["status"] == "failed").all()
    assert res["error"].str.startswith("InvalidOutput: output name '../../../x'").all()
    good = _sweep(tmp_path / "deep" / "er" / "g", n=16)
    before = {p for p in tmp_path.rglob("*")}
    for target in ("../../../x", "../x", "/tmp/x", "x/y", ""):
        rc, _, err = _cli(capsys, "fit", good.path, "--target", target)
        _one_line(rc, err, "--target")
        assert "is not a column name" in err
    assert {p for p in tmp_path.rglob("*")} == before  # nothing written anywhere


def test_fit_refuses_an_input_as_target_and_a_nan_threshold(tmp_path, capsys):
    study = _sweep(tmp_path / "s", n=16)
    before = _files(study.path)
    rc, _, err = _cli(capsys, "fit", study.path, "--target", "x")
    _one_line(rc, err, "--target: 'x' is an input of the study, not an output")
    for value in ("nan", "inf", "-inf"):
        rc, _, err = _cli(capsys, "fit", study.path, "--target", "f", f"--threshold={value}")
        _one_line(rc, err, "--threshold: expected a finite number")
    rc, _, err = _cli(capsys, "refine", study.path, "--budget", "2", "--target", "f",
                      "--threshold", "nan", "--evaluator", "doe_evaluators:smooth")
    _one_line(rc, err, "--threshold: expected a finite number")
    assert _files(study.path) == before


def test_a_keyboard_interrupt_from_the_evaluator_is_a_failed_point(tmp_path):
    design = pd.DataFrame({"x": [0.1, 0.6, 0.3, 0.9], "y": [0.0, 0.1, 0.2, 0.3]})
    for backend in ("serial", "loky"):
        study = doe.run_sweep(XY, design, ev.interrupting, tmp_path / backend, backend=backend,
                              jobs=2, progress=False)
        res = study.results()
        assert res["status"].tolist() == ["failed", "ok", "failed", "ok"], backend
        assert res.loc[0, "error"].startswith("KeyboardInterrupt: raised by the model")
        assert study.manifest["runs"][-1]["state"] == "finished"
    # a resume runs them again (and they fail again): the study is not stuck
    again = doe.run_sweep(XY, design, ev.interrupting, tmp_path / "serial", backend="serial",
                          resume=True, progress=False)
    assert again.manifest["runs"][-1]["state"] == "finished"
    assert again.results()["attempts"].tolist() == [2, 1, 2, 1]


@pytest.mark.parametrize("timeout_s", [None, 60.0])
def test_a_real_interrupt_still_stops_a_serial_sweep(tmp_path, timeout_s):
    """Ctrl-C during a serial evaluation stops the sweep (it is not a failed point), with
    the call made in this process or in its forked time-limited child."""
    space = XY.with_fixed("delay_s", 1.0)
    out = tmp_path / "s"
    proc = subprocess.Popen(
        [sys.executable, "-c",
         "import doe, doe_evaluators as ev\n"
         "from doe.space import ParameterSpace\n"
         f"space = ParameterSpace.from_dict({space.to_dict()!r})\n"
         "design = doe.design_lhs(space, 6, seed=0)\n"
         f"doe.run_sweep(space, design, ev.slow, {str(out)!r}, backend='serial',"
         f" timeout_s={timeout_s!r}, chunk_size=1, progress=False)\n"],
        env=ENV, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and not list((out / "results").glob("part-*")):
        time.sleep(0.02)  # the first point is stored: the second one's call has begun
    time.sleep(0.1)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode != 0 and "KeyboardInterrupt" in err
    study = doe.open_study(out)
    assert study.manifest["runs"][-1]["state"] == "interrupted"
    res = study.results()
    assert 1 <= len(res) < 6 and (res["status"] == "ok").all()  # no point failed by it


# -- leftovers of killed runs -------------------------------------------------------------
def _dead_pid() -> int:
    proc = subprocess.Popen(["true"])
    proc.wait()
    return proc.pid


def test_temporary_files_of_killed_runs_are_removed_by_the_next_run(tmp_path, caplog):
    study = _sweep(tmp_path / "s")
    dead, tag = _dead_pid(), host_tag()
    stale = [
        study.path / "results" / f".part-000004.parquet.a1b2c3.{tag}-{dead}.tmp",
        study.path / f".manifest.json.x9y8z7.{tag}-{dead}.tmp",
        study.path / "surrogates" / f".f.joblib.qwerty.{tag}-{dead}.tmp",
        tmp_path / f".s.k2j3h4.{tag}-{dead}.tmp",  # the half-made study of a killed sweep
    ]
    old = study.path / "results" / ".part-000005.parquet.untagged.tmp"  # before the tags
    live = study.path / "results" / f".part-000006.parquet.live.{tag}-1.tmp"  # pid 1 lives
    for p in [*stale, old, live]:
        p.parent.mkdir(exist_ok=True)
        if p.name.startswith(".s."):
            p.mkdir()
            (p / "manifest.json").write_text("{}")
        else:
            p.write_bytes(b"half")
    os.utime(old, (time.time() - 3600, time.time() - 3600))
    with caplog.at_level(logging.WARNING, logger="doe.store"):
        doe.run_sweep(XY, doe.design_lhs(XY, 12, seed=0), ev.smooth, study.path,
                      backend="serial", resume=True, progress=False)
    assert not any(p.exists() for p in [*stale, old]) and live.exists()
    (line,) = [r.getMessage() for r in caplog.records]
    assert "removed 5 temporary file(s) left by an interrupted run" in line
    # fit cleans too (its own folder included), before it writes
    caplog.clear()
    extra = study.path / "surrogates" / f".f.validation.json.abc.{tag}-{dead}.tmp"
    extra.write_bytes(b"half")
    with caplog.at_level(logging.WARNING, logger="doe.store"):
        from surrogate.study import fit_study

        fit_study(study.path, "f", n_restarts=0, run_validation=False)
    assert not extra.exists() and "removed 1 temporary file(s)" in caplog.text


def _children(pid: int) -> set[int]:
    """Every process descending from ``pid`` (from /proc)."""
    parents: dict[int, int] = {}
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        parents[int(stat.parent.name)] = int(fields[1])
    out, frontier = set(), {pid}
    while frontier:
        frontier = {c for c, p in parents.items() if p in frontier} - out
        out |= frontier
    return out


def test_loky_workers_of_a_killed_sweep_exit_even_before_their_first_task(tmp_path):
    space = tmp_path / "s.toml"
    space.write_text(SPACE_TOML.replace("smooth", "slow") + "[fixed]\ndelay_s = 30.0\n")
    proc = subprocess.Popen([*CHATTER, "sweep", str(space), "--n", "1", "--out",
                             str(tmp_path / "o"), "--jobs", "2", "--no-progress"],
                            env=ENV, start_new_session=True, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 60
        workers: set[int] = set()
        while time.monotonic() < deadline:  # two loky workers (one idle) and the point
            workers = {p for p in _children(proc.pid)
                       if "LokyProcess" in Path(f"/proc/{p}/cmdline").read_bytes().decode(
                           errors="replace")} if proc.poll() is None else set()
            if len(workers) == 2:
                break
            time.sleep(0.05)
        assert len(workers) == 2
        family = _children(proc.pid)
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(10)
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline and any(pid_alive(p) for p in family):
            time.sleep(0.1)
        assert not [p for p in family if pid_alive(p)]
    finally:
        try:
            os.killpg(proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass


def test_status_eta_grows_while_a_point_hangs(tmp_path):
    study = _sweep(tmp_path / "s", n=20)
    manifest = study.manifest
    now = time.time()
    manifest["runs"].append({"kind": "resume", "state": "running", "host": os.uname().nodename,
                             "pid": os.getpid(), "started_unix": now - 100,
                             "updated_unix": now - 90, "n_finished": 10, "n_planned": 20})
    store.write_manifest(study.path, manifest)
    status = study.status()
    # 10 points in 100 s so far, not 10 in the first 10 s: the ETA is not stale
    assert status["rate_per_s"] == pytest.approx(0.1, rel=0.05)
    assert status["eta_s"] == pytest.approx(100, rel=0.05)
    assert status["idle_s"] == pytest.approx(90, abs=5)


def test_the_default_time_limit_is_at_the_evaluators_scale(tmp_path, capsys):
    wiper = doe.load_space(Path(doe.__file__).parent / "examples" / "wiper.toml")
    assert default_timeout_s("fem", wiper) == FEM_TIME_LIMIT_S["coarse"] == 600.0
    assert default_timeout_s("fem:evaluate", wiper.with_fixed("fidelity", "fine")) == 2400.0
    assert default_timeout_s("doe_evaluators:smooth", XY) == 3600.0
    space = tmp_path / "s.toml"
    space.write_text(SPACE_TOML)
    assert _cli(capsys, "sweep", space, "--n", "4", "--out", tmp_path / "a", "--backend",
                "serial", "--no-progress")[0] == 0
    assert doe.open_study(tmp_path / "a").manifest["runs"][-1]["timeout_s"] == 3600.0
    assert _cli(capsys, "sweep", space, "--n", "4", "--out", tmp_path / "b", "--backend",
                "serial", "--no-progress", "--timeout-s", "none")[0] == 0
    assert doe.open_study(tmp_path / "b").manifest["runs"][-1]["timeout_s"] is None


# -- one line, exit 2, nothing written ----------------------------------------------------
@pytest.mark.parametrize("args, fragment", [
    (["--n", "1000000000000"], "--n: expected at most 1000000 points"),
    (["--n", "8", "--seed", "-1"], "--seed: expected an integer 0..4294967295, got -1"),
    (["--n", "8", "--seed", "4294967296"], "--seed: expected an integer 0..4294967295"),
    (["--design", "grid", "--n", "1000000000"], "at most 1000000"),
])
def test_huge_or_negative_design_inputs_are_one_line(tmp_path, capsys, args, fragment):
    space = tmp_path / "s.toml"
    space.write_text(SPACE_TOML)
    rc, _, err = _cli(capsys, "sweep", space, "--out", tmp_path / "o", *args)
    _one_line(rc, err, fragment)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["s.toml"]


def test_synthesize_onto_a_folder_is_one_line(tmp_path, capsys):
    rc, _, err = _cli(capsys, "synthesize", "--conditions", "default", "--out", tmp_path)
    _one_line(rc, err, "is a folder; expected the name of a file")
    assert list(tmp_path.iterdir()) == []


def test_two_new_sweeps_on_one_out_one_wins_the_other_is_one_line(tmp_path, capsys,
                                                                    monkeypatch):
    """The race of two sweeps started at once: the second finishes preparing its study
    after the first created the folder (simulated at exactly that moment)."""
    space = tmp_path / "s.toml"
    space.write_text(SPACE_TOML)
    out = tmp_path / "o"
    real = store.atomic_write_json
    raced: list[bool] = []

    def other_sweep_wins(path, obj):  # the last write before the rename into place
        real(path, obj)
        if Path(path).name == store.MANIFEST_FILE and not raced:
            raced.append(True)
            _sweep(out, n=4)

    monkeypatch.setattr(store, "atomic_write_json", other_sweep_wins)
    rc, _, err = _cli(capsys, "sweep", space, "--n", "4", "--out", out, "--backend", "serial",
                      "--no-progress")
    _one_line(rc, err, "was created by another process while this one prepared it")
    monkeypatch.undo()
    assert doe.open_study(out).status()["done"] == 4  # the winner's study, intact
    assert sorted(p.name for p in tmp_path.iterdir()) == ["o", "s.toml"]  # no temp left


def _without_dac_override() -> None:
    """preexec_fn: as root, give up the capability to ignore file permissions (so a
    read-only folder is read-only for this process too)."""
    libc = ctypes.CDLL(None, use_errno=True)
    for cap in (1, 2):  # CAP_DAC_OVERRIDE, CAP_DAC_READ_SEARCH
        if libc.prctl(24, cap, 0, 0, 0) != 0:  # PR_CAPBSET_DROP
            raise OSError(ctypes.get_errno(), "prctl(PR_CAPBSET_DROP)")


def test_a_read_only_study_is_one_line_for_resume_and_fit():
    root = Path(tempfile.mkdtemp(prefix="chatter-ro-"))
    try:
        space = root / "s.toml"
        space.write_text(SPACE_TOML)
        out = root / "study"
        study = doe.run_sweep(doe.load_space(space), doe.design_lhs(doe.load_space(space), 16,
                                                                      seed=0),
                              ev.smooth, out, backend="serial", progress=False)
        (part,) = (study.path / "results").glob("part-*.parquet")
        part.unlink()  # nothing done: a resume would have all 16 points to evaluate
        for p in [out, *out.rglob("*")]:
            p.chmod(0o555 if p.is_dir() else 0o444)
        before = _files(out)
        preexec = _without_dac_override if os.geteuid() == 0 else None
        for args in (["sweep", str(space), "--n", "16", "--out", str(out), "--resume"],
                     ["fit", str(out), "--target", "f"]):
            r = subprocess.run([*CHATTER, *args], env=ENV, capture_output=True, text=True,
                               timeout=120, preexec_fn=preexec)
            _one_line(r.returncode, r.stderr, "read-only")
        assert _files(out) == before
    finally:
        for p in [root, *root.rglob("*")]:
            if p.is_dir():
                p.chmod(0o755)
        shutil.rmtree(root)


def test_corrupt_and_foreign_parts_are_named_by_the_cli_in_one_line(tmp_path):
    a = _sweep(tmp_path / "a")
    (a.path / "results" / "part-000077.parquet").write_bytes(b"junk")
    r = subprocess.run([*CHATTER, "status", str(a.path), "--json"], env=ENV,
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 0 and json.loads(r.stdout)["done"] == 12
    (line,) = r.stderr.splitlines()
    assert "part-000077.parquet: unreadable Parquet" in line


def test_parts_record_the_study_identity(tmp_path):
    study = _sweep(tmp_path / "s")
    (part,) = (study.path / "results").glob("part-*.parquet")
    meta = pd.read_parquet(part).attrs["chatter_part"]
    assert meta["study_id"] == study.manifest["study_id"] and len(meta["study_id"]) == 32
    assert meta["n_points"] == 12
    design = study.design()
    assert meta["design_sha256"] == store.design_sha256(design, ["x", "y"])
    # the hash depends on the rows, not on the table's order
    assert store.design_sha256(design.iloc[::-1], ["x", "y"]) == meta["design_sha256"]
    moved = design.assign(x=design["x"] + 1e-9)
    assert store.design_sha256(moved, ["x", "y"]) != meta["design_sha256"]
