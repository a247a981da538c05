"""What a merger loses, by resolution: the evidence for the bilobed mass band
(pyexp.remnants.BILOBED_MASS_TOLERANCE).

    python analysis/merger_mass_loss.py --workspace runs/merger-loss [--csv analysis/merger_mass_loss.csv]

Table 1 of Sugiura et al. 2018 calls a remnant bilobed when M_lr / M_target = 2.0, the merger
of both equal bodies; the project reads "= 2.0" as 2.0 - BILOBED_MASS_TOLERANCE <= M_lr /
M_target (pyexp.remnants). For every finished run of a workspace this prints, from its final
state (the checkpoint): the mass that left the largest remnant, 2 - M_lr / M_target, in units
of M_target and in particles of one body; b/a, c/a, the class; and the largest remnant's waist
(pyexp.remnants.waist_ratio: 1 one lobe, small two lobes), so that the band can be set from
what complete mergers lose at each resolution rather than guessed.
"""

import argparse
import csv
import json
from pathlib import Path

from pyexp import remnants, snapshots


def merger_row(run_dir: Path) -> dict | None:
    record_path, checkpoint = run_dir / "run.json", run_dir / "checkpoint.hdf5"
    if not record_path.exists() or not checkpoint.exists():
        return None
    record = json.loads(record_path.read_text())
    if record.get("status") != "done":
        return None
    state = snapshots.read_checkpoint(checkpoint)
    m_target = float(state.m[state.body == 0].sum())
    out = remnants.outcome(state, m_target=m_target)
    n_body = int((state.body == 0).sum())
    lost = 2.0 - out.m_lr_ratio
    return {"v_imp": record["v_imp"], "theta_imp": record["theta_imp"], "n_particles": state.n,
            "t": state.t, "m_lr_ratio": out.m_lr_ratio, "lost_m_target": lost,
            "lost_particles_of_one_body": lost * n_body, "b_a": out.b_a, "c_a": out.c_a,
            "shape_class": out.shape_class, "waist_ratio": out.waist_ratio,
            "run_id": record["run_id"]}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--workspace", required=True)
    parser.add_argument("--csv", help="also write the table here")
    args = parser.parse_args(argv)
    rows = [r for d in sorted(Path(args.workspace).glob("*/")) if (r := merger_row(d))]
    rows.sort(key=lambda r: (r["v_imp"], r["theta_imp"], r["n_particles"]))
    print(f"{'v_imp':>6} {'theta':>5} {'N':>6} {'t (s)':>7} {'M_lr/M_t':>9} {'lost':>8} "
          f"{'(particles)':>11} {'b/a':>6} {'c/a':>6} {'waist':>6}  class   (lost = 2 - M_lr/M_target)")
    for r in rows:
        print(f"{r['v_imp']:6.0f} {r['theta_imp']:5.0f} {r['n_particles']:6d} {r['t']:7.0f} "
              f"{r['m_lr_ratio']:9.5f} {r['lost_m_target']:8.5f} {r['lost_particles_of_one_body']:11.1f} "
              f"{r['b_a']:6.3f} {r['c_a']:6.3f} {r['waist_ratio']:6.3f}  {r['shape_class']}")
    print(f"bilobed band: M_lr/M_target >= {remnants.MERGER_MASS_RATIO - remnants.BILOBED_MASS_TOLERANCE:g} "
          f"(BILOBED_MASS_TOLERANCE = {remnants.BILOBED_MASS_TOLERANCE:g})")
    if args.csv and rows:
        with open(args.csv, "w", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=list(rows[0]))
            writer.writeheader()
            writer.writerows(rows)
        print(f"written to {Path(args.csv).resolve()}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
