"""analysis/atlas/readme_tables.py: the README's generated sections."""

import importlib.util
import json
from pathlib import Path

import pytest

SCRIPT = Path(__file__).resolve().parents[1] / "analysis" / "atlas" / "readme_tables.py"
spec = importlib.util.spec_from_file_location("readme_tables", SCRIPT)
readme_tables = importlib.util.module_from_spec(spec)
spec.loader.exec_module(readme_tables)


def test_splice_replaces_only_its_section_and_refuses_missing_markers():
    text = ("intro\n<!-- BEGIN generated:a -->\nold a\n<!-- END generated:a -->\nmiddle\n"
            "<!-- BEGIN generated:b -->\nold b\n<!-- END generated:b -->\nend\n")
    out = readme_tables.splice(text, "a", "new a\nline 2\n")
    assert out == text.replace("old a\n", "new a\nline 2\n")
    assert readme_tables.splice(out, "a", "new a\nline 2") == out           # idempotent
    with pytest.raises(ValueError, match="'c'"):
        readme_tables.splice(text, "c", "x")
    with pytest.raises(ValueError, match="found 2"):
        readme_tables.splice(text + text, "a", "x")


def test_summary_counts_points_wall_times_and_changes():
    atlas_rows = [
        {"class_2000": "flat", "run_id_2000": "r1", "class_4000": "flat", "run_id_4000": "r2",
         "best_class": "flat", "converged": "True"},
        {"class_2000": "elongated", "run_id_2000": "r3", "class_4000": "", "run_id_4000": "r4",
         "best_class": "elongated", "converged": "False"},
        {"class_2000": "", "run_id_2000": "r5", "best_class": "", "converged": "False"},
    ]
    runs = [{"run_id": "r1", "wall_seconds": 600.0}, {"run_id": "r2", "wall_seconds": 1800.0},
            {"run_id": "r3", "wall_seconds": 1200.0}, {"run_id": "r4", "wall_seconds": 99.0}]
    changes = [{"changed": "True", "why": "end time (1e5 s, not the early stop)"},
               {"changed": "True", "why": "set-up (equal masses); end time (1e5 s, not the early stop)"},
               {"changed": "False", "why": "changed and changed back"}]
    text = readme_tables.summary(atlas_rows, changes, runs, ladder=(2000, 4000))
    lines = text.splitlines()
    assert "| 2000 | 2 of 3 | 0.5 h | 15 min (10-20) |" in lines
    # r4 has no class at 4000 (not finished), so its wall time is not counted
    assert "| 4000 | 1 of 3 | 0.5 h | 30 min (30-30) |" in lines
    assert "Converged: **1 of 3** points." in lines
    assert "Class at each point's finest resolution: flat 1, elongated 1." in lines
    assert ("**2 of the 2** points compared: 2 at end time (1e5 s, not the early stop), "
            "1 at set-up (equal masses)") in text
    assert "not finished" in text and "Still to run" not in text
    text = readme_tables.summary(atlas_rows, changes, runs, ladder=(2000, 4000),
                                 remaining={2000: (1, 900.0), 4000: (2, None)})
    assert "Still to run (refinement that later outcomes ask for not counted): 1 at N = 2000, " \
           "~0.2 h of one thread; 2 at N = 4000." in text
    done = runs + [{"run_id": "f", "n_requested": 100000, "v_imp": 200.0, "theta_imp": 15.0,
                    "status": "done", "shape_class": "elongated", "m_lr_ratio": 1.93, "b_a": 0.25,
                    "c_a": 0.2, "t": 1e5, "steps": 10, "wall_seconds": 7200.0, "threads": 2}]
    assert "**elongated**, M_lr/M_target = 1.930" in readme_tables.summary(atlas_rows, changes, done)
    running = runs + [{"run_id": "f", "n_requested": 100000, "v_imp": 200.0, "theta_imp": 15.0,
                       "status": "running", "t": 1234.0, "t_end": 1e5, "steps": 99,
                       "wall_seconds": 3600.0}]
    assert ("not finished (running at t = 1.23e+03 s of 1e+05 s, 99 steps, 1.0 h wall so far)"
            in readme_tables.summary(atlas_rows, changes, running))


def test_a_refinement_rung_counts_the_points_that_need_it_and_the_budget_is_stated():
    rows = [{"class_2000": "flat", "run_id_2000": "a", "class_4000": "bilobed", "run_id_4000": "b",
             "class_8000": "bilobed", "run_id_8000": "c", "next_n": "", "best_class": "bilobed"},
            {"class_2000": "flat", "run_id_2000": "d", "class_4000": "bilobed", "run_id_4000": "e",
             "class_8000": "", "run_id_8000": "f", "next_n": "8000", "best_class": "bilobed"},
            {"class_2000": "flat", "run_id_2000": "g", "class_4000": "flat", "run_id_4000": "h",
             "class_8000": "", "run_id_8000": "i", "next_n": "", "best_class": "flat"},
            {"class_2000": "flat", "run_id_2000": "j", "class_4000": "bilobed", "run_id_4000": "k",
             "class_8000": "", "run_id_8000": "l", "next_n": "", "budget_stopped_n": "8000",
             "best_class": "bilobed"}]
    runs = [{"run_id": k, "wall_seconds": 60.0} for k in "abdeghjk"] + [{"run_id": "c", "wall_seconds": 1800.0}]
    text = readme_tables.summary(rows, [], runs, ladder=(2000, 4000, 8000), budget=(48 * 3600.0, 5400.0))
    lines = text.splitlines()
    assert "| 4000 | 4 of 4 | 0.1 h | 1 min (1-1) |" in lines
    assert "| 8000 | 1 of the 3 that need it so far | 0.5 h | 30 min (30-30) |" in lines
    assert ("Refinement budget (wall time of the runs above N = 4000, finished or not): "
            "1.5 h of 48.0 h spent.") in lines


def test_time_to_finish_from_the_recent_step_and_the_mean_wall_per_step(tmp_path):
    # 20 chunks: dt 0.5 s, then the last two (the last 10 %) at 0.25 s; 100 steps in 50 s of
    # wall: (1e5 - 1e4) s / 0.25 s * 0.5 s = 1.8e5 s = 50 h
    rows = ["# units: s, 1, s", "t,steps,dt"] + [f"{i},{i},{0.5 if i < 18 else 0.25}"
                                                  for i in range(20)]
    (tmp_path / "conserved.csv").write_text("\n".join(rows) + "\n")
    row = {"run_id": "f", "n_requested": 100000, "v_imp": 200.0, "theta_imp": 15.0,
           "status": "running", "t": 1e4, "t_end": 1e5, "steps": 100, "wall_seconds": 50.0,
           "run_dir": str(tmp_path)}
    text = readme_tables.summary([], [], [row], ladder=(2000,))
    assert ("1e+04 s of 1e+05 s, 100 steps, 0.0 h wall so far; ~50.0 h more at its recent step, "
            "dt = 0.25 s, and its mean 0.5 s of wall a step)") in text
    # its own latest outcome (the catalogue has none for a run that has not ended)
    (tmp_path / "outcomes.json").write_text(json.dumps([
        {"t": 5e3, "m_lr_ratio": 1.5, "b_a": 0.3, "c_a": 0.2, "shape_class": "flat"},
        {"t": 9.5e3, "m_lr_ratio": 1.9046, "b_a": 0.1843, "c_a": 0.1467, "shape_class": "elongated"}]))
    assert ("dt = 0.25 s, and its mean 0.5 s of wall a step; its latest outcome, at t = 9.5e+03 s: "
            "elongated, M_lr/M_target = 1.905, b/a = 0.184, c/a = 0.147)") in \
        readme_tables.summary([], [], [row], ladder=(2000,))
    (tmp_path / "outcomes.json").write_text("[]")      # none yet: nothing said, no traceback
    assert "latest outcome" not in readme_tables.summary([], [], [row], ladder=(2000,))
    (tmp_path / "outcomes.json").unlink()
    row["run_dir"] = str(tmp_path / "gone")       # unreadable: no estimate, no traceback
    assert "wall so far)" in readme_tables.summary([], [], [row], ladder=(2000,))
    row.update(run_dir=str(tmp_path), t_end=None)   # no end time: no estimate either (not "0 h")
    assert "wall so far)" in readme_tables.summary([], [], [row], ladder=(2000,))


def test_early_stop_summary_counts_passes_savings_and_worst_misses():
    def row(criterion, v, t_stop, passes, m, a):
        return {"criterion": criterion, "v_imp": v, "theta_imp": "15", "n_total": "2000",
                "t_stop_s": str(t_stop), "t_end_s": "100000", "passes": str(passes),
                "m_lr_rel_change": str(m), "axis_change": str(a)}
    rows = [row("loose", "50", 20000, True, 0.0, 0.001), row("loose", "300", 60000, False, -0.046, 0.02),
            row("tight", "50", 80000, True, 0.0, 0.0), row("tight", "300", 100000, True, 0.0, 0.0),
            row("tight", "375", 100000, False, 0.1, float("inf"))]
    text = readme_tables.early_stop_summary(rows)
    assert "Over the 3 runs done so far" in text
    assert "| loose | 1 of 2 | 60 % | 4.6 % | 0.020 |" in text
    assert "| tight | 2 of 3 | 7 % | 10.0 % | 0.000 (1 without axes at one end) |" in text
    assert "No run" in readme_tables.early_stop_summary([])


def _atlas_row(v, theta, converged="False", next_n="", **by_n):
    """An atlas.csv row; by_n: n=(class, m_lr_ratio, b_a, c_a, hit_and_run)."""
    row = {"v_imp": str(v), "theta_imp": str(theta), "converged": converged, "next_n": next_n,
           "budget_stopped_n": ""}
    for n in (2000, 4000, 8000, 16000):
        cls, m, b, c, hit = by_n.get(f"n{n}", ("", "", "", "", ""))
        row.update({f"class_{n}": cls, f"m_lr_ratio_{n}": str(m), f"b_a_{n}": str(b),
                    f"c_a_{n}": str(c), f"hit_and_run_{n}": str(hit)})
    return row


def test_refinement_summary_names_what_moved_each_refined_point():
    rows = [
        # never refined: left out
        _atlas_row(50, 5, "True", n2000=("bilobed", 2.0, 0.53, 0.52, 0),
                   n4000=("bilobed", 2.0, 0.55, 0.54, 0)),
        # b/a and c/a cross 0.7 from 2000 to 4000, then hold at 8000
        _atlas_row(75, 5, "True", n2000=("bilobed", 2.0, 0.673, 0.672, 0),
                   n4000=("spherical", 2.0, 0.704, 0.701, 0),
                   n8000=("spherical", 2.0, 0.721, 0.720, 0)),
        # a hit-and-run at 4000 whose bodies merge at 8000; c/a 0.69988 is below 0.7
        _atlas_row(350, 10, "False", "16000", n2000=("spherical", 0.516, 0.862, 0.743, 1),
                   n4000=("super-catastrophic", 0.309, 0.766, 0.554, 1),
                   n8000=("hemispherical", 0.834, 0.875, 0.69988, 0)),
        # b/a 0.69996 at 2000 (elongated), across 0.7 at 4000: waiting for 8000
        _atlas_row(150, 35, "False", "8000", n2000=("elongated", 0.998, 0.69996, 0.598, 1),
                   n4000=("hemispherical", 0.990, 0.721, 0.581, 1)),
    ]
    text = readme_tables.refinement_summary(rows, ladder=(2000, 4000, 8000, 16000))
    lines = text.splitlines()
    assert lines[0].startswith("3 points were taken above N = 4000")
    assert "1 converged, 1 go on to N = 16000, 1 go on to N = 8000." in lines[0]
    assert ("moved 4 times between successive N" in lines[0]
            and "M_lr/M_target across 0.4 (super-catastrophic) (2)" in lines[0]
            and "the bodies merged (1)" in lines[0] and "b/a across 0.7 (2)" in lines[0]
            and "c/a across 0.7 (2)" in lines[0])
    table = [line for line in lines if line.startswith("| ") and line[2].isdigit()]
    assert [line.split(" | ")[0:2] for line in table] == [["| 75", "5"], ["| 150", "35"],
                                                          ["| 350", "10"]]      # by v, theta
    assert table[0] == ("| 75 | 5 | 2000, 4000, 8000 | bilobed → spherical → spherical | merged → "
                        "merged → merged | 2.000 → 2.000 → 2.000 | 0.673 → 0.704 → 0.721 | "
                        "0.672 → 0.701 → 0.720 | 2000 → 4000: b/a across 0.7, c/a across 0.7 | "
                        "converged |")
    assert "| hit-and-run → hit-and-run | 0.998 → 0.990 | 0.69996 → 0.721 |" in table[1]
    assert table[1].endswith("| 2000 → 4000: b/a across 0.7 | to N = 8000 |")
    # the fourth digit shows which side of 0.7 the c/a at 8000 lies
    assert "| 0.743 → 0.554 → 0.6999 |" in table[2]
    assert ("4000 → 8000: the bodies merged, M_lr/M_target across 0.4 (super-catastrophic) | "
            "to N = 16000 |") in table[2]
    assert readme_tables.refinement_summary(rows[:1], ladder=(2000, 4000, 8000)) == \
        "No point has needed more than N = 4000 yet.\n"


def test_conservation_summary_states_the_budget_and_whether_the_drift_moved_the_shapes():
    def row(rid, theta, own, status="done", p=1e-4, e=0.006, l=0.007):
        return {"run_id": rid, "v_imp": "100", "theta_imp": str(theta), "n_particles": "2000",
                "status": status, "mass_change": "0.0", "momentum_change": str(p),
                "angular_momentum_change": str(l), "angular_momentum_change_of_l0": str(own),
                "energy_change": str(e)}
    rows = [row("a", 5, 0.5, p=2e-3), row("b", 15, -0.2), row("c", 45, 0.05, e=-0.013, l=0.028),
            row("d", 10, 0.3, status="running"), row("e", 20, "")]
    outcomes = {
        "a": [{"t": 5e3, "b_a": 0.1, "c_a": 0.1, "shape_class": "elongated"},
              {"t": 2.1e4, "b_a": 0.800, "c_a": 0.500, "shape_class": "flat"},
              {"t": 1e5, "b_a": 0.807, "c_a": 0.512, "shape_class": "flat"}],
        "b": [{"t": 1.9e4, "b_a": 0.69, "c_a": 0.68, "shape_class": "bilobed"},
              {"t": 1e5, "b_a": 0.704, "c_a": 0.681, "shape_class": "spherical"}],
        "d": [{"t": 2e4, "b_a": 0.1, "c_a": 0.1, "shape_class": "flat"},
              {"t": 3e4, "b_a": 0.9, "c_a": 0.9, "shape_class": "spherical"}]}
    text = readme_tables.conservation_summary(rows, lambda rid: outcomes.get(rid, []))
    assert "Over the 5 runs of the workspace (4 finished)" in text
    assert "- momentum: median 1.0e-04, worst 2.0e-03 (100 m/s, 5 deg, N = 2000) of M_imp v_imp;" in text
    assert "- energy: median 0.6 %, worst 1.3 % (100 m/s, 45 deg, N = 2000)" in text
    # the blank value (run e) is not a zero: the median is over a, b, c, d
    assert "of the run's own initial |L|: median 25.0 %, worst 50.0 % (100 m/s, 5 deg" in text
    assert "- 3 runs drifted by more than 10 % of their own |L|, all at theta_imp = 5-15 deg." in text
    # d is not finished, so only a and b are compared, each from its outcome nearest 2e4 s
    assert ("In the 2 of them that finished, from the outcome nearest 2e+04 s (at "
            "1.9e+04-2.1e+04 s) to the last, b/a moved by at most 0.014 and c/a by at most "
            "0.012; 1 changed class (100 m/s, 15 deg, N = 2000: bilobed -> spherical).") in text
    # a remnant that re-merged after 2e4 s moved by reaccumulation: named apart, not compared
    regrown = {"f": [{"t": 2e4, "b_a": 0.46, "c_a": 0.31, "shape_class": "elongated",
                      "m_lr_ratio": 1.03},
                     {"t": 1e5, "b_a": 0.77, "c_a": 0.40, "shape_class": "flat",
                      "m_lr_ratio": 1.98}], **outcomes}
    text = readme_tables.conservation_summary(rows + [row("f", 20, 0.4)],
                                              lambda rid: regrown.get(rid, []))
    assert ("In the 2 of them that finished, from the outcome nearest 2e+04 s (at "
            "1.9e+04-2.1e+04 s) to the last, b/a moved by at most 0.014") in text
    assert ("- Not compared, because the largest remnant's mass moved by more than 0.02 of "
            "M_target after that outcome (reaccumulation, not the drift): 100 m/s, 20 deg, "
            "N = 2000, M_lr/M_target 1.030 at 2e+04 s, 1.980 at the end (b/a moved by 0.310, "
            "c/a by 0.090; elongated -> flat).") in text
    quiet = readme_tables.conservation_summary([row("c", 45, 0.05)], lambda rid: [])
    assert "Over the 1 run of the workspace (1 finished)" in quiet
    assert "No run's angular momentum drifted by more than 10 % of its own." in quiet
    assert "No run" in readme_tables.conservation_summary([], lambda rid: [])
    # an outcome without c/a (a remnant too small for axes) is not compared, and no traceback
    lone = {"a": outcomes["a"][:2] + [dict(outcomes["a"][2], c_a=None)]}
    text = readme_tables.conservation_summary([row("a", 5, 0.5)], lambda rid: lone.get(rid, []))
    assert "- 1 run drifted by more than 10 % of its own |L|, at theta_imp = 5 deg." in text
    assert "In the" not in text          # its last outcome with axes is the one nearest 2e4 s


def test_the_drift_limit_is_the_conservation_report_s():
    script = SCRIPT.parents[1] / "conservation_report.py"
    spec = importlib.util.spec_from_file_location("conservation_report", script)
    report = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(report)
    assert readme_tables.SPIN_DRIFT_LIMIT == report.OWN_ANGULAR_MOMENTUM_LIMIT


def test_resolution_figure_is_the_new_one_where_drawn_else_the_lost_workspaces(tmp_path):
    assert readme_tables.resolution_figure(tmp_path) == "No run of 200 m/s, 15 deg has finished yet.\n"
    (tmp_path / "before-reset").mkdir()
    (tmp_path / "before-reset" / "resolution_200_15.png").write_bytes(b"")
    text = readme_tables.resolution_figure(tmp_path)
    assert "(before-reset/resolution_200_15.png)" in text and "lost workspace" in text
    (tmp_path / "resolution_200_15.png").write_bytes(b"")
    assert readme_tables.resolution_figure(tmp_path) == \
        "![resolution study at 200 m/s, 15 deg](resolution_200_15.png)\n"
