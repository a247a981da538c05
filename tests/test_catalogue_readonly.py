"""Readers never write the catalogue: ``catalog query`` takes one SELECT, and list, show, query,
export and plot open the database read-only (a reader cannot add columns, switch the journal
or write a row); ``catalog rebuild`` is one transaction."""

import hashlib
import shutil
import sqlite3

import pytest

from pyexp import cli
from pyexp.catalogue import Catalogue, RUN_COLUMNS

from helpers import small_catalogue


def _digest(path):
    return hashlib.sha256(path.read_bytes()).hexdigest()


@pytest.fixture()
def ws(tmp_path):
    ws = tmp_path / "ws"
    small_catalogue(ws)
    return ws


def _count(ws):
    with sqlite3.connect(ws / "catalog.sqlite") as conn:
        return conn.execute("SELECT COUNT(*) FROM runs").fetchone()[0]


@pytest.mark.parametrize("sql", [
    "DELETE FROM runs RETURNING run_id",
    "UPDATE runs SET status = 'failed' RETURNING run_id",
    "INSERT INTO runs (run_id) VALUES ('x') RETURNING run_id",
    "PRAGMA journal_mode=DELETE",
    "SELECT 1; DELETE FROM runs",
    "WITH doomed AS (SELECT run_id FROM runs) DELETE FROM runs WHERE run_id IN doomed",
    "  -- a comment first\n DROP TABLE runs",
])
def test_catalog_query_refuses_every_statement_that_writes(ws, sql, capsys):
    before = _count(ws)
    assert cli.main(["catalog", "query", sql, "--workspace", str(ws)]) == 2
    err = capsys.readouterr().err
    assert "pyexp: error:" in err and "damaged" not in err
    assert "one SELECT" in err or "readonly" in err or "read-only" in err or "one statement" in err
    assert _count(ws) == before == 16
    with sqlite3.connect(ws / "catalog.sqlite") as conn:
        assert conn.execute("PRAGMA journal_mode").fetchone()[0] == "wal"


def test_a_select_with_comments_or_a_cte_still_answers(ws, capsys):
    assert cli.main(["catalog", "query", "-- how many\nWITH d AS (SELECT * FROM runs WHERE "
                     "status = 'done') SELECT COUNT(*) AS n FROM d", "--workspace", str(ws)]) == 0
    assert "15" in capsys.readouterr().out


def _old_catalogue(ws):
    """A catalogue as an older pyexp made it: fewer columns, rollback journal (not WAL)."""
    path = ws / "catalog.sqlite"
    with sqlite3.connect(path) as conn:
        conn.execute("PRAGMA journal_mode=DELETE")
        for column in ("waist_ratio",):
            conn.execute(f"ALTER TABLE outcomes DROP COLUMN {column}")
        for column in ("n_requested", "m_target", "code_source", "setup_revision"):
            conn.execute(f"ALTER TABLE runs DROP COLUMN {column}")
    return path


def test_readers_leave_an_old_catalogue_byte_for_byte_as_it_was(ws, tmp_path, capsys):
    path = _old_catalogue(ws)
    before = _digest(path)
    common = ["--workspace", str(ws)]
    assert cli.main(["catalog", "list", *common]) == 0
    assert cli.main(["catalog", "list", "--stale", *common]) == 0
    assert cli.main(["catalog", "show", "run03", *common]) == 0
    assert cli.main(["catalog", "query", "SELECT * FROM runs", *common]) == 0
    assert cli.main(["catalog", "export", str(tmp_path / "all.csv"), *common]) == 0
    assert cli.main(["plot", "map", *common, "--out", str(tmp_path / "map.png")]) == 0
    out = capsys.readouterr().out
    assert "run00" in out and "16 runs written" in out
    assert _digest(path) == before                      # not migrated, not switched to WAL
    assert not (ws / "catalog.sqlite-wal").exists()
    with sqlite3.connect(path) as conn:
        assert "m_target" not in {r[1] for r in conn.execute("PRAGMA table_info(runs)")}


def test_a_read_only_catalogue_refuses_writes_through_the_library(ws):
    cat = Catalogue(ws / "catalog.sqlite", readonly=True)
    try:
        with pytest.raises(PermissionError, match="read-only"):
            cat.upsert_run({"run_id": "x", "status": "done"})
        with pytest.raises(sqlite3.OperationalError, match="readonly|read-only|query_only"):
            cat.db.execute("DELETE FROM runs")
        with pytest.raises(ValueError, match="one SELECT"):
            cat.read_query("DELETE FROM runs")
    finally:
        cat.close()
    assert _count(ws) == 16


def test_a_reader_names_a_missing_or_damaged_catalogue(tmp_path, capsys):
    assert cli.main(["catalog", "list", "--workspace", str(tmp_path / "none")]) == 2
    assert "no catalogue at" in capsys.readouterr().err
    (tmp_path / "bad").mkdir()
    (tmp_path / "bad" / "catalog.sqlite").write_bytes(b"\x93 not a database" * 64)
    assert cli.main(["catalog", "list", "--workspace", str(tmp_path / "bad")]) == 2
    err = capsys.readouterr().err
    assert "cannot be read" in err and "catalog rebuild" in err


def test_rebuild_is_one_transaction(ws, tmp_path, monkeypatch):
    # run directories to rebuild from, then a failure half way through the rows: the
    # catalogue keeps every row it had (before: the DELETE was committed, then 1 of 11 rows)
    import json

    from pyexp import catalogue

    rebuild_ws = tmp_path / "rebuild"
    shutil.copytree(ws, rebuild_ws)
    for k in range(11):
        run_dir = rebuild_ws / f"new{k:02d}"
        run_dir.mkdir()
        (run_dir / "run.json").write_text(json.dumps({"run_id": f"new{k:02d}", "status": "done"}))
    calls = []
    real = catalogue.row_of_record

    def fails_on_the_fifth(record, run_dir=None):
        calls.append(record["run_id"])
        if len(calls) == 5:
            raise OSError(27, "File too large")
        return real(record, run_dir)

    monkeypatch.setattr(catalogue, "row_of_record", fails_on_the_fifth)
    cat = Catalogue(rebuild_ws / "catalog.sqlite")
    try:
        with pytest.raises(OSError, match="File too large"):
            cat.rebuild(rebuild_ws)
    finally:
        cat.close()
    assert _count(rebuild_ws) == 16
    monkeypatch.setattr(catalogue, "row_of_record", real)
    cat = Catalogue(rebuild_ws / "catalog.sqlite")
    try:
        assert cat.rebuild(rebuild_ws) == 11
        assert {r["run_id"] for r in cat.runs()} == {f"new{k:02d}" for k in range(11)}
    finally:
        cat.close()


def test_the_read_only_final_table_names_every_column_of_the_writer(ws):
    ro = Catalogue(ws / "catalog.sqlite", readonly=True)
    rw = Catalogue(ws / "catalog.sqlite")
    try:
        assert ro.final_table() == rw.final_table()
        assert set(ro.final_table()[0]) >= {"run_id", "m_target", "waist_ratio", "outcome_t"}
    finally:
        ro.close()
        rw.close()
    assert set(RUN_COLUMNS) >= {"n_requested", "m_target"}


def _read_only_mounts_work() -> bool:
    import subprocess

    try:
        return subprocess.run(["unshare", "-rm", "true"], capture_output=True).returncode == 0
    except OSError:
        return False


@pytest.mark.skipif(not _read_only_mounts_work(),
                    reason="needs `unshare -rm` (user and mount namespaces) for a read-only mount")
def test_every_reader_works_on_a_catalogue_on_a_read_only_file_system(ws, tmp_path):
    # before: `catalog list` and `plot map` failed there ("attempt to write a readonly database")
    import subprocess
    import sys

    out = tmp_path / "out"
    out.mkdir()
    readers = [["catalog", "list"], ["catalog", "show", "run03"],
               ["catalog", "query", "SELECT COUNT(*) AS n FROM runs"],
               ["catalog", "export", str(out / "all.json")],
               ["plot", "map", "--out", str(out / "map.png")]]
    import shlex

    script = (f"mount --bind {ws} {ws} && mount -o remount,bind,ro {ws} && "
              f"! touch {ws}/probe 2>/dev/null && " + " && ".join(
                  shlex.join([sys.executable, "-m", "pyexp", *r, "--workspace", str(ws)])
                  for r in readers))
    done = subprocess.run(["unshare", "-rm", "sh", "-c", script], capture_output=True, text=True,
                          cwd=tmp_path, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    assert "run15" in done.stdout and "16 runs written" in done.stdout
    assert (out / "map.png").stat().st_size > 1000


@pytest.mark.parametrize("sql", ["SELECT ?", "SELECT 1; SELECT 2"])
def test_a_bad_query_is_called_a_bad_query_not_a_damaged_catalogue(ws, sql, capsys):
    assert cli.main(["catalog", "query", sql, "--workspace", str(ws)]) == 2
    err = capsys.readouterr().err
    assert "bad query" in err and "damaged" not in err and "rebuild" not in err


def test_a_run_argument_is_a_run_id_not_a_path_or_a_pattern(ws, tmp_path, capsys):
    # before: `analyse ../other/66f --workspace ws` analysed (and rewrote) a run of another
    # workspace, and `--run '2?f*'` ended in a glob error
    other = tmp_path / "other" / "66f5f984ed4a70f9"
    other.mkdir(parents=True)
    (other / "run.json").write_text('{"run_id": "66f5f984ed4a70f9", "status": "done"}')
    before = (other / "run.json").read_bytes()
    for argv in (["analyse", "../other/66f"], ["plot", "snapshot", "--run", "../other/66f5f984ed4a70f9"],
                 ["plot", "snapshot", "--run", "2?f*"], ["analyse", "*"]):
        assert cli.main(argv + ["--workspace", str(ws)]) == 2, argv
        err = capsys.readouterr().err
        assert "is not a run id (16 hex digits, or the first few of them)" in err, argv
        assert "Traceback" not in err
    assert (other / "run.json").read_bytes() == before


def test_catalog_show_names_an_ambiguous_prefix_and_takes_wildcards_literally(ws, capsys):
    assert cli.main(["catalog", "show", "run0", "--workspace", str(ws)]) == 2
    assert "run id prefix 'run0' is ambiguous in the catalogue (10 runs)" in capsys.readouterr().err
    for literal in ("run_3", "run%"):                   # LIKE would have matched run03, run0*
        assert cli.main(["catalog", "show", literal, "--workspace", str(ws)]) == 2
        assert f"no run {literal!r} in the catalogue" in capsys.readouterr().err
    assert cli.main(["catalog", "show", "run03", "--workspace", str(ws)]) == 0
    assert '"run_id": "run03"' in capsys.readouterr().out


@pytest.mark.parametrize("reader", [["catalog", "list"], ["catalog", "show", "run03"],
                                    ["catalog", "export", "x.csv"], ["plot", "map"]])
def test_an_empty_catalogue_file_or_a_folder_in_its_place_is_named(tmp_path, reader, capsys):
    # before: an empty file ended in "sqlite3.OperationalError: no such table: runs" (a
    # traceback), and a folder read as "no catalogue"
    empty = tmp_path / "empty"
    empty.mkdir()
    (empty / "catalog.sqlite").write_bytes(b"")
    folder = tmp_path / "folder"
    (folder / "catalog.sqlite").mkdir(parents=True)
    for ws, says in ((empty, "it has no table runs or outcomes"), (folder, "is a folder, not a SQLite file")):
        argv = [a if a != "x.csv" else str(tmp_path / "x.csv") for a in reader]
        assert cli.main(argv + ["--workspace", str(ws)]) == 2
        err = capsys.readouterr().err
        assert says in err and "catalog rebuild" in err and "Traceback" not in err
    assert (empty / "catalog.sqlite").read_bytes() == b""
    assert not (tmp_path / "x.csv").exists()


def test_a_writer_and_rebuild_on_a_folder_in_the_catalogues_place(tmp_path, capsys):
    from pyexp import catalogue

    ws = tmp_path / "ws"
    (ws / "catalog.sqlite").mkdir(parents=True)
    with pytest.raises(catalogue.CatalogueDamaged, match="is a folder, not a SQLite file"):
        Catalogue(ws / "catalog.sqlite")
    assert cli.main(["catalog", "rebuild", "--workspace", str(ws)]) == 0
    out = capsys.readouterr().out
    assert "moved aside to" in out and (ws / "catalog.sqlite").is_file()
    assert [p for p in ws.iterdir() if p.name.startswith("catalog.sqlite.damaged-")][0].is_dir()


def test_rebuild_of_a_workspace_that_is_not_there_or_is_a_file_is_refused(tmp_path, capsys):
    (tmp_path / "a-file").write_text("x")
    for ws in (tmp_path / "typo", tmp_path / "a-file"):
        assert cli.main(["catalog", "rebuild", "--workspace", str(ws)]) == 2
        assert f"no workspace {ws}" in capsys.readouterr().err
    assert not (tmp_path / "typo").exists()


def test_output_into_a_pipe_closed_early_is_no_traceback(ws):
    # `pyexp catalog query ... | head -1`: before, a BrokenPipeError traceback
    import subprocess
    import sys

    sql = "WITH RECURSIVE c(x) AS (SELECT 1 UNION ALL SELECT x + 1 FROM c WHERE x < 200000) SELECT x FROM c"
    proc = subprocess.Popen([sys.executable, "-m", "pyexp.cli", "catalog", "query", sql,
                             "--workspace", str(ws)], stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    assert proc.stdout.readline().split() == [b"x"]
    proc.stdout.close()                                # the reader leaves, as head does
    err = proc.stderr.read().decode()
    assert proc.wait(timeout=60) == 141, err           # 128 + SIGPIPE, as the shell's tools
    assert "Traceback" not in err and "BrokenPipe" not in err
