"""The experiment manager: configuration, a run end to end, resume, the catalogue, the CLI."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import h5py
import numpy as np
import pytest

from pyexp import cli, config as cfg, early_stop, late_phase, lattice, simulation, snapshots, sph
from pyexp.rundir import RunDirectory
from pyexp.catalogue import Catalogue
from pyexp.materials import basalt, softened

# a tiny collision: 2 x 150 particles, a few hundred steps
TINY = {"impact": {"n_total": 300, "v_imp": 200.0, "theta_imp": 15.0, "seed": 1},
        "output": {"t_end": 300.0, "snapshots": 3, "chunk_steps": 20, "outcome_times": [150.0]}}


def tiny(**changes):
    data = json.loads(json.dumps(TINY))
    for dotted, value in changes.items():
        section, key = dotted.split(".")
        data.setdefault(section, {})[key] = value
    return cfg.from_dict(data)


@pytest.fixture(scope="module")
def finished(cache_env, tmp_path_factory):
    ws = tmp_path_factory.mktemp("ws")
    result = simulation.run(tiny(), ws, progress=False)
    return ws, result


# --- configuration ---------------------------------------------------------------------------

def test_defaults_toml_round_trip_and_run_id(tmp_path):
    conf = cfg.RunConfig()
    assert conf.impact.v_imp == 200.0 and conf.impact.theta_imp == 15.0
    path = tmp_path / "c.toml"
    path.write_text(cfg.to_toml(conf))
    assert cfg.load(path) == conf
    assert cfg.run_id(cfg.load(path)) == cfg.run_id(conf)
    # physical changes change the id, output cadence does not
    assert cfg.run_id(cfg.apply_overrides(conf, {"impact.v_imp": 201.0})) != cfg.run_id(conf)
    assert cfg.run_id(cfg.apply_overrides(conf, {"numerics.c_cfl": "0.3"})) != cfg.run_id(conf)
    assert cfg.run_id(cfg.apply_overrides(conf, {"output.snapshots": 3})) == cfg.run_id(conf)
    # an integer and a float of the same value are the same run
    assert cfg.run_id(cfg.apply_overrides(conf, {"impact.v_imp": 200})) == cfg.run_id(conf)
    assert cfg.run_id(cfg.apply_overrides(conf, {"numerics.c_cfl": "1"})) == \
        cfg.run_id(cfg.apply_overrides(conf, {"numerics.c_cfl": "1.0"}))


@pytest.mark.parametrize("text, message", [
    ("[impact]\nv_imp = 0.0\n", r"impact.v_imp = 0.0 must be > 0"),
    ("[impact]\nv_imp = 'fast'\n", r"impact.v_imp = 'fast' must be a number"),
    ("[impact]\ntheta_imp = 90.0\n", r"impact.theta_imp = 90.0 must be < 90"),
    ("[impact]\ntheta_imp = -5\n", r"impact.theta_imp = -5.0 must be >= 0"),
    ("[impact]\nn_total = 1\n", r"impact.n_total = 1 must be >= 100"),
    # types: booleans are booleans, integers are integers (before: 400.0 and 1.0 crashed the
    # set-up, "no" read as true, 16.0 and 0 made new run ids for the same physics)
    ("[impact]\nn_total = 400.0\n", r"impact.n_total = 400.0 must be an integer"),
    ("[impact]\nseed = 1.0\n", r"impact.seed = 1.0 must be an integer"),
    ("[numerics]\nself_gravity = 'no'\n", r"numerics.self_gravity = 'no' must be true or false"),
    ("[settling]\nenabled = 'no'\n", r"settling.enabled = 'no' must be true or false"),
    ("[numerics]\ngravity_leaf_size = 16.0\n", r"numerics.gravity_leaf_size = 16.0 must be an integer"),
    ("[numerics]\nfracture = 0\n", r"numerics.fracture = 0 must be true or false"),
    ("[output]\nsnapshot_times = 5.0\n", r"output.snapshot_times = 5.0 must be a list"),
    ("[impact]\nmaterial = 'cheese'\n", r"impact.material = 'cheese' is not a known material"),
    ("[impact]\nvimp = 3.0\n", r"unknown key in \[impact\]: vimp"),
    ("[output]\nt_end = 0\n", r"output.t_end = 0.0 must be > 0"),
    ("[numerics]\nc_cfl = -1.0\n", r"Numerics.c_cfl = -1.0 must be > 0"),
    ("[nonsense]\na = 1\n", r"unknown table: nonsense"),
    ("[impact\nv_imp = 3\n", r"malformed TOML"),
])
def test_bad_configuration_is_an_error_naming_the_field(tmp_path, text, message):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(cfg.ConfigError, match=message):
        cfg.load(path)


# --- a run end to end ------------------------------------------------------------------------

def test_tiny_run_lands_in_the_catalogue_with_its_outcome(finished):
    ws, result = finished
    assert result.status == "done", result.error
    assert result.t == pytest.approx(300.0)
    cat = Catalogue(ws / "catalog.sqlite")
    row = cat.run(result.run_id)
    assert row["status"] == "done" and row["n_particles"] == 300 and row["v_imp"] == 200.0
    assert row["steps"] == result.steps > 0 and row["finished_at"]
    assert json.loads(row["config_json"])["run_id"] == result.run_id
    # the bodies reach contact undamaged (settled first), recorded per body in run.json
    record = json.loads((result.run_dir / "run.json").read_text())
    assert record["max_damage_at_contact_per_body"] == [0.0, 0.0]
    assert row["max_damage_at_contact"] == 0.0
    outcomes = cat.outcomes(result.run_id)
    assert [o["t"] for o in outcomes] == [150.0, 300.0]
    assert 0 < outcomes[-1]["m_lr_ratio"] <= 2.0 + 1e-9
    assert outcomes[-1]["shape_class"]
    final = cat.final_table()
    assert len(final) == 1
    # the export says how far the run got and with which scheme, beside its outcome
    assert final[0]["t"] == pytest.approx(300.0) and final[0]["t_end"] == 300.0
    assert final[0]["scheme"] == record["scheme"] and final[0]["threads"] == record["threads"]
    assert final[0]["outcome_t"] == 300.0 and final[0]["b_a"] == outcomes[-1]["b_a"]
    cat.close()
    run_dir = result.run_dir
    assert (run_dir / "config.toml").exists() and cfg.load(run_dir / "config.toml") == tiny()


def test_snapshots_are_self_describing_and_open_in_h5py(finished):
    _, result = finished
    snaps = sorted((result.run_dir / "snapshots").glob("snap_*.hdf5"))
    assert [p.name for p in snaps] == ["snap_0000.hdf5", "snap_0001.hdf5", "snap_0002.hdf5"]
    times = []
    for path in snaps:
        with h5py.File(path, "r") as f:
            times.append(float(f["Header"].attrs["Time"][0]))
            part = f["PartType0"]
            for name, unit in [("Coordinates", "m"), ("Velocities", "m/s"), ("Masses", "kg"),
                               ("Densities", "kg/m^3"), ("InternalEnergies", "J/kg"),
                               ("Pressures", "Pa"), ("DeviatoricStress", "Pa"), ("Damage", "1"),
                               ("MaterialIDs", "1"), ("ParticleIDs", "1"), ("BodyIDs", "1"),
                               ("SmoothingLengths", "m")]:
                assert part[name].attrs["units"].split(" ")[0] == unit, name
                assert part[name].shape[0] == f["Header"].attrs["NumPart_Total"][0]
            n = int(f["Header"].attrs["NumPart_Total"][0])
            assert n == 300 and part["Coordinates"].shape == (n, 3)   # 2 x 150, equal bodies
            params = json.loads(f["Parameters"].attrs["json"])
            assert params["info"]["config"]["run_id"] == result.run_id
            assert f["Code"].attrs["Version"]
            assert f["Code"].attrs["Compiler"].startswith("gcc")
            assert "-fopenmp" in f["Code"].attrs["CompilerFlags"]
        assert path.with_suffix(".xdmf").read_text().count("PartType0/Coordinates") == 1
    assert times == pytest.approx([0.0, 150.0, 300.0])


def test_conserved_log_has_every_chunk_and_conserves_mass_and_momentum(finished):
    _, result = finished
    lines = (result.run_dir / "conserved.csv").read_text().splitlines()
    assert lines[0].startswith("# units: s, 1, s, kg")
    header = lines[1].split(",")
    data = np.array([[float(v) for v in ln.split(",")] for ln in lines[2:]])
    col = {name: data[:, i] for i, name in enumerate(header)}
    assert col["t"][-1] == pytest.approx(300.0)
    assert np.all(np.diff(col["steps"]) > 0)
    assert np.ptp(col["mass"]) == 0.0
    # SPH forces conserve momentum to round-off; the tree gravity does not exactly (its force
    # errors of ~5e-4, pyexp.verification, are not pairwise antisymmetric): the drift stays far
    # below the momentum of either body, M v_imp / 2
    p_body = 0.5 * col["mass"][0] * 0.5 * 200.0
    assert np.abs(np.stack([col["px"], col["py"], col["pz"]])).max() < 1e-5 * p_body


def test_a_done_run_is_not_recomputed(finished):
    ws, result = finished
    again = simulation.run(tiny(), ws, progress=False)
    assert again.status == "done" and not again.recomputed
    assert again.outcomes == result.outcomes


def test_interrupted_run_resumes_to_the_bitwise_same_result(cache_env, tmp_path, finished):
    _, reference = finished
    ws = tmp_path / "ws"
    first = simulation.run(tiny(), ws, progress=False, max_wall_seconds=0.0)
    assert first.status == "interrupted" and first.t < 300.0
    cat = Catalogue(ws / "catalog.sqlite")
    assert cat.run(first.run_id)["status"] == "interrupted"
    cat.close()
    second = simulation.run(tiny(), ws, progress=False)
    assert second.status == "done" and second.steps == reference.steps
    a = snapshots.read_checkpoint(second.run_dir / "checkpoint.hdf5")
    b = snapshots.read_checkpoint(reference.run_dir / "checkpoint.hdf5")
    for name in ("x", "v", "rho", "u", "s", "dmg3"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    assert second.outcomes == reference.outcomes


def test_analyse_recomputes_the_outcomes_from_the_snapshots(finished):
    ws, result = finished
    outcomes = simulation.analyse(result.run_id[:6], ws)
    assert [o["t"] for o in outcomes] == pytest.approx([0.0, 150.0, 300.0])
    assert outcomes[-1]["m_lr_ratio"] == pytest.approx(result.outcomes[-1]["m_lr_ratio"])


def test_non_finite_state_fails_the_run_naming_step_quantity_and_particle(cache_env, tmp_path, monkeypatch):
    real_advance = simulation.sph.advance

    def poisoned(state, *args, **kwargs):
        stats = real_advance(state, *args, **kwargs)
        if state.steps >= 40:
            state.u[7] = np.nan
        return stats

    monkeypatch.setattr(simulation.sph, "advance", poisoned)
    result = simulation.run(tiny(), tmp_path, progress=False)
    assert result.status == "failed"
    assert "non-finite u of particle 7" in result.error and "after step 40" in result.error
    snaps = sorted((result.run_dir / "snapshots").glob("snap_*.hdf5"))
    assert [p.name for p in snaps] == ["snap_0000.hdf5"]       # the last good one is kept
    cat = Catalogue(tmp_path / "catalog.sqlite")
    assert cat.run(result.run_id)["status"] == "failed"
    cat.close()


# --- the command line ------------------------------------------------------------------------

@pytest.mark.parametrize("argv, message", [
    (["--n", "1"], "impact.n_total = 1 must be >= 100"),
    (["--v-imp", "0"], "impact.v_imp = 0.0 must be > 0"),
    (["--v-imp", "-3"], "impact.v_imp = -3.0 must be > 0"),
    (["--theta", "95"], "impact.theta_imp = 95.0 must be < 90"),
    (["--t-end", "0"], "output.t_end = 0.0 must be > 0"),
    (["--material", "cheese"], "impact.material = 'cheese' is not a known material"),
    (["--set", "impact.vimp=3"], "unknown key in [impact]: vimp"),
    (["--v-imp", "20"], "bound orbit whose apocentre"),
    (["--v-imp", "1e200"], "impact.v_imp = 1e+200 m/s: the approach orbit cannot be computed"),
])
def test_bad_run_input_exits_2_naming_the_field_with_the_catalogue_untouched(tmp_path, capsys, argv, message):
    ws = tmp_path / "ws"
    status = cli.main(["run", "--workspace", str(ws), "--quiet", *argv])
    assert status == 2
    assert message in capsys.readouterr().err
    assert not ws.exists() or not (ws / "catalog.sqlite").exists()


def test_malformed_toml_and_unwritable_workspace_exit_2(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text("[impact\n")
    assert cli.main(["run", str(bad), "--workspace", str(tmp_path / "ws"), "--quiet"]) == 2
    assert "malformed TOML" in capsys.readouterr().err
    blocked = tmp_path / "file"
    blocked.write_text("not a folder")
    assert cli.main(["run", "--workspace", str(blocked / "ws"), "--quiet", "--n", "300"]) == 2
    assert "is not writable" in capsys.readouterr().err


@pytest.mark.parametrize("command", [["run"], ["sweep"], ["atlas", "status"]])
def test_a_configuration_that_is_not_utf8_is_named(tmp_path, capsys, command):
    bad = tmp_path / "utf16.toml"
    bad.write_bytes("[impact]\nv_imp = 100.0\n".encode("utf-16"))        # starts \xff\xfe
    assert cli.main(command + [str(bad), "--workspace", str(tmp_path / "ws"), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert f"configuration {bad} is not UTF-8 text, as TOML must be (byte 0" in err
    assert "Traceback" not in err and not (tmp_path / "ws").exists()


def test_a_step_that_drives_a_density_through_zero_fails_the_run_saying_so(cache_env, tmp_path,
                                                                           capsys):
    # before: the run went on to its snapshot, whose pressures ended it in a traceback
    conf = cfg.apply_overrides(tiny(), {"numerics.c_cfl": 1e9})
    result = simulation.run(conf, tmp_path, progress=False)
    assert result.status == "failed"
    assert "kg/m^3 <= 0 of particle" in result.error and "numerics.c_cfl = 1e+09" in result.error
    record = json.loads((result.run_dir / "run.json").read_text())
    assert record["status"] == "failed" and record["error"] == result.error


def test_non_numeric_flag_exits_2(capsys):
    with pytest.raises(SystemExit) as exc:
        cli.main(["run", "--v-imp", "fast"])
    assert exc.value.code == 2
    assert "--v-imp" in capsys.readouterr().err


def test_catalog_commands(finished, tmp_path, capsys):
    ws, result = finished
    assert cli.main(["catalog", "list", "--workspace", str(ws)]) == 0
    assert result.run_id in capsys.readouterr().out
    assert cli.main(["catalog", "show", result.run_id[:8], "--workspace", str(ws)]) == 0
    shown = json.loads(capsys.readouterr().out)
    assert shown["run"]["status"] == "done" and len(shown["outcomes"]) >= 2
    assert cli.main(["catalog", "query", "SELECT COUNT(*) AS n FROM runs", "--workspace", str(ws)]) == 0
    assert "1" in capsys.readouterr().out
    assert cli.main(["catalog", "query", "SELECT nonsense FROM", "--workspace", str(ws)]) == 2
    for name in ("runs.csv", "runs.json"):
        assert cli.main(["catalog", "export", str(tmp_path / name), "--workspace", str(ws)]) == 0
    rows = json.loads((tmp_path / "runs.json").read_text())
    assert rows[0]["run_id"] == result.run_id and rows[0]["shape_class"]
    assert (tmp_path / "runs.csv").read_text().splitlines()[0].startswith("run_id,status")
    # rebuild from the run directories gives the same table
    before = Catalogue(ws / "catalog.sqlite").final_table()
    assert cli.main(["catalog", "rebuild", "--workspace", str(ws)]) == 0
    assert Catalogue(ws / "catalog.sqlite").final_table() == before


def _run_command(ws, *extra):
    return [sys.executable, "-m", "pyexp", "run", "--workspace", str(ws), "--quiet",
            "--n", "300", "--seed", "1", "--t-end", "300", "--snapshots", "3",
            "--set", "output.chunk_steps=20", "--set", "output.outcome_times=[150.0]", *extra]


def _start_and_wait_for_chunks(args, cwd, conserved, chunks):
    proc = subprocess.Popen(args, cwd=cwd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 120
    while time.time() < deadline and proc.poll() is None and (
            not conserved.exists() or len(conserved.read_text().splitlines()) < 2 + chunks):
        time.sleep(0.02)
    return proc


def _same_final_state(run_dir, reference):
    a = snapshots.read_checkpoint(run_dir / "checkpoint.hdf5")
    b = snapshots.read_checkpoint(reference.run_dir / "checkpoint.hdf5")
    assert a.steps == b.steps and a.t == b.t
    for name in ("x", "v", "rho", "u", "s", "dmg3"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    assert json.loads((run_dir / "outcomes.json").read_text()) == reference.outcomes


def test_sigterm_checkpoints_and_exits_cleanly_then_resumes(cache_env, tmp_path, finished):
    _, reference = finished
    ws = tmp_path / "ws"
    run_dir = ws / reference.run_id
    proc = _start_and_wait_for_chunks(_run_command(ws), tmp_path, run_dir / "conserved.csv", 2)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 3, f"expected an interrupted run (exit 3), got {proc.returncode}: {err}"
    record = json.loads((run_dir / "run.json").read_text())
    assert record["status"] == "interrupted" and "SIGTERM" in record["error"]
    assert record["t"] < 300.0 and (run_dir / "checkpoint.hdf5").exists()
    done = subprocess.run(_run_command(ws), cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    _same_final_state(run_dir, reference)


def test_kill_9_mid_run_then_rerun_resumes_and_matches_an_uninterrupted_run(cache_env, tmp_path, finished):
    _, reference = finished
    ws = tmp_path / "ws"
    run_dir = ws / reference.run_id
    args = _run_command(ws, "--checkpoint-interval", "1e-6")   # a checkpoint after every chunk
    proc = _start_and_wait_for_chunks(args, tmp_path, run_dir / "conserved.csv", 3)
    proc.kill()
    proc.communicate(timeout=60)
    assert proc.returncode == -signal.SIGKILL
    assert json.loads((run_dir / "run.json").read_text())["status"] == "running"
    killed_at = snapshots.read_checkpoint(run_dir / "checkpoint.hdf5").t
    assert 0 < killed_at < 300.0
    done = subprocess.run(args, cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    _same_final_state(run_dir, reference)
    # the log has no duplicated rows from the killed run's tail
    steps = [float(ln.split(",")[1]) for ln in (run_dir / "conserved.csv").read_text().splitlines()[2:]]
    assert steps == sorted(set(steps))


def test_verification_report_has_a_row_and_a_bar_per_problem(tmp_path):
    from pyexp import verification

    results = verification.run_all(names=["momentum", "rigid_rotation"], echo=lambda *_: None)
    results["fake_failure"] = {"x": 3.0, "checked": "x", "bound": 1.0, "passed": False}
    path = verification.write_report(results, tmp_path)
    text = path.read_text()
    assert "2 of 3 problems within their bounds" in text
    assert text.count("| pass |") == 2 and "**FAIL**" in text
    assert (tmp_path / "verification.png").stat().st_size > 1000
    figures = json.loads((tmp_path / "verification.json").read_text())
    assert figures["fake_failure"]["passed"] is False and figures["momentum"]["checked"] == "force_rel"


def test_a_second_process_cannot_run_the_same_configuration_at_once(finished, tmp_path):
    ws = tmp_path / "ws"
    conf = tiny(**{"output.t_end": 301.0})
    run_dir = simulation.run_directory(conf, ws)
    run_dir.mkdir(parents=True)
    holder = RunDirectory(run_dir).lock()
    try:
        with pytest.raises(simulation.RunBusy, match="being computed by another process"):
            simulation.run(conf, ws, progress=False)
    finally:
        holder.close()


# --- the opt-in schemes: early stop and the late-phase softer material ------------

T_ACC = 1628.0
ES = cfg.EarlyStopConfig(enabled=True, check_every_t_acc=1.0, window_t_acc=3.0, min_time_t_acc=5.0,
                         mass_tolerance=0.01, axis_tolerance=0.02)
CHECKS = [100.0 + k * T_ACC for k in range(1, 20)]


def _outcomes(values):
    return [{"t": t, "m_lr_ratio": m, "b_a": ba, "c_a": ca, "shape_class": cls}
            for t, (m, ba, ca, cls) in zip(CHECKS, values)]


def test_early_stop_when_the_window_is_steady():
    steady = [(1.5 + 0.1 / (k + 1) ** 3, 0.8, 0.6, "spherical") for k in range(10)]
    outcomes = _outcomes(steady)
    t = CHECKS[7]
    reason = early_stop.settled_reason(outcomes, t, ES, T_ACC, CHECKS, t_contact=100.0)
    assert reason is not None and reason.startswith("early stop at t =")


@pytest.mark.parametrize("change, why", [
    ((0.02, 0.0, 0.0, None), "mass beyond 1 %"),
    ((0.0, 0.03, 0.0, None), "b/a beyond 0.02"),
    ((0.0, 0.0, 0.03, None), "c/a beyond 0.02"),
    ((0.0, 0.0, 0.0, "flat"), "another class"),
])
def test_no_early_stop_when_something_changed_inside_the_window(change, why):
    values = [(1.5, 0.8, 0.6, "spherical")] * 10
    dm, dba, dca, cls = change
    values[5] = (1.5 + dm * 1.5, 0.8 + dba, 0.6 + dca, cls or "spherical")
    t = CHECKS[7]              # window = checks 4..7
    assert early_stop.settled_reason(_outcomes(values), t, ES, T_ACC, CHECKS, 100.0) is None, why
    # the same change before the window no longer matters
    values = [(1.5, 0.8, 0.6, "spherical")] * 10
    values[2] = (1.5 + dm * 1.5, 0.8 + dba, 0.6 + dca, cls or "spherical")
    assert early_stop.settled_reason(_outcomes(values), t, ES, T_ACC, CHECKS, 100.0) is not None


def test_no_early_stop_before_the_minimum_time_after_contact_or_with_missing_checks():
    values = [(1.5, 0.8, 0.6, "spherical")] * 10
    # 4 t_acc after contact < 5
    assert early_stop.settled_reason(_outcomes(values), CHECKS[3], ES, T_ACC, CHECKS, 100.0) is None
    missing = _outcomes(values)
    del missing[6]
    assert early_stop.settled_reason(missing, CHECKS[7], ES, T_ACC, CHECKS, 100.0) is None


@pytest.mark.parametrize("table, key, value, message", [
    ("early_stop", "window_t_acc", 0.5, "early_stop.window_t_acc = 0.5 must be at least"),
    ("early_stop", "mass_tolerance", 0.0, "early_stop.mass_tolerance = 0.0 must be > 0"),
    ("early_stop", "enabled", "yes", "early_stop.enabled = 'yes' must be true or false"),
    ("late_phase", "stiffness_factor", 2.0, "late_phase.stiffness_factor = 2.0 must be <= 1.0"),
    ("late_phase", "mach_limit", -1.0, "late_phase.mach_limit = -1.0 must be > 0"),
    ("late_phase", "damaged_threshold", 1.0, "late_phase.damaged_threshold = 1.0 must be < 1.0"),
])
def test_bad_scheme_settings_are_errors_naming_the_field(table, key, value, message):
    with pytest.raises(cfg.ConfigError, match=message.replace("(", r"\(").replace(")", r"\)")):
        cfg.from_dict({table: {key: value}})


def test_schemes_enter_the_run_id_only_when_enabled():
    base = cfg.from_dict({})
    assert cfg.run_id(base) == cfg.run_id(cfg.from_dict({"early_stop": {"window_t_acc": 7.0}}))
    on = cfg.from_dict({"early_stop": {"enabled": True}})
    lp = cfg.from_dict({"late_phase": {"enabled": True}})
    assert len({cfg.run_id(base), cfg.run_id(on), cfg.run_id(lp)}) == 3


def test_softened_material_lengthens_the_step_by_one_over_sqrt_factor():
    b = basalt()
    soft = softened(b, 0.01)
    assert soft.bulk_a == pytest.approx(0.01 * b.bulk_a) and soft.rho0 == b.rho0
    assert soft.cohesion == b.cohesion and soft.friction_angle == b.friction_angle
    steps = {}
    for material in (b, soft):
        state = lattice.sphere(500, 50e3, material, jitter=0.2, seed=3)
        steps[material.name] = sph.advance(state, 1)["dt"]
    assert steps[soft.name] / steps[b.name] == pytest.approx(10.0, rel=1e-6)
    with pytest.raises(ValueError, match="stiffness_factor = 0"):
        softened(b, 0.0)


def test_a_run_that_settles_stops_early_and_says_why(cache_env, tmp_path, monkeypatch):
    calls = []

    def settled_at_second_check(outcomes, t, *args, **kwargs):
        calls.append(t)
        return "early stop at t = test" if len(calls) == 2 else None

    monkeypatch.setattr(simulation, "settled_reason", settled_at_second_check)
    config = tiny(**{"output.t_end": 3000.0, "early_stop.enabled": True,
                     "early_stop.check_every_t_acc": 0.05, "early_stop.window_t_acc": 0.05})
    result = simulation.run(config, tmp_path, progress=False)
    record = json.loads((result.run_dir / "run.json").read_text())
    assert result.status == "done" and record["stop_reason"] == "early stop at t = test"
    assert record["t"] == pytest.approx(calls[1]) and record["t"] < 3000.0
    # the checks are outcome times, and the last snapshot is the stopped state
    times = [o["t"] for o in result.outcomes]
    assert calls[0] in times and calls[1] in times
    last = sorted((result.run_dir / "snapshots").glob("snap_*.hdf5"))[-1]
    assert snapshots.read_snapshot_arrays(last)["Time"] == pytest.approx(record["t"])


def test_late_phase_switches_once_and_is_recorded(cache_env, tmp_path):
    config = tiny(**{"output.t_end": 1200.0, "late_phase.enabled": True,
                     "late_phase.check_every_t_acc": 0.05, "late_phase.min_time_t_acc": 0.1,
                     "late_phase.damage_growth_tolerance": 1.0, "late_phase.mach_limit": 1e6})
    result = simulation.run(config, tmp_path, progress=False)
    record = json.loads((result.run_dir / "run.json").read_text())
    info = record["late_phase"]
    assert record["scheme"].startswith("late phase: stiffness x0.25")
    final = snapshots.read_checkpoint(result.run_dir / "checkpoint.hdf5")
    t_contact, t_acc = final.info["impact"]["time_to_contact_s"], final.info["impact"]["t_acc_s"]
    assert info["t_switch"] >= t_contact + 0.1 * t_acc * (1 - 1e-9)
    assert final.info["late_phase"]["t_switch"] == info["t_switch"]
    assert final.materials[0].name == "basalt x0.25 stiffness" and not final.numerics.fracture
    log = np.genfromtxt(result.run_dir / "conserved.csv", delimiter=",", names=True, skip_header=1)
    before = log["dt"][log["t"] <= info["t_switch"]][-5:]
    after = log["dt"][log["t"] > info["t_switch"] + 50.0]
    # 2x longer steps (the log's dt is a chunk's last step, which may be cut to an event time)
    assert np.median(after) > 1.6 * np.median(before)


def test_late_phase_waits_while_a_big_second_remnant_is_bound():
    pair = lattice.two_spheres_in_contact(600, radius=50e3, jitter=0.1, seed=2)
    pair.x[pair.body == 1] += [60e3, 0.0, 0.0]        # apart: two remnants
    m_target = float(pair.m[pair.body == 0].sum())
    ratio = late_phase.bound_second_remnant(pair, m_target, 0.05)
    assert ratio == pytest.approx(float(pair.m[pair.body == 1].sum()) / m_target)
    # receding faster than the mutual escape speed (~61 m/s at contact): unbound
    pair.v[pair.body == 1] = [200.0, 0.0, 0.0]
    assert late_phase.bound_second_remnant(pair, m_target, 0.05) is None
    # a bound second remnant lighter than the limit does not hold the switch back
    pair.v[:] = 0.0
    assert late_phase.bound_second_remnant(pair, m_target, 1.5) is None
    single = lattice.sphere(300, 50e3, jitter=0.1, seed=1)
    assert late_phase.bound_second_remnant(single, float(single.m.sum()), 0.05) is None


def test_softening_keeps_the_pressure_of_compressed_rock():
    from pyexp.eos import tillotson
    stiff = basalt()
    soft = softened(stiff, 0.01)
    rho = stiff.rho0 * np.array([1.0001, 1.001, 1.01, 0.999, 1.0])
    u = np.array([0.0, 1e3, 1e4, 0.0, 0.0])
    new = late_phase.pressure_preserving_density(rho, u, stiff, soft)
    p_stiff = tillotson(rho, u, stiff)[0]
    p_soft = tillotson(new, u, soft)[0]
    squeezed = p_stiff > 0
    assert squeezed[:3].all()
    np.testing.assert_allclose(p_soft[squeezed], p_stiff[squeezed], rtol=1e-9)
    assert np.all(new[squeezed] > rho[squeezed])               # ~100x the compression strain
    np.testing.assert_array_equal(new[~squeezed], rho[~squeezed])


def test_verify_only_runs_the_named_problem_and_refuses_unknown_names(tmp_path, capsys):
    from pyexp import cli, verification

    assert cli.main(["verify", "--only", "no_such_problem", "--workspace", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "'no_such_problem'" in err and "late_phase" in err
    assert not (tmp_path / "verify").exists()             # refused before any compute
    quick = "momentum"
    assert not verification.PROBLEMS[quick].slow             # a quick (not slow) problem
    assert cli.main(["verify", "--only", quick, "--workspace", str(tmp_path)]) == 0
    report = json.loads((tmp_path / "verify" / "verification.json").read_text())
    assert list(report) == [quick]


def test_softening_refuses_a_pressure_it_cannot_reach():
    from dataclasses import replace as dc_replace
    stiff = basalt()
    # a "soft" material whose pressure cannot rise with density: the bracket never closes
    flat = dc_replace(softened(stiff, 0.01), bulk_a=1e-300, bulk_b=0.0)
    with pytest.raises(RuntimeError, match="not reached"):
        late_phase.pressure_preserving_density(np.array([1.01 * stiff.rho0]), np.array([0.0]),
                                               stiff, flat)


def test_run_checksums_see_a_one_bit_change_and_ignore_provenance(finished, tmp_path):
    import importlib.util
    import shutil

    spec = importlib.util.spec_from_file_location(
        "run_checksums", Path(__file__).resolve().parents[1] / "analysis" / "run_checksums.py")
    checks = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(checks)
    _, result = finished
    copy = tmp_path / result.run_dir.name
    shutil.copytree(result.run_dir, copy)
    before = checks.checksums(result.run_dir)
    assert checks.checksums(copy) == before and any(ln.startswith("checkpoint") for ln in before)
    last = sorted((copy / "snapshots").glob("snap_*.hdf5"))[-1]
    with h5py.File(last, "r+") as f:
        f["Code"].attrs["git_revision"] = "another build"          # provenance: not a number
    assert checks.checksums(copy) == before
    with h5py.File(last, "r+") as f:
        x = f["PartType0/Velocities"]
        x[0, 0] = np.nextafter(x[0, 0], np.inf)                       # one ulp of one value
    changed = [a for a, b in zip(before, checks.checksums(copy)) if a != b]
    assert [ln.split()[0] for ln in changed] == [last.name]


def test_an_error_before_the_record_is_written_leaves_no_record(cache_env, tmp_path, monkeypatch):
    # e.g. a full disk while writing config.toml: the error itself reaches the caller, and no
    # half record (without a run id) is left for the catalogue or a rebuild to trip over
    from pyexp import rundir

    def disk_full(self, *args):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(rundir.RunDirectory, "write_config", disk_full)
    conf = tiny(**{"output.t_end": 302.0})
    with pytest.raises(OSError, match="No space left"):
        simulation.run(conf, tmp_path, progress=False)
    assert not (simulation.run_directory(conf, tmp_path) / "run.json").exists()


def test_a_kernel_error_during_the_run_is_a_failed_run_saying_where(cache_env, tmp_path, monkeypatch):
    real_advance = sph.advance
    calls = []

    def failing_advance(state, *args, **kwargs):
        if state.n == 300:                         # the collision, not a body settling alone
            calls.append(state.t)
        if len(calls) == 2:
            raise sph.KernelError(1, "advance", "test")
        return real_advance(state, *args, **kwargs)

    monkeypatch.setattr(sph, "advance", failing_advance)
    result = simulation.run(tiny(**{"output.t_end": 303.0}), tmp_path, progress=False)
    record = json.loads((result.run_dir / "run.json").read_text())
    assert result.status == "failed" and "advance:" in result.error
    assert record["status"] == "failed" and record["run_id"] == result.run_id
    assert record["steps"] > 0 and record["t"] == pytest.approx(calls[1])
    row = Catalogue(tmp_path / "catalog.sqlite").run(result.run_id)
    assert row["status"] == "failed" and "advance:" in row["error"]


def test_a_changed_output_schedule_is_refused_for_a_started_or_a_done_run(cache_env, tmp_path, capsys):
    # before: a resume with another --snapshots never wrote the t_end snapshot, and a done run
    # silently ignored a new snapshot request
    conf = tiny(**{"output.t_end": 304.0})
    other = tiny(**{"output.t_end": 304.0, "output.snapshots": 5})
    assert cfg.run_id(conf) == cfg.run_id(other)          # the schedule is not in the run id
    started = simulation.run(conf, tmp_path, progress=False, max_wall_seconds=0.0)
    assert started.status == "interrupted"
    with pytest.raises(simulation.ScheduleChanged, match="3 snapshots at 0, 152, 304 s"):
        simulation.run(other, tmp_path, progress=False)
    record = json.loads((started.run_dir / "run.json").read_text())
    assert record["status"] == "interrupted" and record["output_schedule"]["chunk_steps"] == 20
    done = simulation.run(conf, tmp_path, progress=False)
    assert done.status == "done"
    assert len(list((done.run_dir / "snapshots").glob("snap_*.hdf5"))) == 3
    with pytest.raises(simulation.ScheduleChanged, match="asked now for 5 snapshots"):
        simulation.run(other, tmp_path, progress=False)
    args = ["run", "--quiet", "--workspace", str(tmp_path), "--n", "300", "--v-imp", "200",
            "--theta", "15", "--seed", "1", "--t-end", "304", "--snapshots", "5",
            "--set", "output.chunk_steps=20", "--set", "output.outcome_times=[150.0]"]
    assert cli.main(args) == 2
    assert "pyexp: error: run " in capsys.readouterr().err
    from pyexp import sweep

    report = sweep.sweep([other], tmp_path, progress=False)
    assert report.computed == 0 and "output schedule" in report.failed[0][1]
    assert simulation.run(conf, tmp_path, progress=False).recomputed is False


def test_analyse_adds_the_snapshot_outcomes_and_keeps_the_runs_own(cache_env, tmp_path):
    conf = tiny(**{"output.t_end": 300.0, "output.snapshots": 4, "output.outcome_times": [150.0]})
    result = simulation.run(conf, tmp_path, progress=False)
    own = {o["t"]: o for o in result.outcomes}
    assert sorted(own) == [150.0, 300.0]
    merged = simulation.analyse(result.run_id, tmp_path)
    assert [o["t"] for o in merged] == pytest.approx([0.0, 100.0, 150.0, 200.0, 300.0])
    for o in merged:
        if o["t"] in own:
            assert o == own[o["t"]]                        # measured on the exact state: kept
    assert json.loads((result.run_dir / "outcomes.json").read_text()) == merged
    assert simulation.analyse(result.run_id, tmp_path) == merged          # idempotent


@pytest.mark.parametrize("setting", ["numerics.fracture=0", "impact.n_total=400.0",
                                     "settling.enabled='no'", "impact.n_total=1000000000"])
def test_refused_input_touches_neither_workspace_nor_catalogue(tmp_path, setting, capsys):
    ws = tmp_path / "ws"
    assert cli.main(["run", "--quiet", "--workspace", str(ws), "--set", setting]) == 2
    assert "pyexp: error:" in capsys.readouterr().err and not ws.exists()


def test_an_outcome_before_contact_is_recorded_as_such_not_as_a_shape(finished):
    # TINY ends at 300 s, before the bodies touch: the largest "remnant" is one intact body
    ws, result = finished
    state = snapshots.read_checkpoint(result.run_dir / "checkpoint.hdf5")
    t_contact = state.info["impact"]["time_to_contact_s"]
    assert result.outcomes and all(o["t"] < t_contact for o in result.outcomes)
    assert {o["shape_class"] for o in result.outcomes} == {simulation.BEFORE_CONTACT}
    rows = Catalogue(ws / "catalog.sqlite", readonly=True).outcomes(result.run_id)
    assert {r["shape_class"] for r in rows} == {simulation.BEFORE_CONTACT}


def _truncate(path):
    path.write_bytes(path.read_bytes()[: path.stat().st_size // 3])


@pytest.mark.parametrize("damaged", ["checkpoint.hdf5", "outcomes.json", "run.json"])
def test_a_damaged_file_is_set_aside_and_the_run_computed_again(cache_env, tmp_path, finished,
                                                               damaged, capsys):
    # before: a truncated checkpoint blocked every rerun with a traceback (the file not named),
    # a truncated outcomes.json or run.json stopped sweeps and rebuilds
    _, reference = finished
    first = simulation.run(tiny(), tmp_path, progress=False, max_wall_seconds=0.0)
    assert first.status == "interrupted" and (first.run_dir / "checkpoint.hdf5").exists()
    _truncate(first.run_dir / damaged)
    again = simulation.run(tiny(), tmp_path, progress=False)
    assert again.status == "done"
    err = capsys.readouterr().err
    assert str(first.run_dir / damaged) in err and "computed again from the initial" in err
    assert list(first.run_dir.glob(f"{damaged}.damaged-*"))            # kept, not deleted
    _same_final_state(first.run_dir, reference)
    record = json.loads((first.run_dir / "run.json").read_text())
    assert damaged in record["restarts"][0]["reason"]


def test_a_done_run_whose_outcomes_are_damaged_is_computed_again(cache_env, tmp_path, finished,
                                                                  capsys):
    # before: outcomes.json was set aside, then the run was called done with no outcomes, and
    # every later call said "already done" to a run without outcomes
    _, reference = finished
    first = simulation.run(tiny(), tmp_path, progress=False)
    assert first.status == "done"
    _truncate(first.run_dir / "outcomes.json")
    again = simulation.run(tiny(), tmp_path, progress=False)
    assert again.status == "done" and again.recomputed
    assert "computed again from the initial" in capsys.readouterr().err
    assert again.outcomes == reference.outcomes
    _same_final_state(first.run_dir, reference)
    rows = Catalogue(tmp_path / "catalog.sqlite", readonly=True).outcomes(first.run_id)
    assert len(rows) == len(reference.outcomes)


def test_a_file_size_limit_ends_the_run_cleanly_and_it_resumes(cache_env, tmp_path, finished):
    # before: HDF5 hit the limit mid-write and the process died of a segmentation fault (139)
    import resource

    _, reference = finished
    ws = tmp_path / "ws"
    limit = 120_000          # bytes: less than a snapshot of 300 particles (~145 kB)

    def limited():
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))

    args = _run_command(ws, "--checkpoint-interval", "0.001")
    env = dict(os.environ)
    done = subprocess.run(args, cwd=tmp_path, capture_output=True, text=True, timeout=300,
                          preexec_fn=limited, env=env)
    assert done.returncode == 3, done.stderr[-2000:]
    assert "File too large" in done.stderr and "run the same command again" in done.stderr
    assert "Traceback" not in done.stderr
    record = json.loads((ws / reference.run_id / "run.json").read_text())
    assert record["status"] == "interrupted" and "writing " in record["error"]
    assert not list((ws / reference.run_id).rglob("*.tmp.hdf5"))   # no half file holds space
    again = subprocess.run(args, cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert again.returncode == 0, again.stderr[-2000:]
    _same_final_state(ws / reference.run_id, reference)


def test_demo_after_a_run_of_its_configuration_reuses_it_or_refuses_cleanly(cache_env, tmp_path, capsys):
    ws = str(tmp_path / "ws")
    small = ["--n", "300", "--t-end", "300", "--quiet", "--workspace", ws]
    # `pyexp run` with another output schedule: the demo is refused with exit 2, no traceback
    assert cli.main(["run", *small, "--snapshots", "3"]) == 0
    assert cli.main(["demo", *small]) == 2
    assert "output schedule" in capsys.readouterr().err
    # the run's own default schedule is the demo's: the demo finds the result
    ws2 = str(tmp_path / "ws2")
    assert cli.main(["run", "--n", "300", "--t-end", "300", "--quiet", "--workspace", ws2]) == 0
    assert cli.main(["demo", "--n", "300", "--t-end", "300", "--quiet", "--workspace", ws2]) == 0
    assert "already done, not recomputed" in capsys.readouterr().out


@pytest.mark.parametrize("setting, message", [
    ("impact.seed=99999999999999999999", "impact.seed = 99999999999999999999 must be <="),
    ("output.outcome_times=[true]", "output.outcome_times = [True] must be a list of numbers"),
])
def test_more_bad_values_are_refused_before_anything(tmp_path, setting, message, capsys):
    ws = tmp_path / "ws"
    assert cli.main(["run", "--quiet", "--workspace", str(ws), "--set", setting]) == 2
    assert message in capsys.readouterr().err and not ws.exists()


def test_a_run_made_before_schedules_were_recorded_keeps_its_own(cache_env, tmp_path):
    conf = tiny(**{"output.t_end": 305.0})
    first = simulation.run(conf, tmp_path, progress=False, max_wall_seconds=0.0)
    record = json.loads((first.run_dir / "run.json").read_text())
    del record["output_schedule"]                       # as an older pyexp wrote it
    (first.run_dir / "run.json").write_text(json.dumps(record))
    with pytest.raises(simulation.ScheduleChanged):
        simulation.run(tiny(**{"output.t_end": 305.0, "output.snapshots": 7}), tmp_path,
                       progress=False)
    assert simulation.run(conf, tmp_path, progress=False).status == "done"


def test_a_torn_conserved_log_and_a_torn_snapshot_do_not_stop_anything(cache_env, tmp_path, finished, capsys):
    _, reference = finished
    first = simulation.run(tiny(), tmp_path, progress=False, max_wall_seconds=0.0)
    with (first.run_dir / "conserved.csv").open("a") as f:
        f.write("3.14159,12,0.1,nan-and-then-the-disk-was-full\n\x00\x00garbage\n")
    assert simulation.run(tiny(), tmp_path, progress=False).status == "done"
    _same_final_state(first.run_dir, reference)
    rows = (first.run_dir / "conserved.csv").read_text().splitlines()[2:]
    assert all(len(r.split(",")) == 15 for r in rows)
    snap = sorted((first.run_dir / "snapshots").glob("snap_*.hdf5"))[1]
    snap.write_bytes(snap.read_bytes()[:1000])
    merged = simulation.analyse(first.run_id, tmp_path)
    assert f"snapshot {snap} cannot be read" in capsys.readouterr().err
    assert [o["t"] for o in merged] == pytest.approx([0.0, 150.0, 300.0])   # 150: the run's own


def test_a_sweep_whose_runs_together_exceed_the_memory_is_refused(tmp_path, monkeypatch):
    from pyexp import sweep

    monkeypatch.setattr(simulation, "available_memory_bytes", lambda: 10 * 2**30)
    big = cfg.from_dict({"impact": {"n_total": 2_000_000}})
    simulation.validate(big)                              # one of them fits: 6 GiB
    with pytest.raises(cfg.ConfigError, match="2 runs of up to 2000000 particles at once"):
        sweep.sweep([big, cfg.from_dict({"impact": {"n_total": 2_000_000, "seed": 1}})],
                    tmp_path / "ws", workers=2, progress=False)
    assert not (tmp_path / "ws").exists()
