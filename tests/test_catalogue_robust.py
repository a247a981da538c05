"""The catalogue's writer stands up to what happens to it: a damaged file is named with what to
do (and ``Catalogue.rebuild_at`` sets it aside and makes it again), several processes creating
the same new catalogue at once all succeed, and a 'running' row whose process died reads as
interrupted after ``mark_dead_runs``."""

import json
import multiprocessing
import os
import sqlite3

import pytest

from pyexp import cli
from pyexp import catalogue
from pyexp.catalogue import Catalogue
from pyexp.rundir import RunDirectory

from helpers import runs_beside_an_empty_catalogue, small_catalogue


# -- 1. a damaged catalogue ------------------------------------------------------------------------
def _random_bytes(path):
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(os.urandom(8192))


def _truncated(path):
    """A catalogue of 200 runs cut to a third of its length (as a full disk or a killed copy
    leaves it)."""
    cat = Catalogue(path)
    for k in range(200):
        cat.upsert_run({"run_id": f"r{k:03d}", "status": "done", "config_json": "x" * 400})
    cat.close()
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 3])


@pytest.mark.parametrize("damage", [_random_bytes, _truncated])
def test_a_writer_names_a_damaged_catalogue_and_what_to_do(tmp_path, damage):
    path = tmp_path / "ws" / "catalog.sqlite"
    damage(path)
    before = path.read_bytes()
    with pytest.raises(catalogue.CatalogueDamaged) as caught:
        Catalogue(path)
    message = str(caught.value)
    assert str(path) in message and "not a SQLite database" in message
    assert "pyexp catalog rebuild --workspace" in message and "move it aside" in message
    assert isinstance(caught.value, ValueError)
    assert path.read_bytes() == before                  # a failed open leaves the file alone


def test_a_run_on_a_damaged_catalogue_exits_2_naming_it(tmp_path, capsys):
    ws = tmp_path / "ws"
    _random_bytes(ws / "catalog.sqlite")
    status = cli.main(["run", "--workspace", str(ws), "--quiet", "--n", "300"])
    assert status == 2
    err = capsys.readouterr().err
    assert "catalog.sqlite" in err and "catalog rebuild" in err and "Traceback" not in err


def _run_dirs(ws, n):
    """``n`` run directories with a run.json each (no catalogue)."""
    for k in range(n):
        rd = RunDirectory(ws / f"run{k:02d}")
        rd.create()
        rd.write_record({"run_id": rd.run_id, "status": "done", "v_imp": 100.0 + k,
                         "created_at": f"2026-01-01T00:00:{k:02d}"})
        rd.write_outcomes([{"t": 1e4, "m_lr_ratio": 1.5, "shape_class": "elongated"}])


@pytest.mark.parametrize("damage", [_random_bytes, _truncated])
def test_rebuild_at_sets_a_damaged_catalogue_aside_and_makes_it_again(tmp_path, damage):
    ws = tmp_path / "ws"
    _run_dirs(ws, 3)
    path = ws / "catalog.sqlite"
    damage(path)
    before = path.read_bytes()
    done = Catalogue.rebuild_at(path, ws)
    assert done.runs == 3 and done.interrupted == []
    assert done.set_aside is not None and done.set_aside.name.startswith("catalog.sqlite.damaged-")
    assert done.set_aside.read_bytes() == before         # nothing deleted
    cat = Catalogue(path, readonly=True)
    assert [r["run_id"] for r in cat.runs()] == ["run00", "run01", "run02"]
    assert len(cat.outcomes("run01")) == 1
    cat.close()


def test_rebuild_at_a_sound_catalogue_sets_nothing_aside(tmp_path):
    ws = tmp_path / "ws"
    _run_dirs(ws, 2)
    done = Catalogue.rebuild_at(ws / "catalog.sqlite", ws)
    assert done.runs == 2 and done.set_aside is None
    assert not list(ws.glob("catalog.sqlite.damaged-*"))


def test_a_reader_of_a_damaged_catalogue_gets_the_same_error(tmp_path):
    path = tmp_path / "ws" / "catalog.sqlite"
    _random_bytes(path)
    with pytest.raises(catalogue.CatalogueDamaged, match="catalog rebuild"):
        Catalogue(path, readonly=True)


def _page_overwritten(path):
    """A catalogue of 300 runs whose 21st page (of 4096 bytes) is random: its first pages, the
    header and the schema, are sound, so only reading further finds the damage."""
    cat = Catalogue(path)
    for k in range(300):
        cat.upsert_run({"run_id": f"r{k:03d}", "status": "done", "config_json": "y" * 500})
    cat.close()
    data = bytearray(path.read_bytes())
    data[20 * 4096:21 * 4096] = os.urandom(4096)
    path.write_bytes(bytes(data))


def test_damage_past_the_first_pages_is_found_by_the_writer_and_a_reader(tmp_path):
    path = tmp_path / "ws" / "catalog.sqlite"
    path.parent.mkdir()
    _page_overwritten(path)
    with pytest.raises(catalogue.CatalogueDamaged, match="malformed"):
        Catalogue(path)                             # quick_check at the opening
    reader = Catalogue(path, readonly=True)         # a reader opens (it reads the schema only)
    with pytest.raises(catalogue.CatalogueDamaged, match="catalog rebuild --workspace"):
        reader.final_table()
    reader.close()


# -- 2. concurrent creation ------------------------------------------------------------------------
def _create_and_upsert(path, k, barrier, errors):
    try:
        barrier.wait(timeout=60)
        cat = Catalogue(path)
        cat.upsert_run({"run_id": f"run{k}", "status": "running"})
        cat.close()
    except Exception as exc:                       # reported to the parent, which fails the test
        errors.put(f"process {k}: {type(exc).__name__}: {exc}")


def test_processes_creating_one_new_catalogue_at_once_all_succeed(tmp_path):
    # fork: a spawned child could not import this module (pytest puts tests/ on the path, the
    # child imports it as tests.test_catalogue_robust); nothing is open in the parent anyway
    ctx = multiprocessing.get_context("fork")
    n, rounds = 8, 5
    for r in range(rounds):
        path = tmp_path / f"round{r}" / "catalog.sqlite"
        barrier, errors = ctx.Barrier(n), ctx.Queue()
        procs = [ctx.Process(target=_create_and_upsert, args=(path, k, barrier, errors))
                 for k in range(n)]
        for p in procs:
            p.start()
        for p in procs:
            p.join(timeout=120)
        problems = []
        while not errors.empty():
            problems.append(errors.get())
        assert problems == [], f"round {r}: {problems}"
        assert [p.exitcode for p in procs] == [0] * n
        with sqlite3.connect(path) as conn:
            ids = {row[0] for row in conn.execute("SELECT run_id FROM runs")}
            assert conn.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
        assert ids == {f"run{k}" for k in range(n)}


def test_a_writer_adds_missing_columns_to_an_old_catalogue_once(tmp_path):
    ws = tmp_path / "ws"
    small_catalogue(ws)
    path = ws / "catalog.sqlite"
    with sqlite3.connect(path) as conn:
        conn.execute("ALTER TABLE runs DROP COLUMN code_source")
    Catalogue(path).close()
    Catalogue(path).close()                        # a second writer finds nothing to add
    with sqlite3.connect(path) as conn:
        types = {row[1]: row[2] for row in conn.execute("PRAGMA table_info(runs)")}
    assert types["code_source"] == "TEXT"


# -- 3. stale 'running' rows ------------------------------------------------------------------------
def _running(ws, rid, pid=4242, host="somehost"):
    rd = RunDirectory(ws / rid)
    rd.create()
    record = {"run_id": rid, "status": "running", "pid": pid, "host": host, "steps": 10,
              "error": None, "created_at": "2026-01-01T00:00:00"}
    rd.write_record(record)
    cat = Catalogue(ws / "catalog.sqlite")
    cat.upsert_run({k: record[k] for k in ("run_id", "status", "host", "steps", "created_at")})
    cat.close()
    return rd


def test_mark_dead_runs_interrupts_only_runs_whose_lock_is_free(tmp_path):
    ws = tmp_path / "ws"
    dead = _running(ws, "dead01", pid=4242, host="nodeA")
    alive = _running(ws, "alive1")
    gone = _running(ws, "gone01")
    (gone.path / "run.json").unlink()
    gone.snapshot_dir.rmdir()
    gone.path.rmdir()                              # its directory removed: nothing to judge by
    held = alive.lock()                            # a live process computes it
    try:
        cat = Catalogue(ws / "catalog.sqlite")
        marked = cat.mark_dead_runs(ws)
        assert marked == ["dead01"]
        row = cat.run("dead01")
        assert row["status"] == "interrupted"
        assert row["error"] == ("the process running it died (pid 4242 on host nodeA); "
                                "run it again to resume")
        assert cat.run("alive1")["status"] == "running"
        assert cat.run("gone01")["status"] == "running"
        assert cat.mark_dead_runs(ws) == []         # nothing left to mark
        cat.close()
    finally:
        held.close()
    record = dead.read_record()
    assert record["status"] == "interrupted" and "pid 4242 on host nodeA" in record["error"]
    assert record["steps"] == 10                   # the rest of the record kept
    assert alive.read_record()["status"] == "running"
    alive.lock().close()                           # the lock of the dead run was released again
    dead.lock().close()


def test_mark_dead_runs_takes_the_finished_record_of_a_run_that_ended_meanwhile(tmp_path):
    # the row says running, but the run finished between the row and the look at its lock:
    # its own record wins, it is not marked interrupted
    ws = tmp_path / "ws"
    rd = _running(ws, "ended1")
    rd.write_record(dict(rd.read_record(), status="done", steps=99))
    cat = Catalogue(ws / "catalog.sqlite")
    assert cat.mark_dead_runs(ws) == []
    assert cat.run("ended1")["status"] == "done" and cat.run("ended1")["steps"] == 99
    cat.close()


def test_mark_dead_runs_with_a_damaged_run_json_marks_the_row_and_names_the_file(tmp_path):
    ws = tmp_path / "ws"
    rd = _running(ws, "broken")
    rd.record_path.write_text('{"run_id": "broken", "sta')
    cat = Catalogue(ws / "catalog.sqlite")
    assert cat.mark_dead_runs(ws) == ["broken"]
    row = cat.run("broken")
    assert row["status"] == "interrupted" and str(rd.record_path) in row["error"]
    cat.close()
    assert rd.record_path.read_text() == '{"run_id": "broken", "sta'   # left for the user to see


def test_rebuild_at_interrupts_the_dead_runs_it_finds(tmp_path):
    ws = tmp_path / "ws"
    _run_dirs(ws, 1)
    rd = _running(ws, "dead02", pid=7, host="nodeB")
    (ws / "catalog.sqlite").unlink()
    done = Catalogue.rebuild_at(ws / "catalog.sqlite", ws)
    assert done.runs == 2 and done.interrupted == ["dead02"]
    assert json.loads(rd.record_path.read_text())["status"] == "interrupted"


def test_a_writer_on_an_empty_catalogue_file_indexes_the_runs_beside_it(tmp_path, capsys):
    # before: SQLite took the empty file for a new database, and the workspace's runs vanished
    # from every listing until a `catalog rebuild`
    ws = runs_beside_an_empty_catalogue(tmp_path / "ws")
    cat = Catalogue(ws / "catalog.sqlite")
    try:
        assert sorted(r["run_id"] for r in cat.runs()) == [f"{k:016x}" for k in range(3)]
    finally:
        cat.close()
    assert "had no runs table: made again from the 3 run directories" in capsys.readouterr().err
    fresh = tmp_path / "fresh"                      # a new workspace: nothing to index, no word
    Catalogue(fresh / "catalog.sqlite").close()
    Catalogue(fresh / "catalog.sqlite").close()
    assert capsys.readouterr().err == ""
    # a deleted catalogue is made again the same way; `catalog rebuild` indexes once, quietly
    (ws / "catalog.sqlite").unlink()
    for side in ("-wal", "-shm"):
        (ws / f"catalog.sqlite{side}").unlink(missing_ok=True)
    cat = Catalogue(ws / "catalog.sqlite")
    assert len(cat.runs()) == 3
    cat.close()
    assert "made again from the 3 run directories" in capsys.readouterr().err
    (ws / "catalog.sqlite").write_bytes(b"")
    for side in ("-wal", "-shm"):
        (ws / f"catalog.sqlite{side}").unlink(missing_ok=True)
    assert Catalogue.rebuild_at(ws / "catalog.sqlite", ws).runs == 3
    assert capsys.readouterr().err == ""


def test_several_writers_opening_an_empty_catalogue_at_once_index_it_once(tmp_path):
    # the runs table is made under the write lock by one of them: only that one indexes
    import subprocess
    import sys

    ws = runs_beside_an_empty_catalogue(tmp_path / "ws")
    code = ("import sys; from pyexp.catalogue import Catalogue; "
            "Catalogue(sys.argv[1]).close()")
    procs = [subprocess.Popen([sys.executable, "-c", code, str(ws / "catalog.sqlite")],
                              stderr=subprocess.PIPE, text=True) for _ in range(6)]
    errs = [p.communicate(timeout=120)[1] for p in procs]
    assert all(p.returncode == 0 for p in procs), errs
    assert sum("made again from the 3 run directories" in e for e in errs) == 1, errs
    cat = Catalogue(ws / "catalog.sqlite", readonly=True)
    assert len(cat.runs()) == 3
    cat.close()
