"""analysis/atlas/make_atlas.sh's control flow, with a stand-in for the Python it calls (its
``PY``): failed grid runs (``pyexp atlas run`` exit 1) let the later steps go on and make the
script exit 1 at the end; any other failure stops it at once."""

from __future__ import annotations

import os
import shutil
import subprocess
from pathlib import Path

import pytest

SCRIPT = Path(__file__).resolve().parent.parent / "analysis" / "atlas" / "make_atlas.sh"


def _run(tmp_path, atlas_run_exit: int, steps: str = "grid products"):
    # a copy in its own tree: the script writes its products beside itself, and the
    # repository's must not be touched (the stand-in prints nothing into them)
    script = tmp_path / "analysis" / "atlas" / "make_atlas.sh"
    script.parent.mkdir(parents=True, exist_ok=True)
    shutil.copy2(SCRIPT, script)
    log = tmp_path / "calls.log"
    stub = tmp_path / "python"
    # every call is logged; `-m pyexp atlas run` exits as asked, everything else succeeds
    stub.write_text("#!/usr/bin/env bash\n"
                    f'echo "$*" >> "{log}"\n'
                    f'if [ "$3" = atlas ] && [ "$4" = run ]; then exit {atlas_run_exit}; fi\n'
                    "exit 0\n")
    stub.chmod(0o755)
    env = dict(os.environ, PY=str(stub), STEPS=steps, PYEXP_WORKSPACE=str(tmp_path / "ws"))
    done = subprocess.run(["bash", str(script)], env=env, capture_output=True, text=True,
                          timeout=60)
    calls = log.read_text().splitlines() if log.exists() else []
    return done, calls, script


@pytest.mark.parametrize("exit_code, steps_after, final", [(0, True, 0), (1, True, 1), (2, False, 2)])
def test_failed_grid_runs_let_the_later_steps_go_on(tmp_path, exit_code, steps_after, final):
    done, calls, script = _run(tmp_path, exit_code)
    assert done.returncode == final, done.stderr
    assert calls[0].startswith("-m pyexp atlas run") and "--budget-hours 48" in calls[0]
    assert any(c.startswith("-m pyexp atlas status") for c in calls) == steps_after
    assert ("some grid runs failed" in done.stderr) == (exit_code == 1)
    # the products went beside the copy
    assert (script.parent / "resolution_200_15.txt").exists() == steps_after


@pytest.mark.skipif(shutil.which("flock") is None, reason="flock (util-linux) not installed")
def test_a_step_already_running_on_the_workspace_is_not_started_twice(tmp_path):
    import fcntl

    lock_path = tmp_path / "ws" / ".make_atlas-grid.lock"
    lock_path.parent.mkdir()
    with lock_path.open("w") as held:               # another instance's step grid
        fcntl.flock(held, fcntl.LOCK_EX | fcntl.LOCK_NB)
        done, calls, _ = _run(tmp_path, 0)
        assert done.returncode == 3
        assert f"step grid is already running on {tmp_path / 'ws'}" in done.stderr
        assert calls == []                           # nothing started
        # another step is not held back by it
        (tmp_path / "analysis").rename(tmp_path / "first")
        done, calls, _ = _run(tmp_path, 0, steps="products")
        assert done.returncode == 0, done.stderr
        assert calls and calls[0].startswith("-m pyexp atlas status")
    # once the other instance has ended, the step runs
    shutil.rmtree(tmp_path / "analysis")
    (tmp_path / "calls.log").unlink()
    done, calls, _ = _run(tmp_path, 0)
    assert done.returncode == 0, done.stderr
    assert calls[0].startswith("-m pyexp atlas run")


def test_the_default_steps_restore_the_committed_records_first_and_products_write_them(tmp_path):
    script = tmp_path / "analysis" / "atlas" / "make_atlas.sh"
    (script.parent / "records").mkdir(parents=True)
    done, calls, script = _run(tmp_path, 0, steps="restore grid products")
    assert done.returncode == 0, done.stderr
    records, ws = script.parent / "records", tmp_path / "ws"
    assert calls[0] == f"-m pyexp catalog restore {records} --workspace {ws}"
    assert calls[1].startswith("-m pyexp atlas run")
    assert f"-m pyexp catalog archive {records} --workspace {ws}" in calls
    # with no records (a workspace of its own) there is nothing to restore
    shutil.rmtree(tmp_path / "analysis")
    (tmp_path / "calls.log").unlink()
    done, calls, _ = _run(tmp_path, 0, steps="restore grid")
    assert done.returncode == 0 and calls[0].startswith("-m pyexp atlas run")
    assert 'STEPS="${STEPS:-restore ' in SCRIPT.read_text()       # the default's first step


def test_a_deadline_reaches_the_grid_only_when_given_and_skips_the_full_run(tmp_path,
                                                                           monkeypatch):
    monkeypatch.delenv("DEADLINE_HOURS", raising=False)
    done, calls, _ = _run(tmp_path, 0, steps="grid full")
    assert done.returncode == 0 and "--deadline-hours" not in calls[0]
    assert any(c.startswith("-m pyexp run --v-imp 200 --theta 15 --n 100000") for c in calls)
    shutil.rmtree(tmp_path / "analysis")
    (tmp_path / "calls.log").unlink()
    monkeypatch.setenv("DEADLINE_HOURS", "2.5")
    done, calls, _ = _run(tmp_path, 0, steps="grid full")
    assert done.returncode == 0, done.stderr
    hours = float(calls[0].split("--deadline-hours ")[1].split()[0])
    assert 2.49 < hours <= 2.5                       # counted from the script's start
    assert not any(c.startswith("-m pyexp run") for c in calls)
    assert "step full skipped" in done.stdout


def test_a_bad_deadline_is_refused_before_any_step(tmp_path, monkeypatch):
    monkeypatch.setenv("DEADLINE_HOURS", "soon")
    done, calls, _ = _run(tmp_path, 0, steps="grid")
    assert done.returncode == 2 and "DEADLINE_HOURS=soon must be a number of hours" in done.stderr
    assert calls == []
