"""The catalogue's writer stands up to what happens to it: a damaged file is named with what to
do, and several processes creating the same new catalogue at once all succeed."""

import multiprocessing
import os
import sqlite3

import pytest

from pyexp import cli
from pyexp import catalogue
from pyexp.catalogue import Catalogue

from helpers import small_catalogue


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


