"""Do the runs computed again give what the lost workspace's runs gave?

The atlas's first workspace was lost with its machine on 2026-12-17 (163 finished runs: the
135 points at 2000 particles and 28 at 4000). What it had computed survives in the tables
committed at a4a409f, kept in before-reset/ (runs.csv: each run's steps, wall time and final
outcome). Run ids are the hash of the configuration, so a run computed again has the id of the
lost one: this compares the two, run by run, for every run finished in both.

The runs are deterministic on one thread, but the new machine's processor differs (the build
is -march=native), so floating-point rounding may differ in the last bits; a difference that
grows to the size of the convergence margins would say the outcome is chaotic at that point.

    .venv/bin/python analysis/atlas/reproduction.py --workspace runs/atlas \
        --before analysis/atlas/before-reset/runs.csv --csv analysis/atlas/reproduction.csv
"""

from __future__ import annotations

import argparse
import csv
import statistics
import sys
from pathlib import Path

from pyexp.catalogue import Catalogue, CatalogueDamaged

HERE = Path(__file__).resolve().parent
COMPARED = ("m_lr_ratio", "b_a", "c_a")


def _num(text):
    return float(text) if text not in (None, "", "None") else None


def compare(before_rows, now_rows) -> list:
    """One row per run finished in both: its steps, wall times, outcomes and their changes."""
    before = {r["run_id"]: r for r in before_rows if r.get("status") == "done"}
    out = []
    for now in now_rows:
        old = before.get(now["run_id"])
        if old is None or now.get("status") != "done":
            continue
        row = {"run_id": now["run_id"], "v_imp": now["v_imp"], "theta_imp": now["theta_imp"],
               "n_particles": now["n_particles"], "steps_before": int(old["steps"]),
               "steps_now": now["steps"], "class_before": old["shape_class"],
               "class_now": now["shape_class"], "wall_before": _num(old["wall_seconds"]),
               "wall_now": now["wall_seconds"]}
        for key in COMPARED:
            a, b = _num(old[key]), now.get(key)
            row[f"{key}_change"] = (b - a) if a is not None and b is not None else \
                (0.0 if a is None and b is None else None)
        out.append(row)
    return out


def summary(rows, n_before: int) -> str:
    if not rows:
        return f"none of the {n_before} finished runs of the lost workspace computed again yet"
    same_steps = sum(r["steps_before"] == r["steps_now"] for r in rows)
    same_class = sum(r["class_before"] == r["class_now"] for r in rows)
    lines = [f"{len(rows)} of the {n_before} finished runs of the lost workspace computed again: "
             f"the same number of steps in {same_steps}, the same class in {same_class}"]
    for key in COMPARED:
        worst = max(rows, key=lambda r: abs(r[f"{key}_change"] or 0.0))
        largest = abs(worst[f"{key}_change"] or 0.0)
        lines.append(f"  {key}: " + (f"largest change {largest:.2e} ({worst['v_imp']:g} m/s, "
                                     f"{worst['theta_imp']:g} deg, N = {worst['n_particles']})"
                                     if largest > 0 else "no change in any run"))
    ratios = [r["wall_now"] / r["wall_before"] for r in rows if r["wall_before"] and r["wall_now"]]
    if ratios:
        lines.append(f"  wall time now / before: median {statistics.median(ratios):.2f} "
                     f"({min(ratios):.2f}-{max(ratios):.2f}): the machines' speed, not the code's")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--workspace", default="runs/atlas")
    ap.add_argument("--before", default=str(HERE / "before-reset" / "runs.csv"))
    ap.add_argument("--csv", default=str(HERE / "reproduction.csv"))
    args = ap.parse_args(argv)
    db = Path(args.workspace) / "catalog.sqlite"
    for what, path in (("catalogue", db), ("table of the lost workspace", Path(args.before))):
        if not path.is_file():
            print(f"reproduction: no {what} {path}", file=sys.stderr)
            return 2
    try:
        with open(args.before, newline="") as f:
            before = list(csv.DictReader(f))
        cat = Catalogue(db, readonly=True)
        try:
            rows = compare(before, cat.final_table())
        finally:
            cat.close()
        columns = list(rows[0]) if rows else ["run_id"]
        with open(args.csv, "w", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=columns)
            writer.writeheader()
            writer.writerows(rows)
    except KeyError as exc:
        print(f"reproduction: {args.before} has no column {exc}", file=sys.stderr)
        return 2
    except CatalogueDamaged as exc:
        print(f"reproduction: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:
        print(f"reproduction: {exc.filename or ''}: {exc.strerror or exc}", file=sys.stderr)
        return 1
    print(summary(rows, sum(1 for r in before if r.get("status") == "done")))
    return 0


if __name__ == "__main__":
    sys.exit(main())
