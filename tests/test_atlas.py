"""The converged atlas (pyexp.atlas): the margins against a brute-force search, the convergence
rules on hand-made points, the refinement loop on a synthetic outcome law, the early-stop
replay against the stop itself, and the command line."""

from __future__ import annotations

import itertools
import json
import math

import numpy as np
import pytest

from pyexp import atlas, cli, early_stop, plots, simulation
from pyexp import config as cfg
from pyexp import sweep as sweep_mod
from pyexp.catalogue import Catalogue
from pyexp.remnants import classify

from helpers import runs_beside_an_empty_catalogue
from test_simulation import tiny


# --- margins -------------------------------------------------------------------------------

def _near_by_brute_force(m, b, c, dm, da, samples=21):
    base = classify(m, b, c)
    for x, y, z in itertools.product(np.linspace(-1, 1, samples), repeat=3):
        bb, cc = min(max(b + y * da, 0.0), 1.0), min(max(c + z * da, 0.0), 1.0)
        if classify(m + x * dm, bb, cc) != base:
            return True
    return False


def test_near_thresholds_agrees_with_a_brute_force_search_of_the_margin_box():
    rng = np.random.default_rng(7)
    cases = 0
    for _ in range(400):
        m = rng.uniform(0.3, 2.1)
        b = rng.uniform(0.3, 1.0)
        c = rng.uniform(0.2, b)
        notes = atlas.near_thresholds(m, b, c)
        assert bool(notes) == _near_by_brute_force(m, b, c, atlas.MASS_MARGIN, atlas.AXIS_MARGIN), \
            (m, b, c, notes)
        cases += bool(notes)
    assert 40 < cases < 360                # both answers were exercised


@pytest.mark.parametrize("outcome, quantity", [
    ((1.96, 0.5, 0.4), "M_lr/M_target"),      # bilobed, 0.01 inside the 1.95 edge
    ((1.5, 0.72, 0.5), "b/a"),                # flat, b/a 0.02 above 0.7
    ((0.8, 0.9, 0.69), "c/a"),                # hemispherical, c/a 0.01 below 0.7
    ((0.41, 0.8, 0.5), "M_lr/M_target"),     # hemispherical, 0.01 above super-catastrophic
])
def test_near_thresholds_names_the_quantity(outcome, quantity):
    notes = atlas.near_thresholds(*outcome)
    assert len(notes) == 1 and notes[0].startswith(quantity)


def test_far_from_thresholds_is_not_near():
    assert atlas.near_thresholds(1.5, 0.3, 0.2) == []          # elongated, deep inside
    assert atlas.near_thresholds(0.1, None, None) == []        # super-catastrophic
    assert atlas.near_thresholds(2.0, 0.9, 0.85) == []         # spherical


# --- the rules -----------------------------------------------------------------------------

def _point(classes, outcomes=None):
    p = atlas.PointStatus(100.0, 15.0, classes=dict(classes))
    far = {"m_lr_ratio": 1.5, "b_a": 0.3, "c_a": 0.2}                     # elongated, far
    p.outcomes = {n: (outcomes or {}).get(n, far) for n in classes}
    return atlas.judge(p)


def test_rules_of_convergence():
    p = _point({2000: "elongated"})
    assert not p.converged and p.next_n == 4000 and "not run yet at N = 4000" in p.reason
    p = _point({2000: "elongated", 4000: "elongated"})
    assert p.converged and p.next_n is None and "outside the margins" in p.reason
    p = _point({2000: "bilobed", 4000: "elongated"})
    assert not p.converged and p.next_n == 8000 and "changed from bilobed" in p.reason
    p = _point({2000: "bilobed", 4000: "elongated", 8000: "elongated"})
    assert p.converged and "refined" in p.reason
    p = _point({2000: "bilobed", 4000: "elongated", 8000: "bilobed", 16000: "elongated"})
    assert not p.converged and p.next_n is None and "no finer rung" in p.reason
    near = {4000: {"m_lr_ratio": 1.94, "b_a": 0.3, "c_a": 0.2}}
    p = _point({2000: "elongated", 4000: "elongated"}, near)
    assert not p.converged and p.next_n == 8000 and "near a threshold" in p.reason and p.near
    p = _point({2000: "elongated", 4000: "elongated", 8000: "elongated"}, near)
    assert p.converged
    # a gap in the ladder is filled first
    p = _point({2000: "elongated", 8000: "elongated"})
    assert not p.converged and p.next_n == 4000
    # max_n ends the ladder
    p = atlas.judge(_point({2000: "bilobed", 4000: "elongated"}), max_n=4000)
    assert not p.converged and p.next_n is None


# --- the refinement loop on a synthetic law --------------------------------------------------

def _law(v, theta, n):
    """A synthetic outcome: at (100, 15) the class changes from 2000 to 4000 and holds at
    8000; at (100, 30) it is near the bilobed edge at every N; elsewhere far and steady."""
    if (v, theta) == (100.0, 15.0):
        m = {2000: 1.97, 4000: 1.90}.get(n, 1.88)
    elif (v, theta) == (100.0, 30.0):
        m = 1.96
    else:
        m = 1.5
    return {"m_lr_ratio": m, "b_a": 0.3, "c_a": 0.2, "shape_class": classify(m, 0.3, 0.2), "t": 1e5}


@pytest.fixture
def fake_sweep(monkeypatch):
    calls = []

    def fake(configs, workspace, **kwargs):
        calls.append(sorted((c.impact.v_imp, c.impact.theta_imp, c.impact.n_total) for c in configs))
        cat = Catalogue(workspace / "catalog.sqlite")
        try:
            for c in configs:
                rid = cfg.run_id(c)
                cat.upsert_run({"run_id": rid, "status": "done", "v_imp": c.impact.v_imp,
                                "theta_imp": c.impact.theta_imp, "n_particles": c.impact.n_total})
                cat.set_outcomes(rid, [_law(c.impact.v_imp, c.impact.theta_imp, c.impact.n_total)])
        finally:
            cat.close()
        return sweep_mod.SweepReport(len(configs), 0, len(configs), [], [])

    monkeypatch.setattr(sweep_mod, "sweep", fake)
    return calls


def test_run_refines_only_where_the_class_moves_or_is_near(tmp_path, fake_sweep):
    base = cfg.RunConfig()
    points = atlas.run(base, tmp_path, v_imps=(100.0, 200.0), thetas=(15.0, 30.0), progress=False)
    assert len(fake_sweep) == 2
    first, second = fake_sweep
    assert first == sorted((v, t, n) for v in (100.0, 200.0) for t in (15.0, 30.0) for n in (2000, 4000))
    assert second == [(100.0, 15.0, 8000), (100.0, 30.0, 8000)]
    by = {(p.v_imp, p.theta_imp): p for p in points}
    assert all(by[k].converged for k in by)
    assert by[(100.0, 15.0)].classes == {2000: "bilobed", 4000: "elongated", 8000: "elongated"}
    assert by[(200.0, 30.0)].finest_n == 4000
    # running it again computes nothing
    fake_sweep.clear()
    atlas.run(base, tmp_path, v_imps=(100.0, 200.0), thetas=(15.0, 30.0), progress=False)
    assert fake_sweep == []


def test_run_indexes_an_emptied_catalogue_beside_the_runs_as_run_and_sweep_do(tmp_path, fake_sweep,
                                                                             capsys):
    # before: the read-only first read refused the empty file (exit 2, "catalog rebuild")
    ws = runs_beside_an_empty_catalogue(tmp_path / "ws")
    atlas.run(cfg.RunConfig(), ws, v_imps=(100.0,), thetas=(15.0,), budget_s=0.0, progress=False)
    assert "had no runs table: made again from the 3 run directories" in capsys.readouterr().err
    assert fake_sweep == [[(100.0, 15.0, 2000), (100.0, 15.0, 4000)]]
    cat = Catalogue(ws / "catalog.sqlite", readonly=True)
    try:
        assert len(cat.runs()) == 3 + 2
    finally:
        cat.close()


def test_budget_stops_refinement_and_says_so(tmp_path, fake_sweep):
    points = atlas.run(cfg.RunConfig(), tmp_path, v_imps=(100.0,), thetas=(15.0,), budget_s=0.0,
                       progress=False)
    assert len(fake_sweep) == 1
    assert not points[0].converged and "budget" in points[0].reason


def test_status_reads_only_the_runs_of_its_configuration(tmp_path, fake_sweep):
    atlas.run(cfg.RunConfig(), tmp_path, v_imps=(100.0,), thetas=(15.0,), progress=False)
    cat = Catalogue(tmp_path / "catalog.sqlite", readonly=True)
    rows = cat.final_table()
    cat.close()
    other = cfg.apply_overrides(cfg.RunConfig(), {"impact.friction_angle": 30.0})
    assert atlas.status(other, rows, (100.0,), (15.0,))[0].classes == {}
    table = atlas.status_rows(atlas.status(cfg.RunConfig(), rows, (100.0,), (15.0,)), v_esc=61.0)
    assert table[0]["class_4000"] == "elongated" and table[0]["converged"] is True
    assert table[0]["v_imp_over_v_esc"] == pytest.approx(100.0 / 61.0)


def test_cli_status_and_bad_input(tmp_path, fake_sweep, capsys):
    ws = str(tmp_path)
    assert cli.main(["atlas", "run", "--workspace", ws, "--v-imp", "100", "--theta", "15,30",
                     "--quiet", "--csv", str(tmp_path / "a.csv")]) == 0
    out = capsys.readouterr().out
    assert "2 of 2 points converged" in out
    assert (tmp_path / "a.csv").read_text().splitlines()[0].startswith("v_imp,theta_imp,v_imp_over_v_esc")
    assert cli.main(["atlas", "status", "--workspace", ws, "--v-imp", "100", "--theta", "15",
                     "--json", str(tmp_path / "a.json"), "--figures", str(tmp_path / "fig")]) == 0
    assert json.loads((tmp_path / "a.json").read_text())[0]["class_8000"] == "elongated"
    assert cli.main(["atlas", "status", "--workspace", ws, "--v-imp", "100", "--theta", "15,30",
                     "--markdown", str(tmp_path / "a.md")]) == 0
    rows = json.loads((tmp_path / "a.json").read_text())
    md = (tmp_path / "a.md").read_text().splitlines()
    assert len(md) == 2 + 2 and md[0].count("|") == len(md[2].split("|")) - 1
    first = [c.strip() for c in md[2].strip("|").split("|")]
    assert first[:3] == ["100", "15", f"{rows[0]['v_imp_over_v_esc']:.2f}"]
    expected = (f"{rows[0]['class_2000']} ({rows[0]['m_lr_ratio_2000']:.3f} / "
                f"{rows[0]['b_a_2000']:.3f} / {rows[0]['c_a_2000']:.3f})")
    assert first[3] == expected and first[-2] == "yes" and first[-1] == rows[0]["reason"]
    assert {p.name for p in (tmp_path / "fig").iterdir()} >= {"class_map.png", "convergence.png",
                                                            "maps.png"}
    for bad, message in [(["--ladder", "4000,2000"], "--ladder"), (["--max-n", "1000"], "--max-n"),
                         (["--csv", "x.txt"], "--csv"), (["--markdown", "x.csv"], "--markdown"),
                         (["--budget-hours", "0"], "--budget-hours"),
                         (["--deadline-hours", "0"], "--deadline-hours 0.0 must be > 0"),
                         (["--deadline-hours", "nan"], "--deadline-hours nan must be > 0"),
                         (["--records", str(tmp_path / "a.csv")], "is a file, not a folder"),
                         (["--v-imp", "fast"], "--v-imp")]:
        fake_sweep.clear()
        assert cli.main(["atlas", "run", "--workspace", ws] + bad) == 2
        assert message in capsys.readouterr().err and fake_sweep == []


def test_cli_a_table_that_fails_when_written_is_a_message_and_exit_1(tmp_path, fake_sweep,
                                                                     monkeypatch, capsys):
    def disk_full(path, rows, ladder):
        raise OSError(28, "No space left on device", str(path))

    monkeypatch.setattr(atlas, "write_rows", disk_full)
    out = tmp_path / "a.csv"
    assert cli.main(["atlas", "run", "--workspace", str(tmp_path), "--v-imp", "100", "--theta",
                     "15", "--quiet", "--csv", str(out)]) == 1
    captured = capsys.readouterr()
    assert f"pyexp atlas: {out}: No space left on device" in captured.err
    assert "1 of 1 points converged" in captured.out         # the table was printed all the same


# --- the early-stop replay ------------------------------------------------------------------

def test_replay_of_a_run_that_never_stopped_finds_where_the_stop_would_have_been(cache_env, tmp_path):
    stopping = {"output.t_end": 3000.0, "early_stop.enabled": True,
                "early_stop.check_every_t_acc": 0.05, "early_stop.window_t_acc": 0.1,
                "early_stop.min_time_t_acc": 0.15, "early_stop.mass_tolerance": 0.5,
                "early_stop.axis_tolerance": 0.5}
    stopped = simulation.run(tiny(**stopping), tmp_path, progress=False)
    t_stop = json.loads((stopped.run_dir / "run.json").read_text())["t"]
    assert t_stop < 3000.0
    never = tiny(**dict(stopping, **{"early_stop.min_time_t_acc": 1e4}))
    full = simulation.run(never, tmp_path, progress=False)
    record = json.loads((full.run_dir / "run.json").read_text())
    assert record["t"] == pytest.approx(3000.0)
    info = simulation.run_timing(full.run_dir)
    es = tiny(**stopping).early_stop
    t, row = early_stop.replay(full.outcomes, es, info["t_acc_s"], info["t_contact_s"])
    assert t == pytest.approx(t_stop, rel=1e-12)
    assert row["m_lr_ratio"] == pytest.approx(stopped.outcomes[-1]["m_lr_ratio"], rel=1e-12)
    # a cadence the run did not measure at cannot be replayed
    finer = cfg.apply_overrides(tiny(**stopping), {"early_stop.check_every_t_acc": 0.03}).early_stop
    with pytest.raises(ValueError, match="were not measured at the check"):
        early_stop.replay(full.outcomes, finer, info["t_acc_s"], info["t_contact_s"])
    # a run restored from its record has no checkpoint: its config gives the same timing
    (full.run_dir / "checkpoint.hdf5").unlink()
    restored = simulation.run_timing(full.run_dir)
    assert restored["t_acc_s"] == pytest.approx(info["t_acc_s"], rel=1e-12)
    assert restored["t_contact_s"] == pytest.approx(info["t_contact_s"], rel=1e-12)
    assert early_stop.replay(full.outcomes, es, restored["t_acc_s"],
                             restored["t_contact_s"])[0] == pytest.approx(t_stop, rel=1e-12)


def test_flat_fraction_counts_only_remnants_with_a_shape():
    rows = [{"c_a": 0.5, "shape_class": "elongated"}, {"c_a": 0.65, "shape_class": "flat"},
            {"c_a": 0.59, "shape_class": "hemispherical"}, {"c_a": 0.2, "shape_class": "super-catastrophic"},
            {"c_a": None, "shape_class": "unclassified"}, {"c_a": float("nan"), "shape_class": "bilobed"}]
    assert plots.flat_fraction(rows) == (pytest.approx(2 / 3), 3)
    assert plots.flat_fraction([])[1] == 0


def test_the_refinement_budget_counts_the_wall_time_the_runs_recorded(tmp_path, fake_sweep):
    # the fake runs record no wall time: a budget of 1 s is never spent, so refinement goes on
    points = atlas.run(cfg.RunConfig(), tmp_path, v_imps=(100.0,), thetas=(15.0,), budget_s=1.0,
                       progress=False)
    assert points[0].converged and 8000 in points[0].classes
    p = atlas.PointStatus(1.0, 1.0, run_ids={2000: "a", 4000: "b", 8000: "c", 16000: "d"})
    rows = [{"run_id": "a", "wall_seconds": 5.0}, {"run_id": "b", "wall_seconds": 7.0},
            {"run_id": "c", "wall_seconds": 11.0}, {"run_id": "d", "wall_seconds": 2.0}]
    assert atlas.refinement_spent([p], rows) == 13.0            # the first two rungs are not counted
    # a row older than the run's record (a sweep catalogues a run only when it ends)
    (tmp_path / "d").mkdir()
    (tmp_path / "d" / "run.json").write_text(json.dumps({"status": "running", "wall_seconds": 30.0}))
    assert atlas.refinement_spent([p], rows, workspace=tmp_path) == 41.0


def _scripted_sweep(monkeypatch, law, wall=lambda conf: 100.0, error=(), refuse=(), cap=8):
    """A fake ``sweep.sweep``: each run records ``law``'s outcome and ``wall(conf)`` seconds,
    except the (v, theta, N) in ``error`` (catalogued with status failed) and in ``refuse``
    (reported failed, never catalogued, as a sweep refuses a run). More than ``cap`` calls
    raise, so that a loop that never ends fails the test instead of hanging it."""
    calls = []

    def fake(configs, workspace, **kwargs):
        calls.append([(c.impact.v_imp, c.impact.theta_imp, c.impact.n_total) for c in configs])
        if len(calls) > cap:
            raise AssertionError(f"the atlas called the sweep {len(calls)} times: {calls[-3:]}")
        failed = []
        cat = Catalogue(workspace / "catalog.sqlite")
        try:
            for c in configs:
                key, rid = (c.impact.v_imp, c.impact.theta_imp, c.impact.n_total), cfg.run_id(c)
                if key in refuse:
                    failed.append((rid, "refused: its checkpoint was written by other code"))
                    continue
                row = {"run_id": rid, "v_imp": key[0], "theta_imp": key[1], "n_particles": key[2],
                       "status": "failed" if key in error else "done", "wall_seconds": wall(c)}
                if key in error:
                    row["error"] = "FloatingPointError: NaN in the state"
                    failed.append((rid, row["error"]))
                cat.upsert_run(row)
                if key not in error:
                    cat.set_outcomes(rid, [_law(*key) if law is None else law(*key)])
        finally:
            cat.close()
        return sweep_mod.SweepReport(len(configs), 0, len(configs), failed, [])

    monkeypatch.setattr(sweep_mod, "sweep", fake)
    return calls


def _flipping(v, theta, n):
    """(100, 15) changes class at every rung (bilobed, elongated, bilobed, ...), so only the
    ladder or the budget ends its refinement; (200, 15) is far and steady."""
    m = {2000: 1.97, 4000: 1.90, 8000: 1.97, 16000: 1.90}[n] if (v, theta) == (100.0, 15.0) else 1.5
    return {"m_lr_ratio": m, "b_a": 0.3, "c_a": 0.2, "shape_class": classify(m, 0.3, 0.2), "t": 1e5}


def test_the_budget_holds_while_a_first_rung_run_keeps_failing_and_the_failure_is_not_retried(
        tmp_path, monkeypatch):
    calls = _scripted_sweep(monkeypatch, _flipping, error={(200.0, 15.0, 4000)})
    points = atlas.run(cfg.RunConfig(), tmp_path, v_imps=(100.0, 200.0), thetas=(15.0,),
                       budget_s=1.0, progress=False)
    ran = [k for call in calls for k in call]
    assert ran.count((200.0, 15.0, 4000)) == 1              # failed once: not tried again
    assert (100.0, 15.0, 8000) in ran and (100.0, 15.0, 16000) not in ran   # budget spent after 8000
    by = {p.v_imp: p for p in points}
    assert "budget of 0.000277778 h spent" in by[100.0].reason and by[100.0].next_n is None
    assert by[200.0].failed == {4000: "FloatingPointError: NaN in the state"}
    assert "the run at N = 4000" in by[200.0].reason and "failed: FloatingPointError" in by[200.0].reason
    # a later status still says so (the catalogue's error row), and a later call tries it again
    rows = atlas._catalogue_rows(tmp_path)
    again = atlas.status(cfg.RunConfig(), rows, (200.0,), (15.0,))[0]
    assert again.failed and again.next_n == 4000


def test_a_refused_run_ends_the_loop_and_the_command_says_so(tmp_path, monkeypatch, capsys):
    calls = _scripted_sweep(monkeypatch, None, refuse={(200.0, 15.0, 4000)})
    points = atlas.run(cfg.RunConfig(), tmp_path, v_imps=(100.0, 200.0), thetas=(30.0, 15.0),
                       progress=False)
    # one sweep of the first rungs, one refinement round (``_law``), and no retry
    assert calls[1] == [(100.0, 15.0, 8000), (100.0, 30.0, 8000)] and len(calls) == 2
    refused = [p for p in points if p.failed]
    assert [(p.v_imp, p.theta_imp) for p in refused] == [(200.0, 15.0)]
    assert "refused" in refused[0].reason
    calls.clear()
    csv_path = tmp_path / "a.csv"
    assert cli.main(["atlas", "run", "--workspace", str(tmp_path), "--v-imp", "100,200",
                     "--theta", "15,30", "--quiet", "--csv", str(csv_path)]) == 1
    err = capsys.readouterr().err
    assert "200 m/s, 15 deg at N = 4000" in err and "1 run(s) failed" in err
    assert csv_path.exists() and len(csv_path.read_text().splitlines()) == 5
    assert calls == [[(200.0, 15.0, 4000)]]


def test_a_run_done_without_a_class_is_swept_once_and_named(tmp_path, monkeypatch):
    def no_class_at_200(v, theta, n):
        out = _law(v, theta, n)
        return {**out, "shape_class": None} if (v, n) == (200.0, 4000) else out

    calls = _scripted_sweep(monkeypatch, no_class_at_200)
    points = atlas.run(cfg.RunConfig(), tmp_path, v_imps=(100.0, 200.0), thetas=(30.0,),
                       progress=False)
    assert sum(k == (200.0, 30.0, 4000) for call in calls for k in call) == 1
    by = {p.v_imp: p for p in points}
    assert "no outcome with a shape class" in by[200.0].failed[4000] and by[100.0].converged


def test_a_round_starts_only_the_refinement_runs_the_budget_pays_for(tmp_path, monkeypatch):
    calls = _scripted_sweep(monkeypatch, _moved, wall=lambda c: 100.0)
    points = atlas.run(cfg.RunConfig(), tmp_path, v_imps=(100.0, 200.0), thetas=(15.0, 30.0),
                       budget_s=150.0, progress=False)
    # the first refinement run is estimated at 100 s x 2^(4/3) = 252 s: it is started (one
    # at least), then 100 s are spent and 50 s are left, a second is started, and then none
    assert [len(c) for c in calls] == [8, 1, 1]
    refined = [p for p in points if 8000 in p.classes]
    stopped = [p for p in points if "budget of 0.0416667 h spent (0.1 h)" in p.reason]
    assert len(refined) == 2 and len(stopped) == 2 and all(p.next_n is None for p in stopped)
    # `atlas status` with the same budget says the same; without one, the two still want 8000
    rows = atlas._catalogue_rows(tmp_path)
    assert sum(p.next_n == 8000 for p in atlas.status(cfg.RunConfig(), rows, (100.0, 200.0),
                                                      (15.0, 30.0))) == 2
    later = atlas.status(cfg.RunConfig(), rows, (100.0, 200.0), (15.0, 30.0), budget_s=150.0)
    assert all(p.next_n is None for p in later)
    # the table says which rung the budget stopped (readme_tables counts those as needing it)
    table = atlas.status_rows(later)
    assert sorted(r["budget_stopped_n"] or 0 for r in table) == [0, 0, 8000, 8000]
    costs = atlas.run_costs(points)
    assert costs[8000] == 100.0 and costs[16000] == pytest.approx(100.0 * 2 ** (4 / 3))


def _ranked(v, theta, n):
    """(200, 30) changes class from 2000 to 4000 (bilobed -> elongated), (100, 30) has no axes
    (unclassified: cannot be judged), (100, 15) holds as elongated with b/a within the margin of
    0.7, and (200, 15) holds far from every threshold."""
    m, b = {(200.0, 30.0): (1.97 if n == 2000 else 1.90, 0.3), (100.0, 30.0): (1.5, math.nan),
            (100.0, 15.0): (1.5, 0.68)}.get((v, theta), (1.5, 0.3))
    return {"m_lr_ratio": m, "b_a": b, "c_a": 0.2, "shape_class": classify(m, b, 0.2), "t": 1e5}


def test_a_rung_refines_first_the_points_whose_class_changed_then_unjudged_then_near(
        tmp_path, monkeypatch):
    grid = dict(v_imps=(100.0, 200.0), thetas=(15.0, 30.0), progress=False)
    calls = _scripted_sweep(monkeypatch, _ranked)
    atlas.run(cfg.RunConfig(), tmp_path / "unbudgeted", **grid)
    # (v, theta) order would be (100, 15), (100, 30), (200, 30)
    assert calls[1] == [(200.0, 30.0, 8000), (100.0, 30.0, 8000), (100.0, 15.0, 8000)]
    # a budget that pays for one run of the rung spends it on the point whose class changed
    calls.clear()
    points = atlas.run(cfg.RunConfig(), tmp_path / "budgeted", budget_s=1.0, **grid)
    assert calls[1] == [(200.0, 30.0, 8000)] and len(calls) == 2
    by = {(p.v_imp, p.theta_imp): p for p in points}
    assert 8000 in by[200.0, 30.0].classes and by[200.0, 30.0].converged
    assert [by[k].refinement_rank for k in ((100.0, 30.0), (100.0, 15.0))] == [1, 2]
    assert all("budget of" in by[k].reason for k in ((100.0, 30.0), (100.0, 15.0)))


def test_a_started_refinement_run_counts_against_the_budget_and_is_finished(tmp_path, monkeypatch):
    calls = _scripted_sweep(monkeypatch, _flipping, wall=lambda c: 10.0)
    atlas.run(cfg.RunConfig(), tmp_path, v_imps=(100.0,), thetas=(15.0,), budget_s=1e-9,
              progress=False)
    assert calls == [[(100.0, 15.0, 2000), (100.0, 15.0, 4000)], [(100.0, 15.0, 8000)]]
    # an interrupted 16000 run that no sweep has catalogued: its run.json holds its wall time
    conf = atlas.point_configs(cfg.RunConfig(), 100.0, 15.0)[16000]
    (tmp_path / cfg.run_id(conf)).mkdir()
    (tmp_path / cfg.run_id(conf) / "run.json").write_text(json.dumps(
        {"status": "interrupted", "wall_seconds": 500.0}))
    rows = atlas._catalogue_rows(tmp_path)
    points = atlas.status(cfg.RunConfig(), rows, (100.0,), (15.0,), workspace=tmp_path)
    assert atlas.refinement_spent(points, rows, workspace=tmp_path) == 510.0
    # the budget (100 s) is spent, but the started run is resumed, as an unbroken call would have
    calls.clear()
    atlas.run(cfg.RunConfig(), tmp_path, v_imps=(100.0,), thetas=(15.0,), budget_s=100.0,
              progress=False)
    assert calls == [[(100.0, 15.0, 16000)]]


def _moved(v, theta, n):
    """Every point changes class from 2000 to 4000 and then holds."""
    m = 1.97 if n == 2000 else 1.90
    return {"m_lr_ratio": m, "b_a": 0.3, "c_a": 0.2, "shape_class": classify(m, 0.3, 0.2), "t": 1e5}


def test_a_resumed_round_charges_its_started_runs_before_starting_new_ones(tmp_path, monkeypatch):
    calls = _scripted_sweep(monkeypatch, _moved, wall=lambda c: 100.0)
    grid = dict(v_imps=(100.0, 200.0), thetas=(15.0, 30.0), progress=False)
    atlas.run(cfg.RunConfig(), tmp_path, budget_s=0.0, **grid)           # the first rungs only
    calls.clear()
    conf = atlas.point_configs(cfg.RunConfig(), 200.0, 30.0)[8000]
    (tmp_path / cfg.run_id(conf)).mkdir()
    (tmp_path / cfg.run_id(conf) / "run.json").write_text(json.dumps(
        {"status": "interrupted", "wall_seconds": 10.0}))
    # 300 s: 10 spent, and the started run's ~252 - 10 s still to come leave 48 s: no new run
    # fits (each ~252 s), so the round resumes the started one alone
    atlas.run(cfg.RunConfig(), tmp_path, budget_s=300.0, **grid)
    assert calls[0] == [(200.0, 30.0, 8000)]


def test_a_failed_refinement_run_is_not_tried_again_once_the_budget_is_spent(tmp_path, monkeypatch):
    calls = _scripted_sweep(monkeypatch, _moved, wall=lambda c: 500.0,
                            error={(100.0, 15.0, 8000)})
    points = atlas.run(cfg.RunConfig(), tmp_path, v_imps=(100.0,), thetas=(15.0,), budget_s=100.0,
                       progress=False)
    assert calls == [[(100.0, 15.0, 2000), (100.0, 15.0, 4000)], [(100.0, 15.0, 8000)]]
    assert points[0].failed and "budget of 0.0277778 h spent" in points[0].reason
    calls.clear()
    points = atlas.run(cfg.RunConfig(), tmp_path, v_imps=(100.0,), thetas=(15.0,), budget_s=100.0,
                       progress=False)
    assert calls == [] and points[0].next_n is None and "failed" in points[0].reason


def test_a_failed_first_rung_keeps_saying_what_is_not_run_yet():
    p = atlas.PointStatus(100.0, 15.0, run_ids={2000: "a", 4000: "b"})
    atlas.judge(p)
    atlas._note_failures(p, atlas.LADDER, {"b": "NaN"})
    assert p.reason == "not run yet at N = 2000; the run at N = 4000 (b) failed: NaN"


def test_an_unclassified_or_inconsistent_outcome_is_not_judged_converged():
    # elongated-like axes with more than a merger's mass: unclassified, and far from any edge
    p = _point({2000: "unclassified", 4000: "unclassified"},
               {n: {"m_lr_ratio": 2.5, "b_a": 0.3, "c_a": 0.2} for n in (2000, 4000)})
    assert p.near == []
    assert not p.converged and p.next_n == 8000 and "cannot be judged" in p.reason
    p = _point({2000: "flat", 4000: "flat"}, {n: {} for n in (2000, 4000)})
    assert not p.converged and p.next_n == 8000 and "recorded flat" in p.reason
    p = _point({2000: "flat", 4000: "flat", 8000: "flat"}, {n: {} for n in (2000, 4000, 8000)})
    assert not p.converged and p.next_n == 16000


def test_hit_and_run_edges_lie_between_neighbours_that_differ_and_only_where_both_were_run():
    vs, ts = (100.0, 125.0, 150.0, 175.0), (10.0, 15.0, 20.0)
    hit = lambda v, t: v + 5.0 * t > 210.0          # noqa: E731  an oblique transition
    points = []
    for v, t in itertools.product(vs, ts):
        p = atlas.PointStatus(v, t)
        if (v, t) != (150.0, 20.0):                   # one point not run yet
            p.classes[2000] = "flat"
            p.outcomes[2000] = {"hit_and_run": hit(v, t)}
        points.append(p)
    edges = {tuple(map(tuple, e)) for e in plots.hit_and_run_edges(points)}
    # brute force: every pair of grid neighbours, both run, with different flags
    expected = set()
    run = {(p.v_imp, p.theta_imp) for p in points if p.classes}
    for (i, v), (j, t) in itertools.product(enumerate(vs), enumerate(ts)):
        if (v, t) not in run:
            continue
        if i + 1 < len(vs) and (vs[i + 1], t) in run and hit(v, t) != hit(vs[i + 1], t):
            x = (v + vs[i + 1]) / 2
            expected.add(((x, t - 2.5), (x, t + 2.5)))
        if j + 1 < len(ts) and (v, ts[j + 1]) in run and hit(v, t) != hit(v, ts[j + 1]):
            y = (t + ts[j + 1]) / 2
            expected.add(((v - 12.5, y), (v + 12.5, y)))
    assert edges == expected and len(expected) == 5
    assert not any(abs(x0 - 162.5) < 1e-9 and y0 > 17.0 for (x0, y0), _ in edges)  # next to the gap


def test_remaining_estimate_counts_the_wanted_runs_and_scales_the_cost_with_n():
    def point(walls):
        p = atlas.PointStatus(100.0, 15.0)
        for n, w in walls.items():
            p.classes[n] = "flat"
            p.outcomes[n] = {"m_lr_ratio": 1.9, "b_a": 0.8, "c_a": 0.3, "wall_seconds": w}
        return atlas.judge(p)
    points = [point({}), point({2000: 100.0}), point({2000: 300.0}), point({2000: 200.0})]
    # one point wants both first rungs, three want N = 4000; nothing finished at 4000 yet
    est = atlas.remaining_estimate(points)
    assert est[2000] == (1, pytest.approx(200.0))
    assert est[4000] == (4, pytest.approx(4 * 200.0 * 2.0 ** atlas.COST_EXPONENT))
    assert atlas.remaining_estimate([point({})]) == {2000: (1, None), 4000: (1, None)}
    # a finished run at 4000 sets that rung's cost; converged points want nothing
    done = point({2000: 100.0, 4000: 1000.0})
    assert done.converged and atlas.remaining_estimate([done]) == {}
    assert atlas.remaining_estimate(points + [done])[4000] == (4, pytest.approx(4000.0))


def test_grid_edges_of_a_level_skip_missing_and_non_finite_values():
    values = {(100.0, 10.0): 1.9, (125.0, 10.0): 0.3, (150.0, 10.0): 0.1,
              (100.0, 15.0): 0.4, (125.0, 15.0): None, (150.0, 15.0): float("nan")}
    edges = set(plots.grid_edges(values, 0.4))
    # 1.9 | 0.3 in v at 10 deg; 0.3 -> 0.1 stays below; 1.9 -> 0.4 (at the level: above) no edge;
    # the None and NaN neighbours make none
    assert edges == {((112.5, 7.5), (112.5, 12.5))}
    assert plots.grid_edges({}, 0.4, [100.0], [10.0]) == []


def test_a_deadline_defers_the_runs_that_would_not_end_by_it_and_the_call_returns(
        tmp_path, monkeypatch):
    import time

    walls = {2000: 100.0, 4000: 300.0}
    seen = []

    def fake(configs, workspace, deadline=None, costs=None, **kwargs):
        # as the sweep does: a run whose estimated cost would take it past the deadline waits
        seen.append((deadline, dict(costs or {})))
        cat = Catalogue(workspace / "catalog.sqlite")
        late = []
        try:
            for c in configs:
                rid = cfg.run_id(c)
                if deadline is not None and time.time() + (costs or {}).get(rid, 0.0) > deadline:
                    late.append(rid)
                    continue
                key = (c.impact.v_imp, c.impact.theta_imp, c.impact.n_total)
                cat.upsert_run({"run_id": rid, "v_imp": key[0], "theta_imp": key[1],
                                "n_particles": key[2], "status": "done",
                                "wall_seconds": walls.get(key[2], 900.0)})
                cat.set_outcomes(rid, [_law(*key)])
        finally:
            cat.close()
        return sweep_mod.SweepReport(len(configs), 0, len(configs) - len(late), [], [],
                                     deferred=late)

    monkeypatch.setattr(sweep_mod, "sweep", fake)
    grid = dict(v_imps=(100.0, 200.0), thetas=(15.0, 30.0), progress=False)
    atlas.run(cfg.RunConfig(), tmp_path, max_n=4000, **grid)       # the first two rungs
    assert seen[-1] == (None, {})
    deferred = set()
    points = atlas.run(cfg.RunConfig(), tmp_path, deadline=time.time() + 600.0,
                       deferred=deferred, **grid)
    # 8000 costs 1.5 x 300 s (4000's median) x 2^(4/3) = 1134 s: past a deadline 600 s away
    refine = {p.run_ids[8000] for p in points if p.next_n == 8000}
    assert len(refine) == 2 and deferred == refine
    assert all(abs(c - atlas.DEADLINE_COST_FACTOR * 300.0 * 2 ** (4 / 3)) < 1e-6
               for c in seen[-1][1].values())
    assert all("failed" not in p.reason for p in points)
    points = atlas.run(cfg.RunConfig(), tmp_path, deadline=time.time() + 3600.0, **grid)
    assert all(p.next_n != 8000 for p in points) and all(8000 in p.classes for p in points
                                                         if p.run_ids[8000] in refine)


def test_deadline_costs_scale_the_median_and_count_only_what_a_resumed_run_has_left(tmp_path):
    points = [atlas.PointStatus(100.0, t) for t in (15.0, 30.0)]
    for p, wall in zip(points, (100.0, 300.0)):
        p.outcomes[2000] = {"wall_seconds": wall}
    base = cfg.RunConfig()
    fresh, resumed = (atlas.point_configs(base, 200.0, t, (2000, 4000)) for t in (15.0, 30.0))
    rid = cfg.run_id(resumed[2000])
    (tmp_path / rid).mkdir()
    (tmp_path / rid / "run.json").write_text(json.dumps({"t": 2.5e4, "t_end": 1e5}))
    costs = atlas.deadline_costs([fresh[2000], resumed[2000], fresh[4000]], points,
                                 (2000, 4000), tmp_path)
    median = 200.0
    assert costs[cfg.run_id(fresh[2000])] == pytest.approx(atlas.DEADLINE_COST_FACTOR * median)
    assert costs[rid] == pytest.approx(atlas.DEADLINE_COST_FACTOR * median * 0.75)
    assert costs[cfg.run_id(fresh[4000])] == pytest.approx(
        atlas.DEADLINE_COST_FACTOR * median * 2 ** (4 / 3))
    assert atlas.deadline_costs([fresh[2000]], [atlas.PointStatus(1.0, 1.0)], (2000, 4000)) == {}


def test_a_deferred_run_already_started_keeps_its_share_of_the_budget(tmp_path, monkeypatch):
    # (100, 15) and (100, 30) want 8000 (estimated 100 s x 2^(4/3) = 252 s); the first has
    # begun (a checkpoint) and was deferred: the budget left pays for no new run beside it
    walls = {2000: 100.0, 4000: 100.0}
    _scripted_sweep(monkeypatch, None, wall=lambda c: walls.get(c.impact.n_total, 100.0))
    base = cfg.RunConfig()
    grid = dict(v_imps=(100.0,), thetas=(15.0, 30.0), ladder=(2000, 4000, 8000))
    atlas.run(base, tmp_path, max_n=4000, progress=False, **grid)
    rows = atlas._catalogue_rows(tmp_path)
    points = atlas.status(base, rows, ladder=grid["ladder"], v_imps=grid["v_imps"],
                          thetas=grid["thetas"])
    wanting = [p for p in points if p.next_n == 8000]
    assert len(wanting) == 2
    begun = wanting[0].run_ids[8000]
    (tmp_path / begun).mkdir()
    (tmp_path / begun / "checkpoint.hdf5").write_bytes(b"")
    budget = 300.0                                       # one run's estimate, not two
    todo = atlas._round(base, points, rows, tmp_path, grid["ladder"], budget, {}, {begun})
    assert todo == []                                    # the other must not take its place
    todo = atlas._round(base, points, rows, tmp_path, grid["ladder"], budget, {})
    assert [cfg.run_id(c) for c in todo] == [begun]      # not deferred: it is finished first


def test_status_writes_nothing_into_the_workspace(tmp_path, fake_sweep, capsys):
    # before: it made a missing workspace folder and wrote a probe file into it (it is a reader)
    ws = tmp_path / "ws"
    assert cli.main(["atlas", "status", "--workspace", str(ws)]) == 2
    assert "no catalogue in workspace" in capsys.readouterr().err and not ws.exists()
    atlas.run(cfg.RunConfig(), ws, v_imps=(100.0,), thetas=(15.0,), progress=False)
    before = {p: p.stat().st_mtime_ns for p in [ws, *ws.rglob("*")] if not p.name.endswith("-shm")}
    assert cli.main(["atlas", "status", "--workspace", str(ws), "--v-imp", "100",
                     "--theta", "15"]) == 0
    assert "1 of 1 points converged" in capsys.readouterr().out
    after = {p: p.stat().st_mtime_ns for p in [ws, *ws.rglob("*")] if not p.name.endswith("-shm")}
    assert after == before
