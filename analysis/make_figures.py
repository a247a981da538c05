"""All figures of a workspace's catalogue in one go (PNG, and PDF with --pdf).

    python analysis/make_figures.py --workspace runs --out runs/figures
    python analysis/make_figures.py --workspace runs --where "n_particles = 4000" --pdf

Writes: map.png (M_lr/M_target, b/a, c/a and shape class over (v_imp, theta_imp)), compare.png
(simulated against observed shapes and lightcurve bounds), resolution_V_T.png for every impact
condition that was run at more than one N, and observed_stats.txt. Each is also available alone
through `pyexp plot ...` and `pyexp observed stats`; this script calls the same library
functions (pyexp.catalogue, pyexp.observed, pyexp.plots).
"""

import argparse
import sys
from collections import defaultdict
from pathlib import Path

from pyexp import ic, observed, plots
from pyexp.catalogue import Catalogue


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--workspace", default="runs")
    parser.add_argument("--out", help="output folder (default WORKSPACE/figures)")
    parser.add_argument("--where", help="SQL condition on the runs table")
    parser.add_argument("--shapes", help="observed-shape table (default: as pyexp plot compare)")
    parser.add_argument("--lcdb", default=str(observed.beside_project(observed.DEFAULT_LCDB)),
                        help="LCDB F-D basic table (CSV)")
    parser.add_argument("--pdf", action="store_true")
    args = parser.parse_args()
    out = Path(args.out or Path(args.workspace) / "figures")
    out.mkdir(parents=True, exist_ok=True)
    catalogue = Catalogue(Path(args.workspace) / "catalog.sqlite")
    try:
        rows = catalogue.final_rows(args.where)
    finally:
        catalogue.close()
    if not rows:
        raise SystemExit(f"no runs selected in {args.workspace}")
    # the mutual escape speed the run recorded (unequal bodies), else the equal bodies'
    v_esc = rows[0].get("v_esc") or ic.two_body_derived(rows[0]["radius"] or 50e3)["v_esc_m_s"]
    failed = []

    def figure(name, make):
        """Each figure on its own: one that cannot be made is reported, the others still are."""
        try:
            make()
        except (OSError, ValueError) as exc:
            failed.append(name)
            print(f"{name}: not made: {exc}", file=sys.stderr)

    figure("map.png", lambda: plots.outcome_maps(rows, out / "map.png", v_esc, pdf=args.pdf))
    try:
        shape_rows = observed.read_shapes_table(observed.shapes_table(args.shapes))
    except FileNotFoundError as exc:
        shape_rows = None
        failed += ["compare.png", "observed_stats.txt"]
        print(f"compare.png, observed_stats.txt: not made: {exc}", file=sys.stderr)
    lcdb = Path(args.lcdb) if Path(args.lcdb).exists() else None
    if lcdb is None:
        print(f"note: no LCDB table at {args.lcdb} (--lcdb): no lightcurve bounds, and the models "
              f"without a size of their own are left out", file=sys.stderr)
    if shape_rows is not None:
        stats = observed.shape_statistics(
            shape_rows, fallback_diameters=observed.lcdb_diameters(lcdb) if lcdb else None)
        lightcurves = observed.lightcurve_constraints(lcdb) if lcdb else []
        figure("compare.png", lambda: plots.comparison_figure(rows, stats, lightcurves,
                                                              out / "compare.png", pdf=args.pdf))
        figure("observed_stats.txt", lambda: (out / "observed_stats.txt").write_text(
            observed.format_summary(observed.summary(shape_rows, lcdb)) + "\n"))

    by_condition = defaultdict(list)
    for r in rows:
        by_condition[(r["v_imp"], r["theta_imp"])].append(r)
    for (v, t), group in sorted(by_condition.items()):
        if len({r["n_particles"] for r in group if r["status"] == "done"}) > 1:
            name = f"resolution_{v:g}_{t:g}.png"
            figure(name, lambda group=group, name=name: plots.resolution_figure(
                group, out / name, pdf=args.pdf))
    print(f"figures in {out.resolve()}" + (f"; not made: {', '.join(failed)}" if failed else ""))
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
