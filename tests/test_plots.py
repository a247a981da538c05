"""Figures from a small catalogue made by the test: non-blank images."""

import math
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from pyexp import cli, ic, observed, plots
from pyexp.catalogue import Catalogue

import helpers

SHARED = Path(__file__).resolve().parents[2] / "shared" / "data" / "asteroid-shapes"
CLASSES = helpers.CLASSES


def small_catalogue(ws):
    helpers.small_catalogue(ws)


def _non_blank(path):
    import matplotlib.image as mpimg

    img = mpimg.imread(path)
    assert img.shape[0] > 200 and img.shape[1] > 200
    assert np.std(img[..., :3]) > 0.05          # not a blank canvas


def test_map_and_comparison_figures_from_a_small_catalogue(tmp_path, capsys):
    ws = tmp_path / "ws"
    small_catalogue(ws)
    assert cli.main(["plot", "map", "--workspace", str(ws), "--out", str(tmp_path / "map.png"), "--pdf"]) == 0
    _non_blank(tmp_path / "map.png")
    assert (tmp_path / "map.pdf").stat().st_size > 1000
    shapes = tmp_path / "shapes.csv"
    shapes.write_text("number,name,diameter_km,a_km,b_km,c_km,b_a,c_a,method\n"
                      "1,a,100,1,0.8,0.5,0.8,0.5,inertia\n2,b,200,1,0.9,0.7,0.9,0.7,inertia\n"
                      "2,b,200,1,0.9,0.7,0.95,0.75,caliper\n")
    assert cli.main(["plot", "compare", "--workspace", str(ws), "--shapes", str(shapes),
                     "--lcdb", str(tmp_path / "none.csv"), "--out", str(tmp_path / "cmp.png")]) == 0
    _non_blank(tmp_path / "cmp.png")
    assert cli.main(["plot", "map", "--workspace", str(ws), "--where", "v_imp > 1000"]) == 2
    assert "no runs selected" in capsys.readouterr().err
    assert cli.main(["plot", "map", "--workspace", str(ws), "--n", "2000"]) == 2     # flags select too
    assert cli.main(["plot", "map", "--workspace", str(ws), "--n", "1000", "--seed", "0",
                     "--out", str(tmp_path / "map2.png")]) == 0


def test_shape_statistics_counts_one_model_per_asteroid_and_the_flat_fraction():
    rows = [{"number": "1", "name": "a", "diameter_km": "100", "b_a": "0.8", "c_a": "0.5", "method": "inertia"},
            {"number": "1", "name": "a", "diameter_km": "100", "b_a": "0.7", "c_a": "0.4", "method": "inertia"},
            {"number": "2", "name": "b", "diameter_km": "90", "b_a": "0.9", "c_a": "0.7", "method": "inertia"},
            {"number": "3", "name": "c", "diameter_km": "50", "b_a": "0.9", "c_a": "0.2", "method": "inertia"},
            {"number": "2", "name": "b", "diameter_km": "90", "b_a": "0.9", "c_a": "0.1", "method": "caliper"}]
    s = observed.shape_statistics(rows)
    assert s["count"] == 2 and s["names"] == ["a", "b"]
    assert s["fraction_c_a_below_0_6"] == 0.5


def test_lightcurve_bound_is_ten_to_minus_0_4_amplitude(tmp_path):
    path = tmp_path / "lcdb.csv"
    path.write_text("number,name,class,family,H,G,diameter_km,period_flag,period_h,freq_per_day,"
                    "amp_min_mag,amp_max_mag,U,binary,tumbler,survey,private\n"
                    "1,Big,C,MB-O,5,0.15,200,,8,3,0.1,0.5,3,,,,\n"
                    "2,Small,C,MB-O,12,0.15,20,,8,3,0.1,0.5,3,,,,\n"
                    "3,Trojan,D,TR-J,8,0.15,120,,8,3,0.1,0.5,3,,,,\n"
                    "4,NoAmp,C,MB-I,6,0.15,150,,8,3,,,3,,,,\n")
    rows = observed.lightcurve_constraints(path)
    assert [r["name"] for r in rows] == ["Big"]
    assert rows[0]["b_a_max"] == pytest.approx(10 ** -0.2)


@pytest.mark.skipif(not (SHARED / "lcdb" / "lcdb_fd_basic_2020Mar25.csv").exists(),
                    reason="the shared LCDB table is not on this machine")
def test_the_lcdb_gives_hundreds_of_large_main_belt_bounds():
    rows = observed.lightcurve_constraints(SHARED / "lcdb" / "lcdb_fd_basic_2020Mar25.csv")
    assert 200 < len(rows) < 473
    assert all(0 < r["b_a_max"] <= 1 for r in rows)


def test_resolution_figure_needs_one_condition(tmp_path, capsys):
    ws = tmp_path / "ws"
    small_catalogue(ws)
    assert cli.main(["plot", "resolution", "--workspace", str(ws)]) == 2
    assert "one impact condition" in capsys.readouterr().err
    cat = Catalogue(ws / "catalog.sqlite")
    for k, n in enumerate((1000, 4000, 16000)):
        cat.upsert_run({"run_id": f"res{k}", "status": "done", "v_imp": 222.0, "theta_imp": 15.0,
                        "n_particles": n, "radius": 50e3, "created_at": "2026"})
        cat.set_outcomes(f"res{k}", [{"t": 1e4, "m_lr_ratio": 1.5 + 0.1 * k, "b_a": 0.6, "c_a": 0.4,
                                      "shape_class": "elongated"}])
    cat.close()
    out = tmp_path / "res.png"
    assert cli.main(["plot", "resolution", "--workspace", str(ws), "--where", "v_imp = 222",
                     "--out", str(out)]) == 0
    _non_blank(out)


def _small_run(tmp_path, monkeypatch, snapshots):
    """A 300-particle run to 200 s with ``snapshots`` snapshots: (its config, its result)."""
    from pyexp import config as cfg, simulation

    monkeypatch.setenv("PYEXP_CACHE", str(tmp_path / "cache"))
    conf = cfg.from_dict({"impact": {"n_total": 300, "seed": 1},
                          "output": {"t_end": 200.0, "snapshots": snapshots, "chunk_steps": 50}})
    return conf, simulation.run(conf, tmp_path / "ws", progress=False)


def test_snapshot_and_sequence_figures_of_a_run(tmp_path, monkeypatch, capsys):
    conf, result = _small_run(tmp_path, monkeypatch, 3)
    ws = tmp_path / "ws"
    for kind, colour in (("snapshot", "body"), ("snapshot", "density"), ("sequence", "damage")):
        out = tmp_path / f"{kind}-{colour}.png"
        assert cli.main(["plot", kind, "--run", result.run_id[:6], "--color", colour,
                         "--workspace", str(ws), "--out", str(out)]) == 0
        _non_blank(out)
    assert cli.main(["plot", "snapshot", "--run", result.run_id, "--index", "9",
                     "--workspace", str(ws)]) == 2
    # the title says which run and which impact, from the snapshot itself (the configuration in
    # its /Parameters); a copy outside its run directory keeps it
    titles = _titles_of_saved_figures(monkeypatch)
    snaps = sorted((result.run_dir / "snapshots").glob("snap_*.hdf5"))
    plots.snapshot_figure(snaps[-1], tmp_path / "s.png")
    plots.sequence_figure(snaps, tmp_path / "q.png")
    lone = tmp_path / "elsewhere" / "snap.hdf5"
    lone.parent.mkdir()
    lone.write_bytes(snaps[-1].read_bytes())
    plots.snapshot_figure(lone, tmp_path / "lone.png")
    n = conf.impact.n_total
    for title in titles:
        assert title.startswith(f"run {result.run_id}: v_imp = {conf.impact.v_imp:g} m/s, "
                                f"theta_imp = {conf.impact.theta_imp:g} deg, N = {n}"), title
    assert len(titles) == 3
    assert plots.snapshot_run(lone)["run_id"] == result.run_id
    # --extent: every panel of the sequence spans +-extent km about the centre of mass
    limits, save = [], plots._save

    def recording(fig, plt, out_path, pdf):
        limits.extend(ax.get_xlim() + ax.get_ylim() for ax in fig.axes if ax.get_title())
        return save(fig, plt, out_path, pdf)

    monkeypatch.setattr(plots, "_save", recording)
    assert cli.main(["plot", "sequence", "--run", result.run_id, "--extent", "123",
                     "--workspace", str(ws), "--out", str(tmp_path / "e.png")]) == 0
    assert len(limits) == len(snaps) and set(limits) == {(-123.0, 123.0, -123.0, 123.0)}
    capsys.readouterr()
    assert cli.main(["plot", "sequence", "--run", result.run_id, "--extent", "-1",
                     "--workspace", str(ws)]) == 2
    assert "--extent -1" in capsys.readouterr().err


def test_index_is_the_snapshot_number_and_a_bad_snapshot_is_named(tmp_path, monkeypatch, capsys):
    _, result = _small_run(tmp_path, monkeypatch, 4)
    ws = tmp_path / "ws"
    snap = result.run_dir / "snapshots"
    (snap / "snap_0001.hdf5").unlink()                  # numbers 0, 2, 3 are left
    shutil.copy(snap / "snap_0000.hdf5", snap / "snap_final.hdf5")   # a stray name: not numbered
    drawn = []
    monkeypatch.setattr(plots, "snapshot_figure", lambda path, out, *a, **k: drawn.append(path))
    base = ["plot", "snapshot", "--run", result.run_id, "--workspace", str(ws)]
    for index, name in (("2", "snap_0002.hdf5"), ("-1", "snap_0003.hdf5"), ("-3", "snap_0000.hdf5")):
        assert cli.main(base + ["--index", index]) == 0
        assert drawn.pop().name == name                # before: --index 2 drew snap_0003
    for index in ("1", "4", "-4"):
        assert cli.main(base + ["--index", index]) == 2
        assert f"--index {index}: the run has no such snapshot (it has numbers 0, 2-3)" in \
            capsys.readouterr().err
    capsys.readouterr()
    assert cli.main(base + ["--out", str(tmp_path / "fig")]) == 0          # no suffix
    assert f"figure written to {tmp_path / 'fig.png'}" in capsys.readouterr().out
    (snap / "snap_0002.hdf5").write_bytes(b"not hdf5")
    for kind in ("snapshot", "sequence"):
        argv = ["plot", kind, "--run", result.run_id, "--workspace", str(ws)]
        assert cli.main(argv + (["--index", "2"] if kind == "snapshot" else [])) == 1
        assert f"snapshot {snap / 'snap_0002.hdf5'} cannot be read" in capsys.readouterr().err


def test_body_colours_are_one_per_body_with_their_names(tmp_path, monkeypatch):
    from matplotlib.colors import to_rgba

    from pyexp import snapshots

    data = {"Coordinates": np.array([[0.0, 0, 0], [1e3, 0, 0], [2e3, 0, 0], [3e3, 0, 0]]),
            "Masses": np.ones(4), "BodyIDs": np.array([0, 1, 0, 1]), "Damage": np.zeros(4),
            "Densities": np.full(4, 2700.0), "Time": 0.0}
    monkeypatch.setattr(snapshots, "read_snapshot_arrays", lambda path: data)
    figures, save = [], plots._save

    def keep(fig, plt, out_path, pdf):
        fig.canvas.draw()
        figures.append(fig)
        return save(fig, plt, out_path, pdf)

    monkeypatch.setattr(plots, "_save", keep)
    plots.sequence_figure(["snap"], tmp_path / "q.png", colour_by="body")
    plots.snapshot_figure("snap", tmp_path / "s.png", colour_by="body")
    for fig in figures:
        panel, bar = fig.axes[0], fig.axes[-1]
        colours = panel.collections[0].get_facecolors()
        order = np.argsort(data["Coordinates"][:, 2], kind="stable")   # as drawn, far first
        expected = [to_rgba(plots.BODY_COLOURS[b]) for b in data["BodyIDs"][order]]
        assert np.allclose(colours, expected)
        assert [t.get_text() for t in bar.get_yticklabels()] == ["target", "impactor"]
    with pytest.raises(ValueError, match="'spin' must be body, damage or density"):
        plots.sequence_figure(["snap"], tmp_path / "x.png", colour_by="spin")


def _titles_of_saved_figures(monkeypatch):
    """The suptitles of the figures plots._save writes from now on (a list that fills)."""
    titles, save = [], plots._save

    def recording(fig, plt, out_path, pdf):
        titles.append(fig._suptitle.get_text() if fig._suptitle else "")
        return save(fig, plt, out_path, pdf)

    monkeypatch.setattr(plots, "_save", recording)
    return titles


def test_snapshot_title_falls_back_to_the_run_directory(tmp_path):
    # a snapshot without the configuration in its parameters (written by snapshots.write_snapshot
    # outside pyexp.simulation.run): the run directory's run.json, then its name
    import json

    from pyexp import lattice, snapshots

    state = lattice.two_spheres_in_contact(200, radius=5e3)
    run_dir = tmp_path / "0123456789abcdef"
    (run_dir / "snapshots").mkdir(parents=True)
    snap = run_dir / "snapshots" / "snap_0000.hdf5"
    snapshots.write_snapshot(snap, state)
    assert plots.snapshot_title(snap) == "run 0123456789abcdef"
    (run_dir / "run.json").write_text(json.dumps({"run_id": "0123456789abcdef", "v_imp": 150.0,
                                                  "theta_imp": 30.0, "n_particles": 200}))
    assert plots.snapshot_title(snap) == ("run 0123456789abcdef: v_imp = 150 m/s, "
                                          "theta_imp = 30 deg, N = 200")


def test_comparison_without_the_lcdb_says_what_is_missing_in_the_figure(tmp_path, monkeypatch):
    import matplotlib.text

    texts = []
    save = plots._save

    def recording(fig, plt, out_path, pdf):
        texts.append([t.get_text() for t in fig.findobj(matplotlib.text.Text)])
        return save(fig, plt, out_path, pdf)

    monkeypatch.setattr(plots, "_save", recording)
    stats = {"b_a": [0.8], "c_a": [0.5], "count": 1, "fraction_c_a_below_0_6": 1.0}
    rows = [{"shape_class": "bilobed", "b_a": 0.5, "c_a": 0.4}]
    plots.comparison_figure(rows, stats, [], tmp_path / "none.png")
    plots.comparison_figure(rows, stats, [{"b_a_max": 0.7}], tmp_path / "lcdb.png")
    without, with_lcdb = texts
    assert plots.NO_LCDB_NOTE in without
    assert plots.LCDB_TABLE in plots.NO_LCDB_NOTE and "--lcdb" in plots.NO_LCDB_NOTE
    assert plots.NO_LCDB_NOTE not in with_lcdb
    _non_blank(tmp_path / "none.png")


def test_catalogue_exports_read_back_typed(tmp_path):
    ws = tmp_path / "ws"
    small_catalogue(ws)
    cat = Catalogue(ws / "catalog.sqlite")
    cat.upsert_run({"run_id": "1234567890123456", "status": "done", "v_imp": 75.0,
                    "theta_imp": 20.0, "n_particles": 1000, "radius": 50e3, "created_at": "2026"})
    rows = cat.final_table()
    cat.export(tmp_path / "runs.csv")
    cat.close()
    back = plots.read_catalogue_export(tmp_path / "runs.csv")
    assert back == rows                          # the same values and types as the catalogue
    assert any(r["run_id"] == "1234567890123456" for r in back)    # an id stays text
    plots.outcome_maps(back, tmp_path / "map.png", v_esc=61.4)
    _non_blank(tmp_path / "map.png")


def test_unscaled_models_take_their_size_from_the_fallback():
    rows = [{"number": "121", "name": "hermione", "diameter_km": "", "b_a": "0.8", "c_a": "0.55",
             "method": "inertia"}]
    assert observed.shape_statistics(rows)["count"] == 0
    s = observed.shape_statistics(rows, fallback_diameters={"121": 190.0})
    assert s["count"] == 1 and s["fraction_c_a_below_0_6"] == 1.0


def test_analysis_script_makes_every_figure(tmp_path, monkeypatch):
    import runpy
    import sys

    ws = tmp_path / "ws"
    small_catalogue(ws)
    out = tmp_path / "figs"
    script = Path(__file__).resolve().parents[1] / "analysis" / "make_figures.py"
    monkeypatch.setattr(sys, "argv", ["make_figures.py", "--workspace", str(ws), "--out", str(out)])
    with pytest.raises(SystemExit) as done:
        runpy.run_path(str(script), run_name="__main__")
    assert done.value.code == 0                 # every figure made
    _non_blank(out / "map.png")
    _non_blank(out / "compare.png")
    assert (out / "observed_stats.txt").exists()


def test_conservation_report_measures_the_drifts_it_is_given(tmp_path):
    import json
    import runpy

    script = Path(__file__).resolve().parents[1] / "analysis" / "conservation_report.py"
    report = runpy.run_path(str(script))["run_report"]
    run = tmp_path / "abc"
    run.mkdir()
    m, v, radius = 2.0e18, 100.0, 5.0e4
    run.joinpath("run.json").write_text(json.dumps(
        {"run_id": "abc", "v_imp": v, "theta_imp": 15.0, "n_particles": 2000, "radius": radius,
         "status": "done", "scheme": "full physics"}))
    header = "t,steps,dt,mass,px,py,pz,lx,ly,lz,kinetic,internal,elastic,potential,max_damage"
    first = [0, 0, 1, m, 0, 0, 0, 0, 0, 1e24, 1e19, 0, 0, -1e21, 0]
    # p moves by 3e-3 and 4e-3 of M_imp v_imp, L by 1e-3 of M_imp v_imp 2 R, E by 2 % of the
    # impact's kinetic energy (shifted from kinetic to internal, and 2 % lost)
    p_scale, l_scale, e_imp = m / 2 * v, m / 2 * v * 2 * radius, 0.5 * m / 4 * v**2
    last = [1e5, 9, 1, m, 3e-3 * p_scale, 4e-3 * p_scale, 0, 0, 0, 1e24 + 1e-3 * l_scale,
            1e19 - 0.5 * e_imp, 0.48 * e_imp, 0, -1e21, 1]
    run.joinpath("conserved.csv").write_text(
        "# units: ...\n" + header + "\n" + "\n".join(",".join(map(str, r)) for r in (first, last)))
    r = report(run)
    assert r["mass_change"] == 0.0
    assert r["momentum_change"] == pytest.approx(5e-3)
    assert r["angular_momentum_change"] == pytest.approx(1e-3)
    assert r["angular_momentum_change_of_l0"] == pytest.approx(1e-3 * l_scale / 1e24)
    assert r["energy_change"] == pytest.approx(-0.02)
    assert report(tmp_path / "missing") is None
    # the report names its table relative to the working folder (it is committed as
    # conservation.txt, which must not carry one machine's path)
    (tmp_path / "out").mkdir()
    done = subprocess.run([sys.executable, str(script), "--workspace", str(tmp_path),
                           "--csv", str(tmp_path / "out" / "c.csv")], cwd=tmp_path,
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert done.stdout.splitlines()[-1] == f"1 runs; table in {Path('out', 'c.csv')}"
    assert (tmp_path / "out" / "c.csv").read_text().startswith("run_id,")


def test_compare_and_stats_use_the_installed_shape_table_from_any_folder(tmp_path, monkeypatch, capsys):
    # Outside the project folder there is no catalog/observed_shapes.csv: the copy installed
    # with the package must be found, and be the project's table byte for byte.
    import csv

    project_table = Path(__file__).resolve().parents[1] / "catalog" / "observed_shapes.csv"
    ws = tmp_path / "ws"
    small_catalogue(ws)
    monkeypatch.chdir(tmp_path)
    installed = observed.shapes_table(None)
    # not the working folder's catalog/ (there is none here); in an editable install the
    # package's data file is the project's table itself, in a regular one a copy of it
    assert installed != observed.LOCAL_SHAPES_TABLE and installed.is_file()
    assert installed.read_bytes() == project_table.read_bytes()
    with project_table.open(newline="") as handle:
        unsized = sorted({r["name"] for r in csv.DictReader(handle) if not r["diameter_km"]})
    assert unsized                          # the table has unscaled models; the note must name them
    missing_lcdb = str(tmp_path / "none.csv")
    assert cli.main(["plot", "compare", "--workspace", str(ws), "--lcdb", missing_lcdb,
                     "--out", str(tmp_path / "cmp.png")]) == 0
    _non_blank(tmp_path / "cmp.png")
    err = capsys.readouterr().err
    assert f"observed-shape table {installed}" in err          # which table was used
    assert "no LCDB table" in err and all(name in err for name in unsized)
    assert cli.main(["observed", "stats", "--lcdb", missing_lcdb]) == 0
    captured = capsys.readouterr()
    assert "no LCDB table" in captured.err and all(name in captured.err for name in unsized)
    assert "asteroids with D > 80 km" in captured.out
    assert "lightcurves (LCDB)" not in captured.out           # no LCDB, no lightcurve line
    # a table in the working folder's catalog/ wins over the installed copy, and is named
    local = tmp_path / "catalog" / "observed_shapes.csv"
    local.parent.mkdir()
    local.write_text("number,name,diameter_km,a_km,b_km,c_km,b_a,c_a,method\n"
                     "1,a,100,1,0.8,0.5,0.8,0.5,inertia\n2,b,200,1,0.9,0.7,0.9,0.7,inertia\n")
    assert cli.main(["observed", "stats", "--lcdb", missing_lcdb]) == 0
    captured = capsys.readouterr()
    assert "observed-shape table catalog/observed_shapes.csv" in captured.err
    assert "inertia: 2 asteroids with D > 80 km" in captured.out
    assert "caliper: no models with D > 80 km" in captured.out  # (it crashed on an empty method)
    assert cli.main(["observed", "stats", "--shapes", str(tmp_path / "absent.csv")]) == 2
    assert "no observed-shape table" in capsys.readouterr().err
