"""``chatter sweep`` and ``chatter status``: crash safety under SIGKILL, resume, one-line
errors with exit status 2 and no half-made study directory."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import doe_evaluators as ev
import pandas as pd
import pytest

import doe
from doe._environment import pid_alive
from studies.cli import main

TESTS = Path(__file__).resolve().parent
CHATTER = [sys.executable, "-m", "studies"]
ENV = {**os.environ, "PYTHONPATH": os.pathsep.join([str(TESTS), os.environ.get("PYTHONPATH", "")])}

SLOW_TOML = """
[study]
evaluator = "doe_evaluators:slow"
[parameters.x]
bounds = [0.0, 1.0]
[parameters.y]
bounds = [-1.0, 1.0]
[parameters.glass]
choices = ["dry", "wet"]
[fixed]
delay_s = 0.1
"""


def _write(path: Path, text: str) -> Path:
    path.write_text(text)
    return path


def _kill_group(proc: subprocess.Popen) -> None:
    """Clean-up: the session we started (workers included), by its id."""
    try:
        os.killpg(proc.pid, signal.SIGKILL)
    except ProcessLookupError:
        pass


def test_sigkill_mid_sweep_then_resume_gives_the_uninterrupted_results(tmp_path):
    space_file = _write(tmp_path / "slow.toml", SLOW_TOML)
    out = tmp_path / "study"
    n = 30
    cmd = [*CHATTER, "sweep", str(space_file), "--n", str(n), "--out", str(out), "--seed", "5",
           "--chunk-size", "2", "--jobs", "2", "--no-progress"]
    proc = subprocess.Popen(cmd, env=ENV, start_new_session=True, stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE)
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and proc.poll() is None:
            if len(list((out / "results").glob("part-*.parquet"))) >= 3:
                break
            time.sleep(0.02)
        assert proc.poll() is None, "the sweep ended before it could be killed"
        os.kill(proc.pid, signal.SIGKILL)  # the sweep process only, as a crash would
        proc.wait(10)
    finally:
        stderr = proc.stderr.read().decode() if proc.stderr else ""
        proc.stderr.close()
    assert proc.returncode == -signal.SIGKILL, stderr
    before = doe.open_study(out).results(include_meta=True)
    assert 6 <= len(before) < n and before["point_id"].is_unique
    status = doe.open_study(out).status()
    assert status["done"] == len(before) and status["pending"] == n - len(before)
    assert status["state"] == "stopped"
    # resume with no design flags: they are read back from the manifest
    r = subprocess.run([*CHATTER, "sweep", str(space_file), "--out", str(out), "--resume",
                        "--no-progress", "--json"], env=ENV, capture_output=True, text=True,
                       timeout=120)
    _kill_group(proc)
    assert r.returncode == 0, r.stderr
    summary = json.loads(r.stdout)
    assert summary["done"] == n and summary["pending"] == 0
    after = doe.open_study(out).results(include_meta=True)
    assert after["point_id"].tolist() == list(range(n))  # exactly N distinct points
    # nothing finished before the kill was evaluated again
    kept = after.set_index("point_id").loc[before["point_id"]]
    assert (kept["_run"] == 1).all() and (kept["_finished_at"].to_numpy()
                                          == before["_finished_at"].to_numpy()).all()
    assert set(after["_run"]) == {1, 2}
    # the killed sweep's workers exited on their own (watchdog), not left computing
    old_workers = {int(w.split(":")[1]) for w in before["_worker"]}
    time.sleep(1.5)
    assert not [p for p in old_workers if pid_alive(p)]
    # identical to an uninterrupted run with the same seed
    space = doe.load_space(space_file)
    with ThreadPoolExecutor(8) as pool:
        ref = doe.run_sweep(space, doe.design_lhs(space, n, seed=5), ev.slow, tmp_path / "ref",
                            executor=pool, progress=False).results()
    pd.testing.assert_frame_equal(doe.load_study(out).drop(columns="elapsed_s"),
                                  ref.drop(columns="elapsed_s"))


GOOD = """
[study]
evaluator = "doe.analytic:ishigami"
[parameters.x1]
bounds = [-3.0, 3.0]
[parameters.x2]
bounds = [-3.0, 3.0]
[parameters.x3]
bounds = [-3.0, 3.0]
"""

BAD_INPUTS = {
    "missing space file": ("{missing}", [], "not found"),
    "invalid TOML": ("[parameters.x1\n", [], "invalid TOML"),
    "reversed bounds": (GOOD.replace("[-3.0, 3.0]", "[3.0, -3.0]", 1), [], "reversed bounds"),
    "empty bounds": (GOOD.replace("[-3.0, 3.0]", "[1.0, 1.0]", 1), [], "empty range"),
    "wrong type": (GOOD.replace("[-3.0, 3.0]", '[-3.0, "3"]', 1), [], "must be a number"),
    "unknown parameter": (GOOD + "[parameters.x4]\nbounds = [0, 1]\n", [],
                          "x4: unknown parameter"),
    "outside what the model accepts": (GOOD.replace("[-3.0, 3.0]", "[-4.0, 4.0]", 1), [],
                                       "outside the accepted range"),
    "unknown key": (GOOD + "colour = 1\n", [], "unknown key(s) colour"),
    "n not positive": (GOOD, ["--n", "0"], "--n: expected a positive integer"),
    "n missing": (GOOD, ["--n", None], "--n: required"),
    "jobs zero": (GOOD, ["--jobs", "0"], "--jobs: expected a positive integer"),
    "sobol not power of two": (GOOD, ["--design", "sobol", "--n", "20"], "use 16 or 32"),
    "unknown design": (GOOD, ["--design", "halton"], "invalid choice: 'halton'"),
    "negative timeout": (GOOD, ["--timeout-s", "-1"], "--timeout-s: expected a positive"),
    "scheduler without dask": (GOOD, ["--backend", "loky", "--scheduler", "tcp://h:8786"],
                               "only used with"),
    "unimportable evaluator": (GOOD, ["--evaluator", "no_such_mod:f"], "cannot import module"),
    "malformed evaluator": (GOOD, ["--evaluator", "just-a-name"], "expected MODULE:FUNCTION"),
    "fidelity on a free parameter": (
        GOOD.replace("[parameters.x3]", "[parameters.fidelity]\nchoices = ['a', 'b']\n"
                     "[parameters.x3]"), ["--fidelity", "fine"], "fidelity: is a free parameter"),
}


@pytest.mark.parametrize("case", list(BAD_INPUTS))
def test_bad_input_exits_2_with_one_line_and_no_study_directory(tmp_path, capsys, case):
    text, extra, fragment = BAD_INPUTS[case]
    space = tmp_path / "space.toml"
    if text == "{missing}":
        space = tmp_path / "missing.toml"
    else:
        space.write_text(text)
    out = tmp_path / "study"
    args = ["sweep", str(space), "--out", str(out), "--no-progress", "--n", "8"]
    if extra[:2] == ["--n", None]:
        args = args[:-2]
        extra = []
    try:
        rc = main(args + extra)
    except SystemExit as exc:  # argparse usage errors exit from inside parse_args
        rc = exc.code
    err = capsys.readouterr().err
    assert rc == 2
    assert err.count("\n") == 1 and err.startswith("chatter") and fragment in err, err
    assert "Traceback" not in err
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(
        [] if text == "{missing}" else ["space.toml"])


def test_existing_outputs_are_left_untouched(tmp_path, capsys):
    space = _write(tmp_path / "s.toml", GOOD)
    out = tmp_path / "study"
    assert main(["sweep", str(space), "--n", "8", "--out", str(out), "--jobs", "1",
                 "--backend", "serial", "--no-progress"]) == 0
    assert "8 ok, 0 failed, 0 pending of 8 points" in capsys.readouterr().out
    snapshot = {p: p.read_bytes() for p in out.rglob("*") if p.is_file()}
    assert main(["sweep", str(space), "--n", "8", "--out", str(out)]) == 2
    assert "already exists; pass --resume" in capsys.readouterr().err
    assert main(["sweep", str(space), "--n", "8", "--seed", "1", "--out", str(out),
                 "--resume"]) == 2
    assert "the design differs" in capsys.readouterr().err
    assert snapshot == {p: p.read_bytes() for p in out.rglob("*") if p.is_file()}
    other = tmp_path / "other"
    other.mkdir()
    (other / "notes.txt").write_text("mine")
    assert main(["sweep", str(space), "--n", "8", "--out", str(other)]) == 2
    assert "not an empty folder" in capsys.readouterr().err
    assert [p.name for p in other.iterdir()] == ["notes.txt"]


def test_status_reports_counts_as_text_and_json(tmp_path, capsys):
    space = _write(tmp_path / "s.toml", GOOD)
    out = tmp_path / "study"
    assert main(["sweep", str(space), "--n", "16", "--design", "sobol", "--out", str(out),
                 "--backend", "serial", "--no-progress"]) == 0
    capsys.readouterr()
    assert main(["status", str(out), "--json"]) == 0
    status = json.loads(capsys.readouterr().out)
    assert {k: status[k] for k in ("done", "failed", "pending", "total", "state")} == {
        "done": 16, "failed": 0, "pending": 0, "total": 16, "state": "finished"}
    assert status["rate_per_s"] > 0
    assert main(["status", str(out)]) == 0
    assert "16/16 done, 0 failed, 0 pending (finished); rate" in capsys.readouterr().out
    assert main(["status", str(tmp_path / "nope")]) == 2
    assert "is not a study directory" in capsys.readouterr().err


def test_help_and_a_real_process_error(tmp_path):
    for command in ("sweep", "status"):
        r = subprocess.run([*CHATTER, command, "--help"], capture_output=True, text=True,
                           timeout=60)
        assert r.returncode == 0 and f"usage: chatter {command}" in r.stdout
    r = subprocess.run([*CHATTER, "sweep", str(tmp_path / "none.toml"), "--n", "4", "--out",
                        str(tmp_path / "o")], capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and "not found" in r.stderr
    assert not (tmp_path / "o").exists()


@pytest.mark.slow
def test_sigterm_flushes_and_marks_the_run_interrupted(tmp_path):
    space_file = _write(tmp_path / "slow.toml", SLOW_TOML)
    out = tmp_path / "study"
    proc = subprocess.Popen([*CHATTER, "sweep", str(space_file), "--n", "30", "--out", str(out),
                             "--chunk-size", "2", "--no-progress"], env=ENV,
                            start_new_session=True, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and proc.poll() is None:
            if len(list((out / "results").glob("part-*.parquet"))) >= 2:
                break
            time.sleep(0.02)
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=30)
    finally:
        _kill_group(proc)
    assert proc.returncode == 130 and "interrupted" in err
    study = doe.open_study(out)
    assert study.manifest["runs"][-1]["state"] == "interrupted"
    assert study.status()["done"] + study.status()["pending"] == 30
