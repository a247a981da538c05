"""The atlas's committed run records (analysis/atlas/records/) agree with its committed table
(atlas.csv): every class the table gives at every N is that of a recorded, finished run, with
the same M_lr/M_target, b/a and c/a to the last digit, so a fresh clone that restores the
records (make_atlas.sh, step restore) has the runs behind every number of the atlas."""

import csv
import json
import math
from pathlib import Path

import pytest

from pyexp import archive

ATLAS = Path(__file__).resolve().parents[1] / "analysis" / "atlas"
RECORDS = sorted((ATLAS / "records").glob("*.json.gz"))


def _final_outcome(files: dict) -> dict:
    outcomes = json.loads(files.get("outcomes.json", "[]"))
    return max(outcomes, key=lambda o: o["t"]) if outcomes else {}


@pytest.mark.skipif(not RECORDS, reason="no run records committed yet")
def test_every_committed_record_is_a_readable_finished_run():
    for path in RECORDS:
        files = archive.read_record(path)          # raises, naming the file, where it is not
        assert json.loads(files["run.json"])["status"] == "done", path


@pytest.mark.skipif(not RECORDS, reason="no run records committed yet")
def test_every_class_of_the_atlas_table_is_that_of_its_recorded_run():
    recorded = {p.name[: -len(".json.gz")]: p for p in RECORDS}
    with (ATLAS / "atlas.csv").open() as f:
        rows = list(csv.DictReader(f))
    ladder = sorted({int(k[len("class_"):]) for k in rows[0] if k.startswith("class_")})
    checked = 0
    for row in rows:
        for n in ladder:
            if not row[f"class_{n}"]:
                continue
            rid = row[f"run_id_{n}"]
            where = f"{row['v_imp']} m/s, {row['theta_imp']} deg, N = {n} ({rid})"
            assert rid in recorded, f"{where}: in atlas.csv, but no record in records/"
            final = _final_outcome(archive.read_record(recorded[rid]))
            assert final.get("shape_class") == row[f"class_{n}"], where
            for key in ("m_lr_ratio", "b_a", "c_a"):     # empty: none (a super-catastrophic
                table = row[f"{key}_{n}"]                  # remnant below MIN_MASS_FOR_AXES
                value = final.get(key)                     # has none: NaN in outcomes.json)
                value = None if value is None or math.isnan(value) else value
                assert (float(table) if table else None) == value, f"{where}: {key}"
            checked += 1
    assert checked > 0
