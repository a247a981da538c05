"""The run catalogue: SQLite (WAL mode) written through sqlite-utils, schema of
``catalog/runs-schema.md`` (tables ``runs`` and ``outcomes``).

The run directory is the source of truth (``run.json`` and ``outcomes.json`` in it); the
catalogue is an index that ``rebuild`` recreates from the run directories. Every status change is
one transaction. Only one process writes at a time per run (the client of a sweep, or the
process of a single run); WAL lets readers query while a run writes.
"""

from __future__ import annotations

import csv
import json
import sqlite3
import math
from pathlib import Path

import sqlite_utils

__all__ = ["Catalogue", "RUN_COLUMNS", "OUTCOME_COLUMNS", "STATUSES", "row_of_record"]

STATUSES = ("queued", "running", "interrupted", "done", "failed")

RUN_COLUMNS = {
    "run_id": str, "status": str, "v_imp": float, "theta_imp": float, "n_particles": int,
    "n_requested": int, "m_target": float,
    "radius": float, "material": str, "friction_angle": float, "t_end": float, "seed": int,
    "code_version": str, "code_revision": str, "code_source": str, "code_build": str, "setup_revision": int, "allow_code_change": int,
    "created_at": str, "finished_at": str, "wall_seconds": float,
    "steps": int, "t": float, "threads": int, "host": str, "run_dir": str, "error": str,
    "max_damage_at_contact": float, "scheme": str, "stop_reason": str, "config_json": str,
}

OUTCOME_COLUMNS = {
    "run_id": str, "t": float, "m_lr_ratio": float, "m_2nd_ratio": float, "a": float, "b": float,
    "c": float, "b_a": float, "c_a": float, "shape_class": str, "hit_and_run": int, "n_lr": int,
    "caliper_a": float, "caliper_b": float, "caliper_c": float, "caliper_b_a": float,
    "caliper_c_a": float, "waist_ratio": float,
}


def row_of_record(record: dict) -> dict:
    """The ``runs`` row of a run directory's ``run.json`` record: its catalogue columns, with
    the ``code`` provenance dict summarised as ``code_build`` (compiler, flags, build type,
    native/portable) beside ``code_revision``."""
    row = {k: v for k, v in record.items() if k in RUN_COLUMNS}
    code = record.get("code")
    if isinstance(code, dict):
        row["code_source"] = code.get("source_sha256")
        row["code_build"] = json.dumps({k: code.get(k) for k in
                                        ("compiler", "flags", "buildtype", "native", "portable")})
    if "allow_code_change" in row:
        row["allow_code_change"] = int(bool(row["allow_code_change"]))
    return row


def _add_missing_columns(table, columns: dict) -> None:
    """Adds the columns a catalogue made by an older version lacks, each with its type
    (sqlite-utils' add_missing_columns would make them BLOB)."""
    have = set(table.columns_dict)
    for name, kind in columns.items():
        if name not in have:
            table.add_column(name, kind)


def _clean(row: dict) -> dict:
    # NaN (not measured) is stored as NULL
    return {k: (None if isinstance(v, float) and math.isnan(v) else v) for k, v in row.items()}


class Catalogue:
    """The catalogue of a workspace (``WORKSPACE/catalog.sqlite``)."""

    def __init__(self, path):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.db = sqlite_utils.Database(self.path)
        self.db.enable_wal()
        if "runs" not in self.db.table_names():
            self.db["runs"].create(RUN_COLUMNS, pk="run_id")
        else:
            _add_missing_columns(self.db["runs"], RUN_COLUMNS)
        if "outcomes" not in self.db.table_names():
            self.db["outcomes"].create(OUTCOME_COLUMNS, pk=("run_id", "t"))
            self.db["outcomes"].create_index(["run_id"])
        else:
            _add_missing_columns(self.db["outcomes"], OUTCOME_COLUMNS)

    def close(self):
        self.db.close()

    def upsert_run(self, row: dict) -> None:
        """Inserts or updates a run's row (one transaction)."""
        if "status" in row and row["status"] not in STATUSES:
            raise ValueError(f"status = {row['status']!r} must be one of {', '.join(STATUSES)}")
        unknown = set(row) - set(RUN_COLUMNS)
        if unknown:
            raise ValueError(f"unknown catalogue columns: {', '.join(sorted(unknown))}")
        with self.db.conn:
            self.db["runs"].upsert(_clean(row), pk="run_id")

    def set_outcomes(self, run_id: str, outcomes: list) -> None:
        """Replaces a run's outcomes (a list of dicts with ``t``) in one transaction."""
        with self.db.conn:
            self.db.execute("DELETE FROM outcomes WHERE run_id = ?", [run_id])
            rows = [_clean({k: v for k, v in dict(o, run_id=run_id).items() if k in OUTCOME_COLUMNS})
                    for o in outcomes]
            for r in rows:
                r["hit_and_run"] = int(bool(r.get("hit_and_run")))
            if rows:
                self.db["outcomes"].insert_all(rows, pk=("run_id", "t"))

    def run(self, run_id: str) -> dict | None:
        rows = list(self.db.query("SELECT * FROM runs WHERE run_id = ?", [run_id]))
        return rows[0] if rows else None

    def runs(self, where: str | None = None, params=None) -> list:
        sql = "SELECT * FROM runs" + (f" WHERE {where}" if where else "") + " ORDER BY created_at"
        return list(self.db.query(sql, params or []))

    def outcomes(self, run_id: str) -> list:
        return list(self.db.query("SELECT * FROM outcomes WHERE run_id = ? ORDER BY t", [run_id]))

    def query(self, sql: str, params=None) -> list:
        return list(self.db.query(sql, params or []))

    def final_table(self) -> list:
        """One row per run: its parameters, how far it got and with which scheme (``t``: the
        simulated time reached, s; ``stop_reason``: why it stopped, e.g. the early stop, before
        ``t_end``), and its outcome at the latest measured time."""
        return self.query(
            "SELECT r.run_id, r.status, r.v_imp, r.theta_imp, r.n_particles, r.n_requested,"
            " r.m_target, r.radius, r.material,"
            " r.friction_angle, r.t_end, r.t, r.scheme, r.stop_reason, r.seed, r.steps,"
            " r.wall_seconds, r.threads, r.code_version, r.code_revision, r.code_source,"
            " r.max_damage_at_contact, o.t AS outcome_t, o.m_lr_ratio, o.m_2nd_ratio, o.a, o.b,"
            " o.c, o.b_a, o.c_a, o.shape_class, o.hit_and_run, o.n_lr, o.waist_ratio FROM runs r"
            " LEFT JOIN outcomes o ON o.run_id = r.run_id"
            " AND o.t = (SELECT MAX(t) FROM outcomes WHERE run_id = r.run_id)"
            " ORDER BY r.v_imp, r.theta_imp, r.n_particles, r.seed")

    def final_rows(self, where: str | None = None, **equal) -> list:
        """The ``final_table`` rows of the runs that satisfy the SQL condition ``where`` on the
        runs table and have the column values ``equal`` (None: any value); ValueError naming a
        bad condition or column."""
        unknown = set(equal) - set(RUN_COLUMNS)
        if unknown:
            raise ValueError(f"unknown catalogue columns: {', '.join(sorted(unknown))}")
        conditions = [f"({where})"] if where else []
        params = []
        for column, value in equal.items():
            if value is not None:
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
            matches = self.query("SELECT run_id FROM runs WHERE run_id LIKE ?", [run + "%"])
            row = self.run(matches[0]["run_id"]) if len(matches) == 1 else None
        return row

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
        ``run.json``); returns the number of runs found."""
        records = []
        for record_path in sorted(Path(workspace).glob("*/run.json")):
            try:
                record = json.loads(record_path.read_text())
            except (OSError, json.JSONDecodeError):
                continue
            outcomes_path = record_path.with_name("outcomes.json")
            outcomes = json.loads(outcomes_path.read_text()) if outcomes_path.exists() else []
            records.append((record, outcomes))
        with self.db.conn:
            self.db.execute("DELETE FROM outcomes")
            self.db.execute("DELETE FROM runs")
        for record, outcomes in records:
            self.upsert_run(row_of_record(record))
            self.set_outcomes(record["run_id"], outcomes)
        return len(records)
