"""Sweeps over impact conditions: a grid of run configurations computed by a local process pool
or on Dask (dask.distributed: a LocalCluster by default, or an existing scheduler).

Workers only compute: each runs ``pyexp.simulation.run`` with the catalogue off, writing its
run directory (the source of truth), and returns the run's record. The client, this process,
writes every row of the catalogue, so SQLite never sees concurrent writers. Runs already ``done``
are skipped (their rows are refreshed from their run directories); interrupted ones resume from
their checkpoints. A run whose worker is lost is retried (Dask reschedules it; the local engine
resubmits it up to ``retries`` times), resuming from its last checkpoint.

Workers do not outlive their client. A local-engine worker has a guard process watching the
client (``_start_guard``): when the client dies (even by kill -9) the worker is sent SIGTERM,
so its run checkpoints at the end of its chunk and is recorded ``interrupted``, and the worker
exits; one still there ``ORPHAN_GRACE_S`` later (a chunk or a write that does not end) is
killed. The worker processes of the Dask engine's LocalCluster are children of the client
and leave at once when it dies (distributed's own watch of the parent: ``os._exit``, no
checkpoint; see ``_dask``). A run still locked when a sweep starts (a worker of a killed sweep
finishing its checkpoint) is tried again for up to ``BUSY_WAIT_S`` before it is reported busy.

On a SLURM cluster (dask-jobqueue; see README.md):

    from dask_jobqueue import SLURMCluster
    from dask.distributed import Client
    cluster = SLURMCluster(cores=4, processes=1, memory="8GB", walltime="24:00:00",
                           job_script_prologue=["export OMP_NUM_THREADS=4"])
    cluster.scale(jobs=10)
    pyexp.sweep.sweep(configs, workspace, engine="dask", scheduler=cluster.scheduler_address)
"""

from __future__ import annotations

import json
import math
import os
import signal
import statistics
import subprocess
import sys
import threading
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from itertools import product
from pathlib import Path

from . import config as cfg
from .catalogue import Catalogue, row_of_record
from .rundir import check_workspace, done_record, workspace_path

__all__ = ["grid", "sweep", "SweepReport", "ORPHAN_GRACE_S", "BUSY_WAIT_S", "deadline_costs",
           "scaled_costs", "DEADLINE_COST_FACTOR", "COST_EXPONENT"]

#: seconds a local worker whose client has died has, after its SIGTERM, to checkpoint and exit
#: before it is killed (SIGKILL: its run then resumes from its previous checkpoint). The run
#: sees the SIGTERM at the end of its chunk: a chunk longer than this loses that work.
ORPHAN_GRACE_S = 50.0
#: seconds from a sweep's start during which a run found locked (RunBusy) is tried again: a
#: worker of a killed sweep may still be checkpointing it. Longer than ORPHAN_GRACE_S, so that
#: a sweep started right after a kill finds every such worker gone.
BUSY_WAIT_S = 60.0
_BUSY_POLL_S = 0.5
#: the factor on a run's estimated cost (the median of the finished runs at its N) against a
#: deadline: the walls of runs at one N spread by ~2-3x (4-10 min at 2000 particles on one
#: thread), so the median alone would let about half the runs started near the deadline overrun it
DEADLINE_COST_FACTOR = 1.5
#: how a run's cost grows with N where no run at that N has finished yet: N particles times
#: N^(1/3) steps (the step is set by h ~ N^(-1/3)), so cost ~ N^(4/3)
COST_EXPONENT = 4.0 / 3.0


def grid(base: cfg.RunConfig, v_imp=None, theta_imp=None, n_total=None, friction_angle=None,
         seeds=None) -> list:
    """Every combination of the given values (None: keep the base value), as RunConfigs,
    duplicates (same run id) removed."""
    axes = {"impact.v_imp": v_imp, "impact.theta_imp": theta_imp, "impact.n_total": n_total,
            "impact.friction_angle": friction_angle, "impact.seed": seeds}
    axes = {k: list(v) for k, v in axes.items() if v is not None}
    for name, values in axes.items():
        if not values:
            raise cfg.ConfigError(f"sweep over {name}: no values given")
    configs, seen = [], set()
    for combo in product(*axes.values()):
        conf = cfg.apply_overrides(base, dict(zip(axes, combo)))
        rid = cfg.run_id(conf)
        if rid not in seen:
            seen.add(rid)
            configs.append(conf)
    return configs


@dataclass
class SweepReport:
    """What a sweep did: ``records`` and ``failed`` of the computed runs are in the order the
    runs finished (after those already done), not in the order of the configurations."""

    total: int
    skipped: int
    computed: int
    failed: list
    records: list
    superseded: list = None       # (run id, where its old directory went) of recomputed stale runs
    stale_kept: list = None       # ids of done runs made by other code, counted as done
    deferred: list = None         # ids of runs not started: they would not have ended by the deadline


def _run_one(config_tables: dict, workspace: str, threads: int, allow_code_change: bool = False,
             busy_until: float = 0.0, start_by: float | None = None) -> dict:
    """Worker side: run one configuration, catalogue off; return its record and outcomes. A
    run locked by another process is tried again until ``busy_until`` (time.time()). A run
    reached after ``start_by`` (time.time()) is not started: {"status": "deferred"}."""
    from . import config as cfg_  # noqa: PLC0415
    from . import simulation  # noqa: PLC0415
    from .memory import return_freed_memory_to_os  # noqa: PLC0415

    _exit_if_orphaned()             # a task still queued when the client died: not started
    conf = cfg_.from_dict(config_tables)
    if start_by is not None and time.time() > start_by:
        return {"status": "deferred", "run_id": cfg_.run_id(conf)}
    return_freed_memory_to_os()
    try:
        result = _when_free(lambda: simulation.run(
            conf, workspace, threads=threads, progress=False, catalogue=False,
            allow_code_change=allow_code_change), busy_until)
    finally:
        # the run stopped (interrupted by the SIGTERM of a dead client, or ended): with no
        # client to take the result, the worker would wait for the next task for ever
        _exit_if_orphaned()
    record = json.loads((result.run_dir / "run.json").read_text())
    return {"record": record, "outcomes": result.outcomes, "status": result.status}


def _when_free(call, busy_until: float):
    """``call()``, tried again while it raises RunBusy and ``busy_until`` has not passed."""
    from .rundir import RunBusy  # noqa: PLC0415

    while True:
        try:
            return call()
        except RunBusy as exc:
            if time.time() >= busy_until:
                raise RunBusy(f"{exc}; still locked at the end of the sweep's wait for it "
                              f"(sweep.BUSY_WAIT_S = {BUSY_WAIT_S:g} s from its start)") from exc
        time.sleep(_BUSY_POLL_S)


def _record_in_catalogue(cat: Catalogue, payload: dict) -> None:
    record = payload["record"]
    cat.upsert_run(row_of_record(record))
    if payload["status"] == "done":
        cat.set_outcomes(record["run_id"], payload["outcomes"])


def _save_record(ws: Path, payload: dict, records_dir) -> None:
    """A done run's record into ``records_dir`` (none given: nothing); a failure (a full disk)
    is said, not fatal: the run is done and catalogued, and ``pyexp catalog archive`` writes
    its record later."""
    from . import archive  # noqa: PLC0415

    if records_dir is None or payload["status"] != "done":
        return
    run_dir = Path(ws) / payload["record"]["run_id"]
    try:
        state = archive.save_run(run_dir, records_dir)
    except OSError as exc:
        print(f"sweep: the record of run {run_dir.name} was not written ({exc}); `pyexp catalog "
              f"archive {records_dir}` writes it later", file=sys.stderr)
        return
    if state == "differs":
        print(f"sweep: run {run_dir.name} differs from its record in {records_dir}: the record "
              "is kept (`pyexp catalog archive --replace` writes this run's)", file=sys.stderr)


def _done_payload(run_dir: Path):
    done = done_record(run_dir)
    if done is None:
        return None
    # where the run is now (a moved workspace's run.json keeps the old path)
    return {"record": dict(done[0], run_dir=str(Path(run_dir).resolve())), "outcomes": done[1],
            "status": "done"}


def _check_memory(configs, workers) -> None:
    """Refuses (ConfigError) a sweep whose concurrent runs need more memory together than the
    machine has available: each run alone is checked by ``simulation.validate``."""
    from . import simulation  # noqa: PLC0415

    if not configs:
        return
    at_once = min(int(workers), len(configs))
    largest = max(c.impact.n_total for c in configs)
    need = at_once * (simulation.MEMORY_BASE_BYTES + simulation.MEMORY_PER_PARTICLE_BYTES * largest)
    have = simulation.available_memory_bytes()
    if have is not None and need > have:
        raise cfg.ConfigError(f"workers = {workers}: {at_once} runs of up to {largest} particles at "
                              f"once need about {need / 2**30:.1f} GiB, more than the "
                              f"{have / 2**30:.1f} GiB this machine has available; use fewer workers")


def scaled_costs(median_by_n: dict, ns) -> dict:
    """{N: cost} for every N of ``ns`` and of ``median_by_n``: the median cost measured at N,
    else that at the nearest measured N (in log N) scaled by (N / N_measured)^COST_EXPONENT;
    empty when nothing was measured."""
    out = {}
    for n in set(ns) | set(median_by_n):
        if n in median_by_n:
            out[n] = median_by_n[n]
        elif median_by_n:
            near = min(median_by_n, key=lambda m: abs(math.log(n / m)))
            out[n] = median_by_n[near] * (n / near) ** COST_EXPONENT
    return out


def deadline_costs(configs, workspace=None, factor: float = DEADLINE_COST_FACTOR) -> dict:
    """{run id: estimated wall seconds still to go} of ``configs``, for ``sweep(deadline=...)``:
    ``factor`` x the median wall seconds per simulated second of the workspace's done runs at
    the same particle number (``scaled_costs`` where none is done at it), times the simulated
    time the run has still to go (t_end less the t its run directory has reached: a resumed
    run). Empty when the workspace has no done run: runs then start until the deadline itself.
    The walls are those of the threads the done runs had."""
    ws = workspace_path(workspace)
    path = ws / "catalog.sqlite"
    try:
        cat = Catalogue(path, readonly=True)
        try:
            rows = cat.runs()
        finally:
            cat.close()
    except (OSError, ValueError):       # none, or damaged: no estimate (the sweep's writer says)
        return {}
    rates = {}
    for r in rows:
        if r.get("status") == "done" and r.get("wall_seconds") and r.get("t") \
                and r.get("n_requested"):
            rates.setdefault(int(r["n_requested"]), []).append(float(r["wall_seconds"]) / float(r["t"]))
    per_n = scaled_costs({n: statistics.median(v) for n, v in rates.items()},
                         {c.impact.n_total for c in configs})
    out = {}
    for conf in configs:
        rid, rate = cfg.run_id(conf), per_n.get(conf.impact.n_total)
        if rate is None:
            continue
        try:
            reached = float(json.loads((ws / rid / "run.json").read_text()).get("t") or 0.0)
        except (OSError, ValueError, AttributeError):
            reached = 0.0
        out[rid] = factor * rate * max(conf.output.t_end - reached, 0.0)
    return out


def sweep(configs, workspace=None, engine: str = "local", workers: int = 2,
          threads_per_run: int = 1, scheduler: str | None = None, retries: int = 2,
          progress: bool = True, recompute_stale: bool = False,
          allow_code_change: bool = False, records_dir=None, deadline: float | None = None,
          costs: dict | None = None) -> SweepReport:
    """Computes every configuration not yet done and records all of them in the catalogue.

    A run made by another code revision than the installed one (``simulation.is_stale``) counts
    as done unless ``recompute_stale``: then its directory is moved to ``WORKSPACE/superseded/``
    (nothing is deleted) and it is computed again. An unfinished run whose checkpoint another
    revision wrote is started again under ``recompute_stale``, resumed under
    ``allow_code_change``, and otherwise reported as failed with the reason, uncomputed.
    With ``records_dir`` (a folder), each done run's record (``pyexp.archive``) is saved there as
    the run is catalogued. With ``deadline`` (time.time()), a run is not started once it would
    not end by then: by ``costs`` ({run id: estimated wall seconds still to go}; a run not in
    it, 0), checked as a worker takes it; such runs are ``deferred`` in the report, neither
    computed nor failed (a call after the deadline computes them)."""
    from . import simulation  # noqa: PLC0415

    if engine not in ("local", "dask"):
        raise cfg.ConfigError(f"engine = {engine!r} must be 'local' or 'dask'")
    if scheduler and engine != "dask":
        raise cfg.ConfigError(f"scheduler = {scheduler!r} is an address for engine 'dask'; "
                              f"engine = {engine!r} runs its own workers")
    if int(workers) != workers or workers < 1:
        raise cfg.ConfigError(f"workers = {workers!r} must be an integer >= 1")
    if int(threads_per_run) != threads_per_run or threads_per_run < 1:
        raise cfg.ConfigError(f"threads_per_run = {threads_per_run!r} must be an integer >= 1")
    configs = list(configs)
    for conf in configs:
        simulation.validate(conf)
    _check_memory(configs, workers)
    if records_dir is not None:
        try:                   # made now: a record must not fail only after a run of hours
            Path(records_dir).mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise cfg.ConfigError(f"records_dir = {str(records_dir)!r}: the folder cannot be "
                                  f"made ({exc.strerror or exc})") from exc
    busy_until = time.time() + BUSY_WAIT_S
    ws = workspace_path(workspace)
    check_workspace(ws)
    cat = Catalogue(ws / "catalog.sqlite")
    for rid in cat.mark_dead_runs(ws):        # 'running' rows of processes that died
        print(f"sweep: run {rid}: its process had died; marked interrupted (resumed below if "
              "it is one of this sweep's)", file=sys.stderr)
    records, failed, todo, skipped, superseded, stale_kept, deferred = [], [], [], 0, [], [], []
    try:
        if recompute_stale:
            # runs of these conditions made under an older set-up revision have other ids
            # (config.SETUP_REVISION): moved aside too, so that no figure shows both
            wanted = {cfg.run_id(c) for c in configs}
            for old in sorted(p.parent for p in ws.glob("*/config.json")):
                now_id = simulation.current_run_id(old)
                if now_id in wanted and now_id != old.name:
                    try:
                        superseded.append((old.name, _when_free(
                            lambda old=old: simulation.supersede(old), busy_until)))
                    except simulation.RunBusy as exc:
                        failed.append((old.name, str(exc)))
        for conf in configs:
            run_dir = ws / cfg.run_id(conf)
            payload = _done_payload(run_dir)
            stale = payload is not None and simulation.is_stale(run_dir)
            problem = simulation.checkpoint_code_problem(run_dir) if payload is None else None
            if (changed := simulation.schedule_problem(run_dir, conf)) is not None:
                failed.append((run_dir.name, changed))       # bad input for this run: not computed
                continue
            if recompute_stale and (stale or problem):
                try:
                    superseded.append((run_dir.name, _when_free(
                        lambda: simulation.supersede(run_dir), busy_until)))
                except simulation.RunBusy as exc:
                    failed.append((run_dir.name, str(exc)))
                    continue
                payload = problem = None
            elif stale:
                stale_kept.append(run_dir.name)
            if problem and not allow_code_change:
                failed.append((run_dir.name, problem))
                continue
            if payload is not None:
                _record_in_catalogue(cat, payload)
                _save_record(ws, payload, records_dir)
                records.append(payload["record"])
                skipped += 1
            else:
                todo.append(conf)
        start_by = [None if deadline is None else
                    deadline - float((costs or {}).get(cfg.run_id(c), 0.0)) for c in todo]
        # the runs already too late are deferred here, without a worker to start
        now = time.time()
        late = {i for i, by in enumerate(start_by) if by is not None and now > by}
        deferred += [cfg.run_id(todo[i]) for i in sorted(late)]
        todo = [c for i, c in enumerate(todo) if i not in late]
        start_by = [by for i, by in enumerate(start_by) if i not in late]
        tables = [cfg.resolved_tables(c) for c in todo]
        bar = _Bar(progress, len(configs), skipped + len(late))
        if engine == "local":
            finished = _local(tables, str(ws), workers, threads_per_run, retries, allow_code_change,
                              busy_until, start_by)
        else:
            finished = _dask(tables, str(ws), workers, threads_per_run, scheduler, retries,
                             allow_code_change, busy_until, start_by)
        # each run is catalogued as it finishes (not when the whole sweep has), so that the
        # catalogue and the progress bar follow a sweep of hours, and an interrupted one loses
        # nothing from its catalogue either
        try:
            for i, payload in finished:
                conf = todo[i]
                if isinstance(payload, BaseException):
                    failed.append((cfg.run_id(conf), f"{type(payload).__name__}: {payload}"))
                    bar.update()
                    continue
                if payload["status"] == "deferred":
                    deferred.append(payload["run_id"])
                    bar.update()
                    continue
                _record_in_catalogue(cat, payload)
                _save_record(ws, payload, records_dir)
                records.append(payload["record"])
                if payload["status"] != "done":
                    failed.append((payload["record"]["run_id"], payload["record"].get("error")))
                bar.update()
        finally:
            # a failure here (say, in writing the catalogue) must not leave the pool running
            # the queued runs, nor a Dask cluster up, until the generator is collected
            finished.close()
        bar.close()
    finally:
        cat.close()
    return SweepReport(len(configs), skipped, len(todo) - (len(deferred) - len(late)), failed,
                       records, superseded, stale_kept, deferred)


class _Bar:
    def __init__(self, enabled, total, initial):
        self.bar = None
        if enabled:
            from tqdm import tqdm  # noqa: PLC0415

            self.bar = tqdm(total=total, initial=initial, desc="sweep", unit="run", file=sys.stderr)

    def update(self):
        if self.bar is not None:
            self.bar.update(1)

    def close(self):
        if self.bar is not None:
            self.bar.close()


def _local(tables, workspace, workers, threads, retries, allow_code_change=False, busy_until=0.0,
           start_by=None):
    """A process pool (spawned processes: OpenMP does not survive fork), yielding (index,
    record or exception) as the runs finish. A broken pool (a lost worker) is rebuilt and the
    unfinished runs resubmitted, up to ``retries`` times."""
    import multiprocessing  # noqa: PLC0415

    pending = list(range(len(tables)))
    attempts = {i: 0 for i in pending}
    context = multiprocessing.get_context("spawn")
    while pending:
        with ProcessPoolExecutor(max_workers=workers, mp_context=context,
                                 initializer=_worker_init, initargs=(threads, os.getpid())) as pool:
            futures = {pool.submit(_run_one, tables[i], workspace, threads, allow_code_change,
                                   busy_until, start_by[i] if start_by else None): i
                       for i in pending}
            lost = []
            try:
                yield from _completed_in_pool(futures, attempts, retries, lost)
            except GeneratorExit:
                # the consumer stopped (an error, an interrupt): the queued runs are dropped
                # (the next sweep computes them); leaving the block waits for those already
                # running, whose checkpoints a later sweep would resume from anyway
                pool.shutdown(wait=True, cancel_futures=True)
                raise
        pending = lost


def _completed_in_pool(futures, attempts, retries, lost):
    """(index, record or exception) of each future of one pool as it completes; runs lost
    with the pool (BrokenProcessPool) go to ``lost`` for a new pool while they have retries."""
    for fut in as_completed(futures):
        i = futures[fut]
        try:
            payload = fut.result()
        except BrokenProcessPool as exc:
            attempts[i] += 1
            if attempts[i] > retries:
                yield i, exc
            else:
                lost.append(i)
            continue
        except Exception as exc:  # noqa: BLE001  (reported per run, the sweep goes on)
            payload = exc
        yield i, payload


def _worker_init(threads, client_pid):
    os.environ["OMP_NUM_THREADS"] = str(threads)
    global _CLIENT_PID  # noqa: PLW0603  (one per worker process, read by _exit_if_orphaned)
    _CLIENT_PID = client_pid
    _start_guard(client_pid)


#: pid of the client of a local-engine worker (None elsewhere: in the client, on Dask)
_CLIENT_PID = None
_GUARD = None           # the guard process, kept referenced (and reaped) for the worker's life

# The guard of one worker (a process of its own: the kernels hold the GIL for a whole chunk,
# so a thread of the worker could not act while one runs, nor bound how long it takes). It
# waits on two pipes: the client's (multiprocessing's parent sentinel: end of file when the
# client has died, however) and the worker's (end of file when the worker has exited). When
# the client has gone it sends the worker SIGTERM, once (a second one could arrive after the
# run's handler is removed and kill it while it writes its final checkpoint), and SIGKILL if
# the worker is still there after the grace time.
_GUARD_SOURCE = """
import os, select, signal, sys
signal.signal(signal.SIGINT, signal.SIG_IGN)   # Ctrl-C: the client and the worker stop the runs
client, worker, pid = (int(a) for a in sys.argv[1:4])
grace = float(sys.argv[4])
while True:
    ready = select.select([client, worker], [], [])[0]
    if worker in ready:
        sys.exit(0)
    if not os.read(client, 4096):
        break
try:
    os.kill(pid, signal.SIGTERM)
    if not select.select([worker], [], [], grace)[0]:
        os.kill(pid, signal.SIGKILL)
except ProcessLookupError:
    pass
"""


def _start_guard(client_pid: int) -> None:
    """Starts the guard process of this worker (see _GUARD_SOURCE); where it cannot be started,
    a thread that sends SIGTERM once the parent pid has changed (acts between chunks only)."""
    import multiprocessing  # noqa: PLC0415

    global _GUARD  # noqa: PLW0603
    if os.getppid() != client_pid:
        os.kill(os.getpid(), signal.SIGTERM)      # the client died before this worker started
        return
    parent = multiprocessing.parent_process()     # set in a spawned process, as here
    if parent is None:
        threading.Thread(target=_poll_parent, args=(client_pid,), daemon=True,
                         name="pyexp-orphan-poll").start()
        return
    # alive_w stays open in this worker until it exits (not inherited: os.pipe's fds are not)
    alive_r, alive_w = os.pipe()
    try:
        _GUARD = subprocess.Popen(
            [sys.executable, "-I", "-S", "-c", _GUARD_SOURCE, str(parent.sentinel), str(alive_r),
             str(os.getpid()), str(ORPHAN_GRACE_S)],
            pass_fds=(parent.sentinel, alive_r), stdin=subprocess.DEVNULL)
    except OSError as exc:
        os.close(alive_w)
        print(f"pyexp sweep: worker {os.getpid()}: cannot start its guard process ({exc}); it "
              "stops within a chunk of its client's death instead", file=sys.stderr)
        threading.Thread(target=_poll_parent, args=(client_pid,), daemon=True,
                         name="pyexp-orphan-poll").start()
    finally:
        os.close(alive_r)


def _poll_parent(client_pid: int) -> None:
    while os.getppid() == client_pid:
        time.sleep(1.0)
    os.kill(os.getpid(), signal.SIGTERM)


def _exit_if_orphaned() -> None:
    """Ends a local-engine worker whose client has died (its parent pid is no longer the
    client's): nothing is left to take its results or give it tasks."""
    if _CLIENT_PID is not None and os.getppid() != _CLIENT_PID:
        os._exit(0)


def _dask(tables, workspace, workers, threads, scheduler, retries, allow_code_change=False,
          busy_until=0.0, start_by=None):
    from dask.distributed import Client, LocalCluster  # noqa: PLC0415
    from dask.distributed import as_completed as as_completed_dask  # noqa: PLC0415

    # A LocalCluster's worker processes are the client's children; distributed
    # (process.AsyncProcess._immediate_exit_when_closed) ends each with os._exit as soon as its
    # parent has gone, even by kill -9 (seen within 0.2 s with distributed 2026.11, chunks of
    # 20 steps; a chunk in the kernels delays it to the chunk's end). That exit writes no
    # checkpoint and leaves run.json 'running': the next sweep resumes from the last periodic
    # checkpoint (output.checkpoint_interval) or starts the run again. The run's SIGTERM
    # handler is not there to help: Dask runs tasks in threads, where none can be installed.
    # Workers of an existing scheduler (``scheduler``) belong to it and are left alone.
    cluster = None
    if scheduler:
        try:
            client = Client(scheduler)
        except OSError as exc:             # no scheduler there: a timeout after ~30 s
            raise cfg.ConfigError(f"scheduler = {scheduler!r}: no Dask scheduler answers "
                                  f"there ({exc})") from exc
    else:
        cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                               dashboard_address=None,
                               env={"OMP_NUM_THREADS": str(threads)})
        client = Client(cluster)
    try:
        futures = {client.submit(_run_one, t, workspace, threads, allow_code_change, busy_until,
                                 start_by[i] if start_by else None, retries=retries, pure=False,
                                 key=f"run-{cfg.run_id(cfg.from_dict(t))}"): i
                   for i, t in enumerate(tables)}
        for fut in as_completed_dask(futures):
            try:
                payload = fut.result()
            except Exception as exc:  # noqa: BLE001
                payload = exc
            yield futures[fut], payload
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
