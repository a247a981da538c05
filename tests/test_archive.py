"""Run records (pyexp.archive): finished runs outlive their workspace. A record saved from one
workspace and restored into a new one gives the same catalogue rows and outcomes, and a sweep
there computes nothing again; a record that is damaged, of another run or not done is refused."""

import gzip
import json
import shutil
from pathlib import Path

import pytest

from pyexp import archive, cli, config as cfg, sweep
from pyexp.catalogue import Catalogue

BASE = cfg.from_dict({"impact": {"n_total": 300, "seed": 1},
                      "output": {"t_end": 300.0, "snapshots": 2, "chunk_steps": 20}})


@pytest.fixture(scope="module")
def finished(tmp_path_factory):
    """A workspace with two done runs (computed once for the module) and an unfinished one."""
    import os

    root = tmp_path_factory.mktemp("archive")
    old = {k: os.environ.get(k) for k in ("PYEXP_CACHE", "OMP_NUM_THREADS")}
    os.environ.update(PYEXP_CACHE=str(root / "cache"), OMP_NUM_THREADS="1")
    try:
        configs = sweep.grid(BASE, v_imp=[100.0, 200.0])
        report = sweep.sweep(configs, root / "ws", workers=1, progress=False)
    finally:
        for k, v in old.items():
            os.environ.pop(k, None) if v is None else os.environ.__setitem__(k, v)
    assert report.failed == [] and report.computed == 2
    unfinished = root / "ws" / "0123456789abcdef"
    unfinished.mkdir()
    (unfinished / "run.json").write_text(json.dumps({"run_id": unfinished.name,
                                                     "status": "interrupted"}))
    return root / "ws", configs


def _catalogue(ws):
    cat = Catalogue(ws / "catalog.sqlite", readonly=True)
    try:
        runs = {r["run_id"]: r for r in cat.runs()}
        return runs, {rid: cat.outcomes(rid) for rid in runs}
    finally:
        cat.close()


def test_a_restored_workspace_has_the_same_runs_and_a_sweep_computes_none(finished, tmp_path,
                                                                          monkeypatch):
    ws, configs = finished
    saved = archive.save(ws, tmp_path / "records")
    assert sorted(saved.written) == sorted(cfg.run_id(c) for c in configs)
    assert saved.unfinished == ["0123456789abcdef"]
    new = tmp_path / "new-ws"
    assert cli.main(["catalog", "restore", str(tmp_path / "records"), "--workspace", str(new)]) == 0
    runs, outcomes = _catalogue(ws)
    got_runs, got_outcomes = _catalogue(new)
    assert set(got_runs) == {cfg.run_id(c) for c in configs}
    skip = {"run_dir"}                              # where the run now is: the one change
    for rid, row in got_runs.items():
        assert {k: v for k, v in row.items() if k not in skip} == \
               {k: v for k, v in runs[rid].items() if k not in skip}
        assert got_outcomes[rid] == outcomes[rid] and got_outcomes[rid]
        record = json.loads((new / rid / "run.json").read_text())
        assert record["run_dir"] == str((new / rid).resolve())
        assert record["restored_from"]["run_dir"] == str((ws / rid).resolve())
        assert (new / rid / "conserved.csv").read_text() == (ws / rid / "conserved.csv").read_text()
        assert not (new / rid / "snapshots").exists()
    monkeypatch.setenv("PYEXP_CACHE", str(tmp_path / "cache"))
    again = sweep.sweep(configs, new, workers=1, progress=False)
    assert again.computed == 0 and again.skipped == 2 and again.failed == []


def test_saving_again_rewrites_nothing_and_restoring_again_keeps_what_is_there(finished,
                                                                               tmp_path):
    ws, configs = finished
    archive.save(ws, tmp_path / "records")
    before = {p.name: p.read_bytes() for p in (tmp_path / "records").iterdir()}
    again = archive.save(ws, tmp_path / "records")
    assert again.written == [] and len(again.unchanged) == 2
    assert {p.name: p.read_bytes() for p in (tmp_path / "records").iterdir()} == before
    new = tmp_path / "new-ws"
    assert len(archive.restore(tmp_path / "records", new).restored) == 2
    marker = new / cfg.run_id(configs[0]) / "run.json"
    marker.write_text(marker.read_text().replace('"done"', '"interrupted"'))
    second = archive.restore(tmp_path / "records", new)
    assert second.restored == [] and len(second.present) == 2
    assert '"interrupted"' in marker.read_text()             # the workspace's own run is kept


def _rewritten(path, change):
    record = json.loads(gzip.decompress(path.read_bytes()))
    change(record)
    path.write_bytes(gzip.compress(json.dumps(record).encode()))


@pytest.mark.parametrize("damage, why", [
    (lambda p: p.write_bytes(b"not gzip"), "not a readable run record"),
    (lambda p: p.write_bytes(p.read_bytes()[:40] + bytes(64) + p.read_bytes()[104:]),
     "not a readable run record"),                                 # damaged inside the stream
    (lambda p: _rewritten(p, lambda r: r["files"].update({"outcomes.json": "[{"})),
     "cannot be read"),
    (lambda p: _rewritten(p, lambda r: r.update(format="something else")), "format"),
    (lambda p: _rewritten(p, lambda r: r.update(run_id="ffffffffffffffff")), "not the one its name"),
    (lambda p: _rewritten(p, lambda r: r["files"].update(
        {"run.json": r["files"]["run.json"].replace('"done"', '"running"')})), "not 'done'"),
    (lambda p: _rewritten(p, lambda r: r["files"].pop("config.json")), "no run.json or config.json"),
])
def test_a_bad_record_is_refused_by_name_and_the_others_restored(finished, tmp_path, capsys,
                                                                 damage, why):
    ws, configs = finished
    archive.save(ws, tmp_path / "records")
    bad = tmp_path / "records" / (cfg.run_id(configs[0]) + ".json.gz")
    damage(bad)
    new = tmp_path / "new-ws"
    assert cli.main(["catalog", "restore", str(tmp_path / "records"), "--workspace", str(new)]) == 1
    err = capsys.readouterr().err
    assert str(bad) in err and why in err
    assert sorted(p.name for p in new.iterdir() if (p / "run.json").exists()) == \
           [cfg.run_id(configs[1])]
    runs, _ = _catalogue(new)
    assert list(runs) == [cfg.run_id(configs[1])]


def test_the_command_line_names_a_missing_folder_and_a_file_in_the_way(finished, tmp_path, capsys):
    ws, _ = finished
    assert cli.main(["catalog", "restore", str(tmp_path / "nowhere"),
                     "--workspace", str(tmp_path / "w")]) == 2
    assert "no run-record folder" in capsys.readouterr().err
    (tmp_path / "afile").write_text("")
    assert cli.main(["catalog", "archive", str(tmp_path / "afile"), "--workspace", str(ws)]) == 2
    assert "is a file, not a folder" in capsys.readouterr().err
    assert cli.main(["catalog", "archive", str(tmp_path / "out"),
                     "--workspace", str(tmp_path / "no-ws")]) == 2
    assert "no workspace" in capsys.readouterr().err
    assert cli.main(["catalog", "archive", str(tmp_path / "out"), "--workspace", str(ws)]) == 0
    assert "2 written, 0 unchanged; 1 runs not done have none" in capsys.readouterr().out
    shutil.rmtree(tmp_path / "out")


def test_a_restored_run_saved_again_gives_its_record_byte_for_byte(finished, tmp_path):
    ws, configs = finished
    archive.save(ws, tmp_path / "records")
    first = {p.name: p.read_bytes() for p in (tmp_path / "records").iterdir()}
    new = tmp_path / "new-ws"
    archive.restore(tmp_path / "records", new)
    again = archive.save(new, tmp_path / "records")              # the committed folder
    assert again.written == [] and len(again.unchanged) == 2
    archive.save(new, tmp_path / "elsewhere")                    # and a fresh one
    assert {p.name: p.read_bytes() for p in (tmp_path / "elsewhere").iterdir()} == first
    third = tmp_path / "third-ws"                                 # restored from a restored one
    archive.restore(tmp_path / "elsewhere", third)
    record = json.loads((third / cfg.run_id(configs[0]) / "run.json").read_text())
    assert record["restored_from"]["run_dir"] == str((ws / cfg.run_id(configs[0])).resolve())


def test_a_restored_workspace_rebuilds_to_the_same_catalogue(finished, tmp_path, capsys):
    ws, _ = finished
    archive.save(ws, tmp_path / "records")
    new = tmp_path / "new-ws"
    assert cli.main(["catalog", "restore", str(tmp_path / "records"), "--workspace", str(new)]) == 0
    before = _catalogue(new)
    assert cli.main(["catalog", "rebuild", "--workspace", str(new)]) == 0
    assert "catalogue rebuilt from 2 run directories" in capsys.readouterr().out
    assert _catalogue(new) == before


def test_save_takes_only_run_directories(finished, tmp_path):
    ws, _ = finished
    other = tmp_path / "ws"
    shutil.copytree(ws, other)
    done = next(p for p in other.iterdir() if (p / "outcomes.json").exists())
    shutil.copytree(done, other / "not-a-run-id")                 # say, a copy made by hand
    saved = archive.save(other, tmp_path / "records")
    assert len(saved.written) == 2
    assert sorted(p.name for p in (tmp_path / "records").iterdir()) == \
           sorted(p.name + ".json.gz" for p in ws.iterdir() if (p / "outcomes.json").exists())


def test_a_full_disk_in_restore_is_named_and_leaves_no_half_run(finished, tmp_path, capsys,
                                                                monkeypatch):
    import errno

    ws, _ = finished
    archive.save(ws, tmp_path / "records")

    def full(path, text):
        raise OSError(errno.ENOSPC, "No space left on device", str(path))

    monkeypatch.setattr(archive, "atomic_write_text", full)
    new = tmp_path / "new-ws"
    assert cli.main(["catalog", "restore", str(tmp_path / "records"), "--workspace", str(new)]) == 1
    err = capsys.readouterr().err
    assert "pyexp catalog restore: " in err and "No space left on device" in err
    assert [p.name for p in new.iterdir() if p.is_dir()] == []    # no run, no building folder


def test_a_figure_of_a_restored_run_says_it_has_no_snapshots_and_why(finished, tmp_path, capsys):
    ws, configs = finished
    archive.save(ws, tmp_path / "records")
    new = tmp_path / "new-ws"
    archive.restore(tmp_path / "records", new)
    rid = cfg.run_id(configs[0])
    assert cli.main(["plot", "snapshot", "--workspace", str(new), "--run", rid,
                     "--out", str(tmp_path / "x.png")]) == 2
    err = capsys.readouterr().err
    assert f"run {rid} has no snapshots (restored from its record" in err
    hint = f"`pyexp run {new / rid / 'config.toml'} --workspace NEW`"
    assert hint in err
    # the hint works: that configuration in a new workspace is the same run, computed again
    assert cfg.run_id(cfg.load(new / rid / "config.toml")) == rid
    assert not (tmp_path / "x.png").exists()


def test_a_sweep_given_a_records_folder_saves_each_run_as_it_finishes(tmp_path, monkeypatch):
    monkeypatch.setenv("PYEXP_CACHE", str(tmp_path / "cache"))
    monkeypatch.setenv("OMP_NUM_THREADS", "1")
    seen = []
    real = archive.save_run

    def spy(run_dir, directory, replace=False):
        # the records of the runs finished before this one are already there
        seen.append(sorted(p.name for p in Path(directory).glob("*.json.gz")))
        return real(run_dir, directory, replace)

    monkeypatch.setattr(archive, "save_run", spy)
    configs = sweep.grid(BASE, v_imp=[100.0, 200.0])
    report = sweep.sweep(configs, tmp_path / "ws", workers=1, progress=False,
                         records_dir=tmp_path / "records")
    assert report.computed == 2 and report.failed == []
    assert len(seen) == 2 and len(seen[0]) == 0 and len(seen[1]) == 1
    assert sorted(p.name for p in (tmp_path / "records").iterdir()) == \
        sorted(cfg.run_id(c) + ".json.gz" for c in configs)


def test_a_record_whose_run_was_computed_again_is_kept_unless_replaced(finished, tmp_path,
                                                                       capsys):
    ws, configs = finished
    other = tmp_path / "ws"
    shutil.copytree(ws, other)
    archive.save(other, tmp_path / "records")
    rid = cfg.run_id(configs[0])
    before = (tmp_path / "records" / (rid + ".json.gz")).read_bytes()
    record = json.loads((other / rid / "run.json").read_text())
    record["wall_seconds"] += 1.0                                 # computed again, elsewhere
    (other / rid / "run.json").write_text(json.dumps(record, indent=1))
    assert cli.main(["catalog", "archive", str(tmp_path / "records"), "--workspace", str(other)]) == 0
    assert "kept 1 records whose run in the workspace differs" in capsys.readouterr().out
    assert (tmp_path / "records" / (rid + ".json.gz")).read_bytes() == before
    assert cli.main(["catalog", "archive", str(tmp_path / "records"), "--workspace", str(other),
                     "--replace"]) == 0
    assert "1 written" in capsys.readouterr().out
    assert json.loads(archive.read_record(tmp_path / "records" / (rid + ".json.gz"))["run.json"]) \
        ["wall_seconds"] == record["wall_seconds"]


def test_a_record_that_cannot_be_read_is_written_again(finished, tmp_path):
    ws, configs = finished
    archive.save(ws, tmp_path / "records")
    bad = tmp_path / "records" / (cfg.run_id(configs[0]) + ".json.gz")
    good = bad.read_bytes()
    bad.write_bytes(good[: len(good) // 2])                      # a truncated copy
    again = archive.save(ws, tmp_path / "records")
    assert cfg.run_id(configs[0]) in again.written and again.differs == []
    assert bad.read_bytes() == good


def test_the_demo_of_a_restored_run_says_it_has_no_snapshots(tmp_path, monkeypatch, capsys):
    """`pyexp demo` finds its run in the catalogue; restored from a record, that run has no
    snapshots, so the demo says so instead of drawing from the last snapshot (an IndexError)."""
    monkeypatch.setenv("PYEXP_CACHE", str(tmp_path / "cache"))
    monkeypatch.setenv("OMP_NUM_THREADS", "1")
    demo = ["demo", "--n", "300", "--t-end", "300", "--quiet"]
    assert cli.main(demo + ["--workspace", str(tmp_path / "ws")]) == 0
    first = capsys.readouterr().out
    assert "picture of the largest remnant: " in first
    archive.save(tmp_path / "ws", tmp_path / "records")
    archive.restore(tmp_path / "records", tmp_path / "new-ws")
    assert cli.main(demo + ["--workspace", str(tmp_path / "new-ws")]) == 0
    out = capsys.readouterr().out
    (rid,) = [p.name for p in (tmp_path / "new-ws").iterdir() if (p / "run.json").is_file()]
    assert f"run {rid} has no snapshots here (restored from its record)" in out
    assert "picture of the largest remnant: " not in out
    assert not (tmp_path / "new-ws" / rid / "largest_remnant.png").exists()
