"""Conserved quantities of every run of a workspace, from each run's conserved.csv.

    python analysis/conservation_report.py --workspace runs [--csv runs/conservation.csv]

For each run, between its first and last rows: the relative change of the total mass (exact in
this scheme: particles neither appear nor vanish), the change of the total momentum and of the
angular momentum, each relative to the scale the collision sets (the impactor's momentum
M_imp v_imp, and the orbital angular momentum of the impact, which is at most M_imp v_imp
(R_t + R_i) and is used as the scale for every angle), and the change of the total energy
(kinetic + internal + elastic + potential) relative to the initial kinetic energy of the
impact. The angular momentum's change is also given relative to the run's own initial |L|
(``angular_momentum_change_of_l0``): the scale above is an upper bound, M_imp v_imp (R_t + R_i),
which is sin(theta_imp) / 2 times the orbital angular momentum of equal bodies at most, so at
5-15 deg a change that is small against it is a large fraction of the remnant's spin. The
late-phase scheme (pyexp.late_phase) switches to a softer material mid-run, which changes the
elastic energy at the switch; its energy change is reported but is not a conservation error of
the integrator. Runs whose mass, momentum or angular momentum changed by more than the printed
limits are listed.
"""

import argparse
import csv
import json
import math
import os
from pathlib import Path

#: flag limits: mass is conserved to round-off; momentum to the tree's force errors
#: (gravity_theta 0.5: ~1e-3 of the forces) accumulated over the run; angular momentum, in
#: addition, only up to the discretisation error of the deviatoric-stress force (Eq. 2 with
#: the uncorrected kernel gradient; tests/test_sph.py), a torque that in a settled, spinning
#: remnant is steady in the body frame and so drifts L along the spin axis
#: (analysis/atlas/README.md, "What the runs conserve")
MASS_LIMIT = 1e-12
MOMENTUM_LIMIT = 1e-2
ANGULAR_MOMENTUM_LIMIT = 1e-2
#: flag limit on the angular momentum's change relative to the run's own initial |L|
OWN_ANGULAR_MOMENTUM_LIMIT = 0.1


def run_report(run_dir: Path) -> dict | None:
    record_path, log_path = run_dir / "run.json", run_dir / "conserved.csv"
    if not record_path.exists() or not log_path.exists():
        return None
    record = json.loads(record_path.read_text())
    with log_path.open() as f:
        rows = [r for r in csv.DictReader(line for line in f if not line.startswith("#"))]
    if len(rows) < 2:
        return None
    first, last = ({k: float(v) for k, v in r.items()} for r in (rows[0], rows[-1]))
    mass = first["mass"]
    # the impactor's mass and the contact distance R_t + R_i (the run record's, for unequal
    # bodies; half the mass and 2 R for the study's equal ones)
    m_imp = float(record.get("m_impactor") or mass / 2.0)
    m_tgt = mass - m_imp
    v_imp = float(record["v_imp"])
    radius = float(record["radius"])
    contact = radius + float(record.get("impactor_radius") or radius)
    p_scale = m_imp * v_imp
    l_scale = m_imp * v_imp * contact
    l_own = math.sqrt(sum(first[k] ** 2 for k in ("lx", "ly", "lz")))

    def change(keys, scale):
        return math.sqrt(sum((last[k] - first[k]) ** 2 for k in keys)) / scale

    energy = ("kinetic", "internal", "elastic", "potential")
    # kinetic energy in the centre-of-mass frame, mu v^2 / 2 (m_imp / 4 v^2 for equal bodies)
    e_impact = 0.5 * (m_tgt * m_imp / mass) * v_imp**2
    return {
        "run_id": record["run_id"], "v_imp": v_imp, "theta_imp": float(record["theta_imp"]),
        "n_particles": record.get("n_particles"), "status": record.get("status"),
        "t_first": first["t"], "t_last": last["t"],
        "mass_change": abs(last["mass"] - mass) / mass,
        "momentum_change": change(("px", "py", "pz"), p_scale),
        "angular_momentum_change": change(("lx", "ly", "lz"), l_scale),
        "angular_momentum_change_of_l0": change(("lx", "ly", "lz"), l_own) if l_own > 0 else None,
        "energy_change": (sum(last[k] for k in energy) - sum(first[k] for k in energy)) / e_impact,
        "scheme": record.get("scheme"),
    }


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--workspace", default="runs")
    parser.add_argument("--csv", help="write the table here")
    args = parser.parse_args()
    reports = [r for d in sorted(Path(args.workspace).glob("*/"))
               if (r := run_report(d)) is not None]
    if not reports:
        print(f"no runs with a conserved.csv under {Path(args.workspace).resolve()}")
        return
    if args.csv:
        with open(args.csv, "w", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=list(reports[0]))
            writer.writeheader()
            writer.writerows(reports)
    for key, limit in (("mass_change", MASS_LIMIT), ("momentum_change", MOMENTUM_LIMIT),
                       ("angular_momentum_change", ANGULAR_MOMENTUM_LIMIT),
                       ("angular_momentum_change_of_l0", OWN_ANGULAR_MOMENTUM_LIMIT),
                       ("energy_change", None)):
        values = [r[key] for r in reports if r[key] is not None]
        if not values:
            continue
        worst = max((r for r in reports if r[key] is not None), key=lambda r: abs(r[key]))
        print(f"{key:>30}: median {sorted(values)[len(values) // 2]:.2e}, worst "
              f"{worst[key]:+.2e} ({worst['run_id']}, {worst['v_imp']:g} m/s, "
              f"{worst['theta_imp']:g} deg)")
        if limit is not None:
            for r in reports:
                if r[key] is not None and abs(r[key]) > limit:
                    print(f"{'':>32}over {limit:g}: {r['run_id']} ({r['v_imp']:g} m/s, "
                          f"{r['theta_imp']:g} deg): {r[key]:.2e}")
    # relative to the working folder, so that the report (conservation.txt) names no machine's path
    print(f"{len(reports)} runs" + (f"; table in {os.path.relpath(args.csv)}" if args.csv else ""))


if __name__ == "__main__":
    main()
