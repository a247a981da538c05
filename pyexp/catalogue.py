"""The run catalogue: SQLite (WAL mode) written through sqlite-utils, schema of
``catalog/runs-schema.md`` (tables ``runs`` and ``outcomes``).

The run directory is the source of truth (``run.json`` and ``outcomes.json`` in it); the
catalogue is an index that ``rebuild`` recreates from the run directories. Every status change is
one transaction. Only one process writes at a time per run (the client of a sweep, or the
process of a single run); WAL lets readers query while a run writes.

What can happen to it, and what then:

* a damaged file (random bytes, truncated): opening it raises ``CatalogueDamaged`` naming the
  file and what to do; ``Catalogue.rebuild_at(path, workspace)`` (``pyexp catalog rebuild``)
  moves it aside to ``catalog.sqlite.damaged-YYYYMMDDTHHMMSS`` (nothing is deleted) and makes
  it again from the run directories;
* several processes creating or opening it at once (the runs of a sweep started together):
  each waits for the others (``BUSY_TIMEOUT_S``) and the schema is set up in one write
  transaction, ``IF NOT EXISTS``, retried a few times if SQLite still answers "locked";
* a run whose process died (kill -9, a lost node) leaves its row 'running':
  ``Catalogue.mark_dead_runs(workspace)`` marks the rows whose run directory's lock is free
  as 'interrupted' (and their ``run.json`` too).
"""

from __future__ import annotations

import contextlib
import csv
import json
import math
import os
import random
import re
import sqlite3
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import sqlite_utils

from .config import ConfigError
from .rundir import RunBusy, RunDirectory, set_aside

__all__ = ["Catalogue", "CatalogueBusy", "CatalogueDamaged", "Rebuilt", "RUN_COLUMNS", "OUTCOME_COLUMNS", "STATUSES",
           "BUSY_TIMEOUT_S", "row_of_record"]

#: how long a writer waits for another process's write transaction before SQLite answers
#: "database is locked", s: a run's status change takes milliseconds, so only a crowd of
#: processes starting together (a sweep) waits at all; 30 s is far beyond that
BUSY_TIMEOUT_S = 30.0

#: attempts at the schema set-up when SQLite answers "locked" even so (switching to WAL needs
#: the file to itself and does not wait on the busy timeout), with a pause growing from
#: _SETUP_PAUSE_S between them
_SETUP_ATTEMPTS = 8
_SETUP_PAUSE_S = 0.05


#: the error of a run found 'running' whose process is gone (``Catalogue.mark_dead_runs``)
DEAD_RUN_ERROR = "the process running it died (pid {pid} on host {host}); run it again to resume"


class CatalogueDamaged(ConfigError):
    """The catalogue file is not a SQLite database, or a damaged one. A ConfigError (so a
    ValueError), like an unwritable workspace: the command is refused (exit 2) before anything
    is computed, saying which file and what to do."""

STATUSES = ("queued", "running", "interrupted", "done", "failed")

RUN_COLUMNS = {
    "run_id": str, "status": str, "v_imp": float, "theta_imp": float, "n_particles": int,
    "n_requested": int, "m_target": float,
    "radius": float, "material": str, "friction_angle": float, "t_end": float, "seed": int,
    "code_version": str, "code_revision": str, "code_source": str, "code_build": str, "setup_revision": int, "allow_code_change": int,
    "created_at": str, "finished_at": str, "wall_seconds": float,
    "steps": int, "t": float, "threads": int, "host": str, "run_dir": str, "error": str,
    "max_damage_at_contact": float, "scheme": str, "stop_reason": str, "config_json": str,
    # unequal bodies (target = body 0, impactor = body 1; catalog/runs-schema.md)
    "impactor_radius": float, "impactor_material": str, "impactor_friction_angle": float,
    "mass_ratio": float, "m_impactor": float, "m_total": float, "q_impact": float,
    "q_reduced": float, "v_esc": float, "target_spin": str, "impactor_spin": str,
}

OUTCOME_COLUMNS = {
    "run_id": str, "t": float, "m_lr_ratio": float, "m_2nd_ratio": float, "a": float, "b": float,
    "c": float, "b_a": float, "c_a": float, "shape_class": str, "hit_and_run": int, "n_lr": int,
    "caliper_a": float, "caliper_b": float, "caliper_c": float, "caliper_b_a": float,
    "caliper_c_a": float, "waist_ratio": float,
    # unequal bodies and spin (pyexp.remnants.Outcome; catalog/runs-schema.md)
    "axes_averaged": int, "m_lr_total_ratio": float, "m_2nd_total_ratio": float,
    "lr_impactor_fraction": float, "second_impactor_fraction": float,
    "impactor_in_lr_fraction": float, "impactor_in_2nd_fraction": float,
    "spin_period": float, "spin_rate": float, "spin_axis_angle": float,
    "m_bound_ratio": float, "m_bound_total_ratio": float,
}


#: the runs columns holding a body's angular-velocity vector (rad/s) as JSON text
_SPIN_COLUMNS = ("target_spin", "impactor_spin")


def row_of_record(record: dict, run_dir=None) -> dict:
    """The ``runs`` row of a run directory's ``run.json`` record: its catalogue columns, with
    the ``code`` provenance dict summarised as ``code_build`` (compiler, flags, build type,
    native/portable) beside ``code_revision``, and a spin vector (``target_spin``,
    ``impactor_spin``) given as a list of three numbers stored as its JSON text. ``run_dir``:
    where the run directory is now (a workspace copied or moved keeps the old path in its
    run.json), which the row then gives."""
    row = {k: v for k, v in record.items() if k in RUN_COLUMNS}
    if run_dir is not None:
        row["run_dir"] = str(Path(run_dir).resolve())
    code = record.get("code")
    if isinstance(code, dict):
        row["code_source"] = code.get("source_sha256")
        row["code_build"] = json.dumps({k: code.get(k) for k in
                                        ("compiler", "flags", "buildtype", "native", "portable")})
    if "allow_code_change" in row:
        row["allow_code_change"] = int(bool(row["allow_code_change"]))
    for spin in _SPIN_COLUMNS:
        # an angular-velocity vector in the record is stored as its JSON text
        if isinstance(row.get(spin), (list, tuple)):
            row[spin] = json.dumps([float(w) for w in row[spin]])
    return row


def _add_missing_columns(conn, name: str, columns: dict) -> None:
    """Adds the columns a catalogue made by an older version lacks, each with its type
    (sqlite-utils' add_missing_columns would make them BLOB), through ``conn`` so that it is
    part of the schema set-up's one transaction."""
    have = {row[1] for row in conn.execute(f'PRAGMA table_info("{name}")')}
    for column, kind in columns.items():
        if column not in have:
            conn.execute(f'ALTER TABLE "{name}" ADD COLUMN "{column}" '
                         f"{sqlite_utils.db.COLUMN_TYPE_MAPPING[kind]}")


def _clean(row: dict) -> dict:
    # NaN (not measured) is stored as NULL
    return {k: (None if isinstance(v, float) and math.isnan(v) else v) for k, v in row.items()}


class CatalogueBusy(ConfigError):
    """Other processes kept the catalogue locked for longer than the set-up waits: nothing was
    computed (the message names the file); run the command again once they are done."""


@dataclass(frozen=True)
class Rebuilt:
    """What ``Catalogue.rebuild_at`` did."""
    runs: int                       #: run directories catalogued
    set_aside: Path | None          #: where the damaged catalogue was moved, or None
    interrupted: list               #: run ids found 'running' whose process had died
    unreadable: list = field(default_factory=list)   #: run directories left out, and why


class Catalogue:
    """The catalogue of a workspace (``WORKSPACE/catalog.sqlite``).

    ``readonly=True`` is how readers open it (``pyexp catalog list / show / query / export``,
    ``pyexp plot``): the file is opened with SQLite's ``mode=ro`` and ``PRAGMA query_only``, so
    nothing a reader does can change it, and it is neither migrated nor switched to WAL; a
    read-only copy (no write permission, or on a read-only medium) opens too. Writers
    (runs, sweeps, ``rebuild``) open it read-write, which creates it and adds the columns a
    catalogue made by an older version lacks."""

    def __init__(self, path, readonly: bool = False, _index_runs: bool = True):
        self.path = Path(path)
        self.readonly = readonly
        if readonly:
            self.db = sqlite_utils.Database(_connect_readonly(self.path))
            return
        self.path.parent.mkdir(parents=True, exist_ok=True)
        _refuse_folder(self.path)
        conn, created = _connect_writer(self.path)
        self.db = sqlite_utils.Database(conn)
        if created and _index_runs and any(self.path.parent.glob("*/run.json")):
            # the runs table made just now (by this process alone: under the write lock) beside
            # run directories: the file was deleted, emptied or cut to 0 bytes (SQLite takes
            # that for a new database), and the runs would vanish from every listing
            n = self.rebuild(self.path.parent)
            print(f"pyexp: the catalogue {self.path} had no runs table: made again from the "
                  f"{n} run directories beside it"
                  + (f" ({len(self.unreadable)} left out, cannot be read)" if self.unreadable else ""),
                  file=sys.stderr)

    def _writable(self):
        if self.readonly:
            raise PermissionError(f"the catalogue {self.path} was opened read-only")

    def close(self):
        self.db.close()

    def upsert_run(self, row: dict) -> None:
        """Inserts or updates a run's row (one transaction)."""
        self._writable()
        if "status" in row and row["status"] not in STATUSES:
            raise ValueError(f"status = {row['status']!r} must be one of {', '.join(STATUSES)}")
        unknown = set(row) - set(RUN_COLUMNS)
        if unknown:
            raise ValueError(f"unknown catalogue columns: {', '.join(sorted(unknown))}")
        with _damage_named(self.path), self.db.conn:
            self.db["runs"].upsert(_clean(row), pk="run_id")

    def set_outcomes(self, run_id: str, outcomes: list) -> None:
        """Replaces a run's outcomes (a list of dicts with ``t``) in one transaction."""
        self._writable()
        with _damage_named(self.path), self.db.conn:
            self.db.conn.execute("DELETE FROM outcomes WHERE run_id = ?", [run_id])
            _insert(self.db.conn, "outcomes", [_outcome_row(run_id, o) for o in outcomes])

    def run(self, run_id: str) -> dict | None:
        rows = self.query("SELECT * FROM runs WHERE run_id = ?", [run_id])
        return rows[0] if rows else None

    def runs(self, where: str | None = None, params=None) -> list:
        sql = "SELECT * FROM runs" + (f" WHERE {where}" if where else "") + " ORDER BY created_at"
        return self.query(sql, params)

    def outcomes(self, run_id: str) -> list:
        return self.query("SELECT * FROM outcomes WHERE run_id = ? ORDER BY t", [run_id])

    def query(self, sql: str, params=None) -> list:
        """The rows of ``sql``; CatalogueDamaged where it meets a damaged page."""
        with _damage_named(self.path):
            return list(self.db.query(sql, params or []))

    def final_table(self) -> list:
        """One row per run: its parameters, how far it got and with which scheme (``t``: the
        simulated time reached, s; ``stop_reason``: why it stopped, e.g. the early stop, before
        ``t_end``), and its outcome at the latest measured time. A column that a catalogue made
        by an older version lacks reads as None."""
        with _damage_named(self.path):
            have = {t: {c.name for c in self.db[t].columns} for t in ("runs", "outcomes")}

        def col(table, alias, name, label=None):
            label = label or name
            return f"{alias}.{name} AS {label}" if name in have[table] else f"NULL AS {label}"

        select = [col("runs", "r", c) for c in _FINAL_RUN_COLUMNS] + \
            [col("outcomes", "o", "t", "outcome_t")] + [col("outcomes", "o", c) for c in _FINAL_OUTCOME_COLUMNS]
        return self.query(
            f"SELECT {', '.join(select)} FROM runs r"
            " LEFT JOIN outcomes o ON o.run_id = r.run_id"
            " AND o.t = (SELECT MAX(t) FROM outcomes WHERE run_id = r.run_id)"
            " ORDER BY r.v_imp, r.theta_imp, r.n_particles, r.seed")

    def read_query(self, sql: str) -> list:
        """The rows of one SELECT (or WITH ... SELECT, or VALUES) statement; ValueError for
        anything else, so that ``pyexp catalog query`` can never change the catalogue (a
        read-only catalogue also refuses any write SQLite is asked for)."""
        if not _READ_STATEMENT.match(sql):
            raise ValueError("catalog query takes one SELECT (or WITH ... SELECT) statement; "
                             f"got {sql.strip()[:60]!r}")
        try:
            return self.query(sql)
        except (sqlite3.Error, sqlite3.Warning) as exc:
            raise ValueError(f"bad query: {exc}") from exc

    def final_rows(self, where: str | None = None, **equal) -> list:
        """The ``final_table`` rows of the runs that satisfy the SQL condition ``where`` on the
        runs table and have the column values ``equal`` (None: any value); ValueError naming a
        bad condition or column."""
        unknown = set(equal) - set(RUN_COLUMNS)
        if unknown:
            raise ValueError(f"unknown catalogue columns: {', '.join(sorted(unknown))}")
        conditions = [f"({where})"] if where else []
        params = []
        with _damage_named(self.path):
            have = {c.name for c in self.db["runs"].columns}
        for column, value in equal.items():
            if value is not None:
                if column not in have:
                    # a catalogue made by an older version (opened read-only, so not upgraded)
                    # lacks the column: it is NULL in every row, and NULL = value holds nowhere
                    return []
                conditions.append(f"{column} = ?")
                params.append(value)
        rows = self.final_table()
        if not conditions:
            return rows
        try:
            keep = {r["run_id"] for r in self.query(
                "SELECT run_id FROM runs WHERE " + " AND ".join(conditions), params)}
        except sqlite3.Error as exc:
            raise ValueError(f"bad --where: {exc}") from exc
        return [r for r in rows if r["run_id"] in keep]

    def made_by_other_code(self, code_source: str) -> list:
        """The ``final_table`` rows of runs whose sources digest is not ``code_source`` (e.g.
        ``provenance.code_source()``: the installed code), or unknown."""
        return [r for r in self.final_table() if r.get("code_source") != code_source]

    def find_run(self, run: str) -> dict | None:
        """The row of run id ``run``, or of the one run whose id starts with it, else None."""
        row = self.run(run)
        if row is None:
            matches = self.prefixed(run)
            row = self.run(matches[0]) if len(matches) == 1 else None
        return row

    def prefixed(self, prefix: str) -> list:
        """The run ids that start with ``prefix``, taken literally (LIKE would read % and _ as
        wildcards)."""
        rows = self.query("SELECT run_id FROM runs WHERE substr(run_id, 1, length(?)) = ?",
                          [prefix, prefix])
        return [r["run_id"] for r in rows]

    def export(self, path, rows=None) -> int:
        """Writes rows (default: ``final_table``) as CSV or JSON by the file's suffix."""
        rows = self.final_table() if rows is None else rows
        path = Path(path)
        if path.suffix.lower() == ".json":
            path.write_text(json.dumps(rows, indent=1))
        elif path.suffix.lower() == ".csv":
            columns = list(rows[0]) if rows else ["run_id"]
            with path.open("w", newline="") as f:
                writer = csv.DictWriter(f, fieldnames=columns)
                writer.writeheader()
                writer.writerows(rows)
        else:
            raise ValueError(f"export file {path} must end in .csv or .json")
        return len(rows)

    def rebuild(self, workspace) -> int:
        """Recreates both tables from the run directories under ``workspace`` (each with a
        ``run.json``), in one transaction: on any failure the catalogue stays as it was. Returns
        the number of runs found. A run directory whose run.json or outcomes.json cannot be read
        is left out and named in ``self.unreadable`` (a run of it sets the file aside and
        computes the run again)."""
        self._writable()
        runs, outcomes, self.unreadable = [], [], []
        for record_path in sorted(Path(workspace).glob("*/run.json")):
            outcomes_path = record_path.with_name("outcomes.json")
            try:
                record = json.loads(record_path.read_text())
                measured = json.loads(outcomes_path.read_text()) if outcomes_path.exists() else []
                run_id = record["run_id"]
            except (OSError, ValueError, KeyError, TypeError) as exc:
                self.unreadable.append(f"{record_path.parent}: {type(exc).__name__}: {exc}")
                continue
            runs.append(_clean(row_of_record(record, record_path.parent)))
            outcomes += [_outcome_row(run_id, o) for o in measured]
        conn = self.db.conn
        with _damage_named(self.path), conn:   # one transaction: committed at the end, or rolled back
            conn.execute("DELETE FROM outcomes")
            conn.execute("DELETE FROM runs")
            _insert(conn, "runs", runs)
            _insert(conn, "outcomes", outcomes)
        return len(runs)

    @classmethod
    def rebuild_at(cls, path, workspace) -> Rebuilt:
        """``pyexp catalog rebuild``: the catalogue ``path`` made again from the run directories
        under ``workspace`` (``rebuild``), then its dead runs marked (``mark_dead_runs``). A
        damaged catalogue (CatalogueDamaged) is first moved aside to
        ``NAME.damaged-YYYYMMDDTHHMMSS`` (with its ``-wal`` and ``-shm`` files, so that the copy
        stays what it was; nothing is deleted) and a new one made in its place."""
        path = Path(path)
        set_aside = None
        try:
            cat = cls(path, _index_runs=False)        # indexed once, below
        except CatalogueDamaged:
            set_aside = _set_aside(path)
            cat = cls(path, _index_runs=False)
        try:
            n = cat.rebuild(workspace)
            interrupted = cat.mark_dead_runs(workspace)
        finally:
            cat.close()
        return Rebuilt(n, set_aside, interrupted, cat.unreadable)

    def mark_dead_runs(self, workspace) -> list:
        """Marks 'interrupted' each 'running' run whose process has died, in its row and its
        ``run.json``, with the error ``DEAD_RUN_ERROR``; returns their run ids.

        A run's process holds its directory's lock (``RunDirectory.lock``, an flock the kernel
        releases when the process dies, even by kill -9), so a lock that can be taken means no
        process computes the run. It is held while the row and the record are rewritten, so
        that no run of it can start meanwhile, and released at once. A run whose directory
        is not under ``workspace`` is left as it is (nothing to judge by); one that ended
        between the look at its row and the lock keeps its own record's status. (Where the
        run directories are on a file system whose flock is local to a node, a run computed on
        another node looks dead here; its next status save writes 'running' again.)"""
        self._writable()
        marked = []
        for row in self.runs("status = 'running'"):
            rd = RunDirectory(Path(workspace) / row["run_id"])
            if not rd.path.is_dir():
                continue
            try:
                lock = rd.lock()
            except RunBusy:
                continue                                    # a live process computes it
            try:
                if self._mark_dead(rd, row):
                    marked.append(rd.run_id)
            finally:
                lock.close()
        return marked

    def _mark_dead(self, rd: RunDirectory, row: dict) -> bool:
        """The rewrite of one run found 'running' with its lock free (held by the caller)."""
        unreadable = None
        try:
            record = rd.read_record()
        except (OSError, ValueError) as exc:                # a truncated run.json: left as it is
            record, unreadable = {}, exc
        if record.get("status", "running") != "running":    # it ended meanwhile: its record wins
            self.upsert_run(row_of_record(record, rd.path))
            return False
        error = DEAD_RUN_ERROR.format(pid=record.get("pid", "unknown"),
                                      host=record.get("host") or row.get("host") or "unknown")
        if unreadable is not None:
            error += f" (its record {rd.record_path} cannot be read: {unreadable})"
        elif record:                                        # no run.json: none is made up
            record.update(status="interrupted", error=error)
            rd.write_record(record)
        self.upsert_run({"run_id": rd.run_id, "status": "interrupted", "error": error})
        return True


def _set_aside(path: Path) -> Path:
    """Moves the damaged catalogue ``path`` (and its ``-wal``, ``-shm``) to a name of its own,
    ``NAME.damaged-YYYYMMDDTHHMMSS`` (``-2``, ``-3`` ... where that is taken); returns it."""
    target = set_aside(path)
    for side in ("-wal", "-shm"):
        # moved with it: a stale -wal beside a new catalogue would be read as part of it
        if (extra := path.with_name(path.name + side)).exists():
            os.rename(extra, target.with_name(target.name + side))
    return target


def _outcome_row(run_id: str, outcome: dict) -> dict:
    row = _clean({k: v for k, v in dict(outcome, run_id=run_id).items() if k in OUTCOME_COLUMNS})
    row["hit_and_run"] = int(bool(row.get("hit_and_run")))
    if row.get("axes_averaged") is not None:       # absent from an older record: stays NULL
        row["axes_averaged"] = int(bool(row["axes_averaged"]))
    return row


def _insert(conn, table: str, rows: list) -> None:
    """Plain INSERTs through the connection (sqlite-utils' insert_all commits by itself, which
    would split ``rebuild``'s one transaction)."""
    columns = sorted({k for r in rows for k in r})
    if not rows:
        return
    sql = (f"INSERT INTO {table} ({', '.join(columns)}) "
           f"VALUES ({', '.join('?' for _ in columns)})")
    conn.executemany(sql, [[r.get(c) for c in columns] for r in rows])


#: the statements a reader may run: one SELECT, WITH or VALUES (after comments and blanks)
_READ_STATEMENT = re.compile(r"\A\s*(?:(?:--[^\n]*\n|/\*.*?\*/)\s*)*(?:SELECT|WITH|VALUES)\b",
                             re.IGNORECASE | re.DOTALL)

_FINAL_RUN_COLUMNS = ("run_id", "status", "v_imp", "theta_imp", "n_particles", "n_requested",
                      "m_target", "radius", "material", "friction_angle", "t_end", "t", "scheme",
                      "stop_reason", "seed", "steps", "wall_seconds", "threads", "code_version",
                      "code_revision", "code_source", "max_damage_at_contact",
                      "impactor_radius", "impactor_material", "impactor_friction_angle",
                      "mass_ratio", "m_impactor", "m_total", "q_impact", "q_reduced", "v_esc",
                      "target_spin", "impactor_spin")
_FINAL_OUTCOME_COLUMNS = ("m_lr_ratio", "m_2nd_ratio", "a", "b", "c", "b_a", "c_a", "shape_class",
                          "hit_and_run", "n_lr", "waist_ratio", "axes_averaged",
                          "m_lr_total_ratio", "m_2nd_total_ratio", "lr_impactor_fraction",
                          "second_impactor_fraction", "impactor_in_lr_fraction",
                          "impactor_in_2nd_fraction", "spin_period", "spin_rate",
                          "spin_axis_angle", "m_bound_ratio", "m_bound_total_ratio")


def _connect_readonly(path: Path) -> sqlite3.Connection:
    """A connection that cannot write ``path``: ``mode=ro`` and ``query_only``. A catalogue in
    WAL mode whose folder cannot be written (a read-only copy) needs SQLite's ``immutable``
    flag to be opened at all; it is used only then."""
    _refuse_folder(path)
    if not path.is_file():
        raise FileNotFoundError(f"no catalogue at {path} (run something first, or pyexp catalog rebuild)")
    uri = path.resolve().as_uri()
    last = None
    for flags in ("mode=ro", "mode=ro&immutable=1"):
        try:
            conn = sqlite3.connect(f"{uri}?{flags}", uri=True)
            conn.execute("PRAGMA query_only = ON")
            tables = {r[0] for r in conn.execute("SELECT name FROM sqlite_master WHERE type = 'table'")}
        except sqlite3.DatabaseError as exc:
            last = exc
            continue
        if missing := [t for t in ("runs", "outcomes") if t not in tables]:
            # an empty file (a copy cut short, a `touch`) is a valid database without tables
            conn.close()
            raise CatalogueDamaged(_damaged_message(path, f"it has no table {' or '.join(missing)}"))
        return conn
    if _is_damage(last):
        raise CatalogueDamaged(_damaged_message(path, last)) from last
    raise ValueError(f"the catalogue {path} cannot be read ({last}); it is an index of the run "
                     "directories: `pyexp catalog rebuild` (after moving it aside) makes it again")


def _is_damage(exc: BaseException) -> bool:
    """Whether a SQLite error says the file is no database or a damaged one (not: locked, no
    permission, disk full, which a retry or the user's fix of the cause cures)."""
    if not isinstance(exc, sqlite3.DatabaseError):
        return False
    code = getattr(exc, "sqlite_errorcode", None)
    if code is not None:
        return code & 0xFF in (sqlite3.SQLITE_CORRUPT, sqlite3.SQLITE_NOTADB)
    # no code: only the plain DatabaseError says "damaged"; ProgrammingError, InterfaceError
    # and the others are a bad statement or a bad use, not a bad file
    return type(exc) is sqlite3.DatabaseError


def _refuse_folder(path: Path) -> None:
    """CatalogueDamaged where the catalogue's path is a folder (SQLite says only "unable to open
    database file"): ``rebuild_at`` then moves it aside like a damaged file."""
    if path.is_dir():
        raise CatalogueDamaged(f"the catalogue {path} is a folder, not a SQLite file; move it "
                               f"aside (or run `pyexp catalog rebuild --workspace {path.parent}`, "
                               "which does, and makes the catalogue again from the run directories)")


def _damaged_message(path: Path, detail) -> str:
    return (f"the catalogue {path} cannot be read: it is not a SQLite database, or a damaged one "
            f"({detail}); it is only an index of the run directories, so nothing is lost: move it "
            f"aside and run `pyexp catalog rebuild --workspace {path.parent}`")


@contextlib.contextmanager
def _damage_named(path: Path):
    """Turns SQLite's "file is not a database" / "malformed" met after the opening (a page
    the opening did not read) into CatalogueDamaged naming the file."""
    try:
        yield
    except sqlite3.DatabaseError as exc:
        if _is_damage(exc):
            raise CatalogueDamaged(_damaged_message(path, exc)) from exc
        raise


def _is_locked(exc: sqlite3.OperationalError) -> bool:
    code = getattr(exc, "sqlite_errorcode", None)
    if code is not None:
        return code & 0xFF in (sqlite3.SQLITE_BUSY, sqlite3.SQLITE_LOCKED)
    return "locked" in str(exc) or "busy" in str(exc)


def _connect_writer(path: Path) -> tuple:
    """(a read-write connection to ``path`` with its schema set up (created if new, columns
    added if old, WAL), whether this call made the runs table): CatalogueDamaged if the file
    is no SQLite database or a damaged one; safe when several processes do it at the same
    moment (one of them makes the table)."""
    # the busy timeout makes this connection wait for another process's write transaction
    # (a run saving its status, another writer setting the schema up) instead of failing
    conn = sqlite3.connect(str(path), timeout=BUSY_TIMEOUT_S)
    try:
        pause = _SETUP_PAUSE_S
        for attempt in range(1, _SETUP_ATTEMPTS + 1):
            try:
                created = _set_up_schema(conn)
                break
            except sqlite3.OperationalError as exc:
                if not _is_locked(exc):
                    raise
                if attempt == _SETUP_ATTEMPTS:
                    raise CatalogueBusy(
                        f"the catalogue {path} stayed locked by other processes through "
                        f"{_SETUP_ATTEMPTS} attempts of {BUSY_TIMEOUT_S:g} s each ({exc}); "
                        "is a process hanging on it (fuser, lsof)?") from exc
                # jittered, growing pause: processes started together do not retry together
                time.sleep(pause * random.uniform(0.5, 1.5))
                pause *= 2
    except sqlite3.DatabaseError as exc:
        conn.close()
        if _is_damage(exc):
            raise CatalogueDamaged(_damaged_message(path, exc)) from exc
        raise
    except BaseException:
        conn.close()
        raise
    return conn, created


def _set_up_schema(conn: sqlite3.Connection) -> bool:
    """WAL (switched only when not already: the switch needs the file to itself), then both
    tables, the index and any missing columns in one IMMEDIATE transaction: it takes the write
    lock before looking at the schema, so two processes never both find a table missing (and
    the second one's CREATE never fails), and the busy timeout, not an error, is what a second
    writer meets. A file that is no database fails here, on its first page; a damaged one
    further in on ``quick_check``."""
    if conn.execute("PRAGMA journal_mode").fetchone()[0].lower() != "wal":
        conn.execute("PRAGMA journal_mode=WAL")
    problems = [row[0] for row in conn.execute("PRAGMA quick_check")]
    if problems != ["ok"]:
        raise sqlite3.DatabaseError("; ".join(problems[:3]))
    db = sqlite_utils.Database(conn, recursive_triggers=False, execute_plugins=False)
    conn.execute("BEGIN IMMEDIATE")
    try:
        created = not conn.execute("SELECT count(*) FROM sqlite_master WHERE type = 'table' "
                                   "AND name = 'runs'").fetchone()[0]
        conn.execute(db.create_table_sql("runs", RUN_COLUMNS, pk="run_id", if_not_exists=True))
        conn.execute(db.create_table_sql("outcomes", OUTCOME_COLUMNS, pk=("run_id", "t"),
                                         if_not_exists=True))
        conn.execute('CREATE INDEX IF NOT EXISTS "idx_outcomes_run_id" ON "outcomes" ("run_id")')
        _add_missing_columns(conn, "runs", RUN_COLUMNS)
        _add_missing_columns(conn, "outcomes", OUTCOME_COLUMNS)
        conn.commit()
    except BaseException:
        conn.rollback()
        raise
    return created
