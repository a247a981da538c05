"""Sweeps: a grid of tiny runs on a Dask LocalCluster and on the local process pool."""

import json
import os
import signal
import threading
import time
from pathlib import Path

import pytest

from pyexp import cli, config as cfg, sweep
from pyexp.catalogue import Catalogue

BASE = cfg.from_dict({"impact": {"n_total": 300, "seed": 1},
                      "output": {"t_end": 300.0, "snapshots": 2, "chunk_steps": 20}})


@pytest.fixture()
def env(tmp_path, monkeypatch):
    monkeypatch.setenv("PYEXP_CACHE", str(tmp_path / "cache"))
    monkeypatch.setenv("OMP_NUM_THREADS", "1")
    return tmp_path / "ws"


def _rows(ws):
    cat = Catalogue(ws / "catalog.sqlite")
    try:
        return cat.runs(), cat.query("SELECT run_id, t FROM outcomes")
    finally:
        cat.close()


def test_grid_is_every_combination_without_duplicates():
    configs = sweep.grid(BASE, v_imp=[100.0, 200.0], theta_imp=[15.0, 30.0], seeds=[1, 1])
    assert len(configs) == 4
    assert {(c.impact.v_imp, c.impact.theta_imp) for c in configs} == {
        (100.0, 15.0), (100.0, 30.0), (200.0, 15.0), (200.0, 30.0)}
    with pytest.raises(cfg.ConfigError, match=r"impact.v_imp = -1.0 must be > 0"):
        sweep.grid(BASE, v_imp=[100.0, -1.0])


def test_dask_sweep_records_exactly_four_runs_and_a_rerun_computes_nothing(env):
    configs = sweep.grid(BASE, v_imp=[100.0, 200.0], theta_imp=[15.0, 30.0])
    report = sweep.sweep(configs, env, engine="dask", workers=2, progress=False)
    assert report.failed == [] and report.computed == 4 and report.skipped == 0
    runs, outcomes = _rows(env)
    assert len(runs) == 4 and all(r["status"] == "done" for r in runs)
    assert {r["run_id"] for r in runs} == {cfg.run_id(c) for c in configs}
    assert len(outcomes) == 4                       # one outcome (t_end) per run
    again = sweep.sweep(configs, env, engine="dask", workers=2, progress=False)
    assert again.computed == 0 and again.skipped == 4
    assert len(_rows(env)[0]) == 4


def test_killing_a_dask_worker_mid_sweep_loses_no_run_and_duplicates_none(env):
    configs = sweep.grid(BASE, v_imp=[100.0, 150.0, 200.0, 250.0], seeds=[1],
                         n_total=[400])
    result = {}
    thread = threading.Thread(target=lambda: result.update(
        report=sweep.sweep(configs, env, engine="dask", workers=2, progress=False)))
    thread.start()
    killed = None
    deadline = time.time() + 180
    while killed is None and time.time() < deadline and thread.is_alive():
        for run_dir in env.glob("*/"):
            log = run_dir / "conserved.csv"
            record = run_dir / "run.json"
            if log.exists() and len(log.read_text().splitlines()) >= 4 and record.exists():
                rec = json.loads(record.read_text())
                if rec.get("status") == "running":
                    os.kill(rec["pid"], signal.SIGKILL)
                    killed = rec["run_id"]
                    break
        time.sleep(0.05)
    thread.join(timeout=600)
    assert killed is not None, "no run was caught mid-way to kill its worker"
    report = result["report"]
    assert report.failed == [], report.failed
    runs, outcomes = _rows(env)
    assert len(runs) == 4 and all(r["status"] == "done" for r in runs)
    assert sorted(r["run_id"] for r in runs) == sorted({cfg.run_id(c) for c in configs})
    assert len(outcomes) == 4


def test_local_engine_and_the_command_line(env, capsys):
    status = cli.main(["sweep", "--workspace", str(env), "--quiet", "--v-imp", "100,200",
                       "--theta", "15", "--n", "300", "--seeds", "1", "--t-end", "300",
                       "--snapshots", "2", "--set", "output.chunk_steps=20", "--workers", "2"])
    out = capsys.readouterr().out
    assert status == 0, out
    assert "2 runs, 0 already done, 2 computed, 0 failed" in out
    runs, _ = _rows(env)
    assert len(runs) == 2 and all(r["status"] == "done" for r in runs)
    assert cli.main(["sweep", "--workspace", str(env), "--v-imp", "100,fast"]) == 2
    assert "must be a comma-separated list of numbers" in capsys.readouterr().err


def test_each_run_is_catalogued_as_it_finishes_not_when_the_sweep_has(env, monkeypatch):
    # one worker, three runs: when the first row is written the later runs are not done yet
    # (before, every row was written once the whole sweep had finished)
    from pyexp.simulation import done_record

    configs = sweep.grid(BASE, v_imp=[100.0, 150.0, 200.0])
    done_when_recorded = []
    record = sweep._record_in_catalogue

    def counting(cat, payload):
        done_when_recorded.append(sum(done_record(d) is not None for d in env.glob("*/")))
        record(cat, payload)

    monkeypatch.setattr(sweep, "_record_in_catalogue", counting)
    report = sweep.sweep(configs, env, engine="local", workers=1, progress=False)
    assert report.failed == [] and report.computed == 3
    assert done_when_recorded[0] < 3, done_when_recorded
    assert len(_rows(env)[0]) == 3


def test_a_failure_while_cataloguing_stops_the_queued_runs(env, monkeypatch):
    # the first catalogue write fails: the sweep raises, and the runs still queued are dropped
    # rather than computed by a pool left behind (one worker: the failed first run, the one
    # running and the two in the pool's call queue can be done, not the fifth)
    from pyexp.simulation import done_record

    configs = sweep.grid(BASE, v_imp=[100.0, 125.0, 150.0, 175.0, 200.0])

    def failing(cat, payload):
        raise RuntimeError("disk full")

    monkeypatch.setattr(sweep, "_record_in_catalogue", failing)
    import multiprocessing

    with pytest.raises(RuntimeError, match="disk full"):
        sweep.sweep(configs, env, engine="local", workers=1, progress=False)
    # no worker is left computing behind the error (so the count below is final)
    assert multiprocessing.active_children() == []
    done = sum(done_record(d) is not None for d in env.glob("*/"))
    assert 1 <= done <= 4, done


def test_a_sweep_starts_no_run_that_would_not_end_by_its_deadline(env):
    configs = sweep.grid(BASE, v_imp=[100.0, 200.0])
    late = sweep.sweep(configs, env, workers=1, progress=False, deadline=time.time() - 1.0)
    assert sorted(late.deferred) == sorted(cfg.run_id(c) for c in configs)
    assert late.computed == 0 and late.failed == []
    assert not [p for p in env.iterdir() if p.is_dir()]                 # nothing begun
    costs = {cfg.run_id(configs[0]): 7200.0}                     # two hours: past the deadline
    report = sweep.sweep(configs, env, workers=1, progress=False,
                         deadline=time.time() + 3600.0, costs=costs)
    assert report.deferred == [cfg.run_id(configs[0])] and report.computed == 1
    runs, _ = _rows(env)
    assert [r["run_id"] for r in runs] == [cfg.run_id(configs[1])]


def test_deadline_costs_are_the_done_runs_rate_scaled_and_less_what_a_run_has_done(env):
    configs = sweep.grid(BASE, v_imp=[100.0, 200.0, 250.0])
    assert sweep.deadline_costs(configs, env) == {}                 # nothing done: no estimate
    assert sweep.sweep(configs[:1], env, workers=1, progress=False).computed == 1
    (done,), _ = _rows(env)
    rate = done["wall_seconds"] / done["t"]                         # wall s per simulated s
    resumed = env / cfg.run_id(configs[2])
    resumed.mkdir()
    (resumed / "run.json").write_text(json.dumps({"status": "interrupted", "t": 75.0}))
    bigger = cfg.apply_overrides(configs[1], {"impact.n_total": 600, "output.t_end": 600.0})
    costs = sweep.deadline_costs(configs[1:] + [bigger], env)
    assert costs[cfg.run_id(configs[1])] == pytest.approx(1.5 * rate * 300.0)
    assert costs[cfg.run_id(configs[2])] == pytest.approx(1.5 * rate * 225.0)
    assert costs[cfg.run_id(bigger)] == pytest.approx(1.5 * rate * 2 ** (4 / 3) * 600.0)
    assert sweep.deadline_costs(configs[1:2], env, factor=1.0)[cfg.run_id(configs[1])] == \
        pytest.approx(rate * 300.0)


def test_the_sweep_command_defers_by_its_deadline_and_names_a_bad_one(env, capsys, tmp_path):
    flags = ["sweep", "--n", "300", "--t-end", "300", "--snapshots", "2", "--set",
             "impact.seed=1", "--set", "output.chunk_steps=20", "--workspace", str(env),
             "--quiet"]
    for bad in ("0", "-1", "nan", "inf"):
        assert cli.main(flags + ["--v-imp", "100", "--deadline-hours", bad]) == 2
        assert f"--deadline-hours {float(bad)} must be > 0" in capsys.readouterr().err
    cant = tmp_path / "cannot-be-made"
    real_mkdir = Path.mkdir

    def mkdir(self, *args, **kwargs):          # a folder the file system refuses (EACCES)
        if self == cant:
            raise PermissionError(13, "Permission denied", str(self))
        return real_mkdir(self, *args, **kwargs)

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(Path, "mkdir", mkdir)
        for bad, says in (("", "--records '' needs a folder"),
                          (str(cant), f"records_dir = '{cant}': the folder cannot be made "
                                      "(Permission denied)")):
            assert cli.main(flags + ["--v-imp", "100", "--records", bad]) == 2
            assert says in capsys.readouterr().err
    # refused for another reason first: the folder is not made
    assert cli.main(flags + ["--v-imp", "100", "--records", str(tmp_path / "r2"), "--scheduler",
                             "tcp://127.0.0.1:1"]) == 2
    assert not (tmp_path / "r2").exists()
    assert not env.exists() or not [p for p in env.iterdir() if p.is_dir()]   # nothing begun
    assert cli.main(flags + ["--v-imp", "100", "--records", str(tmp_path / "records")]) == 0
    capsys.readouterr()
    (row,), _ = _rows(env)
    assert [p.name for p in (tmp_path / "records").iterdir()] == [row["run_id"] + ".json.gz"]
    # 0.4 ms of deadline: the done run's rate says the other two would not end by it
    assert cli.main(flags + ["--v-imp", "100,150,200", "--deadline-hours", "1e-7"]) == 0
    out = capsys.readouterr().out
    assert "3 runs, 1 already done, 0 computed, 0 failed" in out
    assert "2 runs not started: they would not have ended within --deadline-hours" in out
    assert len(_rows(env)[0]) == 1


def test_a_scheduler_that_does_not_answer_or_is_given_to_the_local_engine_is_named(env):
    import dask

    configs = sweep.grid(BASE, v_imp=[100.0])
    with pytest.raises(cfg.ConfigError, match="is an address for engine 'dask'"):
        sweep.sweep(configs, env, engine="local", scheduler="tcp://127.0.0.1:1", progress=False)
    with dask.config.set({"distributed.comm.timeouts.connect": "2s"}):
        with pytest.raises(cfg.ConfigError, match="'tcp://127.0.0.1:1': no Dask scheduler answers there"):
            sweep.sweep(configs, env, engine="dask", scheduler="tcp://127.0.0.1:1", progress=False)
    assert not [p for p in env.iterdir() if p.is_dir()]                 # nothing begun
