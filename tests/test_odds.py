"""Shape odds (pyexp.odds) against an independent Monte Carlo of speeds and angles over the
atlas's grid, the uncovered parts, the atlas tables, and the `velocities` / `odds` commands."""

from __future__ import annotations

import csv
import json
import math

import numpy as np
import pytest

from pyexp import cli, odds
from pyexp.velocities import SpeedDistribution

V = [50.0, 75.0, 100.0]
T = [5.0, 10.0, 15.0]
CLASSES = {(v, t): ("bilobed" if v < 60 else "elongated" if t < 12 else "hemispherical")
           for v in V for t in T}


def _dist(density, edges, above=0.0):
    return SpeedDistribution(np.asarray(edges, float), np.asarray(density, float), above,
                             1.0, 1.0, 1, 1)


def test_angle_distribution():
    assert odds.angle_probability(0, 90) == pytest.approx(1.0)
    assert odds.angle_probability(0, 45) == pytest.approx(0.5)
    assert odds.angle_probability(45, 47.5) == pytest.approx(0.5 * (math.cos(math.pi / 2) - math.cos(math.radians(95))))


def test_odds_against_a_monte_carlo_of_speeds_and_angles():
    edges = np.linspace(0, 200, 201)
    density = np.exp(-0.5 * ((0.5 * (edges[1:] + edges[:-1]) - 60.0) / 25.0) ** 2)
    density /= density.sum() * 1.0
    v_esc = 40.0
    result = odds.odds(_dist(density, edges), CLASSES, v_esc, focusing=False)
    assert sum(result.probabilities.values()) == pytest.approx(1.0)
    rng = np.random.default_rng(2)
    n = 400_000
    u = rng.choice(0.5 * (edges[1:] + edges[:-1]), n, p=density) + rng.uniform(-0.5, 0.5, n)
    v_imp = np.sqrt(u ** 2 + v_esc ** 2)
    theta = np.degrees(0.5 * np.arccos(1 - 2 * rng.uniform(size=n)))   # dP = sin 2theta dtheta
    counts = {}
    for v, t in zip(v_imp, theta):
        if v >= 112.5:
            key = "faster than the atlas"
        elif v < 37.5:
            key = "slower than the atlas"
        elif t < 2.5 or t >= 17.5:
            key = "angle outside the atlas"
        else:
            key = CLASSES[(V[int(np.argmin(np.abs(np.array(V) - v)))], T[int(np.argmin(np.abs(np.array(T) - t)))])]
        counts[key] = counts.get(key, 0) + 1
    for key, count in counts.items():
        assert result.probabilities[key] == pytest.approx(count / n, abs=0.004), key
    covered = 1 - sum(result.probabilities[k] for k in odds.UNCOVERED)
    assert sum(result.conditional.values()) == pytest.approx(1.0)
    assert result.conditional["bilobed"] == pytest.approx(result.probabilities["bilobed"] / covered)


def test_focusing_weights_slow_encounters_by_one_plus_vesc2_over_u2():
    edges = np.array([0.0, 20.0, 200.0])
    density = np.array([0.5, 0.5]) / np.diff(edges)          # half in each bin
    f = odds.focused(_dist(density, edges), 30.0)
    w = np.array([1 + (30 / 10) ** 2, 1 + (30 / 110) ** 2])
    assert f.density * np.diff(edges) == pytest.approx(w / w.sum())
    # the odds use it: the slow bin (v_imp 30-36 m/s, below the atlas's first cell) gains
    plain = odds.odds(_dist(density, edges), CLASSES, 30.0, focusing=False)
    weighted = odds.odds(_dist(density, edges), CLASSES, 30.0)
    slow = "slower than the atlas"
    # U < sqrt(37.5^2 - 30^2) = 22.5 m/s: all of the first bin and 2.5/180 of the second
    part = 2.5 / 180.0
    assert plain.probabilities[slow] == pytest.approx(0.5 + 0.5 * part)
    assert weighted.probabilities[slow] == pytest.approx((w[0] + w[1] * part) / w.sum())


def test_speeds_beyond_the_atlas_are_reported_not_spread():
    edges = np.linspace(0, 1000, 11)
    density = np.zeros(10)
    density[-1] = 0.005            # all mass in 900-1000 m/s: beyond the 112.5 m/s cell
    result = odds.odds(_dist(density, edges, above=0.5), CLASSES, 10.0)
    assert result.probabilities["faster than the atlas"] == pytest.approx(1.0)
    assert result.covered == pytest.approx(0.0)
    # a point without an outcome is 'not computed', not a class
    missing = {**CLASSES, (75.0, 10.0): None}
    low = odds.odds(_dist(np.full(10, 1e-3), np.linspace(0, 100, 11)), missing, 0.0)
    assert low.probabilities["not computed"] > 0 and None not in low.probabilities


def test_read_atlas_takes_both_tables(tmp_path):
    status = tmp_path / "status.csv"
    with status.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["v_imp", "theta_imp", "finest_n", "best_class"])
        w.writerow([50, 5, 4000, "bilobed"])
        w.writerow([75, 5, "", ""])
        w.writerow([50, 10, 2000, "flat"])
    assert odds.read_atlas(status) == {(50.0, 5.0): "bilobed", (75.0, 5.0): None,
                                       (50.0, 10.0): "flat"}
    export = tmp_path / "export.csv"
    with export.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["v_imp", "theta_imp", "n_particles", "status", "shape_class"])
        w.writerow([50, 5, 2000, "done", "flat"])
        w.writerow([50, 5, 4000, "done", "bilobed"])          # the finest wins
        w.writerow([75, 5, 2000, "failed", "spherical"])      # not done: no class
        w.writerow([50, 10, 2000, "done", "flat"])
        w.writerow([50, 10, 4000, "running", ""])             # a finer run not done: keep 2000
    assert odds.read_atlas(export) == {(50.0, 5.0): "bilobed", (75.0, 5.0): None,
                                       (50.0, 10.0): "flat"}
    one_axis = tmp_path / "one.csv"
    one_axis.write_text("v_imp,theta_imp,best_class\n50,5,bilobed\n50,10,flat\n")
    with pytest.raises(ValueError, match="one v_imp only"):
        odds.read_atlas(one_axis)
    not_numbers = tmp_path / "nan.csv"
    not_numbers.write_text("v_imp,theta_imp,best_class\n50,5,bilobed\nfast,10,flat\n")
    with pytest.raises(ValueError, match="nan.csv:3"):
        odds.read_atlas(not_numbers)
    bad = tmp_path / "bad.csv"
    bad.write_text("a,b\n1,2\n")
    with pytest.raises(ValueError, match="no v_imp"):
        odds.read_atlas(bad)


def test_the_converged_atlas_counts_as_complete_only_with_every_point_at_both_first_rungs(tmp_path):
    head = "v_imp,theta_imp,class_2000,class_4000,class_8000,best_class,reason\n"
    table = tmp_path / "atlas.csv"
    table.write_text(head + "50,5,bilobed,bilobed,,bilobed,converged\n"
                            "75,5,bilobed,,,bilobed,the run at N = 4000 (x) failed: NaN\n")
    assert not cli._atlas_complete(table)          # a failed first rung is not complete
    table.write_text(head + "50,5,bilobed,bilobed,,bilobed,converged\n"
                            "75,5,flat,bilobed,,bilobed,class changed\n")
    assert cli._atlas_complete(table)
    table.write_text(head + "50,5,bilobed,bilobed,,bilobed,converged,one too many\n")
    assert cli._atlas_complete(table)              # a ragged row does not raise
    table.write_text("v_imp,theta_imp,shape_class\n50,5,bilobed\n")   # an export: no rungs
    assert not cli._atlas_complete(table)


def test_velocities_and_odds_commands(tmp_path, capsys):
    out = tmp_path / "vel"
    assert cli.main(["velocities", "--synthetic", "e=0.15,i=0.13", "--n-orbits", "40", "--quiet",
                     "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "mean impact speed (collision-weighted)" in text and "P(U < 400 m/s)" in text
    written = sorted(p.name for p in out.iterdir())
    assert [p.split(".")[-1] for p in written] == ["csv", "json", "png"]
    speeds = next(out.glob("*.json"))
    assert json.loads(speeds.read_text())["n_pairs"] == 40 * 39 // 2
    odds_out = tmp_path / "odds"
    assert cli.main(["odds", "--speeds", str(speeds), "--synthetic", "e=0.01,i=0.01", "--n-orbits",
                     "40", "--quiet", "--out", str(odds_out)]) == 0
    text = capsys.readouterr().out
    assert "covered by the atlas" in text and "faster than the atlas" in text
    table = list(csv.reader((odds_out / "odds.csv").open()))
    assert len(table[0]) == 3 and {r[0] for r in table[1:]} >= {"faster than the atlas"}
    for column in (1, 2):
        assert sum(float(r[column]) for r in table[1:]) == pytest.approx(1.0, abs=1e-6)
    (tmp_path / "bad.json").write_text("{}")
    syn = ["--synthetic", "e=0.1,i=0.1"]
    for bad, message in [(["velocities"], "give one population"),
                         (["velocities", "--synthetic", "e=0.1"], "needs both"),
                         (["odds", "--synthetic", "e=0.1,i=x"], "not a number"),
                         (["odds", "--atlas", str(tmp_path / "none.csv")], "no atlas table"),
                         (["velocities", *syn, "--nodes", "1"], "--nodes 1"),
                         (["odds", "--nodes", "0"], "--nodes 0"),
                         (["velocities", *syn, "--nodes", "3000000000"], "--nodes 3000000000"),
                         (["odds", "--v-esc", "-1"], "--v-esc -1"),
                         (["velocities", *syn, "--v-esc", "nan"], "--v-esc nan"),
                         (["velocities", *syn, "--albedo", "-1"], "--albedo -1"),
                         (["velocities", *syn, "--below", "-5"], "--below -5"),
                         (["velocities", *syn, "--max-pairs", "0"], "--max-pairs 0"),
                         (["odds", "--speeds", str(tmp_path)], "not a distribution"),
                         (["odds", "--speeds", str(tmp_path / "bad.json")], "bad.json")]:
        assert cli.main(bad + ["--out", str(tmp_path / "x")]) == 2
        assert message in capsys.readouterr().err


def test_velocities_from_an_sbdb_export(tmp_path, capsys):
    export = tmp_path / "sbdb.csv"
    rows = [("1 Ceres", 2.77, 0.078, 10.6, 80.3, 73.6, 3.34, 939.4),
            ("2 Pallas", 2.77, 0.230, 34.8, 173.0, 310.4, 4.12, 513.0),
            ("4 Vesta", 2.36, 0.089, 7.1, 103.8, 151.2, 3.25, 525.4),
            ("10 Hygiea", 3.14, 0.112, 3.8, 283.2, 312.3, 5.65, 433.0),
            ("433 Eros", 1.46, 0.223, 10.8, 304.3, 178.9, 10.4, 16.8)]      # not main belt
    with export.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["full_name", "a", "e", "i", "om", "w", "H", "diameter"])
        w.writerows(rows)
    assert cli.main(["velocities", "--orbits", str(export), "--min-diameter", "100", "--quiet",
                     "--out", str(tmp_path / "v")]) == 0
    out = capsys.readouterr()
    assert "4 orbits" in out.err and "pairs: 6" in out.out
    assert cli.main(["velocities", "--orbits", str(tmp_path / "missing.csv"),
                     "--out", str(tmp_path / "v")]) == 2
