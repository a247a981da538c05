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
   out, stays not converged, with that reason.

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
from dataclasses import dataclass, field
from pathlib import Path

from . import config as cfg
from .remnants import classify

__all__ = ["STUDY_V_IMPS", "STUDY_THETAS", "LADDER", "MASS_MARGIN", "AXIS_MARGIN", "PointStatus",
           "near_thresholds", "judge", "point_configs", "status", "run", "status_rows", "write_rows",
           "markdown_table", "refinement_seconds", "remaining_estimate", "COST_EXPONENT"]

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
    if c_coarse != c_fine:
        why = f"class changed from {c_coarse} at N = {coarse} to {c_fine} at N = {fine}"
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
           ladder=LADDER, max_n: int | None = None) -> list:
    """Every grid point's PointStatus, judged from the finished runs among ``catalogue_rows``
    (``Catalogue.final_table``) whose run ids the grid's configurations have."""
    by_id = {r["run_id"]: r for r in catalogue_rows
             if r.get("status") == "done" and r.get("shape_class") is not None}
    points = []
    for v, theta in itertools.product(v_imps, thetas):
        p = PointStatus(float(v), float(theta))
        for n, conf in point_configs(base, v, theta, ladder).items():
            rid = cfg.run_id(conf)
            p.run_ids[n] = rid
            if rid in by_id:
                p.classes[n] = by_id[rid]["shape_class"]
                p.outcomes[n] = _outcome_of(by_id[rid])
        points.append(judge(p, ladder, max_n))
    return points


def run(base: cfg.RunConfig, workspace, v_imps=STUDY_V_IMPS, thetas=STUDY_THETAS, ladder=LADDER,
        max_n: int | None = None, budget_s: float | None = None, workers: int = 2,
        threads_per_run: int = 1, progress: bool = True, allow_code_change: bool = False,
        on_round=None) -> list:
    """Runs the grid at the first two rungs, then refines, round by round, every point that
    is not converged at the rung it needs next, until none needs one or ``budget_s`` is spent:
    the wall-clock seconds the refinement runs (rungs above the first two) recorded in the
    catalogue, summed over every call, so that the budget holds across interrupted and
    resumed calls (the grid's first two rungs are not counted nor stopped). Returns the final
    statuses. ``on_round(round, statuses)``
    is called after each round."""
    from . import sweep as sweep_  # noqa: PLC0415
    from .catalogue import Catalogue  # noqa: PLC0415
    from .rundir import workspace_path  # noqa: PLC0415

    ws = workspace_path(workspace)
    for n in tuple(ladder)[:2]:
        if max_n is not None and n > max_n:
            raise cfg.ConfigError(f"max_n = {max_n} is below the ladder's second rung {n}")
    round_no = 0
    while True:
        cat = Catalogue(ws / "catalog.sqlite") if (ws / "catalog.sqlite").exists() else None
        try:
            rows = cat.final_table() if cat is not None else []
        finally:
            if cat is not None:
                cat.close()
        points = status(base, rows, v_imps, thetas, ladder, max_n)
        if on_round is not None:
            on_round(round_no, points)
        # the first two rungs of every point in one sweep (all the grid's runs at once, so
        # that the workers are never idle between rungs), then one rung per round
        todo = [conf for p in points if p.next_n is not None
                for n, conf in point_configs(base, p.v_imp, p.theta_imp, _wanted(p, ladder)).items()]
        if not todo:
            return points
        refining = all(c.impact.n_total not in tuple(ladder)[:2] for c in todo)
        if refining and budget_s is not None and refinement_seconds(points, ladder) >= budget_s:
            for p in points:
                if p.next_n is not None:
                    p.reason += (f"; refinement budget of {budget_s / 3600:g} h spent before "
                                 f"N = {p.next_n}")
            return points
        todo.sort(key=lambda c: (c.impact.n_total, c.impact.v_imp, c.impact.theta_imp))
        report = sweep_.sweep(todo, ws, workers=workers, threads_per_run=threads_per_run,
                              progress=progress, allow_code_change=allow_code_change)
        round_no += 1
        if report.failed and report.computed == len(report.failed):
            raise RuntimeError("every run of the round failed: " +
                               "; ".join(f"{rid}: {err}" for rid, err in report.failed[:3]))


#: how a run's cost grows with N where no run at that N has finished yet: N particles times
#: N^(1/3) steps (the step is set by h ~ N^(-1/3)), so cost ~ N^(4/3)
COST_EXPONENT = 4.0 / 3.0


def remaining_estimate(points, ladder=LADDER) -> dict:
    """The runs still wanted now (each point's next rung, and both first rungs of a point not
    yet run at either) and their estimated wall seconds, per N: {N: (runs, seconds)}. The
    cost of a run at N is the median wall time of the finished runs at N, else that at the
    nearest finished N scaled by (N / N_done)^COST_EXPONENT (None when nothing has finished).
    Refinement that later rungs will ask for is not counted: it depends on their outcomes."""
    walls = {}
    for p in points:
        for n, o in p.outcomes.items():
            if o.get("wall_seconds"):
                walls.setdefault(n, []).append(float(o["wall_seconds"]))
    median = {n: sorted(w)[len(w) // 2] if len(w) % 2 else 0.5 * sum(sorted(w)[len(w) // 2 - 1:
              len(w) // 2 + 1]) for n, w in walls.items()}
    wanted = {}
    for p in points:
        if p.next_n is None:
            continue
        for n in _wanted(p, ladder):
            wanted[n] = wanted.get(n, 0) + 1
    out = {}
    for n, count in sorted(wanted.items()):
        if n in median:
            cost = median[n]
        elif median:
            near = min(median, key=lambda m: abs(math.log(n / m)))
            cost = median[near] * (n / near) ** COST_EXPONENT
        else:
            cost = None
        out[n] = (count, None if cost is None else count * cost)
    return out


def refinement_seconds(points, ladder=LADDER) -> float:
    """Wall-clock seconds the points' runs above the ladder's first two rungs recorded."""
    first = tuple(ladder)[:2]
    return float(sum(o.get("wall_seconds") or 0.0 for p in points for n, o in p.outcomes.items()
                     if n not in first))


def _wanted(point: PointStatus, ladder) -> tuple:
    first = tuple(ladder)[:2]
    if point.next_n in first:
        return tuple(n for n in first if n not in point.classes)
    return (point.next_n,)


def status_rows(points, ladder=LADDER, v_esc: float | None = None) -> list:
    """One flat row per point (for CSV / JSON / pandas): class, M_lr / M_target, b/a, c/a and
    run id at each N, the finest N, its class, converged, near (the thresholds within the
    margins at the finest N) and the reason."""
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
                   near="; ".join(p.near), next_n=p.next_n, reason=p.reason)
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
