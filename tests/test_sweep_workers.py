"""A sweep whose client is killed (kill -9) leaves no worker behind, and the same sweep run
again completes its runs (before, the workers went on computing, holding the runs'
locks, and then hung for ever; the next sweep reported those runs as RunBusy)."""

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from pyexp import cli, config as cfg, sweep
from pyexp.rundir import RunDirectory

# two runs of 300 particles, ~10 s each on one core: still running when the client is killed
# a few seconds in, short enough for the resume to finish them quickly
SWEEP = ["sweep", "--quiet", "--v-imp", "100,200", "--theta", "15", "--n", "300", "--seeds", "1",
         "--t-end", "30000", "--snapshots", "2", "--set", "output.chunk_steps=20", "--workers", "2"]
#: how long the workers of a killed client may take to go (SIGTERM, checkpoint at the end of
#: a 20-step chunk, exit)
GONE_WITHIN_S = 20.0


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:         # someone else's process under a reused pid: not ours
        return False
    try:                             # a zombie (exited, not yet reaped) has gone too
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return True                  # no /proc (not Linux): kill(pid, 0) succeeded


def _children(pid: int) -> list:
    """The pids of the child processes of ``pid`` (a worker's guard), from /proc ([] elsewhere)."""
    found = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            if int(stat.read_text().rsplit(")", 1)[1].split()[1]) == pid:
                found.append(int(stat.parent.name))
        except (OSError, ValueError, IndexError):   # gone meanwhile
            pass
    return found


def _records(ws):
    records = {}
    for path in ws.glob("*/run.json"):
        try:
            records[path.parent.name] = json.loads(path.read_text())
        except (OSError, json.JSONDecodeError):   # written at this moment (atomic rename)
            pass
    return records


def _log_rows(run_dir) -> int:
    log = run_dir / "conserved.csv"
    return len(log.read_text().splitlines()) if log.exists() else 0


@pytest.fixture()
def env(tmp_path, monkeypatch):
    monkeypatch.setenv("PYEXP_CACHE", str(tmp_path / "cache"))
    monkeypatch.setenv("OMP_NUM_THREADS", "1")
    return tmp_path / "ws"


def test_killing_the_sweep_client_stops_its_workers_and_a_rerun_completes_the_runs(env, capsys):
    args = SWEEP + ["--workspace", str(env)]
    client = subprocess.Popen([sys.executable, "-m", "pyexp", *args], stdout=subprocess.PIPE,
                              stderr=subprocess.STDOUT, text=True)
    worker_pids = []
    try:
        # both runs in their time loop (a few log rows each), then kill -9 the client alone
        deadline = time.time() + 180      # the relaxation of a cold cache comes first
        while time.time() < deadline and client.poll() is None:
            records = _records(env)
            running = [r for r in records.values() if r.get("status") == "running"
                       and _log_rows(env / r["run_id"]) >= 4]
            if len(running) == 2:
                worker_pids = [r["pid"] for r in running]
                break
            time.sleep(0.05)
        assert client.poll() is None, f"the sweep ended before it could be killed:\n" \
                                      f"{client.communicate()[0]}"
        assert len(worker_pids) == 2, f"the two runs were not both running: {_records(env)}"
        assert client.pid not in worker_pids
        guards = [c for p in worker_pids for c in _children(p)]     # gone with their workers
        client.send_signal(signal.SIGKILL)
        client.wait()

        deadline = time.time() + GONE_WITHIN_S
        while time.time() < deadline and any(_alive(p) for p in worker_pids + guards):
            time.sleep(0.1)
        left = [p for p in worker_pids if _alive(p)]
        assert not left, f"workers {left} still alive {GONE_WITHIN_S:g} s after their client died"
        left = [p for p in guards if _alive(p)]
        assert not left, f"processes {left} of the workers still alive after them"
    finally:
        if client.poll() is None:
            client.kill()
            client.wait()
        for pid in worker_pids:                    # on failure: leave no worker running behind
            if _alive(pid):
                os.kill(pid, signal.SIGKILL)

    # each worker stopped at the end of a chunk: interrupted, with a checkpoint to resume from
    records = _records(env)
    assert len(records) == 2
    for rid, rec in records.items():
        assert rec["status"] == "interrupted", (rid, rec["status"], rec.get("error"))
        assert "SIGTERM" in (rec.get("error") or ""), rec.get("error")
        assert (env / rid / "checkpoint.hdf5").exists()
        assert rec["t"] < 30000.0

    # the same sweep again: both runs resumed and finished, none busy
    status = cli.main(args)
    out = capsys.readouterr().out
    assert status == 0, out
    assert "2 runs, 0 already done, 2 computed, 0 failed" in out, out
    assert "RunBusy" not in out
    assert all(r["status"] == "done" for r in _records(env).values())



# --- a run locked when the sweep starts ---------------------------------------------------------

SHORT = cfg.from_dict({"impact": {"n_total": 300, "v_imp": 100.0, "theta_imp": 15.0, "seed": 1},
                       "output": {"t_end": 300.0, "snapshots": 2, "chunk_steps": 20}})


def _locked(ws):
    """The lock of SHORT's run directory, held here as a worker of a killed sweep that is still
    checkpointing the run would hold it; close the handle to release it."""
    rd = RunDirectory(ws / cfg.run_id(SHORT))
    rd.create()
    return rd.lock()


def test_a_run_locked_at_the_start_is_waited_for_and_then_computed(env):
    ws = env
    ws.mkdir()
    from datetime import datetime, timezone

    handle = _locked(ws)
    released = []

    def release():                                      # the dying worker is done after 6 s
        released.append(datetime.now(timezone.utc).replace(microsecond=0))
        handle.close()

    timer = threading.Timer(6.0, release)
    timer.start()
    try:
        report = sweep.sweep([SHORT], ws, engine="local", workers=1, progress=False)
    finally:
        timer.cancel()
        handle.close()
    assert report.failed == [] and report.computed == 1, report.failed
    record = report.records[0]
    assert record["status"] == "done"
    # the run started after the lock was released: the sweep waited for it (6 s is well past
    # a worker's start-up, so the wait, not a late start, is what the test sees)
    assert released and datetime.fromisoformat(record["created_at"]) >= released[0]


def test_a_run_locked_for_longer_than_the_wait_is_reported_busy(env, monkeypatch):
    ws = env
    ws.mkdir()
    monkeypatch.setattr(sweep, "BUSY_WAIT_S", 1.0)
    handle = _locked(ws)
    try:
        started = time.time()
        report = sweep.sweep([SHORT], ws, engine="local", workers=1, progress=False)
    finally:
        handle.close()
    assert len(report.failed) == 1, report.failed
    rid, error = report.failed[0]
    assert rid == cfg.run_id(SHORT)
    assert error.startswith("RunBusy: ") and "still locked at the end of the sweep's wait" in error
    assert time.time() - started < 30
