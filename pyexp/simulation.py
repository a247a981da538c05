"""One collision run: initial conditions, the step loop in Fortran chunks, snapshots, the
conserved-quantity log, checkpoints, outcomes, the catalogue row.

Run directory ``WORKSPACE/RUN_ID/`` (the source of truth; the catalogue indexes it):

    config.toml, config.json   the fully resolved configuration (json: with run id and version)
    run.json                   status record: status, times, steps, wall time, error, the code
                               (``code``, ``code_revision``), requested and actual particles
    conserved.csv              t, steps, dt, mass, momentum, angular momentum, kinetic, internal,
                               elastic and potential energy, max damage, per chunk (SI)
    snapshots/snap_KKKK.hdf5   snapshots (SWIFT format, pyexp.snapshots: swiftsimio, yt and
                               pynbody open them) with an XDMF side file
               snap_KKKK.xdmf  (ParaView, meshio)
    checkpoint.hdf5            the state to continue from, bit for bit
    outcomes.json              the outcome at each configured time (pyexp.remnants.outcome)

Nothing is lost: a checkpoint is written every ``output.checkpoint_interval`` wall-clock seconds,
on SIGTERM / SIGINT (then the run stops as ``interrupted``) and at the end. Running the same
configuration again resumes from the checkpoint; chunk boundaries fall on the same steps and
times either way (every ``output.chunk_steps`` steps and at every output time), so a resumed
run equals an uninterrupted one bit for bit (same thread count and build). Every output names
the code that made it (``pyexp.provenance``: version, git revision, compiler and flags in
``run.json``'s ``code``, the snapshots' ``/Code``, the checkpoint and the catalogue); a
checkpoint written by another revision is resumed only with ``allow_code_change`` (recorded
in ``run.json`` as ``code_changes``), and ``supersede`` moves a stale run aside so that a sweep
can compute it again. A non-finite value in the state
stops the run as ``failed``, naming the step, the quantity and the particle; the snapshots
written before stay. A run already ``done`` is not recomputed.
"""

from __future__ import annotations

import json
import math
import os
import platform
import signal
import sys
import time
from dataclasses import dataclass, field, replace
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

from . import __version__, ic, provenance, remnants, snapshots, sph
from .catalogue import Catalogue, row_of_record
from .config import ConfigError, RunConfig, material_of, resolved, run_id, to_toml
from .constants import G_NEWTON
from .eos import tillotson
from .materials import softened

__all__ = ["run", "validate", "RunResult", "RunFailed", "RunBusy", "CodeChanged", "workspace_path",
           "run_directory", "is_stale", "checkpoint_code_problem", "supersede", "current_run_id"]

CONSERVED_COLUMNS = ("t", "steps", "dt", "mass", "px", "py", "pz", "lx", "ly", "lz", "kinetic",
                     "internal", "elastic", "potential", "max_damage")
CONSERVED_UNITS = ("s", "1", "s", "kg", "kg m/s", "kg m/s", "kg m/s", "kg m^2/s", "kg m^2/s",
                   "kg m^2/s", "J", "J", "J", "J", "1")


class RunFailed(RuntimeError):
    """The run stopped on a non-finite value (message: step, quantity, particle)."""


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


def workspace_path(workspace=None) -> Path:
    return Path(workspace or os.environ.get("PYEXP_WORKSPACE", "runs"))


def run_directory(config: RunConfig, workspace=None) -> Path:
    return workspace_path(workspace) / run_id(config)


def _now():
    return datetime.now(timezone.utc).isoformat(timespec="seconds")


def _check_workspace(workspace: Path) -> None:
    try:
        workspace.mkdir(parents=True, exist_ok=True)
        probe = workspace / f".write-test-{os.getpid()}"
        probe.write_text("")
        probe.unlink()
    except OSError as exc:
        raise ConfigError(f"workspace {workspace} is not writable: {exc.strerror or exc}") from exc


def _atomic_write_text(path: Path, text: str) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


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

    def close(self):
        if self.bar is not None:
            self.bar.close()


def _truncate_conserved(path: Path, t_max: float) -> None:
    """Drops log rows written after the checkpoint being resumed from (a killed run's tail)."""
    if not path.exists():
        return
    lines = path.read_text().splitlines(keepends=True)
    keep = [ln for ln in lines if ln.startswith(("#", "t,")) or float(ln.split(",")[0]) <= t_max]
    _atomic_write_text(path, "".join(keep))


def _time_to_first_interaction(config, state):
    """Time (s) at which the centres are 2 R + kernel support apart on the point-mass orbit,
    or None if they start closer than that."""
    imp = config.impact
    reach = 2.0 + state.numerics.kernel_support * state.h / imp.radius
    if reach >= ic.START_DISTANCE_RADII:
        return None
    g = ic.impact_geometry(imp.v_imp, imp.theta_imp, imp.radius, float(state.m.sum()),
                           contact_radii=reach)
    return g.time_to_contact


def _outcome_row(state, m_target, t):
    o = remnants.outcome(state.x, state.m, m_target=m_target, h=state.h)
    return dict(o.as_dict(), t=float(t))


def _check_times(start, every, end):
    """start + k every for k = 1, 2, ... below end (s)."""
    times, k = [], 1
    while start + k * every < end * (1 - 1e-12):
        times.append(start + k * every)
        k += 1
    return times


def settled_reason(outcomes, t, early_stop, t_acc, check_times, t_contact=0.0):
    """Why the run may stop at time ``t`` under ``early_stop`` (pyexp.config.EarlyStopConfig),
    or None: every outcome measured at the checks of the last ``window_t_acc`` t_acc agrees
    with the latest within the tolerances and has its shape class (and ``t`` is at least
    ``min_time_t_acc`` t_acc after contact at ``t_contact``, s)."""
    if t < t_contact + early_stop.min_time_t_acc * t_acc * (1 - 1e-12):
        return None
    window = early_stop.window_t_acc * t_acc
    checks = [c for c in check_times if t - window * (1 + 1e-12) <= c <= t * (1 + 1e-12)]
    needed = int(round(early_stop.window_t_acc / early_stop.check_every_t_acc)) + 1
    by_t = {round(o["t"], 6): o for o in outcomes}
    rows = [by_t.get(round(c, 6)) for c in checks]
    if len(rows) < needed or any(r is None for r in rows):
        return None
    last = rows[-1]
    for r in rows:
        if r["shape_class"] != last["shape_class"]:
            return None
        if abs(r["m_lr_ratio"] - last["m_lr_ratio"]) > early_stop.mass_tolerance * last["m_lr_ratio"]:
            return None
        for key in ("b_a", "c_a"):
            if (r[key] is None) != (last[key] is None):
                return None
            if r[key] is not None and abs(r[key] - last[key]) > early_stop.axis_tolerance:
                return None
    return (f"early stop at t = {t:.0f} s: M_lr/M_target, b/a, c/a within "
            f"{early_stop.mass_tolerance:g} (relative), {early_stop.axis_tolerance:g}, "
            f"{early_stop.axis_tolerance:g} and the shape class unchanged over the last "
            f"{early_stop.window_t_acc:g} t_acc ({window:.0f} s)")


def _rms_speed(state):
    """Mass-weighted rms speed in the centre-of-mass frame (m/s)."""
    v_cm = state.m @ state.v / state.m.sum()
    return float(np.sqrt(state.m @ ((state.v - v_cm) ** 2).sum(axis=1) / state.m.sum()))


def bound_second_remnant(state, m_target, mass_limit):
    """The mass ratio M_2nd / M_target of a second remnant heavier than ``mass_limit`` M_target
    that is gravitationally bound to the largest (two-body energy of the friends-of-friends
    groups' centres of mass < 0), or None when there is none."""
    labels = remnants.friends_of_friends(state.x, remnants.LINKING_FACTOR * state.h, state.m)
    if labels.max(initial=0) < 1:
        return None
    m1, m2 = (float(state.m[labels == k].sum()) for k in (0, 1))
    if m2 < mass_limit * m_target:
        return None
    c = [np.average(state.x[labels == k], axis=0, weights=state.m[labels == k]) for k in (0, 1)]
    v = [np.average(state.v[labels == k], axis=0, weights=state.m[labels == k]) for k in (0, 1)]
    reduced = m1 * m2 / (m1 + m2)
    energy = 0.5 * reduced * float(np.sum((v[1] - v[0]) ** 2)) \
        - G_NEWTON * m1 * m2 / float(np.linalg.norm(c[1] - c[0]))
    return m2 / m_target if energy < 0.0 else None


def _damaged_fraction(state, threshold):
    """Mass fraction with damage D above ``threshold``."""
    return float(state.m[state.damage > threshold].sum() / state.m.sum())


#: compression-strain doublings allowed when bracketing a pressure (2^60: never reached by
#: a pressure the stiff material holds)
_BRACKET_DOUBLINGS = 60


def pressure_preserving_density(rho, u, stiff, soft, iterations=60):
    """Densities at which ``soft`` has the pressure ``stiff`` has at (rho, u), where that is
    positive (elsewhere rho itself). Softening at fixed density would drop the pressure, and
    with it the frictional strength mu p of the rubble, by the stiffness factor at once: a
    spinning merged pair then flew apart in the first steps. Bisection: the Tillotson pressure
    rises with density in compression."""
    rho = np.asarray(rho, dtype=float)
    u = np.asarray(u, dtype=float)
    target, _ = tillotson(rho, u, stiff)
    out = rho.copy()
    squeezed = target > 0.0
    if not squeezed.any():
        return out
    r, e, p_goal = rho[squeezed], u[squeezed], target[squeezed]
    lo = r.copy()
    hi = r.copy()
    for _ in range(_BRACKET_DOUBLINGS):    # widen until the soft pressure reaches the goal
        short = tillotson(hi, e, soft)[0] < p_goal
        if not short.any():
            break
        hi[short] = soft.rho0 + 2.0 * (hi[short] - soft.rho0) + 1e-3 * soft.rho0
    else:
        raise RuntimeError(f"pressure_preserving_density: {int(short.sum())} particles' "
                           f"pressures (up to {p_goal[short].max():.3e} Pa) not reached by "
                           f"{soft.name} below rho = {hi[short].max():.1f} kg m^-3")
    for _ in range(iterations):
        mid = 0.5 * (lo + hi)
        below = tillotson(mid, e, soft)[0] < p_goal
        lo = np.where(below, mid, lo)
        hi = np.where(below, hi, mid)
    out[squeezed] = 0.5 * (lo + hi)
    return out


def soften(state, late_phase) -> dict:
    """Switches ``state`` to the late-phase scheme (pyexp.config.LatePhaseConfig): every
    material softened by its stiffness factor at unchanged pressure (the density of compressed
    particles raised to match, ``pressure_preserving_density``), fracture off, derivatives
    recomputed."""
    soft = tuple(softened(m, late_phase.stiffness_factor) for m in state.materials)
    rho_before = state.rho.copy()
    for slot, (stiff, weak) in enumerate(zip(state.materials, soft), start=1):
        on = state.mat == slot
        state.rho[on] = pressure_preserving_density(state.rho[on], state.u[on], stiff, weak)
    state.materials = soft
    state.numerics = replace(state.numerics, fracture=False)
    sph.derivatives(state)
    info = {"t_switch": state.t, "steps_at_switch": state.steps,
            "stiffness_factor": late_phase.stiffness_factor,
            "damaged_fraction": _damaged_fraction(state, late_phase.damaged_threshold),
            "rms_speed_m_s": _rms_speed(state),
            "max_density_change": float(np.max(state.rho / rho_before - 1.0, initial=0.0))}
    state.info["late_phase"] = info
    return info


def validate(config: RunConfig) -> None:
    """Checks what the dataclasses cannot check alone (that the impact orbit exists), before
    any compute; raises ConfigError naming the value."""
    imp = config.impact
    material = material_of(imp)
    mass = 2.0 * ic.two_body_derived(imp.radius, material)["m_target_kg"]
    try:
        ic.impact_geometry(imp.v_imp, imp.theta_imp, imp.radius, mass)
    except ValueError as exc:
        raise ConfigError(f"impact: {exc}") from exc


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
    _check_workspace(ws)
    run_dir = ws / run_id(config)
    done = _finished(run_dir)
    if done is not None:
        return done
    (run_dir / "snapshots").mkdir(parents=True, exist_ok=True)
    lock = _lock(run_dir)
    try:
        if not allow_code_change:
            problem = checkpoint_code_problem(run_dir)
            if problem:
                raise CodeChanged(problem)
        return _finished(run_dir) or _run_locked(config, ws, run_dir, threads, progress,
                                                 catalogue, max_wall_seconds, allow_code_change)
    finally:
        lock.close()


def done_record(run_dir: Path):
    """(run.json record, outcomes) of a run directory whose run is done, else None."""
    record_path = run_dir / "run.json"
    if not record_path.exists():
        return None
    record = json.loads(record_path.read_text())
    if record.get("status") != "done":
        return None
    return record, json.loads((run_dir / "outcomes.json").read_text())


def _finished(run_dir: Path):
    done = done_record(run_dir)
    if done is None:
        return None
    record, outcomes = done
    return RunResult(run_dir.name, "done", run_dir, outcomes, record.get("steps", 0),
                     record.get("t", 0.0), record.get("wall_seconds", 0.0), recomputed=False)


class RunBusy(RuntimeError):
    """Another live process is running the same configuration."""


def _lock(run_dir: Path):
    """An exclusive lock on the run directory (released when the process dies, even by kill -9)."""
    import fcntl  # noqa: PLC0415

    handle = (run_dir / ".lock").open("a+")
    try:
        fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError as exc:
        handle.close()
        raise RunBusy(f"run {run_dir.name} is being computed by another process right now "
                      f"(lock {run_dir / '.lock'})") from exc
    return handle


def checkpoint_code_problem(run_dir: Path) -> str | None:
    """Why the checkpoint of ``run_dir`` cannot be resumed by this installation (written by
    another code revision, or in another checkpoint format), or None (no checkpoint, or the
    same code)."""
    path = Path(run_dir) / "checkpoint.hdf5"
    if not path.exists():
        return None
    fmt, code = provenance.checkpoint_provenance(path)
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
    record_path = Path(run_dir) / "run.json"
    try:
        record = json.loads(record_path.read_text())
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
        data = json.loads((Path(run_dir) / "config.json").read_text())
        return run_id(from_dict({k: v for k, v in data.items() if k in _SECTIONS}))
    except (OSError, ValueError, TypeError):
        return None


def supersede(run_dir: Path) -> Path:
    """Moves a run directory aside, to ``WORKSPACE/superseded/RUN_ID.REVISION.TIME/``, so that
    its configuration can be computed again; nothing is deleted. Returns the new place.
    Raises RunBusy when a live process holds the run."""
    run_dir = Path(run_dir)
    lock = _lock(run_dir)
    try:
        try:
            label = provenance.revision_label(json.loads((run_dir / "run.json").read_text()).get("code"))
        except (OSError, json.JSONDecodeError):
            label = "unknown"
        stamp = datetime.now(timezone.utc).strftime("%Y%m%dT%H%M%S")
        target = run_dir.parent / "superseded" / f"{run_dir.name}.{label}.{stamp}"
        target.parent.mkdir(parents=True, exist_ok=True)
        os.replace(run_dir, target)
    finally:
        lock.close()
    return target


def _run_locked(config, ws, run_dir, threads, progress, catalogue, max_wall_seconds,
                allow_code_change=False):
    rid = run_dir.name
    record_path = run_dir / "run.json"
    record = json.loads(record_path.read_text()) if record_path.exists() else {}
    if threads is not None:
        sph.set_threads(threads)
    cat = Catalogue(ws / "catalog.sqlite") if catalogue else None
    full = resolved(config)
    _atomic_write_text(run_dir / "config.toml", to_toml(config))
    _atomic_write_text(run_dir / "config.json", json.dumps(full, indent=1))
    imp, out = config.impact, config.output
    here = provenance.code_info()
    before = record.get("code")
    if before and before != here and provenance.same_code(before, here):
        # the same code built another way (flags, compiler, host's -march=native): recorded,
        # since the last bits may differ from an uninterrupted run
        record.setdefault("code_changes", []).append({
            "at": _now(), "previous_build": before, "resumed_with": here, "host": platform.node()})
    record.update({
        "run_id": rid, "v_imp": imp.v_imp, "theta_imp": imp.theta_imp,
        "n_requested": imp.n_total, "n_particles": record.get("n_particles"),
        "radius": imp.radius, "material": imp.material, "friction_angle": imp.friction_angle,
        "t_end": out.t_end, "seed": imp.seed, "code_version": __version__,
        "code_revision": provenance.code_revision(), "code": here,
        "setup_revision": full["setup_revision"],
        "created_at": record.get("created_at", _now()), "threads": sph.thread_report()[1],
        "host": platform.node(), "pid": os.getpid(), "run_dir": str(run_dir.resolve()),
        "config_json": json.dumps(full),
        "error": None, "finished_at": None,
        "scheme": record.get("scheme", "full physics"), "stop_reason": None})
    wall_before = float(record.get("wall_seconds") or 0.0)

    def save(status, **extra):
        record.update(status=status, **extra)
        _atomic_write_text(record_path, json.dumps(record, indent=1))
        if cat is not None:
            cat.upsert_run(row_of_record(record))

    start = time.perf_counter()
    checkpoint_path = run_dir / "checkpoint.hdf5"
    outcomes_path = run_dir / "outcomes.json"
    conserved_path = run_dir / "conserved.csv"
    material = material_of(imp)
    m_target = ic.two_body_derived(imp.radius, material)["m_target_kg"]
    state = None
    try:
        save("running")
        if checkpoint_path.exists():
            problem = checkpoint_code_problem(run_dir)
            if problem:                          # allowed (run() refuses otherwise): recorded
                fmt, old = provenance.checkpoint_provenance(checkpoint_path)
                record.setdefault("code_changes", []).append({
                    "at": _now(), "checkpoint_code": old, "checkpoint_format": fmt,
                    "resumed_with": provenance.code_info(), "allow_code_change": True})
                record["allow_code_change"] = True
            state = snapshots.read_checkpoint(checkpoint_path)
            outcomes = json.loads(outcomes_path.read_text()) if outcomes_path.exists() else []
            outcomes = [o for o in outcomes if o["t"] <= state.t]
            _truncate_conserved(conserved_path, state.t)
        else:
            state = ic.impact(imp.v_imp, imp.theta_imp, imp.n_total, radius=imp.radius,
                              material=material, seed=imp.seed, numerics=config.numerics,
                              relaxation=config.relaxation, progress=progress,
                              settling=config.settling)
            state.info["config"] = full
            outcomes = []
            _atomic_write_text(conserved_path, "# units: " + ", ".join(CONSERVED_UNITS) + "\n"
                               + ",".join(CONSERVED_COLUMNS) + "\n")
        record["n_particles"] = state.n
        record["m_target"] = float(state.m[state.body == 0].sum())     # kg, the target's mass
        snap_times = out.snapshot_schedule()
        derived = ic.two_body_derived(imp.radius, material)
        t_acc = derived["t_acc_s"]
        es, lp = config.early_stop, config.late_phase
        t_contact = float(state.info.get("impact", {}).get("time_to_contact_s") or 0.0)
        stop_checks = (_check_times(t_contact, es.check_every_t_acc * t_acc, out.t_end)
                       if es.enabled else [])
        outcome_times = tuple(sorted(set(out.outcome_schedule()) | set(stop_checks)))
        soft_checks = (_check_times(t_contact, lp.check_every_t_acc * t_acc, out.t_end)
                       if lp.enabled else [])
        stop_reason = None
        # the moment the bodies' kernels first overlap (centre distance 2 R + 3 h on the
        # point-mass orbit): the damage then is the damage before contact (DESIGN.md pitfall)
        t_touch = _time_to_first_interaction(config, state)
        events = sorted(set(snap_times) | set(outcome_times) | set(soft_checks)
                        | ({t_touch} if t_touch is not None and t_touch < out.t_end else set()))

        def late_phase_due():
            """Checks the late-phase criterion at its check times and switches once."""
            if not lp.enabled or "late_phase" in state.info:
                return
            if not any(abs(state.t - c) <= 1e-9 * max(c, 1.0) for c in soft_checks):
                return
            watch = state.info.setdefault("late_phase_watch", {})
            fraction = _damaged_fraction(state, lp.damaged_threshold)
            previous = watch.get("damaged_fraction")
            watch.update(t=state.t, damaged_fraction=fraction)
            if state.t < t_contact + lp.min_time_t_acc * t_acc * (1 - 1e-12) or previous is None:
                return
            # bulk sound speed of the softened materials at rest, sqrt(f A / rho0) (Tillotson)
            c_soft = math.sqrt(lp.stiffness_factor * min(m.bulk_a / m.rho0 for m in state.materials))
            if fraction - previous < lp.damage_growth_tolerance and \
                    _rms_speed(state) < lp.mach_limit * c_soft and \
                    bound_second_remnant(state, m_target, lp.second_remnant_limit) is None:
                info = soften(state, lp)
                record["scheme"] = (f"late phase: stiffness x{lp.stiffness_factor:g}, fracture off "
                                    f"from t = {info['t_switch']:.0f} s")
                record["late_phase"] = info

        def write_snapshots_due():
            for k, ts in enumerate(snap_times):
                path = run_dir / "snapshots" / f"snap_{k:04d}.hdf5"
                if ts <= state.t * (1 + 1e-12) + 1e-12 and not path.exists():
                    tmp = path.with_name(path.stem + ".tmp.hdf5")
                    snapshots.write_snapshot(tmp, state)
                    os.replace(tmp, path)           # a killed run never leaves half a snapshot
                    snapshots.write_xdmf(path, state.n, state.t)

        def measure_outcomes_due():
            done_times = {o["t"] for o in outcomes}
            for ts in outcome_times:
                if ts <= state.t * (1 + 1e-12) + 1e-12 and ts not in done_times:
                    outcomes.append(_outcome_row(state, m_target, ts))
            _atomic_write_text(outcomes_path, json.dumps(outcomes, indent=1))

        def checkpoint():
            tmp = checkpoint_path.with_name("checkpoint.tmp.hdf5")
            snapshots.write_checkpoint(tmp, state)
            os.replace(tmp, checkpoint_path)

        write_snapshots_due()
        last_checkpoint = time.perf_counter()
        bar = _Bar(progress, state.t, out.t_end, f"run {rid}")
        interrupted = None
        with _Signals() as signals:
            try:
                while state.t < out.t_end * (1 - 1e-14):
                    next_event = min(t for t in events if t > state.t * (1 + 1e-14)) \
                        if any(t > state.t * (1 + 1e-14) for t in events) else out.t_end
                    max_steps = out.chunk_steps - state.steps % out.chunk_steps
                    chunk_start = time.perf_counter()
                    stats = sph.advance(state, max_steps, t_stop=next_event)
                    bad = _first_non_finite(state)
                    if bad is not None:
                        name, i, value = bad
                        raise RunFailed(f"non-finite {name} of particle {i} ({value}) after step "
                                        f"{state.steps} at t = {state.t} s")
                    with conserved_path.open("a") as f:
                        f.write(",".join(repr(float(v)) for v in _conserved_row(state, stats)) + "\n")
                    if t_touch is not None and record.get("max_damage_at_contact") is None \
                            and state.t >= t_touch * (1 - 1e-12):
                        record["max_damage_at_contact"] = float(state.damage.max())
                        record["max_damage_at_contact_per_body"] = [
                            float(state.damage[state.body == k].max()) for k in (0, 1)]
                    write_snapshots_due()
                    measure_outcomes_due()
                    late_phase_due()
                    if es.enabled and any(abs(state.t - c) <= 1e-9 * max(c, 1.0) for c in stop_checks):
                        stop_reason = settled_reason(outcomes, state.t, es, t_acc, stop_checks,
                                                     t_contact)
                        if stop_reason:
                            break
                    elapsed = time.perf_counter() - chunk_start
                    bar.update(state.t, stats["steps"] / max(elapsed, 1e-9))
                    now = time.perf_counter()
                    if now - last_checkpoint >= out.checkpoint_interval:
                        checkpoint()
                        last_checkpoint = now
                        save("running", steps=state.steps, t=state.t,
                             wall_seconds=wall_before + now - start)
                    if signals.received:
                        interrupted = f"interrupted by {signals.received}"
                        break
                    if max_wall_seconds is not None and now - start >= max_wall_seconds:
                        interrupted = f"stopped after max_wall_seconds = {max_wall_seconds} s"
                        break
            finally:
                bar.close()
        checkpoint()
        wall = wall_before + time.perf_counter() - start
        if interrupted:
            save("interrupted", steps=state.steps, t=state.t, wall_seconds=wall, error=interrupted)
            return RunResult(rid, "interrupted", run_dir, outcomes, state.steps, state.t, wall,
                             interrupted)
        measure_outcomes_due()
        if stop_reason:
            # the stopped state is the run's last snapshot (in the slot of t_end)
            path = run_dir / "snapshots" / f"snap_{len(snap_times) - 1:04d}.hdf5"
            tmp = path.with_name(path.stem + ".tmp.hdf5")
            snapshots.write_snapshot(tmp, state)
            os.replace(tmp, path)
            snapshots.write_xdmf(path, state.n, state.t)
        if cat is not None:
            cat.set_outcomes(rid, outcomes)
        save("done", steps=state.steps, t=state.t, wall_seconds=wall, finished_at=_now(),
             stop_reason=stop_reason or f"reached t_end = {out.t_end:g} s")
        return RunResult(rid, "done", run_dir, outcomes, state.steps, state.t, wall)
    except RunFailed as exc:
        wall = wall_before + time.perf_counter() - start
        save("failed", steps=state.steps if state else 0, t=state.t if state else 0.0,
             wall_seconds=wall, error=str(exc), finished_at=_now())
        return RunResult(rid, "failed", run_dir, [], state.steps if state else 0,
                         state.t if state else 0.0, wall, str(exc))
    except BaseException as exc:
        # an unexpected error or KeyboardInterrupt outside the loop: record it, then re-raise
        wall = wall_before + time.perf_counter() - start
        save("failed", wall_seconds=wall, error=f"{type(exc).__name__}: {exc}", finished_at=_now())
        raise
    finally:
        if cat is not None:
            cat.close()


def find_run_dir(run, workspace=None) -> Path:
    """The directory of run id ``run`` (or a unique prefix of one) in the workspace."""
    ws = workspace_path(workspace)
    exact = ws / run
    if (exact / "run.json").exists():
        return exact
    matches = [p.parent for p in ws.glob(f"{run}*/run.json")] if run else []
    if len(matches) != 1:
        raise FileNotFoundError(f"no run {run!r} in {ws}" if not matches else
                                f"run id prefix {run!r} is ambiguous in {ws}")
    return matches[0]


def analyse(run, workspace=None, catalogue: bool = True) -> list:
    """Recomputes a run's outcomes from its snapshots (one per snapshot time), writes them to
    ``outcomes.json`` and the catalogue, and returns them."""
    run_dir = find_run_dir(run, workspace)
    config = json.loads((run_dir / "config.json").read_text())
    imp = config["impact"]
    from .config import MATERIALS  # noqa: PLC0415

    material = MATERIALS[imp["material"]]()
    m_target = ic.two_body_derived(imp["radius"], material)["m_target_kg"]
    outcomes = []
    for path in sorted((run_dir / "snapshots").glob("snap_*.hdf5")):
        if path.name.endswith(".tmp.hdf5"):
            continue
        data = snapshots.read_snapshot_arrays(path)
        h = float(data["SmoothingLengths"][0])
        o = remnants.outcome(data["Coordinates"], data["Masses"], m_target=m_target, h=h)
        outcomes.append(dict(o.as_dict(), t=data["Time"]))
    if not outcomes:
        raise FileNotFoundError(f"run {run_dir.name} has no snapshots to analyse")
    _atomic_write_text(run_dir / "outcomes.json", json.dumps(outcomes, indent=1))
    if catalogue:
        cat = Catalogue(run_dir.parent / "catalog.sqlite")
        try:
            cat.set_outcomes(run_dir.name, outcomes)
        finally:
            cat.close()
    return outcomes
