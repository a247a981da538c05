"""Output paths: a command whose output cannot be written there says so before any compute
(exit 2, naming the flag and the path), and an output that fails when it is written is a
message and exit 1, not a traceback."""

import os
from pathlib import Path

import pytest

from pyexp import atlas, cli, config as cfg, observed, qstar


def _no_compute(*args, **kwargs):
    raise AssertionError("computed before the output path was checked")


@pytest.fixture
def guarded(monkeypatch):
    """Every compute the commands below would start fails the test."""
    monkeypatch.setattr(cli, "_speeds_of", _no_compute)
    monkeypatch.setattr(qstar, "qstar", _no_compute)
    monkeypatch.setattr(atlas, "run", _no_compute)
    monkeypatch.setattr(observed, "build_table", _no_compute)


def _cases(tmp_path):
    a_file = tmp_path / "afile"
    a_file.write_text("not a folder")
    shapes = tmp_path / "shapes"
    shapes.mkdir()
    (shapes / "manifest.csv").write_text("name\n")
    ws = str(tmp_path / "ws")
    below = f"{a_file}/out"
    return [
        (["velocities", "--synthetic", "e=0.1,i=0.1", "--out", below],
         f"--out {below}: {a_file} is a file, so nothing can be written below it"),
        (["odds", "--synthetic", "e=0.1,i=0.1", "--out", str(a_file)],
         f"--out {a_file}: is a file, not a folder"),
        (["qstar", "--v-imp", "3000", "--theta", "45", "--n-target", "3000", "--out",
          f"{below}.json", "--workspace", ws], f"--out {below}.json: {a_file} is a file"),
        (["plot", "map", "--workspace", ws, "--out", str(tmp_path)],
         f"--out {tmp_path}: is a folder, not a file"),
        (["plot", "sequence", "--run", "abc", "--workspace", ws, "--out", f"{below}.png"],
         f"--out {below}.png: {a_file} is a file"),
        (["atlas", "run", "--workspace", ws, "--csv", f"{below}.csv"],
         f"--csv {below}.csv: {a_file} is a file"),
        (["atlas", "status", "--workspace", ws, "--figures", str(a_file)],
         f"--figures {a_file}: is a file, not a folder"),
        (["observed", "build", "--from", str(shapes), "--out", f"{below}.csv"],
         f"--out {below}.csv: {a_file} is a file"),
    ]


@pytest.mark.parametrize("index", range(8))
def test_an_output_that_cannot_be_written_is_refused_before_any_compute(tmp_path, guarded, capsys,
                                                                        index):
    argv, message = _cases(tmp_path)[index]
    assert cli.main(argv) == 2
    err = capsys.readouterr().err
    assert f"pyexp: error: {message}" in err, err
    assert "Traceback" not in err
    assert not (tmp_path / "ws").exists()          # not even an empty workspace


def test_an_output_that_fails_when_written_is_a_message_and_exit_1(tmp_path, monkeypatch, capsys):
    shapes = tmp_path / "shapes"
    shapes.mkdir()
    (shapes / "manifest.csv").write_text("name\n")
    out = tmp_path / "table.csv"

    def disk_full(folder, path):
        raise OSError(28, "No space left on device", str(path))

    monkeypatch.setattr(observed, "build_table", disk_full)
    assert cli.main(["observed", "build", "--from", str(shapes), "--out", str(out)]) == 1
    assert f"pyexp observed: {out}: No space left on device" in capsys.readouterr().err


@pytest.mark.parametrize("command, figure, kept", [
    ("velocities", "speed_figure", "speeds-*.csv"),
    ("odds", "odds_figure", "odds.csv"),
])
def test_a_figure_that_fails_after_the_compute_is_a_message_and_exit_1(tmp_path, monkeypatch,
                                                                      capsys, command, figure,
                                                                      kept):
    from pyexp import plots

    def disk_full(data, path, *args, **kwargs):
        raise OSError(28, "No space left on device", str(path))

    monkeypatch.setattr(plots, figure, disk_full)
    out = tmp_path / "v"
    assert cli.main([command, "--synthetic", "e=0.1,i=0.1", "--n-orbits", "20", "--quiet",
                     "--out", str(out)]) == 1
    err = capsys.readouterr().err
    assert f"pyexp {command}: " in err and ".png: No space left on device" in err
    assert "Traceback" not in err
    assert list(out.glob(kept))                      # what was written before it is kept


def test_a_writable_output_passes_the_check(tmp_path):
    cli._check_output("--out", tmp_path / "new" / "deeper" / "x.csv")     # folders made later
    cli._check_output("--out", tmp_path / "figs", folder=True)
    cli._check_output("--out", None)


def test_an_output_in_a_folder_this_process_may_not_write_is_named(tmp_path, monkeypatch, capsys):
    # as root every folder is writable, so the refusal is what os.access says of the folder
    locked = tmp_path / "locked"
    locked.mkdir()
    real = os.access
    monkeypatch.setattr(os, "access", lambda p, mode: Path(p) != locked and real(p, mode))
    with pytest.raises(cfg.ConfigError, match=f"the folder {locked} is not writable"):
        cli._check_output("--out", locked / "new" / "x.csv")
    cli._check_output("--out", tmp_path / "x.csv")                       # its parent may be
    assert cli.main(["velocities", "--synthetic", "e=0.1,i=0.1", "--n-orbits", "20", "--quiet",
                     "--out", str(locked / "v")]) == 2
    assert f"the folder {locked} is not writable" in capsys.readouterr().err
    assert not (locked / "v").exists()


def test_qstar_whose_table_fails_during_the_search_is_a_message_and_exit_1(tmp_path, monkeypatch,
                                                                           capsys):
    def search(*args, on_run=None, **kwargs):
        on_run({"runs": []})                         # the JSON after the first run

    def disk_full(result, path):
        raise OSError(28, "No space left on device", str(path))

    monkeypatch.setattr(qstar, "qstar", search)
    monkeypatch.setattr(qstar, "write_result", disk_full)
    out = tmp_path / "q.json"
    assert cli.main(["qstar", "--v-imp", "3000", "--theta", "45", "--n-target", "3000",
                     "--out", str(out), "--workspace", str(tmp_path / "ws"), "--quiet"]) == 1
    err = capsys.readouterr().err
    assert f"pyexp qstar: {out}: No space left on device" in err and "Traceback" not in err


@pytest.mark.parametrize("command", [["sweep"], ["atlas", "run"]])
def test_the_deadline_help_gives_the_factor_the_code_uses(command, capsys):
    # the command line imports no module of the package before a command runs
    # (tests/test_layers.py), so its help states the factor in words: it must be the code's
    from pyexp import sweep

    with pytest.raises(SystemExit):
        cli.main(command + ["--help"])
    help_text = " ".join(capsys.readouterr().out.split())
    assert f"at {sweep.DEADLINE_COST_FACTOR:g} times its cost" in help_text
