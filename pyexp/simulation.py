"""One collision run: initial conditions, the step loop in Fortran chunks, snapshots, the
conserved-quantity log, checkpoints, outcomes, the catalogue row.

The run loop (``_advance``) is a short sequence over named parts: the chunk schedule and its
one time test (``pyexp.schedule``), the run directory and its atomic files
(``pyexp.rundir``, which also lists the directory's files), the snapshot and checkpoint
writers (``pyexp.snapshots``), the opt-in schemes (``pyexp.early_stop``,
``pyexp.late_phase``), and ``_Run``, which holds one run's state, outcomes and run.json
record while it is computed.

What a run id covers (``pyexp.config.run_id``): the physics (impact, numerics, relaxation,
settling, t_end, the opt-in schemes when enabled) and ``SETUP_REVISION``. The output schedule
(snapshot and outcome times, ``chunk_steps``) is not in it, but it decides where the chunks
stop, and so enters the trajectory at round-off level: it is recorded in run.json
(``output_schedule``), and a run is continued or reused only with the same schedule (another
one raises ``ScheduleChanged``, exit 2, before any compute). ``analyse`` adds outcomes at the
snapshots to those the run measured; it never drops one.

Nothing is lost: a checkpoint is written every ``output.checkpoint_interval`` wall-clock seconds,
on SIGTERM / SIGINT (then the run stops as ``interrupted``) and at the end. Running the same
configuration again resumes from the checkpoint; chunk boundaries fall on the same steps and
times either way (every ``output.chunk_steps`` steps and at every event of the schedule), so a
resumed run equals an uninterrupted one bit for bit (same thread count and build). Every output
names the code that made it (``pyexp.provenance``: version, git revision, compiler and flags in
``run.json``'s ``code``, the snapshots' ``/Code``, the checkpoint and the catalogue); a
checkpoint written by another revision is resumed only with ``allow_code_change`` (recorded
in ``run.json`` as ``code_changes``), and ``supersede`` moves a stale run aside so that a sweep
can compute it again. A non-finite value in the state stops the run as ``failed``, naming the
step, the quantity and the particle; the snapshots written before stay. A run already ``done``
is not recomputed.
"""

from __future__ import annotations

import json
import math
import os
import platform
import signal
import sqlite3
import sys
import time
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

from . import __version__, ic, provenance, remnants, snapshots, sph
from .catalogue import Catalogue, row_of_record
from .config import ConfigError, RunConfig, bodies, body_material, resolved, run_id, to_toml
from .early_stop import settled_reason
from .late_phase import LatePhase
from .rundir import RunBusy, RunDirectory, done_record, find_run_dir, workspace_path, check_workspace
from .schedule import Schedule, check_times, reached

__all__ = ["run", "validate", "analyse", "RunResult", "RunFailed", "RunBusy", "CodeChanged",
           "ScheduleChanged", "output_schedule", "schedule_problem",
           "workspace_path", "run_directory", "find_run_dir", "done_record", "is_stale",
           "checkpoint_code_problem", "supersede", "current_run_id"]


class RunFailed(RuntimeError):
    """The run stopped on a non-finite value (message: step, quantity, particle)."""


class ScheduleChanged(ConfigError):
    """A run was started with another output schedule (snapshot and outcome times, chunk_steps)
    than the one asked for now. The schedule decides where the chunks stop, so the same run id
    with another schedule would be another trajectory (at round-off level) or miss outputs:
    refused before any compute (exit 2)."""


class CodeChanged(ConfigError):
    """A run's checkpoint was written by another code revision (or checkpoint format) than the
    installed one; resuming it would make one result from two codes. Bad input (exit 2):
    nothing was computed."""


@dataclass
class RunResult:
    run_id: str
    status: str
    run_dir: Path
    outcomes: list = field(default_factory=list)
    steps: int = 0
    t: float = 0.0
    wall_seconds: float = 0.0
    error: str | None = None
    recomputed: bool = True


def output_schedule(config: RunConfig) -> dict:
    """What of ``config.output`` decides where a run's chunks stop (besides the physics in the
    run id): the snapshot times, the outcome times (s) and ``chunk_steps``; recorded in
    run.json as ``output_schedule``."""
    out = config.output
    return json.loads(json.dumps({"snapshot_times": list(out.snapshot_schedule()),
                                  "outcome_times": list(out.outcome_schedule()),
                                  "chunk_steps": out.chunk_steps}))


def schedule_problem(run_dir: Path, config: RunConfig) -> str | None:
    """Why the run in ``run_dir`` cannot be continued or reused with ``config``'s output
    schedule (it recorded another one), or None."""
    rd = RunDirectory(run_dir)
    try:
        recorded = rd.read_record().get("output_schedule")
        if recorded is None and rd.record_path.exists():
            # a run made before the schedule was recorded: its config.json has its [output]
            from .config import from_dict  # noqa: PLC0415

            recorded = output_schedule(from_dict({"output": rd.read_config()["output"]}))
    except (OSError, ValueError, KeyError, TypeError):
        return None
    wanted = output_schedule(config)
    if recorded is None or recorded == wanted:
        return None

    def text(schedule):
        snaps = schedule["snapshot_times"]
        return (f"{len(snaps)} snapshots at {', '.join(f'{t:g}' for t in snaps[:6])}"
                f"{' ...' if len(snaps) > 6 else ''} s, outcomes at "
                f"{', '.join(f'{t:g}' for t in schedule['outcome_times'])} s, chunk_steps "
                f"{schedule['chunk_steps']}")

    return (f"run {Path(run_dir).name} was made with {text(recorded)}; asked now for "
            f"{text(wanted)}. The output schedule decides where the steps stop, so it is part "
            "of what a run computed: ask for the recorded schedule, use another workspace for "
            "the new one, or `pyexp analyse` for outcomes at the snapshots that exist")


def run_directory(config: RunConfig, workspace=None) -> Path:
    return workspace_path(workspace) / run_id(config)


def _now():
    return datetime.now(timezone.utc).isoformat(timespec="seconds")


_FINITE_FIELDS = ("x", "v", "rho", "u", "s", "dmg3")


def _first_non_finite(state):
    for name in _FINITE_FIELDS:
        a = getattr(state, name)
        bad = ~np.isfinite(a)
        if bad.any():
            i = int(np.flatnonzero(bad.reshape(a.shape[0], -1).any(axis=1))[0])
            return name, i, a[i]
    return None


def _conserved_row(state, stats):
    p = state.momentum()
    ang = state.angular_momentum()
    return (state.t, state.steps, stats.get("dt", 0.0), float(state.m.sum()), *p, *ang,
            state.kinetic_energy(), state.internal_energy(), state.elastic_energy(),
            state.potential_energy(), float(state.damage.max()))


class _Signals:
    """SIGTERM / SIGINT set a flag; the loop checkpoints and stops at the end of its chunk."""

    def __init__(self):
        self.received = None
        self._previous = {}

    def __enter__(self):
        try:
            for sig in (signal.SIGTERM, signal.SIGINT):
                self._previous[sig] = signal.signal(sig, self._handler)
        except ValueError:            # not the main thread (e.g. a worker thread): no handlers
            self._previous = {}
        return self

    def _handler(self, signum, _frame):
        self.received = signal.Signals(signum).name

    def __exit__(self, *exc):
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)
        return False


class _Bar:
    """The progress bar in simulated seconds (tqdm on stderr), or nothing."""

    def __init__(self, enabled, t0, t_end, label):
        self.bar = None
        if enabled:
            from tqdm import tqdm  # noqa: PLC0415

            self.bar = tqdm(total=t_end, initial=t0, desc=label, unit="sim s", file=sys.stderr,
                            bar_format="{desc}: {percentage:3.0f}%|{bar}| t = {n:.4g}/{total:.4g} s "
                                       "[{elapsed}<{remaining}{postfix}]")
        self.last = t0

    def update(self, t, steps_per_s):
        if self.bar is not None:
            self.bar.update(t - self.last)
            self.bar.set_postfix_str(f"{steps_per_s:.3g} steps/s")
        self.last = t

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        if self.bar is not None:
            self.bar.close()
        return False


def _time_to_first_interaction(config, state):
    """Time (s) at which the centres are R_t + R_i + kernel support apart on the point-mass
    orbit, or None if they start closer than that."""
    imp = config.impact
    target, impactor = bodies(config)
    half = 0.5 * (target.radius + impactor.radius)     # impact_geometry's unit of distance
    reach = 2.0 + state.numerics.kernel_support * state.h / half
    if reach >= ic.START_DISTANCE_RADII:
        return None
    g = ic.impact_geometry(imp.v_imp, imp.theta_imp, half, float(state.m.sum()),
                           contact_radii=reach)
    return g.time_to_contact


#: the shape class an outcome measured before the bodies touch is recorded with: the largest
#: remnant is then one of the two bodies, whose shape says nothing about the collision
BEFORE_CONTACT = "before contact"


def _outcome_row(x, m, h, m_target, t, t_contact, body=None, v=None, m_total=None):
    o = dict(remnants.outcome(x, m, m_target=m_target, h=h, body=body, v=v,
                              m_total=m_total).as_dict(), t=float(t))
    if t < t_contact:
        o["shape_class"] = BEFORE_CONTACT
    return o


#: peak resident memory of a run per particle (bytes), for refusing runs this machine cannot
#: hold: the step's measured peak is 1.48 kB per particle at N = 1e6 (docs/performance.md), and
#: the relaxation of each body's cube (6/pi times the body's particles) and the flaw draws come
#: before it; twice the measured step is a safe bound
MEMORY_PER_PARTICLE_BYTES = 3000
#: and what a run needs besides (the interpreter, numpy, h5py, the kernels)
MEMORY_BASE_BYTES = 300 * 2**20


def available_memory_bytes() -> int | None:
    """Memory this process can still use (MemAvailable of /proc/meminfo, else the physical
    memory), or None where neither is known."""
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemAvailable:"):
                return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):
        return None


def validate(config: RunConfig) -> None:
    """Checks what the dataclasses cannot check alone (that the impact orbit exists, that this
    machine's memory holds the run), before any compute; raises ConfigError naming the value."""
    imp = config.impact
    need = MEMORY_BASE_BYTES + MEMORY_PER_PARTICLE_BYTES * imp.n_total
    have = available_memory_bytes()
    if have is not None and need > have:
        raise ConfigError(f"impact.n_total = {imp.n_total} needs about {need / 2**30:.1f} GiB "
                          f"({MEMORY_PER_PARTICLE_BYTES} B per particle), more than the "
                          f"{have / 2**30:.1f} GiB this machine has available")
    derived = pair_derived(config)
    try:
        _nominal_time_to_contact(config, derived)
    except ValueError as exc:
        raise ConfigError(f"impact: {exc}") from exc
    except ArithmeticError as exc:            # e.g. v_imp = 1e200: the orbit overflows
        raise ConfigError(f"impact.v_imp = {imp.v_imp:g} m/s: the approach orbit cannot be "
                          f"computed ({exc})") from exc


def pair_derived(config: RunConfig) -> dict:
    """``ic.pair_derived`` of the configuration's two bodies at its v_imp."""
    target, impactor = bodies(config)
    return ic.pair_derived(target.radius, body_material(target), impactor.radius,
                           body_material(impactor), config.impact.v_imp)


def run(config: RunConfig, workspace=None, threads: int | None = None, progress: bool = True,
        catalogue: bool = True, max_wall_seconds: float | None = None,
        allow_code_change: bool = False) -> RunResult:
    """Runs (or resumes, or returns the finished result of) the collision of ``config``.

    ``workspace``: folder of run directories and ``catalog.sqlite`` (default
    ``$PYEXP_WORKSPACE`` or ``./runs``). ``threads``: OpenMP threads (default: as OpenMP
    decides). ``catalogue=False`` leaves the catalogue to the caller (a sweep's client).
    ``max_wall_seconds``: stop (checkpointed, ``interrupted``) after this much wall time.
    ``allow_code_change``: resume a checkpoint written by another code revision (recorded in
    ``run.json`` as ``code_changes``); without it such a resume raises ``CodeChanged`` before
    anything is computed.
    """
    if not isinstance(config, RunConfig):
        raise ConfigError(f"config = {config!r} must be a pyexp.config.RunConfig")
    validate(config)
    ws = workspace_path(workspace)
    check_workspace(ws)
    rd = RunDirectory(ws / run_id(config))
    if problem := schedule_problem(rd.path, config):
        raise ScheduleChanged(problem)
    done = _finished(rd.path)
    if done is not None:
        return done
    # a damaged catalogue is refused (CatalogueDamaged, exit 2) before anything is made
    cat = Catalogue(ws / "catalog.sqlite") if catalogue else None
    try:
        rd.create()
        lock = rd.lock()
        try:
            return _run_in(rd, config, cat, threads, progress, max_wall_seconds, allow_code_change)
        finally:
            lock.close()
    finally:
        if cat is not None:
            cat.close()


def _run_in(rd, config, cat, threads, progress, max_wall_seconds, allow_code_change):
    """``run`` once the run directory is locked: the checks that need the lock, then the run."""
    if not allow_code_change:
        problem = checkpoint_code_problem(rd.path)
        if problem:
            raise CodeChanged(problem)
    if problem := schedule_problem(rd.path, config):        # recorded meanwhile
        raise ScheduleChanged(problem)
    restart = _set_aside_damage(rd)
    # done meanwhile (by a process that held the lock): unless damage was just set aside, for
    # a done run.json whose outcomes.json was damaged is no longer done, it has no outcomes
    if restart is None and (done := _finished(rd.path)) is not None:
        return done
    if threads is not None:
        sph.set_threads(threads)
    job = _Run(config, rd, cat)
    if restart:
        job.record.setdefault("restarts", []).append({"at": _now(), "reason": restart})
    job.record["warnings"] = numerical_warnings(config)
    for warning in job.record["warnings"]:
        print(f"pyexp: warning: run {rd.run_id}: {warning}", file=sys.stderr)
    return _run_locked(job, progress, max_wall_seconds)


#: the planar compression rho / rho0 at which neighbouring particle planes, spacing / c apart,
#: come closer than h / sqrt(2), where the Gaussian kernel's pair force |grad W| ~ r exp(-r^2/h^2)
#: peaks: beyond it the force between approaching particles weakens, and in the planar-shock
#: problem the shocked planes pass through the piston (u = 0.87 u_p from u_p = 2 km/s at
#: h_factor 1, 0.99 u_p at 5 km/s with h_factor 0.7: ``pyexp verify --only planar_shock_piston``).
#: In units of 1 / h_factor.
KERNEL_FORCE_PEAK_COMPRESSION = math.sqrt(2.0)


#: the largest Courant number (``numerics.c_cfl``, with the P-wave speed) at which the stress
#: force "corrected" was stable in the breathing elastic sphere (12 periods at 2000 and 8000
#: particles: stable at 0.45, a growing surface mode from ~0.5; "paper" holds to 0.70;
#: pyexp.sph.Numerics, tests/test_sph.py)
CORRECTED_STRESS_MAX_CFL = 0.45


def numerical_warnings(config: RunConfig) -> list:
    """What of ``config`` the numerics are known not to handle well (the run still runs): a
    contact shock (``eos.impact_shock``, planar, an upper bound) that compresses either body
    beyond KERNEL_FORCE_PEAK_COMPRESSION / h_factor, and the stress force "corrected" at a
    Courant number above CORRECTED_STRESS_MAX_CFL."""
    num = config.numerics
    warnings = []
    if num.stress_force == "corrected" and num.c_cfl > CORRECTED_STRESS_MAX_CFL:
        warnings.append(f"numerics.stress_force = 'corrected' at numerics.c_cfl = {num.c_cfl:g}: "
                        f"it was stable in elastic oscillation only up to {CORRECTED_STRESS_MAX_CFL:g} "
                        "(a surface mode grows beyond ~0.5); numerics.c_cfl <= "
                        f"{CORRECTED_STRESS_MAX_CFL:g} keeps it inside")
    return warnings + _shock_warnings(config)


def _shock_warnings(config: RunConfig) -> list:
    from .eos import impact_shock  # noqa: PLC0415

    target, impactor = bodies(config)
    h_factor = config.numerics.h_factor
    limit = KERNEL_FORCE_PEAK_COMPRESSION / h_factor
    try:
        shock = impact_shock(config.impact.v_imp, body_material(target), body_material(impactor))
    except (ValueError, ArithmeticError, RuntimeError) as exc:     # a warning never stops a run
        return [f"the contact shock could not be estimated ({exc})"]
    worst = max(shock["compression_target"], shock["compression_impactor"])
    if worst <= limit:
        return []
    return [f"the contact shock at v_imp = {config.impact.v_imp:g} m/s compresses to rho/rho0 = "
            f"{worst:.3f} (planar impact), beyond {limit:.3f} = sqrt(2) / numerics.h_factor, where "
            "the Gaussian kernel's pair force peaks; shocked particles may interpenetrate. "
            f"numerics.h_factor <= {KERNEL_FORCE_PEAK_COMPRESSION / worst:.2f} keeps it below"]


def _set_aside_damage(rd: RunDirectory) -> str | None:
    """Sets a run directory's damaged files aside (``RunDirectory.set_aside_for_restart``) and
    says so on stderr; returns what was done, for run.json's ``restarts``, or None."""
    damage = rd.damage()
    if not damage:
        return None
    moved = rd.set_aside_for_restart()
    note = ("; ".join(damage) + "; set aside: " + ", ".join(f"{a.name} -> {b.name}" for a, b in moved)
            + "; computed again from the initial conditions (the same numbers: a run is "
            "deterministic)")
    print(f"pyexp: run {rd.run_id}: {note}", file=sys.stderr)
    return note


def _finished(run_dir: Path):
    done = done_record(run_dir)
    if done is None:
        return None
    record, outcomes = done
    return RunResult(run_dir.name, "done", run_dir, outcomes, record.get("steps", 0),
                     record.get("t", 0.0), record.get("wall_seconds", 0.0), recomputed=False)


def checkpoint_code_problem(run_dir: Path) -> str | None:
    """Why the checkpoint of ``run_dir`` cannot be resumed by this installation (written by
    another code revision, or in another checkpoint format), or None (no checkpoint, or the
    same code)."""
    path = RunDirectory(run_dir).checkpoint_path
    if not path.exists():
        return None
    try:
        fmt, code = provenance.checkpoint_provenance(path)
    except (OSError, KeyError, ValueError):
        return None                  # damaged, not another code's: run() sets it aside
    here = provenance.code_info()
    if fmt == provenance.CHECKPOINT_FORMAT and provenance.same_code(code, here):
        return None
    theirs = (code or {}).get("source_sha256") or "unknown"
    return (f"run {Path(run_dir).name}: its checkpoint ({path}) was written by pyexp "
            f"{provenance.revision_label(code)} (sources {theirs}, checkpoint format {fmt}), "
            f"this is {provenance.revision_label(here)} (sources {here['source_sha256']}, format "
            f"{provenance.CHECKPOINT_FORMAT}); resuming "
            "would make one result from two codes. Pass --allow-code-change to resume anyway "
            "(recorded in its run.json), or sweep with --recompute-stale to start it again "
            "(the old run directory is kept under superseded/)")


def is_stale(run_dir: Path) -> bool:
    """Whether the run in ``run_dir`` was made (or last continued) by another code than the
    installed one: its ``run.json`` records another, or no, ``code``."""
    try:
        record = json.loads(RunDirectory(run_dir).record_path.read_text())
    except (OSError, json.JSONDecodeError):
        return False
    return not provenance.same_code(record.get("code"))


def current_run_id(run_dir: Path) -> str | None:
    """The run id this code gives the configuration of ``run_dir`` (its ``config.json``): the
    directory's own name, or another one for a run made under an older ``SETUP_REVISION``
    (whose id no configuration reaches any more); None when the configuration cannot be read
    by this code."""
    from .config import _SECTIONS, from_dict  # noqa: PLC0415

    try:
        data = RunDirectory(run_dir).read_config()
        return run_id(from_dict({k: v for k, v in data.items() if k in _SECTIONS}))
    except (OSError, ValueError, TypeError):
        return None


def supersede(run_dir: Path) -> Path:
    """Moves a run directory aside, to ``WORKSPACE/superseded/RUN_ID.REVISION.TIME/``, so that
    its configuration can be computed again; nothing is deleted. Returns the new place.
    Raises RunBusy when a live process holds the run."""
    rd = RunDirectory(run_dir)
    lock = rd.lock()
    try:
        try:
            label = provenance.revision_label(rd.read_record().get("code"))
        except (OSError, json.JSONDecodeError):
            label = "unknown"
        stamp = datetime.now(timezone.utc).strftime("%Y%m%dT%H%M%S")
        target = rd.path.parent / "superseded" / f"{rd.run_id}.{label}.{stamp}"
        target.parent.mkdir(parents=True, exist_ok=True)
        os.replace(rd.path, target)
    finally:
        lock.close()
    return target


def _catalogue_write(cat, run, write, *args) -> None:
    """A write to the catalogue that does not stop a run when it fails (disk full, locked for
    too long): the catalogue is an index of the run directories, and the failure is said."""
    try:
        write(*args)
    except (sqlite3.Error, ConfigError) as exc:
        print(f"pyexp: run {run}: the catalogue {cat.path} was not updated ({exc}); `pyexp "
              "catalog rebuild` makes it again from the run directories", file=sys.stderr)


@dataclass
class _Stop:
    """Why the loop ended before t_end: ``interrupted`` (checkpointed, to be resumed) or an
    early stop (the run is done)."""

    reason: str
    interrupted: bool


class _Run:
    """One run while it is computed: its configuration, run directory, state, outcomes and
    run.json record, and the writes that keep the directory consistent with the state."""

    def __init__(self, config: RunConfig, rd: RunDirectory, catalogue: Catalogue | None):
        self.config, self.rd = config, rd
        self.record = rd.read_record()
        self.resolved = resolved(config)
        self.bodies = bodies(config)
        self.material = body_material(self.bodies[0])
        self.derived = pair_derived(config)
        self.m_target = self.derived["m_target_kg"]
        self.state = None
        self.outcomes = []
        self.schedule = None
        self.started = time.perf_counter()
        self.wall_before = float(self.record.get("wall_seconds") or 0.0)
        self.cat = catalogue

    def wall(self) -> float:
        return self.wall_before + time.perf_counter() - self.started

    def save(self, status, **extra):
        """run.json (and the catalogue row) with ``status``."""
        self.record.update(status=status, **extra)
        self.rd.write_record(self.record)
        if self.cat is not None:
            _catalogue_write(self.cat, self.rd.run_id, self.cat.upsert_run, row_of_record(self.record))

    def _catalogue_outcomes(self):
        if self.cat is not None:
            _catalogue_write(self.cat, self.rd.run_id, self.cat.set_outcomes, self.rd.run_id,
                             self.outcomes)

    def save_progress(self, status="running", **extra):
        state = self.state
        self.save(status, steps=state.steps if state else 0, t=state.t if state else 0.0,
                  wall_seconds=self.wall(), **extra)

    def open_record(self):
        """Writes the configuration and the record of this attempt (the code that runs it;
        a build change of the same code is recorded, since the last bits may differ)."""
        imp, out = self.config.impact, self.config.output
        self.rd.write_config(to_toml(self.config), self.resolved)
        here, record = provenance.code_info(), self.record
        before = record.get("code")
        if before and before != here and provenance.same_code(before, here):
            record.setdefault("code_changes", []).append({
                "at": _now(), "previous_build": before, "resumed_with": here, "host": platform.node()})
        record.update({
            "run_id": self.rd.run_id, "v_imp": imp.v_imp, "theta_imp": imp.theta_imp,
            "n_requested": imp.n_total, "n_particles": record.get("n_particles"),
            **self._body_columns(),
            "t_end": out.t_end, "seed": imp.seed, "code_version": __version__,
            "code_revision": provenance.code_revision(), "code": here,
            "setup_revision": self.resolved["setup_revision"],
            "created_at": record.get("created_at", _now()), "threads": sph.thread_report()[1],
            "host": platform.node(), "pid": os.getpid(), "run_dir": str(self.rd.path.resolve()),
            "config_json": json.dumps(self.resolved),
            "error": None, "finished_at": None,
            "scheme": record.get("scheme", "full physics"), "stop_reason": None,
            "output_schedule": output_schedule(self.config)})
        self.save("running")

    def _body_columns(self) -> dict:
        """The two bodies' catalogue columns (radius, material and friction angle are the
        target's; the impactor's beside them, with Q, Q_R and v_esc)."""
        (target, impactor), d = self.bodies, self.derived
        return {"radius": target.radius, "material": target.material,
                "friction_angle": target.friction_angle, "impactor_radius": impactor.radius,
                "impactor_material": impactor.material,
                "impactor_friction_angle": impactor.friction_angle,
                "mass_ratio": d["mass_ratio"], "m_impactor": d["m_impactor_kg"],
                "m_total": d["m_total_kg"], "q_impact": d["q_impact_j_kg"],
                "q_reduced": d["q_reduced_j_kg"], "v_esc": d["v_esc_m_s"],
                "target_spin": json.dumps(list(target.spin)),
                "impactor_spin": json.dumps(list(impactor.spin))}

    def resume_or_start(self, progress: bool):
        """The state from the checkpoint (the outcomes and log cut back to its time), else
        the initial conditions."""
        rd, config = self.rd, self.config
        if rd.checkpoint_path.exists():
            if checkpoint_code_problem(rd.path):     # allowed (run() refuses otherwise): recorded
                fmt, old = provenance.checkpoint_provenance(rd.checkpoint_path)
                self.record.setdefault("code_changes", []).append({
                    "at": _now(), "checkpoint_code": old, "checkpoint_format": fmt,
                    "resumed_with": provenance.code_info(), "allow_code_change": True})
                self.record["allow_code_change"] = True
            self.state = snapshots.read_checkpoint(rd.checkpoint_path)
            self.outcomes = [o for o in rd.read_outcomes() if o["t"] <= self.state.t]
            rd.write_outcomes(self.outcomes)       # without a killed run's later ones
            rd.truncate_conserved(self.state.t)
        else:
            imp, (target, impactor) = config.impact, self.bodies
            self.state = ic.impact(
                imp.v_imp, imp.theta_imp, imp.n_total, radius=target.radius,
                material=self.material, seed=imp.seed, numerics=config.numerics,
                relaxation=config.relaxation, progress=progress, settling=config.settling,
                impactor_radius=impactor.radius, impactor_material=body_material(impactor),
                spins=tuple(b.spin if b.spinning else None for b in self.bodies),
                flaw_seeds=tuple(None if b.flaw_seed < 0 else b.flaw_seed for b in self.bodies))
            self.state.info["config"] = self.resolved
            self.outcomes = []
            rd.write_outcomes(self.outcomes)
            rd.start_conserved()
        self.record["n_particles"] = self.state.n
        self.record["m_target"] = float(self.state.m[self.state.body == 0].sum())   # kg
        self.schedule = self._schedule()

    def _schedule(self) -> Schedule:
        out, es, lp = self.config.output, self.config.early_stop, self.config.late_phase
        t_acc, t_contact = self.derived["t_acc_s"], self.t_contact
        stop_checks = check_times(t_contact, es.check_every_t_acc * t_acc, out.t_end) if es.enabled else ()
        # the moment the bodies' kernels first overlap (centre distance 2 R + 3 h on the
        # point-mass orbit): the damage then is the damage before contact (DESIGN.md pitfall)
        touch = _time_to_first_interaction(self.config, self.state)
        return Schedule(
            t_end=out.t_end, snapshots=out.snapshot_schedule(),
            outcomes=tuple(sorted(set(out.outcome_schedule()) | set(stop_checks))),
            early_stop_checks=stop_checks,
            late_phase_checks=check_times(t_contact, lp.check_every_t_acc * t_acc, out.t_end)
            if lp.enabled else (),
            contact=touch if touch is not None and touch < out.t_end else None)

    @property
    def t_contact(self) -> float:
        return float(self.state.info.get("impact", {}).get("time_to_contact_s") or 0.0)

    def late_phase(self) -> LatePhase | None:
        lp = self.config.late_phase
        return LatePhase(lp, self.t_contact, self.derived["t_acc_s"], self.m_target) if lp.enabled else None

    def after_chunk(self, stats):
        """What follows every chunk: the finite check, the log row, the damage at contact, the
        snapshots and outcomes that are due."""
        state = self.state
        bad = _first_non_finite(state)
        if bad is not None:
            name, i, value = bad
            raise RunFailed(f"non-finite {name} of particle {i} ({value}) after step "
                            f"{state.steps} at t = {state.t} s")
        if (emptied := np.flatnonzero(state.rho <= 0.0)).size:
            # a density the continuity equation drove through zero: a step far too long
            # (numerics.c_cfl) or a blow-up; the EOS has no pressure for it
            i = int(emptied[0])
            raise RunFailed(f"density {state.rho[i]:g} kg/m^3 <= 0 of particle {i} after step "
                            f"{state.steps} at t = {state.t} s (numerics.c_cfl = "
                            f"{self.config.numerics.c_cfl:g})")
        self.rd.append_conserved(_conserved_row(state, stats))
        contact = self.schedule.contact
        if contact is not None and self.record.get("max_damage_at_contact") is None \
                and reached(contact, state.t):
            self.record["max_damage_at_contact"] = float(state.damage.max())
            self.record["max_damage_at_contact_per_body"] = [
                float(state.damage[state.body == k].max()) for k in (0, 1)]
        self.write_due_snapshots()
        self.measure_due_outcomes()

    def write_due_snapshots(self):
        for k in self.schedule.due(self.schedule.snapshots, self.state.t):
            if not self.rd.snapshot_path(k).exists():
                snapshots.save_snapshot(self.rd.snapshot_path(k), self.state)

    def measure_due_outcomes(self):
        """Measures the outcomes due and not measured yet; outcomes.json is rewritten only when
        one was added (not after every chunk)."""
        measured = {o["t"] for o in self.outcomes}
        times = self.schedule.outcomes
        due = [times[k] for k in self.schedule.due(times, self.state.t) if times[k] not in measured]
        for t in due:
            self.outcomes.append(_outcome_row(self.state.x, self.state.m, self.state.h,
                                              self.m_target, t, self.t_contact, self.state.body,
                                              self.state.v, self.derived["m_total_kg"]))
        if due:
            self.rd.write_outcomes(self.outcomes)

    def switch_late_phase(self, late: LatePhase):
        info = late.check(self.state)
        if info is not None:
            self.record["scheme"] = late.scheme(info)
            self.record["late_phase"] = info

    def settled(self):
        es = self.config.early_stop
        return settled_reason(self.outcomes, self.state.t, es, self.derived["t_acc_s"],
                              self.schedule.early_stop_checks, self.t_contact)

    def checkpoint(self):
        snapshots.save_checkpoint(self.rd.checkpoint_path, self.state)

    def finish(self, stop: _Stop | None) -> RunResult:
        """Checkpoints; an interrupted run is recorded as such, a finished one measured,
        catalogued and done (an early-stopped state is the last snapshot, in t_end's slot)."""
        self.checkpoint()
        state, wall, rid = self.state, self.wall(), self.rd.run_id
        if stop is not None and stop.interrupted:
            self.save("interrupted", steps=state.steps, t=state.t, wall_seconds=wall, error=stop.reason)
            return RunResult(rid, "interrupted", self.rd.path, self.outcomes, state.steps, state.t,
                             wall, stop.reason)
        self.measure_due_outcomes()
        if stop is not None:
            snapshots.save_snapshot(self.rd.snapshot_path(len(self.schedule.snapshots) - 1), state)
        self._catalogue_outcomes()
        self.save("done", steps=state.steps, t=state.t, wall_seconds=wall, finished_at=_now(),
                  stop_reason=stop.reason if stop else f"reached t_end = {self.config.output.t_end:g} s")
        return RunResult(rid, "done", self.rd.path, self.outcomes, state.steps, state.t, wall)

    def write_failed(self, exc: OSError) -> RunResult:
        """A write failed (disk full, a file-size limit): the run stops, interrupted, with its
        last complete checkpoint (files are replaced only once written whole)."""
        state = self.state
        where = f" at t = {state.t:.6g} s, step {state.steps}" if state is not None else ""
        again = ("its last checkpoint is kept: free space (or raise the file-size limit) and "
                 "run the same command again to resume" if self.rd.checkpoint_path.exists()
                 else "it has no checkpoint yet: free space (or raise the file-size limit) and "
                 "run the same command again to start it again")
        message = f"{exc}; the run stopped{where}; {again}"
        try:
            self.save_progress("interrupted", error=message)
        except OSError:
            pass                          # run.json cannot be written either: said on stderr
        print(f"pyexp: run {self.rd.run_id}: {message}", file=sys.stderr)
        return RunResult(self.rd.run_id, "interrupted", self.rd.path, self.outcomes,
                         state.steps if state else 0, state.t if state else 0.0, self.wall(),
                         message)

    def failed(self, exc: Exception) -> RunResult:
        """A run stopped by a non-finite value (RunFailed) or by an error the kernels returned
        (sph.KernelError, e.g. an allocation that failed): recorded as failed, where it was."""
        self.save_progress("failed", error=str(exc), finished_at=_now())
        return RunResult(self.rd.run_id, "failed", self.rd.path, [], self.record["steps"],
                         self.record["t"], self.record["wall_seconds"], str(exc))


def _run_locked(job: _Run, progress: bool, max_wall_seconds) -> RunResult:
    job.open_record()           # raises before any record is written: nothing to mark failed
    try:
        job.resume_or_start(progress)
        job.write_due_snapshots()
        stop = _advance(job, progress, max_wall_seconds)
        with _Signals():                # a second SIGTERM must not cut the final checkpoint
            return job.finish(stop)
    except (RunFailed, sph.KernelError) as exc:
        return job.failed(exc)
    except OSError as exc:              # a write failed: disk full, a file-size limit
        return job.write_failed(exc)
    except BaseException as exc:
        # an unexpected error or KeyboardInterrupt outside the loop: record it, then re-raise
        job.save("failed", wall_seconds=job.wall(), error=f"{type(exc).__name__}: {exc}",
                 finished_at=_now())
        raise


def _advance(job: _Run, progress: bool, max_wall_seconds) -> _Stop | None:
    """Advances the run chunk by chunk to t_end; returns why it stopped before, or None."""
    state, schedule, out = job.state, job.schedule, job.config.output
    late = job.late_phase()
    last_checkpoint = time.perf_counter()
    with _Signals() as signals, _Bar(progress, state.t, out.t_end, f"run {job.rd.run_id}") as bar:
        while not schedule.finished(state.t):
            chunk_start = time.perf_counter()
            max_steps = out.chunk_steps - state.steps % out.chunk_steps
            stats = sph.advance(state, max_steps, t_stop=schedule.next_event(state.t))
            job.after_chunk(stats)
            if late is not None and schedule.is_late_phase_check(state.t):
                job.switch_late_phase(late)
            if schedule.is_early_stop_check(state.t) and (reason := job.settled()):
                return _Stop(reason, interrupted=False)
            now = time.perf_counter()
            bar.update(state.t, stats["steps"] / max(now - chunk_start, 1e-9))
            if now - last_checkpoint >= out.checkpoint_interval:
                job.checkpoint()
                last_checkpoint = now
                job.save_progress()
            if signals.received:
                return _Stop(f"interrupted by {signals.received}", interrupted=True)
            if max_wall_seconds is not None and now - job.started >= max_wall_seconds:
                return _Stop(f"stopped after max_wall_seconds = {max_wall_seconds} s", interrupted=True)
    return None


def _run_config(rd):
    """The config a run directory's ``config.json`` holds (its sections, without the resolved
    extras written beside them)."""
    from .config import _SECTIONS, from_dict  # noqa: PLC0415

    return from_dict({k: v for k, v in rd.read_config().items() if k in _SECTIONS})


def _nominal_time_to_contact(config, derived) -> float:
    """Time (s) from the start (``ic.START_DISTANCE_RADII``) to contact (centre distance
    R_t + R_i, ``ic.CONTACT_DISTANCE_RADII``) on the point-mass orbit of the nominal bodies
    (``ic.impact_geometry``); 0 if they start in contact. Raises ValueError where no such orbit
    reaches the start distance."""
    return ic.impact_geometry(config.impact.v_imp, config.impact.theta_imp,
                              0.5 * (derived["radius_m"] + derived["radius_impactor_m"]),
                              derived["m_total_kg"]).time_to_contact or 0.0


def run_timing(run) -> dict:
    """A run's t_acc (s) and time of contact (s, from the start, on the point-mass orbit of
    its actual bodies), as its checks of the schemes used them, from its checkpoint; for a run
    without one (restored from its record, ``pyexp catalog restore``), from its config, on the
    orbit of the nominal bodies, as ``analyse`` takes it (the actual masses are the nominal ones
    to rounding, far inside the schedule's time tolerance). For ``early_stop.replay``. ``run``: a
    run directory, or a run id in the default workspace."""
    rd = RunDirectory(Path(run) if (Path(run) / "run.json").exists() else find_run_dir(str(run)))
    if not rd.checkpoint_path.exists():
        config = _run_config(rd)
        derived = pair_derived(config)
        return {"t_acc_s": float(derived["t_acc_s"]),
                "t_contact_s": float(_nominal_time_to_contact(config, derived))}
    info = snapshots.read_checkpoint(rd.checkpoint_path).info
    impact = info.get("impact", {})
    return {"t_acc_s": float(impact["t_acc_s"]),
            "t_contact_s": float(impact.get("time_to_contact_s") or 0.0)}


def analyse(run, workspace=None, catalogue: bool = True) -> list:
    """Measures a run's outcome at each of its snapshots and merges them with the outcomes the
    run measured itself (those, taken from the exact state, win at a time both have; none is
    ever dropped); writes the merged list to ``outcomes.json`` and the catalogue, and returns
    it, in time order."""
    rd = RunDirectory(find_run_dir(run, workspace))
    from .schedule import at  # noqa: PLC0415

    config = _run_config(rd)
    derived = pair_derived(config)
    m_target = derived["m_target_kg"]
    t_contact = _nominal_time_to_contact(config, derived)
    measured = rd.read_outcomes()
    merged = list(measured)
    for path in rd.snapshots():
        try:
            data = snapshots.read_snapshot_arrays(path)
        except (OSError, KeyError, ValueError) as exc:
            print(f"pyexp analyse: snapshot {path} cannot be read ({exc}): left out",
                  file=sys.stderr)
            continue
        if any(at(o["t"], data["Time"]) for o in measured):
            continue
        merged.append(_outcome_row(data["Coordinates"], data["Masses"],
                                   float(data["SmoothingLengths"][0]), m_target, data["Time"],
                                   t_contact, data.get("BodyIDs"), data.get("Velocities"),
                                   derived["m_total_kg"]))
    if not merged:
        raise FileNotFoundError(f"run {rd.run_id} has no snapshots to analyse")
    merged.sort(key=lambda o: o["t"])
    rd.write_outcomes(merged)
    if catalogue:
        cat = Catalogue(rd.path.parent / "catalog.sqlite")
        try:
            _catalogue_write(cat, rd.run_id, cat.set_outcomes, rd.run_id, merged)
        finally:
            cat.close()
    return merged
