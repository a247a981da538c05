"""Writes the generated sections of analysis/atlas/README.md from the atlas's products.

The README keeps its prose by hand; what the computation decides (the class of every point at
every resolution, how far the atlas has got, the wall time of each part, the class changes
since the first atlas) is written between marker lines

    <!-- BEGIN generated:NAME -->
    ...
    <!-- END generated:NAME -->

so that the text and the numbers cannot drift apart. Sections: ``summary`` (progress, wall
times, classes, changes), ``points`` (the per-point table of ``pyexp atlas status
--markdown``), ``refined`` (the points refined above the second resolution: what moved them),
``earlystop`` (the stop criteria replayed on every run done) and
``conservation`` (each run's conservation budget, and whether the angular-momentum drift moved
the shapes). Run by step ``products`` of make_atlas.sh:

    .venv/bin/python analysis/atlas/readme_tables.py --workspace runs/atlas
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import re
import statistics
import sys
from collections import Counter
from pathlib import Path

from pyexp import atlas
from pyexp import config as cfg
from pyexp.atlas import LADDER
from pyexp.catalogue import Catalogue
from pyexp.remnants import (AXIS_RATIO_THRESHOLD, BILOBED_MASS_TOLERANCE,
                            FLAT_HEMISPHERICAL_MASS_RATIO, MERGER_MASS_RATIO,
                            SUPER_CATASTROPHIC_MASS_RATIO)

HERE = Path(__file__).resolve().parent
#: the 1e5-particle collision of step ``full`` (the study's resolution)
FULL_N, FULL_V_IMP, FULL_THETA = 100000, 200.0, 15.0


def splice(text: str, name: str, body: str) -> str:
    """``text`` with the lines between the markers of section ``name`` replaced by ``body``
    (ValueError naming the section when its markers are missing or repeated)."""
    pattern = re.compile(rf"(<!-- BEGIN generated:{name} -->\n)(.*?)(<!-- END generated:{name} -->)",
                         re.DOTALL)
    found = pattern.findall(text)
    if len(found) != 1:
        raise ValueError(f"README must hold the markers of section {name!r} exactly once "
                         f"(found {len(found)})")
    return pattern.sub(lambda m: m.group(1) + body.rstrip("\n") + "\n" + m.group(3), text)


def _num(text):
    return float(text) if text not in (None, "", "None") else None


def _hours(seconds) -> str:
    return f"{seconds / 3600:.1f} h"


#: the share of a run's last chunks whose time step stands for the steps still to come
RECENT_SHARE = 0.1


def _time_to_finish(row) -> str:
    """"; ~H h more at ..." for an unfinished run: the simulated time left over the median step
    of the last RECENT_SHARE of its chunks (``conserved.csv``), times its mean wall time a step
    so far. Empty when the run directory or its numbers cannot be read."""
    try:
        t, steps, wall = float(row["t"]), int(row["steps"]), float(row["wall_seconds"])
        t_end = float(row["t_end"])
        with open(Path(row["run_dir"]) / "conserved.csv") as f:
            table = list(csv.DictReader(line for line in f if not line.startswith("#")))
        dts = [float(r["dt"]) for r in table]
    except (KeyError, TypeError, ValueError, OSError):
        return ""
    if not dts or steps <= 0 or wall <= 0:
        return ""
    recent = statistics.median(dts[-max(1, math.ceil(RECENT_SHARE * len(dts))):])
    per_step = wall / steps
    left = max(0.0, t_end - t) / recent * per_step
    return (f"; ~{_hours(left)} more at its recent step, dt = {recent:.3g} s, and its mean "
            f"{per_step:.2g} s of wall a step")


def _latest_outcome(row) -> str:
    """"; its outcome at t = ...: CLASS, M_lr/M_target ..." from an unfinished run's own
    outcomes.json (the catalogue holds a run's outcomes only once it has ended); empty when
    there is none or it cannot be read."""
    try:
        with open(Path(row["run_dir"]) / "outcomes.json") as f:
            o = json.load(f)[-1]
        return (f"; its latest outcome, at t = {float(o['t']):.3g} s: {o['shape_class']}, "
                f"M_lr/M_target = {float(o['m_lr_ratio']):.3f}, b/a = {float(o['b_a']):.3f}, "
                f"c/a = {float(o['c_a']):.3f}")
    except (KeyError, TypeError, ValueError, IndexError, OSError):
        return ""


def summary(atlas_rows, changes_rows, runs, ladder=LADDER, remaining=None,
            budget=None) -> str:
    """The ``summary`` section: per N the points done and their wall time, the convergence,
    the classes at the finest N, the changes since the first atlas, the 1e5-particle run and
    (``remaining``: ``pyexp.atlas.remaining_estimate``) what is still to run, and
    (``budget``: (budget, spent) in seconds) the refinement budget.
    ``runs`` are catalogue rows (``Catalogue.final_table``)."""
    by_id = {r["run_id"]: r for r in runs}
    lines = ["| N (particles) | points done | wall time, all runs | per run (median, range) |",
             "|---|---|---|---|"]
    for n in ladder:
        walls = [by_id[r[f"run_id_{n}"]].get("wall_seconds") for r in atlas_rows
                 if r.get(f"class_{n}") and r.get(f"run_id_{n}") in by_id]
        walls = [w for w in walls if w]
        spread = (f"{statistics.median(walls) / 60:.0f} min ({min(walls) / 60:.0f}-"
                  f"{max(walls) / 60:.0f})" if walls else "-")
        done = sum(1 for r in atlas_rows if r.get(f"class_{n}"))
        if n in tuple(ladder)[:2]:
            of = f"{done} of {len(atlas_rows)}"
        else:       # a refinement rung is run only where a point needs it (or needed it
            # when the budget ran out)
            wanting = sum(1 for r in atlas_rows
                          if str(n) in (str(r.get("next_n") or ""), str(r.get("budget_stopped_n") or "")))
            of = f"{done} of the {done + wanting} that need it so far"
        lines.append(f"| {n} | {of} | {_hours(sum(walls))} | {spread} |")
    full = [r for r in runs if r.get("n_requested") == FULL_N and r.get("v_imp") == FULL_V_IMP
            and r.get("theta_imp") == FULL_THETA and r.get("status") == "done"]
    lines.append("")
    if full:
        f = full[-1]
        lines.append(f"The {FULL_N}-particle run ({FULL_V_IMP:g} m/s, {FULL_THETA:g} deg): "
                     f"**{f['shape_class']}**, M_lr/M_target = {f['m_lr_ratio']:.3f}, "
                     f"b/a = {f['b_a']:.3f}, c/a = {f['c_a']:.3f} at t = {f['t']:.3g} s; "
                     f"{f['steps']} steps, {_hours(f['wall_seconds'])} wall on "
                     f"{f['threads']} thread(s) (run {f['run_id']}).")
    else:
        started = [r for r in runs if r.get("n_requested") == FULL_N and r.get("v_imp") == FULL_V_IMP
                   and r.get("theta_imp") == FULL_THETA]
        where = (f" ({started[-1].get('status')} at t = {started[-1].get('t') or 0:.3g} s of "
                 f"{started[-1].get('t_end') or 0:.3g} s, {started[-1].get('steps') or 0} steps, "
                 f"{_hours(started[-1].get('wall_seconds') or 0)} wall so far"
                 f"{_time_to_finish(started[-1])}{_latest_outcome(started[-1])})" if started else "")
        lines.append(f"The {FULL_N}-particle run ({FULL_V_IMP:g} m/s, {FULL_THETA:g} deg): "
                     f"not finished{where}.")
    if remaining:
        lines += ["", "Still to run (refinement that later outcomes ask for not counted): " + "; ".join(
            f"{count} at N = {n}" + (f", ~{sec / 3600:.1f} h of one thread" if sec else "")
            for n, (count, sec) in remaining.items()) + "."]
    if budget is not None:
        lines += ["", f"Refinement budget (wall time of the runs above N = {ladder[1]}, finished "
                      f"or not): {_hours(budget[1])} of {_hours(budget[0])} spent."]
    converged = sum(1 for r in atlas_rows if r.get("converged") == "True")
    lines += ["", f"Converged: **{converged} of {len(atlas_rows)}** points."]
    classes = Counter(r["best_class"] for r in atlas_rows if r.get("best_class"))
    if classes:
        lines.append("Class at each point's finest resolution: " + ", ".join(
            f"{c} {k}" for c, k in classes.most_common()) + ".")
    changed = [r for r in changes_rows if r.get("changed") == "True"]
    compared = sum(1 for r in atlas_rows if r.get("class_2000"))
    reasons = Counter(why for r in changed for why in r["why"].split("; "))
    lines.append(f"Changed class since the first atlas: **{len(changed)} of the {compared}** "
                 "points compared" + (": " + ", ".join(f"{k} at {why}" for why, k in
                                                        reasons.most_common()) if reasons else "")
                 + " (`changes.csv`; a change at several steps counts at each).")
    return "\n".join(lines) + "\n"


def _truthy(value) -> bool:
    return str(value).strip().lower() in ("1", "true", "yes")


def _moved_by(row, n_from, n_to) -> str:
    """What took a point's class from its value at ``n_from`` to that at ``n_to``: a change in
    whether the bodies merged, and each of Table 1's thresholds (``pyexp.remnants``) that
    M_lr/M_target, b/a or c/a crossed between the two resolutions."""
    causes = []
    hit_from, hit_to = _truthy(row.get(f"hit_and_run_{n_from}")), _truthy(row.get(f"hit_and_run_{n_to}"))
    if hit_from != hit_to:
        causes.append("the bodies separated" if hit_to else "the bodies merged")
    m_from, m_to = _num(row.get(f"m_lr_ratio_{n_from}")), _num(row.get(f"m_lr_ratio_{n_to}"))
    if m_from is not None and m_to is not None:
        low, high = sorted((m_from, m_to))
        for threshold, what in ((SUPER_CATASTROPHIC_MASS_RATIO, "super-catastrophic"),
                                (FLAT_HEMISPHERICAL_MASS_RATIO, "flat / hemispherical"),
                                (MERGER_MASS_RATIO - BILOBED_MASS_TOLERANCE, "bilobed band")):
            if low < threshold <= high:
                causes.append(f"M_lr/M_target across {threshold:g} ({what})")
    for axis in ("b_a", "c_a"):
        a_from, a_to = _num(row.get(f"{axis}_{n_from}")), _num(row.get(f"{axis}_{n_to}"))
        if a_from is not None and a_to is not None and \
                min(a_from, a_to) < AXIS_RATIO_THRESHOLD <= max(a_from, a_to):
            causes.append(f"{axis.replace('_', '/')} across {AXIS_RATIO_THRESHOLD:g}")
    return ", ".join(causes) or "no threshold crossed"


def _standing(now: str) -> str:
    """"converged" -> "converged", "to N = 8000" -> "go on to N = 8000" (a count's words)."""
    return "go on " + now if now.startswith("to N") else now


def refinement_summary(atlas_rows, ladder=LADDER) -> str:
    """The ``refined`` section: every point that the refinement took (or will take) above the
    ladder's second rung, with its class, whether its bodies merged, M_lr/M_target, b/a and
    c/a at each N run, what moved its class between successive N, and where it stands; and a
    tally of those moves by cause. ``atlas_rows`` are rows of ``atlas.csv``."""
    ladder = tuple(ladder)
    above = {str(n) for n in ladder[2:]}
    refined = [r for r in atlas_rows
               if any(r.get(f"class_{n}") for n in ladder[2:])
               or str(r.get("next_n") or "") in above or str(r.get("budget_stopped_n") or "") in above]
    if not refined:
        return f"No point has needed more than N = {ladder[1]} yet.\n"
    lines = ["| v_imp (m/s) | theta (deg) | N run | class | bodies | M_lr/M_target | b/a | c/a | "
             "what moved the class | now |", "|---|---|---|---|---|---|---|---|---|---|"]
    tally, counts, n_moves = Counter(), Counter(), 0
    for r in sorted(refined, key=lambda r: (float(r["v_imp"]), float(r["theta_imp"]))):
        ns = [n for n in ladder if r.get(f"class_{n}")]

        def ratio(value):       # more digits where three would put it on a threshold
            v, digits = float(value), 3
            while digits < 6 and any(round(v, digits) == t != v for t in (
                    AXIS_RATIO_THRESHOLD, SUPER_CATASTROPHIC_MASS_RATIO, FLAT_HEMISPHERICAL_MASS_RATIO)):
                digits += 1
            return f"{v:.{digits}f}"

        def seq(key, fmt=lambda v: v):
            return " → ".join(fmt(r.get(f"{key}_{n}")) for n in ns)

        moves = []
        for a, b in zip(ns, ns[1:]):
            if r[f"class_{a}"] != r[f"class_{b}"]:
                why = _moved_by(r, a, b)
                moves.append(f"{a} → {b}: {why}")
                n_moves += 1
                tally.update(why.split(", "))
        if r.get("converged") == "True":
            now = "converged"
        elif r.get("next_n"):
            now = f"to N = {r['next_n']}"
        elif r.get("budget_stopped_n"):
            now = f"budget spent before N = {r['budget_stopped_n']}"
        else:
            now = "not converged"
        counts[now] += 1
        lines.append(
            f"| {float(r['v_imp']):g} | {float(r['theta_imp']):g} | {', '.join(map(str, ns))} | "
            f"{seq('class')} | "
            f"{seq('hit_and_run', lambda v: 'hit-and-run' if _truthy(v) else 'merged')} | "
            f"{seq('m_lr_ratio', ratio)} | {seq('b_a', ratio)} | {seq('c_a', ratio)} | "
            f"{'; '.join(moves) or '-'} | {now} |")
    head = (f"{len(refined)} points were taken above N = {ladder[1]} (their class moved between "
            f"resolutions, or their outcome lies within the margins of a threshold): "
            + ", ".join(f"{k} {_standing(what)}" for what, k in
                        sorted(counts.items(), key=lambda kv: (-kv[1], kv[0]))) + ".")
    if tally:
        head += (f" Their class moved {n_moves} times between successive N; what moved it (a move "
                 "can have several causes): " + "; ".join(f"{why} ({k})" for why, k in tally.most_common())
                 + ".")
    return head + "\n\n" + "\n".join(lines) + "\n"


def early_stop_summary(rows) -> str:
    """The ``earlystop`` section: for each criterion of ``early_stop.csv`` (rows of
    early_stop_study.py), at how many of the points run so far it gives the outcome at 1e5 s
    within the tolerances, the simulated time it would save, and its worst misses."""
    by = {}
    for r in rows:
        by.setdefault(r["criterion"], []).append(r)
    if not by:
        return "No run has recorded its outcome to 1e5 s yet.\n"
    points = len({(r["v_imp"], r["theta_imp"], r["n_total"]) for r in rows})
    lines = [f"Over the {points} runs done so far (all resolutions):", "",
             "| criterion | passes | simulated time saved | worst M_lr miss | worst axis miss |",
             "|---|---|---|---|---|"]
    for name, sel in by.items():
        t_end = sum(float(r["t_end_s"]) for r in sel)
        saved = sum(float(r["t_end_s"]) - float(r["t_stop_s"]) for r in sel) / t_end
        mass = max(abs(_num(r["m_lr_rel_change"]) or 0.0) for r in sel)
        axes = [abs(_num(r["axis_change"]) or 0.0) for r in sel]
        finite = [a for a in axes if math.isfinite(a)]
        axis = f"{max(finite):.3f}" if finite else "-"
        if len(finite) < len(axes):       # a remnant too small to have axes at one of the times
            axis += f" ({len(axes) - len(finite)} without axes at one end)"
        passes = sum(r["passes"] == "True" for r in sel)
        lines.append(f"| {name} | {passes} of {len(sel)} | {100 * saved:.0f} % | "
                     f"{100 * mass:.1f} % | {axis} |")
    return "\n".join(lines) + "\n"


#: the drift of angular momentum, as a fraction of the run's own initial |L|, past which a run's
#: shapes are checked for its effect (as analysis/conservation_report.py's
#: OWN_ANGULAR_MOMENTUM_LIMIT, which lists those runs)
SPIN_DRIFT_LIMIT = 0.1
#: the time from which a drifting run's shape is compared with its last (1e5 s): the first
#: ~12 t_acc, by which the collision is over and most of the drift is still to come (it grows
#: linearly in time in a settled remnant), so what moves after it bounds what the drift did,
#: together with any late reaccumulation
SETTLED_T = 2e4


def _where(row) -> str:
    return f"{float(row['v_imp']):g} m/s, {float(row['theta_imp']):g} deg, N = {row['n_particles']}"


def conservation_summary(rows, outcomes_of) -> str:
    """The ``conservation`` section: over the rows of conservation.csv
    (analysis/conservation_report.py), the median and worst change of mass, momentum, energy
    and angular momentum, the runs whose angular momentum drifted by more than
    SPIN_DRIFT_LIMIT of their own, and, for those that finished, how far b/a, c/a and the
    class moved from the outcome nearest SETTLED_T to their last (``outcomes_of(run_id)``:
    the run's outcome rows, ``t``, ``b_a``, ``c_a``, ``shape_class``, ``m_lr_ratio``, in time
    order). A run whose M_lr/M_target moved by more than atlas.MASS_MARGIN over that span is
    named apart, not compared: its bodies separated or re-merged, which moves the shape whatever
    the drift did."""
    def values(key):
        return [(abs(v), r) for r in rows if (v := _num(r.get(key))) is not None]

    def spread(key, fmt):
        pairs = values(key)
        if not pairs:
            return "-"
        worst, at = max(pairs, key=lambda p: p[0])
        return (f"median {fmt(statistics.median(v for v, _ in pairs))}, worst {fmt(worst)} "
                f"({_where(at)})")

    if not rows:
        return "No run has a conservation log yet.\n"
    done = [r for r in rows if r.get("status") == "done"]
    sci, pct = (lambda v: f"{v:.1e}"), (lambda v: f"{100 * v:.1f} %")
    mass = max((v for v, _ in values("mass_change")), default=0.0)
    lines = [f"Over the {len(rows)} run{'s' if len(rows) > 1 else ''} of the workspace "
             f"({len(done)} finished), from the first "
             "logged step to the last (`conservation.txt`):", "",
             f"- mass: worst change {sci(mass)} of the total;",
             f"- momentum: {spread('momentum_change', sci)} of M_imp v_imp;",
             f"- energy: {spread('energy_change', pct)} of the impact's kinetic energy in the "
             "centre-of-mass frame;",
             f"- angular momentum: {spread('angular_momentum_change', pct)} of M_imp v_imp "
             f"(R_t + R_i); of the run's own initial |L|: {spread('angular_momentum_change_of_l0', pct)}."]
    drifting = [r for v, r in values("angular_momentum_change_of_l0") if v > SPIN_DRIFT_LIMIT]
    if not drifting:
        lines.append(f"- No run's angular momentum drifted by more than "
                     f"{100 * SPIN_DRIFT_LIMIT:.0f} % of its own.")
        return "\n".join(lines) + "\n"
    angles = sorted({float(r["theta_imp"]) for r in drifting})
    span = f"{angles[0]:g}" + (f"-{angles[-1]:g}" if len(angles) > 1 else "")
    lines.append(f"- {len(drifting)} run{'s' if len(drifting) > 1 else ''} drifted by more than "
                 f"{100 * SPIN_DRIFT_LIMIT:.0f} % of {'their' if len(drifting) > 1 else 'its'} own |L|, "
                 f"{'all ' if len(drifting) > 1 else ''}at theta_imp = {span} deg.")
    moves, changed, compared, times, regrown = [], [], 0, [], []
    for r in drifting:
        if r.get("status") != "done":
            continue
        outcomes = [o for o in outcomes_of(r["run_id"])
                    if o.get("b_a") is not None and o.get("c_a") is not None]
        if len(outcomes) < 2:
            continue
        settled = min(outcomes, key=lambda o: abs(o["t"] - SETTLED_T))
        last = outcomes[-1]
        if last["t"] <= settled["t"]:
            continue
        mass_then, mass_last = _num(settled.get("m_lr_ratio")), _num(last.get("m_lr_ratio"))
        if (mass_then is not None and mass_last is not None
                and abs(mass_last - mass_then) > atlas.MASS_MARGIN):
            # the largest remnant gained or lost a body after SETTLED_T: its shape then moves
            # by reaccumulation, which says nothing about the drift
            regrown.append(f"{_where(r)}, M_lr/M_target {mass_then:.3f} at "
                           f"{settled['t']:.3g} s, {mass_last:.3f} at the end (b/a moved by "
                           f"{abs(last['b_a'] - settled['b_a']):.3f}, c/a by "
                           f"{abs(last['c_a'] - settled['c_a']):.3f}; "
                           f"{settled['shape_class']} -> {last['shape_class']})")
            continue
        compared += 1
        times.append(settled["t"])
        moves.append((abs(last["b_a"] - settled["b_a"]), abs(last["c_a"] - settled["c_a"])))
        if last["shape_class"] != settled["shape_class"]:
            changed.append(f"{_where(r)}: {settled['shape_class']} -> {last['shape_class']}")
    if compared:
        lines.append(f"- In the {compared} of them that finished, from the outcome nearest "
                     f"{SETTLED_T:.0e} s (at {min(times):.3g}-{max(times):.3g} s) to the last, "
                     "b/a moved by at most "
                     f"{max(m[0] for m in moves):.3f} and c/a by at most {max(m[1] for m in moves):.3f}; "
                     + (f"{len(changed)} changed class ({'; '.join(changed)})." if changed
                        else "no class changed."))
    if regrown:
        lines.append(f"- Not compared, because the largest remnant's mass moved by more than "
                     f"{atlas.MASS_MARGIN} of M_target after that outcome (reaccumulation, not "
                     f"the drift): {'; '.join(regrown)}.")
    return "\n".join(lines) + "\n"


def resolution_figure(folder) -> str:
    """The ``resolution`` section: the figure of every resolution of 200 m/s, 15 deg where step
    products drew one (a run of that point has finished), else the lost workspace's, named so."""
    if (Path(folder) / "resolution_200_15.png").exists():
        return "![resolution study at 200 m/s, 15 deg](resolution_200_15.png)\n"
    if (Path(folder) / "before-reset" / "resolution_200_15.png").exists():
        return ("No run of 200 m/s, 15 deg has finished in this workspace yet. The figure of the "
                "lost workspace (`before-reset/`, the 1e5-particle run at 2.7e4 s):\n\n"
                "![resolution study at 200 m/s, 15 deg, lost workspace]"
                "(before-reset/resolution_200_15.png)\n")
    return "No run of 200 m/s, 15 deg has finished yet.\n"


def _read(path):
    path = Path(path)
    if not path.exists():
        return []
    with path.open(newline="") as f:
        return list(csv.DictReader(f))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--workspace", default="runs/atlas")
    ap.add_argument("--readme", default=str(HERE / "README.md"))
    ap.add_argument("--atlas", default=str(HERE / "atlas.csv"))
    ap.add_argument("--points", default=str(HERE / "atlas.md"),
                    help="the per-point table (`pyexp atlas status --markdown`)")
    ap.add_argument("--changes", default=str(HERE / "changes.csv"))
    ap.add_argument("--config", default=str(HERE / "atlas.toml"),
                    help="the atlas's run settings (as for `pyexp atlas status`)")
    ap.add_argument("--early-stop", dest="early_stop", default=str(HERE / "early_stop.csv"))
    ap.add_argument("--conservation", default=str(HERE / "conservation.csv"),
                    help="each run's conservation budget (analysis/conservation_report.py --csv)")
    ap.add_argument("--ladder", default=",".join(map(str, LADDER)),
                    help="the atlas's particle numbers, coarsest first (as for `pyexp atlas`)")
    ap.add_argument("--budget-hours", dest="budget_hours", type=float, default=None,
                    help="the refinement budget (as for `pyexp atlas run`)")
    args = ap.parse_args(argv)
    try:
        ladder = tuple(int(n) for n in args.ladder.split(","))
    except ValueError:
        ladder = ()
    if len(ladder) < 2 or any(b <= a for a, b in zip(ladder, ladder[1:])):
        print(f"readme_tables: --ladder {args.ladder!r} must be two or more increasing particle "
              "numbers", file=sys.stderr)
        return 2
    if args.budget_hours is not None and not args.budget_hours > 0:
        print(f"readme_tables: --budget-hours {args.budget_hours} must be > 0", file=sys.stderr)
        return 2
    for path in (args.readme, args.atlas, args.points):
        if not Path(path).exists():
            print(f"readme_tables: {path} does not exist (run step products first)", file=sys.stderr)
            return 2
    db = Path(args.workspace) / "catalog.sqlite"
    if not db.exists():
        print(f"readme_tables: no catalogue {db}", file=sys.stderr)
        return 2
    cat = Catalogue(db, readonly=True)
    try:
        runs = cat.final_table()
        outcome_rows = cat.query("SELECT run_id, t, b_a, c_a, shape_class, m_lr_ratio FROM outcomes "
                                 "ORDER BY t")
    finally:
        cat.close()
    by_run = {}
    for o in outcome_rows:
        by_run.setdefault(o["run_id"], []).append(o)

    def outcomes_of(run_id):
        return by_run.get(run_id, [])

    for row in runs:      # the final table leaves run_dir empty; a run's directory is its id
        if not row.get("run_dir") and row.get("run_id"):
            row["run_dir"] = str(Path(args.workspace) / row["run_id"])
    readme = Path(args.readme)
    text = readme.read_text()
    base = cfg.load(args.config)
    budget_s = args.budget_hours * 3600 if args.budget_hours else None
    points = atlas.status(base, runs, ladder=ladder, budget_s=budget_s, workspace=args.workspace)
    remaining = atlas.remaining_estimate(points, ladder)
    budget = (budget_s, atlas.refinement_spent(points, runs, ladder, args.workspace)) if budget_s else None
    try:
        text = splice(text, "summary", summary(_read(args.atlas), _read(args.changes), runs,
                                               ladder, remaining, budget))
        text = splice(text, "points", Path(args.points).read_text())
        text = splice(text, "refined", refinement_summary(_read(args.atlas), ladder))
        text = splice(text, "earlystop", early_stop_summary(_read(args.early_stop)))
        text = splice(text, "conservation", conservation_summary(_read(args.conservation),
                                                                 outcomes_of))
        text = splice(text, "resolution", resolution_figure(Path(args.readme).parent))
    except ValueError as exc:
        print(f"readme_tables: {exc}", file=sys.stderr)
        return 2
    readme.write_text(text)
    print(f"written: {readme}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
