"""The converged atlas: one grid of impact conditions run at a ladder of resolutions, and refined
where the shape class moves (``pyexp atlas``; analysis/atlas/README.md).

Every grid point (v_imp, theta_imp) is run at the first two resolutions of the ladder
(``LADDER``: 2000, 4000, 8000, 16000 particles in all). Its class is then judged from the
finest two it has (N_{k-1}, N_k), by these rules (the project's, in the spirit of a convergence
study: a class counts when it holds at two successive resolutions):

1. classes differ between N_{k-1} and N_k -> not converged: run N_{k+1};
2. classes agree, and N_k is a refinement rung (k >= 2, the third rung or beyond) -> converged;
3. classes agree at the first two rungs, and the outcome at N_k is farther than the margins
   (``MASS_MARGIN``, ``AXIS_MARGIN``) from every threshold of Table 1 that decides its class
   -> converged;
4. classes agree at the first two rungs but the outcome at N_k lies within the margins of a
   threshold (``near_thresholds``) -> not converged: run N_{k+1};
5. a point that needs a rung above the ladder (or above ``max_n``), or for which the budget ran
   out, stays not converged, with that reason;
6. a class that is "unclassified", or that the outcome's own values do not give (a value
   missing), cannot be judged: not converged, run N_{k+1}.

The refinement budget is wall-clock seconds (thread-seconds for one-thread runs): everything
the refinement runs (rungs above the first two) have recorded, finished or not, in the
catalogue or, for a run a sweep has not catalogued yet, in its ``run.json``. Once it is spent,
no refinement run starts, and the points that wanted one say so; a refinement run already
started is finished, so that a call interrupted and resumed does what one unbroken call does.
Before it is spent, a round starts only as many new refinement runs as the rest of the budget
pays for at the runs' estimated cost (``run_costs``), after the started runs' estimated rest, so
the budget is overrun by at most about one run's estimate, not a round's. Within a rung, the new
runs start with the points whose class changed (rule 1), then those that cannot be judged
(rule 6), then those near a threshold (rule 4), each by (v_imp, theta_imp): a budget that runs
out within a rung leaves unrefined the points most likely to hold their class. A failed run has
ended: trying it again is a new start, which the budget must pay for.

A point is "near" a threshold when moving M_lr / M_target by up to MASS_MARGIN, or b/a or c/a by
up to AXIS_MARGIN (one at a time, or together), changes its class under
``pyexp.remnants.classify``. The margins are the project's choice, from the resolution study of
the first atlas at 200 m/s, 15 deg (2000 to 64 000 particles): there M_lr / M_target moved by at
most 0.012 over all resolutions and by 0.03 from the early stop to 1e5 s, and b/a and c/a by at
most 0.016 between successive resolutions from 4000 particles up (0.034 from 2000 to 4000).

Runs are found by their run ids (the grid point's configuration at each N), so the atlas
reads exactly the runs its configuration asks for, whatever else the workspace holds, and
running it again resumes: finished runs are skipped, interrupted ones resume from their
checkpoints.
"""

from __future__ import annotations

import csv
import itertools
import json
import math
import statistics
from dataclasses import dataclass, field
from pathlib import Path

from . import config as cfg
from .remnants import classify
# one cost rule for both deadlines (pyexp sweep, pyexp atlas run): the factor, and N^(4/3)
from .sweep import COST_EXPONENT, DEADLINE_COST_FACTOR, scaled_costs

__all__ = ["STUDY_V_IMPS", "STUDY_THETAS", "LADDER", "MASS_MARGIN", "AXIS_MARGIN", "PointStatus",
           "near_thresholds", "judge", "point_configs", "status", "run", "status_rows", "write_rows",
           "markdown_table", "refinement_spent", "remaining_estimate",
           "run_costs", "COST_EXPONENT"]

#: the study's grid (Sect. 3.2): v_imp 50..400 m/s by 25 and theta_imp 5..45 deg by 5
STUDY_V_IMPS = tuple(float(v) for v in range(50, 401, 25))
STUDY_THETAS = tuple(float(t) for t in range(5, 46, 5))
#: particles in all (both bodies), coarsest first; every point is run at the first two
LADDER = (2000, 4000, 8000, 16000)
#: margin on M_lr / M_target (dimensionless, absolute) within which a threshold counts as near
MASS_MARGIN = 0.02
#: margin on b/a and c/a (absolute)
AXIS_MARGIN = 0.03


def _finite(x) -> bool:
    return x is not None and isinstance(x, (int, float)) and math.isfinite(x)


def near_thresholds(m_lr_ratio, b_a, c_a, merger_mass=2.0, mass_margin=MASS_MARGIN,
                    axis_margin=AXIS_MARGIN) -> list:
    """What of an outcome lies within the margins of a Table 1 threshold that decides its class:
    one text per quantity whose change within its margin changes the class (empty: none).
    Axis ratios are kept in [0, 1] when moved; missing axes (a remnant too small to have any)
    are not moved."""
    base = classify(m_lr_ratio, b_a, c_a, merger_mass=merger_mass)
    moves = {"M_lr/M_target": (m_lr_ratio, mass_margin), "b/a": (b_a, axis_margin),
             "c/a": (c_a, axis_margin)}
    names = [k for k, (value, _) in moves.items() if _finite(value)]
    flips = {}
    for signs in itertools.product((-1, 0, 1), repeat=len(names)):
        moved = {k: v for k, (v, _) in moves.items()}
        for name, sign in zip(names, signs):
            value, margin = moves[name]
            moved[name] = value + sign * margin
            if name != "M_lr/M_target":
                moved[name] = min(max(moved[name], 0.0), 1.0)
        other = classify(moved["M_lr/M_target"], moved["b/a"], moved["c/a"], merger_mass=merger_mass)
        if other != base:
            changed = tuple(n for n, s in zip(names, signs) if s)
            flips.setdefault(changed, other)
    notes = []
    for name in names:
        if (name,) in flips:
            value, margin = moves[name]
            notes.append(f"{name} = {value:.3f} within {margin:g} of a threshold "
                         f"({base} -> {flips[(name,)]})")
    if flips and not notes:
        changed, other = min(flips.items(), key=lambda kv: len(kv[0]))
        notes.append(f"{' and '.join(changed)} together within their margins of thresholds "
                     f"({base} -> {other})")
    return notes


@dataclass
class PointStatus:
    """One grid point: its class and outcome at every resolution run (keyed by N, the
    requested particles in all), whether its class has converged and why, and the resolution
    to run next (None: converged, or nothing more to run)."""

    v_imp: float
    theta_imp: float
    classes: dict = field(default_factory=dict)
    outcomes: dict = field(default_factory=dict)
    run_ids: dict = field(default_factory=dict)
    converged: bool = False
    reason: str = ""
    next_n: int | None = None
    near: list = field(default_factory=list)
    failed: dict = field(default_factory=dict)   # {N: why} of the runs that failed at a rung it wants
    budget_stopped_n: int | None = None          # the rung it wanted when the budget ran out
    #: which points a refinement rung runs first (lowest first; see ``judge``), so that a
    #: budget that runs out within a rung has refined the points known not to be converged
    refinement_rank: int = 2

    @property
    def finest_n(self) -> int | None:
        return max(self.classes) if self.classes else None

    @property
    def best_class(self) -> str | None:
        """The class at the finest resolution run (converged or not: see ``converged``)."""
        return self.classes[self.finest_n] if self.classes else None


def judge(point: PointStatus, ladder=LADDER, max_n: int | None = None) -> PointStatus:
    """Sets ``converged``, ``reason``, ``next_n`` and ``near`` of ``point`` from its classes
    and outcomes, by the rules of the module's docstring."""
    ladder = tuple(n for n in ladder if max_n is None or n <= max_n)
    done = []
    for n in ladder:                      # the rungs run, from the coarsest, without a gap
        if n not in point.classes:
            break
        done.append(n)
    point.converged, point.near = False, []
    if len(done) < 2:
        point.next_n = ladder[len(done)] if len(done) < len(ladder) else None
        missing = [n for n in ladder[:2] if n not in point.classes]
        point.reason = (f"not run yet at N = {', '.join(map(str, missing))}" if missing
                        else "the ladder has fewer than two rungs")
        return point
    k = len(done) - 1
    coarse, fine = done[k - 1], done[k]
    above = ladder[k + 1] if k + 1 < len(ladder) else None
    c_coarse, c_fine = point.classes[coarse], point.classes[fine]
    o = point.outcomes.get(fine) or {}
    point.near = near_thresholds(o.get("m_lr_ratio"), o.get("b_a"), o.get("c_a"),
                                 o.get("merger_mass", 2.0))
    unjudged = _unjudgeable(c_fine, o)
    # refined first: a class that changed (known not converged), then one that cannot be
    # judged, then one that holds but lies near a threshold (it may well hold further)
    point.refinement_rank = 0 if c_coarse != c_fine else 1 if unjudged else 2
    if c_coarse != c_fine:
        why = f"class changed from {c_coarse} at N = {coarse} to {c_fine} at N = {fine}"
    elif unjudged:
        why = f"{c_fine} at N = {coarse} and {fine}, but {unjudged}"
    elif k >= 2:
        point.converged, point.next_n = True, None
        point.reason = (f"{c_fine} at N = {coarse} and {fine} (refined)"
                        + (f"; still near a threshold: {'; '.join(point.near)}" if point.near else ""))
        return point
    elif not point.near:
        point.converged, point.next_n = True, None
        point.reason = (f"{c_fine} at N = {coarse} and {fine}, outside the margins of every "
                        "threshold")
        return point
    else:
        why = f"{c_fine} at N = {coarse} and {fine}, but near a threshold: {'; '.join(point.near)}"
    point.next_n = above
    point.reason = why if above is not None else f"{why}; no finer rung in the ladder (max N {fine})"
    return point


def _unjudgeable(recorded: str, outcome: dict) -> str:
    """Why an outcome's class cannot be judged (empty: it can): "unclassified" is no shape,
    and a class its own values do not give (a value missing, or another classification)
    cannot be placed against the thresholds."""
    if recorded == "unclassified":
        return "unclassified: a class cannot be judged"
    derived = classify(outcome.get("m_lr_ratio"), outcome.get("b_a"), outcome.get("c_a"),
                       merger_mass=outcome.get("merger_mass", 2.0))
    if derived != recorded:
        return (f"its outcome values give {derived}, not the recorded {recorded}: the margins "
                "cannot be judged")
    return ""


def point_configs(base: cfg.RunConfig, v_imp: float, theta_imp: float, ladder=LADDER) -> dict:
    """The configuration of one grid point at each N of the ladder."""
    return {n: cfg.apply_overrides(base, {"impact.v_imp": float(v_imp),
                                          "impact.theta_imp": float(theta_imp),
                                          "impact.n_total": int(n)}) for n in ladder}


def _outcome_of(row: dict) -> dict:
    mass_ratio = row.get("mass_ratio")
    return {"m_lr_ratio": row.get("m_lr_ratio"), "b_a": row.get("b_a"), "c_a": row.get("c_a"),
            "m_2nd_ratio": row.get("m_2nd_ratio"), "hit_and_run": row.get("hit_and_run"),
            "t": row.get("t"), "steps": row.get("steps"), "wall_seconds": row.get("wall_seconds"),
            "n_particles": row.get("n_particles"),
            "merger_mass": 1.0 + (mass_ratio if _finite(mass_ratio) else 1.0)}


def status(base: cfg.RunConfig, catalogue_rows, v_imps=STUDY_V_IMPS, thetas=STUDY_THETAS,
           ladder=LADDER, max_n: int | None = None, budget_s: float | None = None,
           workspace=None, failed: dict | None = None) -> list:
    """Every grid point's PointStatus, judged from the finished runs among ``catalogue_rows``
    (``Catalogue.final_table``) whose run ids the grid's configurations have. A run the point
    wants next that failed (a catalogue row with status ``failed``, or ``failed``: {run id:
    why} of runs a sweep refused or lost) is named in its reason and ``failed``. With
    ``budget_s``, the refinement budget is applied as the module's docstring says (the
    walls of runs not catalogued yet are read from ``workspace``'s run directories)."""
    by_id = {r["run_id"]: r for r in catalogue_rows
             if r.get("status") == "done" and r.get("shape_class") is not None}
    errors = {r["run_id"]: r.get("error") or "no reason recorded" for r in catalogue_rows
              if r.get("status") == "failed"}
    errors.update(failed or {})
    points = []
    for v, theta in itertools.product(v_imps, thetas):
        p = PointStatus(float(v), float(theta))
        for n, conf in point_configs(base, v, theta, ladder).items():
            rid = cfg.run_id(conf)
            p.run_ids[n] = rid
            if rid in by_id:
                p.classes[n] = by_id[rid]["shape_class"]
                p.outcomes[n] = _outcome_of(by_id[rid])
        points.append(_note_failures(judge(p, ladder, max_n), ladder, errors))
    if budget_s is not None:
        spent = refinement_spent(points, catalogue_rows, ladder, workspace)
        if spent >= budget_s:
            for p in points:
                if (p.next_n is not None and p.next_n not in tuple(ladder)[:2]
                        and not _started(p.run_ids[p.next_n], catalogue_rows, workspace)):
                    p.reason += (f"; refinement budget of {budget_s / 3600:g} h spent "
                                 f"({spent / 3600:.1f} h) before N = {p.next_n}")
                    p.budget_stopped_n, p.next_n = p.next_n, None
    return points


def _note_failures(point: PointStatus, ladder, errors: dict) -> PointStatus:
    texts = []
    for n in (_wanted(point, ladder) if point.next_n is not None else ()):
        rid = point.run_ids.get(n)
        if rid in errors:
            point.failed[n] = errors[rid]
            texts.append(f"the run at N = {n} ({rid}) failed: {errors[rid]}")
    if texts and point.reason.startswith("not run yet"):
        missing = [n for n in tuple(ladder)[:2] if n not in point.classes and n not in point.failed]
        point.reason = "; ".join(([f"not run yet at N = {', '.join(map(str, missing))}"]
                                  if missing else []) + texts)
    elif texts:
        point.reason = "; ".join([point.reason] + texts)
    return point


def _run_record(workspace, rid) -> dict | None:
    if workspace is None:
        return None
    try:
        return json.loads((Path(workspace) / rid / "run.json").read_text())
    except (OSError, ValueError):
        return None


#: the statuses of a run that has begun and not ended (a failed run has ended: trying it again
#: is a new start, which the budget must pay for)
_UNFINISHED = ("queued", "running", "interrupted")


def _started(rid, catalogue_rows, workspace) -> bool:
    """Whether a run has begun and not ended: its run directory's record says so (it is newer
    than the catalogue while a sweep runs it), else its catalogue row, else a checkpoint."""
    record = _run_record(workspace, rid)
    if record is not None:
        return record.get("status") in _UNFINISHED
    rows = [r for r in catalogue_rows if r.get("run_id") == rid]
    if rows:
        return rows[0].get("status") in _UNFINISHED
    return workspace is not None and any((Path(workspace) / rid).glob("checkpoint*"))


def _wall_so_far(rid, catalogue_rows, workspace) -> float:
    """The wall seconds a run has recorded: the larger of its catalogue row's and its
    ``run.json``'s (a sweep catalogues a run only when it ends, so a row can be older)."""
    walls = [float(r.get("wall_seconds") or 0.0) for r in catalogue_rows if r.get("run_id") == rid]
    record = _run_record(workspace, rid)
    if record is not None:
        walls.append(float(record.get("wall_seconds") or 0.0))
    return max(walls, default=0.0)


def refinement_spent(points, catalogue_rows, ladder=LADDER, workspace=None) -> float:
    """Wall-clock seconds the grid's refinement runs (rungs above the first two) have
    recorded, finished or not: for each, the larger of its catalogue row's and its
    ``run.json``'s in ``workspace``."""
    first = tuple(ladder)[:2]
    wanted = {rid for p in points for n, rid in p.run_ids.items() if n not in first}
    rows = [r for r in catalogue_rows if r.get("run_id") in wanted]
    return sum(_wall_so_far(rid, rows, workspace) for rid in wanted)


def _catalogue_rows(ws: Path) -> list:
    from .catalogue import Catalogue  # noqa: PLC0415

    if not (ws / "catalog.sqlite").exists():
        return []
    cat = Catalogue(ws / "catalog.sqlite", readonly=True)
    try:
        return cat.final_table()
    finally:
        cat.close()


def _round(base, points, rows, ws, ladder, budget_s, given_up, later=frozenset()) -> list:
    """The configurations of the next round: every wanted run at the first two rungs, the
    refinement runs already started, and as many new refinement runs as the rest of the
    budget pays for once the started ones have their estimated cost (at least one while no
    run is started and some budget is left); none a sweep of this call gave up on, and none
    it deferred (``later``: past its deadline), though a deferred run already started keeps
    its estimated cost reserved, as it will be finished by a later call."""
    first, started, held, new = [], [], [], []
    for p in points:
        if p.next_n is None:
            continue
        for n, conf in point_configs(base, p.v_imp, p.theta_imp, _wanted(p, ladder)).items():
            rid = p.run_ids[n]
            if rid in given_up:
                continue
            if n in tuple(ladder)[:2]:
                if rid not in later:
                    first.append(conf)
            elif _started(rid, rows, ws):
                (held if rid in later else started).append(conf)
            elif rid not in later:
                new.append((p.refinement_rank, conf))
    order = (lambda c: (c.impact.n_total, c.impact.v_imp, c.impact.theta_imp))
    # a rung's new runs by the rank of their points (``PointStatus.refinement_rank``), then
    # by (v_imp, theta_imp): the budget goes to the points whose class changed first
    new = [conf for _, conf in sorted(new, key=lambda rc: (rc[1].impact.n_total, rc[0],
                                                            rc[1].impact.v_imp,
                                                            rc[1].impact.theta_imp))]
    if budget_s is not None and new:
        # the started runs will spend about the rest of their estimated cost too
        costs = run_costs(points, ladder)
        left = budget_s - refinement_spent(points, rows, ladder, ws) - sum(
            max((costs.get(c.impact.n_total) or 0.0) - _wall_so_far(cfg.run_id(c), rows, ws), 0.0)
            for c in started + held)
        take, total = 0, 0.0
        for conf in new:
            cost = costs.get(conf.impact.n_total) or 0.0
            if (take or started or held) and total + cost > left:
                break
            take, total = take + 1, total + cost
        new = new[:take]
    return sorted(first + started, key=order) + new


def run(base: cfg.RunConfig, workspace, v_imps=STUDY_V_IMPS, thetas=STUDY_THETAS, ladder=LADDER,
        max_n: int | None = None, budget_s: float | None = None, workers: int = 2,
        threads_per_run: int = 1, progress: bool = True, allow_code_change: bool = False,
        on_round=None, records_dir=None, deadline: float | None = None,
        deferred: set | None = None) -> list:
    """Runs the grid at the first two rungs, then refines, round by round, every point that
    is not converged at the rung it needs next, until none needs one or the refinement
    budget ``budget_s`` (seconds; the module's docstring says how it counts and holds across
    interrupted and resumed calls) is spent. A run that fails or that its sweep refuses is not
    tried again in this call; its point says why (``PointStatus.failed``), and the next call
    tries it again. Returns the final statuses. ``on_round(round, statuses)`` is called
    before each round. With ``records_dir``, each finished run's record is saved there as it
    finishes (``pyexp.archive``). With ``deadline`` (time.time()), no run starts that would
    not end by then at its estimated cost (``deadline_costs``); such runs are left for the
    next call (their ids are added to ``deferred``, a set, where one is given), and the call
    returns once nothing else can start: a session of known length then ends with few runs
    in flight (a run may still take longer than its estimate)."""
    from . import sweep as sweep_  # noqa: PLC0415
    from .rundir import workspace_path  # noqa: PLC0415

    ws = workspace_path(workspace)
    for n in tuple(ladder)[:2]:
        if max_n is not None and n > max_n:
            raise cfg.ConfigError(f"max_n = {max_n} is below the ladder's second rung {n}")
    from .catalogue import Catalogue  # noqa: PLC0415

    # opened once as a writer, as `pyexp run` and `sweep` open it: a catalogue emptied or
    # deleted beside the workspace's runs is then indexed again, rather than refused by the
    # read-only reads below (or read as "no runs", which would sweep every point again)
    Catalogue(ws / "catalog.sqlite").close()
    given_up: dict = {}
    later: set = set()
    tried: set = set()
    round_no = 0
    while True:
        rows = _catalogue_rows(ws)
        points = status(base, rows, v_imps, thetas, ladder, max_n, budget_s, ws, given_up)
        # the first two rungs of every point in one sweep (all the grid's runs at once, so
        # that the workers are never idle between rungs), then one rung per round
        todo = _round(base, points, rows, ws, ladder, budget_s, given_up, later)
        # a run is swept once per call: one that is still wanted after its sweep reported no
        # failure (done, but with no outcome that has a class) would otherwise come back forever
        again = {cfg.run_id(c) for c in todo} & tried
        if again:
            given_up.update({rid: "done, but the catalogue has no outcome with a shape class "
                                  "for it" for rid in again})
            continue
        if on_round is not None:
            on_round(round_no, points)
        if not todo:
            return points
        costs = None if deadline is None else deadline_costs(todo, points, ladder, ws)
        report = sweep_.sweep(todo, ws, workers=workers, threads_per_run=threads_per_run,
                              progress=progress, allow_code_change=allow_code_change,
                              records_dir=records_dir, deadline=deadline, costs=costs)
        tried.update(cfg.run_id(c) for c in todo)
        given_up.update({rid: err or "no reason recorded" for rid, err in report.failed})
        later.update(report.deferred or ())
        if deferred is not None:
            deferred.update(report.deferred or ())
        round_no += 1


def deadline_costs(configs, points, ladder=LADDER, workspace=None) -> dict:
    """{run id: estimated wall seconds still to go} of ``configs`` for a deadline:
    DEADLINE_COST_FACTOR x the cost at its N (``run_costs``), times the fraction of its
    simulated time still to run where its run directory says how far it got (a resumed run).
    A run of an N whose cost cannot be estimated (nothing has finished at any N) is left out:
    it is started until the deadline itself."""
    per_n = run_costs(points, ladder)
    out = {}
    for conf in configs:
        rid, cost = cfg.run_id(conf), per_n.get(conf.impact.n_total)
        if cost is None:
            continue
        record = _run_record(workspace, rid) or {}
        t, t_end = record.get("t"), record.get("t_end") or conf.output.t_end
        done = min(max(float(t) / float(t_end), 0.0), 1.0) if t and t_end else 0.0
        out[rid] = DEADLINE_COST_FACTOR * cost * (1.0 - done)
    return out


def remaining_estimate(points, ladder=LADDER) -> dict:
    """The runs still wanted now (each point's next rung, and both first rungs of a point not
    yet run at either) and their estimated wall seconds, per N: {N: (runs, seconds)}. The
    cost of a run at N is the median wall time of the finished runs at N, else that at the
    nearest finished N scaled by (N / N_done)^COST_EXPONENT (None when nothing has finished).
    Refinement that later rungs will ask for is not counted: it depends on their outcomes."""
    costs = run_costs(points, ladder)
    wanted = {}
    for p in points:
        if p.next_n is None:
            continue
        for n in _wanted(p, ladder):
            wanted[n] = wanted.get(n, 0) + 1
    return {n: (count, count * costs[n] if n in costs else None)
            for n, count in sorted(wanted.items())}


def run_costs(points, ladder=LADDER) -> dict:
    """{N: estimated wall seconds of one run at N} for every N of the ladder: the median wall
    time of the finished runs at N, else that at the nearest finished N scaled by
    (N / N_done)^COST_EXPONENT; empty when nothing has finished."""
    walls = {}
    for p in points:
        for n, o in p.outcomes.items():
            if o.get("wall_seconds"):
                walls.setdefault(n, []).append(float(o["wall_seconds"]))
    return scaled_costs({n: statistics.median(w) for n, w in walls.items()}, ladder)


def _wanted(point: PointStatus, ladder) -> tuple:
    first = tuple(ladder)[:2]
    if point.next_n in first:
        return tuple(n for n in first if n not in point.classes)
    return (point.next_n,)


def status_rows(points, ladder=LADDER, v_esc: float | None = None) -> list:
    """One flat row per point (for CSV / JSON / pandas): class, M_lr / M_target, b/a, c/a and
    run id at each N, the finest N, its class, converged, near (the thresholds within the
    margins at the finest N), the next N, the N the budget stopped it before, and the reason."""
    rows = []
    for p in points:
        row = {"v_imp": p.v_imp, "theta_imp": p.theta_imp}
        if v_esc:
            row["v_imp_over_v_esc"] = p.v_imp / v_esc
        for n in ladder:
            o = p.outcomes.get(n, {})
            row[f"class_{n}"] = p.classes.get(n)
            for key in ("m_lr_ratio", "b_a", "c_a", "hit_and_run"):
                row[f"{key}_{n}"] = o.get(key)
            row[f"run_id_{n}"] = p.run_ids.get(n)
        row.update(finest_n=p.finest_n, best_class=p.best_class, converged=p.converged,
                   near="; ".join(p.near), next_n=p.next_n, budget_stopped_n=p.budget_stopped_n,
                   reason=p.reason)
        rows.append(row)
    return rows


def _cell(row, n) -> str:
    cls = row.get(f"class_{n}")
    if not cls:
        return "-"
    values = [row.get(f"{key}_{n}") for key in ("m_lr_ratio", "b_a", "c_a")]
    text = " / ".join(f"{v:.3f}" if _finite(v) else "-" for v in values)
    return f"{cls} ({text}{', hit-and-run' if row.get(f'hit_and_run_{n}') else ''})"


def markdown_table(rows, ladder=LADDER) -> str:
    """``status_rows`` as a Markdown table: per point, the class and (M_lr / M_target, b/a,
    c/a) at each N ("-": not run), converged or not, and the reason."""
    has_ratio = any("v_imp_over_v_esc" in r for r in rows)
    head = (["v_imp (m/s)", "theta (deg)"] + (["v_imp/v_esc"] if has_ratio else [])
            + [f"N = {n}" for n in ladder] + ["converged", "reason"])
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in rows:
        cells = [f"{r['v_imp']:g}", f"{r['theta_imp']:g}"]
        if has_ratio:
            cells.append(f"{r['v_imp_over_v_esc']:.2f}")
        cells += [_cell(r, n) for n in ladder]
        cells += ["yes" if r["converged"] else "no", str(r["reason"]).replace("|", "/")]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def write_rows(path, rows, ladder=LADDER) -> Path:
    """``status_rows`` as CSV, JSON or Markdown (``markdown_table``), by the file's suffix
    (ValueError for another)."""
    path = Path(path)
    if path.suffix.lower() not in (".csv", ".json", ".md"):
        raise ValueError(f"{path} must end in .csv, .json or .md")
    path.parent.mkdir(parents=True, exist_ok=True)
    if path.suffix.lower() == ".md":
        path.write_text(markdown_table(rows, ladder))
        return path
    if path.suffix.lower() == ".json":
        path.write_text(json.dumps(rows, indent=1))
        return path
    with path.open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]) if rows else ["v_imp", "theta_imp"])
        writer.writeheader()
        writer.writerows(rows)
    return path
