"""Command-line input a user can get slightly wrong: each slip is refused before any compute,
naming the flag and the value, and what a command prints is what it did."""

import json
import shutil

import pytest

from pyexp import cli, rundir
from pyexp.catalogue import Catalogue


@pytest.mark.parametrize("flag, value, says", [
    ("--v-imp", "", "--v-imp '' must be a comma-separated list of numbers"),
    ("--v-imp", "100,,200", "--v-imp '100,,200' must be a comma-separated list of numbers"),
    ("--theta", "15,", "--theta '15,' must be a comma-separated list of numbers"),
    ("--seeds", "1.5", "--seeds '1.5' must be a comma-separated list of integers"),
    ("--n", "2000,4e3", "--n '2000,4e3' must be a comma-separated list of integers"),
])
def test_a_sweep_list_with_a_slip_is_refused_naming_it(tmp_path, capsys, flag, value, says):
    # before: '' ran the default 200 m/s, '100,,200' ran 100 and 200, and 1.5 "numbers"
    ws = tmp_path / "ws"
    assert cli.main(["sweep", flag, value, "--workspace", str(ws), "--quiet"]) == 2
    assert says in capsys.readouterr().err
    assert not ws.exists() or not [p for p in ws.iterdir() if p.is_dir()]


SYNTHETIC = ["--synthetic", "e=0.1,i=0.1", "--n-orbits", "20"]


@pytest.mark.parametrize("extra, says", [
    (SYNTHETIC + ["--seed", "-1"], "--seed -1 must be >= 0"),
    (SYNTHETIC + ["--min-diameter", "100"], "--min-diameter selects bodies of an orbit file (--orbits)"),
    (["--orbits", "x.csv", "--min-diameter", "nan"], "--min-diameter nan km must be a finite"),
])
def test_velocities_flags_are_named(tmp_path, capsys, extra, says):
    assert cli.main(["velocities", "--quiet", "--out", str(tmp_path / "v")] + extra) == 2
    assert says in capsys.readouterr().err
    assert not (tmp_path / "v").exists()


def test_max_pairs_takes_the_form_its_help_writes(tmp_path, capsys):
    assert "(default 1e6)" in " ".join(cli.build_parser()._subparsers._group_actions[0]
                                       .choices["velocities"].format_help().split())
    assert cli._whole_number("1e6") == 1_000_000 and cli._whole_number("250") == 250
    assert cli.main(["velocities", "--synthetic", "e=0.1,i=0.1", "--n-orbits", "20", "--quiet",
                     "--max-pairs", "1e2", "--out", str(tmp_path / "v")]) == 0
    with pytest.raises(SystemExit):
        cli.main(["velocities", "--synthetic", "e=0.1,i=0.1", "--max-pairs", "2.5"])
    assert "invalid whole number: '2.5'" in capsys.readouterr().err


def test_an_empty_workspace_variable_is_unset_not_the_working_folder(monkeypatch, tmp_path):
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("PYEXP_WORKSPACE", "")
    assert rundir.workspace_path() == rundir.workspace_path(None) and \
        str(rundir.workspace_path()) == "runs"
    monkeypatch.setenv("PYEXP_WORKSPACE", str(tmp_path / "w"))
    assert rundir.workspace_path() == tmp_path / "w"


def test_rebuild_of_a_moved_workspace_points_at_where_the_runs_are_now(tmp_path, capsys):
    old = tmp_path / "old"
    run_dir = old / "0123456789abcdef"
    run_dir.mkdir(parents=True)
    (run_dir / "run.json").write_text(json.dumps({"run_id": run_dir.name, "status": "done",
                                                  "run_dir": str(run_dir)}))
    new = tmp_path / "new"
    shutil.move(old, new)
    assert cli.main(["catalog", "rebuild", "--workspace", str(new)]) == 0
    cat = Catalogue(new / "catalog.sqlite", readonly=True)
    try:
        assert cat.run(run_dir.name)["run_dir"] == str((new / run_dir.name).resolve())
    finally:
        cat.close()


def test_analyse_names_a_damaged_outcomes_file(tmp_path, capsys):
    run_dir = tmp_path / "0123456789abcdef"
    run_dir.mkdir()
    (run_dir / "config.json").write_text("{}")
    (run_dir / "run.json").write_text(json.dumps({"run_id": run_dir.name, "status": "done"}))
    (run_dir / "outcomes.json").write_text("{bad")
    assert cli.main(["analyse", run_dir.name, "--workspace", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert f"{run_dir / 'outcomes.json'} cannot be read" in err


def test_version_says_what_runs_record(capsys):
    from pyexp import provenance

    with pytest.raises(SystemExit) as exit_:
        cli.main(["--version"])
    assert exit_.value.code == 0
    out = capsys.readouterr().out
    assert out.startswith(f"pyexp {provenance.code_revision()} (sources "
                          f"{provenance.code_info()['source_sha256']}")


def test_the_atlas_table_cuts_no_class_name(capsys):
    from pyexp import atlas

    point = atlas.PointStatus(375.0, 15.0)
    point.classes = {2000: "super-catastrophic", 4000: "before contact"}
    cli._print_atlas([point], (2000, 4000))
    out = capsys.readouterr().out
    assert "super-catastrophic" in out and "before contact" in out


def test_catalog_list_and_rebuild_take_no_argument(tmp_path, capsys):
    for action in ("list", "rebuild"):
        assert cli.main(["catalog", action, "v_imp > 100", "--workspace", str(tmp_path)]) == 2
        assert f"catalog {action} takes no argument (given 'v_imp > 100')" in capsys.readouterr().err
    assert not (tmp_path / "catalog.sqlite").exists()


def test_a_broken_pipe_that_is_not_stdout_is_not_hidden(monkeypatch):
    # only a closed stdout (`| head`) is the quiet exit 141; another pipe's error is raised
    def broken(args):
        raise BrokenPipeError(32, "Broken pipe (a worker's)")

    monkeypatch.setattr(cli, "cmd_catalog", broken)
    with pytest.raises(BrokenPipeError, match="a worker's"):
        cli.main(["catalog", "list"])
