"""Run records kept outside the workspace, so that finished runs outlive it.

A workspace lives on one machine: a new machine, or a deleted folder, loses every run in it,
and a sweep of hours starts again from nothing. A *run record* is the light part of a finished
run's directory (``rundir``), one compressed file per run, small enough to commit beside the
tables made from it (a 2000-particle run to 1e5 s: ~70 KB, most of it the conserved-quantity
log; the 270 runs of an atlas at 2000 and 4000 particles: ~20 MB):

    DIR/RUN_ID.json.gz   {"format": RECORD_FORMAT, "run_id": ..., "files": {NAME: text}}
                         for the run directory's config.toml, config.json, run.json,
                         outcomes.json and conserved.csv

The snapshots and the checkpoint (MBs each) are not kept. ``restore`` writes those files into
``WORKSPACE/RUN_ID/`` of every record whose run the workspace lacks; the run is then done as far
as a sweep, ``pyexp atlas``, the catalogue and every table or figure from them are concerned,
and a figure that needs its snapshots (``pyexp plot snapshot | sequence``) says it has none.
The restored ``run.json`` is the recorded one with two changes, both named in it: ``run_dir``
is where it now is, and ``restored_from`` gives the record, the run directory it was saved
from and when it was restored. Nothing else is changed: the code revision, the wall time and the
outcomes are those of the machine that computed the run. Like any run made by an earlier
code revision, a restored run counts as done (``simulation.is_stale``: kept, not computed
again, unless a sweep is asked to ``--recompute-stale``).

Saving a restored run undoes those two changes, so its record stays the one it was restored
from, and saving again, on this machine or another, leaves the committed records as they are
(compared by content, not by gzip bytes). A run computed again where its record was not
restored differs from it in the last bits (another processor) and in its wall time: its record
is kept, and named, unless the caller asks to replace it.

A sweep given a records folder (``pyexp atlas run --records DIR``) saves each run's record as
the run finishes, so a workspace lost mid-sweep loses only the runs in flight, once the folder
is committed.

What a record does not keep: runs that had not finished. So a lost workspace loses its
unfinished runs' progress, and the wall time they had spent (``pyexp atlas``'s refinement
budget counts only what the workspace and the records hold).
"""

from __future__ import annotations

import gzip
import json
import os
import re
import shutil
import zlib
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path

from .rundir import RunDirectory, atomic_write_text, done_record, temporary_name

__all__ = ["RECORD_FORMAT", "RECORD_FILES", "SaveReport", "RestoreReport", "save", "save_run",
           "restore", "read_record"]

#: the format named in every record; a record of another format is refused, not guessed at
RECORD_FORMAT = "pyexp run record 1"
#: the files of a run directory a record keeps (outcomes.json and conserved.csv may be absent)
RECORD_FILES = ("config.toml", "config.json", "run.json", "outcomes.json", "conserved.csv")
_SUFFIX = ".json.gz"
#: a run id (``config.run_id``): the only names of run directories a record is made of
_RUN_ID = re.compile(r"[0-9a-f]{16}")
#: where restore builds a run directory before renaming it into place (never a run id)
BUILDING = ".restoring"


@dataclass
class SaveReport:
    written: list = field(default_factory=list)      # run ids whose record is new or changed
    unchanged: list = field(default_factory=list)    # run ids whose record was already this
    unfinished: list = field(default_factory=list)   # run directories not done: no record
    differs: list = field(default_factory=list)      # run ids whose record is kept, though
    #                                                  the run here has other content


@dataclass
class RestoreReport:
    restored: list = field(default_factory=list)     # run ids written into the workspace
    present: list = field(default_factory=list)      # run ids the workspace already has
    unreadable: list = field(default_factory=list)   # "FILE: why" of records that were refused


def _as_recorded(run_json: str) -> str:
    """A run.json as its record has it: a restored run's own run_dir, no restored_from."""
    record = json.loads(run_json)
    restored = record.pop("restored_from", None)
    if not isinstance(restored, dict):
        return run_json
    record["run_dir"] = restored.get("run_dir")
    return json.dumps(record, indent=1)


def _record_of(run_dir: Path) -> dict:
    files = {name: (run_dir / name).read_text(encoding="utf-8") for name in RECORD_FILES
             if (run_dir / name).exists()}
    files["run.json"] = _as_recorded(files["run.json"])
    return {"format": RECORD_FORMAT, "run_id": run_dir.name, "files": files}


def _encoded(record: dict) -> bytes:
    return gzip.compress(json.dumps(record, sort_keys=True, indent=0).encode("utf-8"), mtime=0)


def _content(path: Path):
    try:
        return json.loads(gzip.decompress(path.read_bytes()))
    except (OSError, EOFError, ValueError, zlib.error):
        return None


def save_run(run_dir, directory, replace: bool = False) -> str:
    """Writes the record of the run in ``run_dir`` into ``directory`` (made if needed),
    atomically; returns what was done: ``written`` (new), ``unchanged``, ``unfinished`` (not
    done: no record) or, where a record of the run is there with other content (the run was
    computed again), ``differs`` (the record is kept) or, with ``replace``, ``replaced``."""
    run_dir, directory = Path(run_dir), Path(directory)
    if done_record(run_dir) is None:
        return "unfinished"
    record = _record_of(run_dir)
    target = directory / (run_dir.name + _SUFFIX)
    state = "written"
    if target.exists():
        content = _content(target)
        if content == record:
            return "unchanged"
        if content is not None and not replace:
            return "differs"
        state = "replaced"             # asked to, or the record there cannot be read
    directory.mkdir(parents=True, exist_ok=True)
    tmp = temporary_name(target)
    tmp.write_bytes(_encoded(record))
    os.replace(tmp, target)
    return state


def save(workspace, directory, replace: bool = False) -> SaveReport:
    """Writes the record of every done run under ``workspace`` into ``directory`` where it is
    new (``save_run``; a record whose run differs is kept unless ``replace``)."""
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    report = SaveReport()
    for record_path in sorted(Path(workspace).glob("*/run.json")):
        run_dir = record_path.parent
        if not _RUN_ID.fullmatch(run_dir.name):
            continue
        state = save_run(run_dir, directory, replace)
        {"written": report.written, "replaced": report.written, "unchanged": report.unchanged,
         "unfinished": report.unfinished, "differs": report.differs}[state].append(run_dir.name)
    return report


def read_record(path) -> dict:
    """The files of one record, {NAME: text}; ValueError naming what is wrong with it."""
    path = Path(path)
    try:
        record = json.loads(gzip.decompress(path.read_bytes()))
    except (EOFError, ValueError, zlib.error, gzip.BadGzipFile) as exc:
        raise ValueError(f"{path}: not a readable run record ({exc})") from None
    if not isinstance(record, dict) or record.get("format") != RECORD_FORMAT:
        found = record.get("format") if isinstance(record, dict) else None
        raise ValueError(f"{path}: format {found!r} is not {RECORD_FORMAT!r}")
    files, run_id = record.get("files"), record.get("run_id")
    if not isinstance(run_id, str) or run_id + _SUFFIX != path.name or not _RUN_ID.fullmatch(run_id):
        raise ValueError(f"{path}: holds run {run_id!r}, not the one its name gives")
    if not isinstance(files, dict) or "run.json" not in files or "config.json" not in files:
        raise ValueError(f"{path}: has no run.json or config.json")
    if set(files) - set(RECORD_FILES) or not all(isinstance(t, str) for t in files.values()):
        raise ValueError(f"{path}: holds files other than {', '.join(RECORD_FILES)}, or not as text")
    try:
        status = json.loads(files["run.json"]).get("status")
        config_id = json.loads(files["config.json"]).get("run_id")
        outcomes = json.loads(files.get("outcomes.json", "[]"))
    except (ValueError, AttributeError) as exc:
        raise ValueError(f"{path}: a JSON file in it cannot be read ({exc})") from None
    if status != "done":
        raise ValueError(f"{path}: its run's status is {status!r}, not 'done'")
    if config_id != run_id:
        raise ValueError(f"{path}: its config.json is of run {config_id!r}, not {run_id!r}")
    if not isinstance(outcomes, list):
        raise ValueError(f"{path}: its outcomes.json is not a list of outcomes")
    return files


def restore(directory, workspace, on_restored=None) -> RestoreReport:
    """Writes every record in ``directory`` whose run ``workspace`` lacks into a run directory
    of its own (built under ``WORKSPACE/.restoring/``, then renamed into place, so that a kill
    leaves no half run among the runs). ``on_restored(run_directory)`` is called for each
    (the catalogue's upsert). A run directory already in the workspace is kept as it is,
    whatever its state: it may be newer than the record, or running."""
    directory, workspace = Path(directory), Path(workspace)
    if not directory.is_dir():
        raise FileNotFoundError(f"no run-record folder {directory}")
    workspace.mkdir(parents=True, exist_ok=True)
    report = RestoreReport()
    for path in sorted(directory.glob("*" + _SUFFIX)):
        try:
            files = read_record(path)
        except ValueError as exc:
            report.unreadable.append(str(exc))
            continue
        run_id = path.name[: -len(_SUFFIX)]
        target = workspace / run_id
        if target.exists() or not _write_run_dir(files, path, target):
            report.present.append(run_id)
            continue
        report.restored.append(run_id)
        if on_restored is not None:
            on_restored(target)
    return report


def _write_run_dir(files: dict, source: Path, target: Path) -> bool:
    """The run directory ``target`` made from a record's files; False where a run of the same
    configuration made it meanwhile (it is kept)."""
    building = target.parent / BUILDING / f"{target.name}-{os.getpid()}"
    shutil.rmtree(building, ignore_errors=True)
    building.mkdir(parents=True)
    try:
        record = json.loads(files["run.json"])
        record["restored_from"] = {"record": str(source.resolve()),
                                   "run_dir": record.get("run_dir"),
                                   "at": datetime.now(timezone.utc).isoformat(timespec="seconds")}
        record["run_dir"] = str(target.resolve())
        for name, text in files.items():
            if name != "run.json":
                atomic_write_text(building / name, text)
        RunDirectory(building).write_record(record)
        # a directory renamed onto an existing one fails unless that one is empty; a run
        # makes its directory and its lock file at once, so an empty one is no run's
        if target.exists() and any(target.iterdir()):
            return False
        os.rename(building, target)
        return True
    except OSError:
        if target.exists() and any(target.iterdir()):
            return False
        raise
    finally:
        shutil.rmtree(building, ignore_errors=True)
        try:
            building.parent.rmdir()
        except OSError:
            pass                                    # another restore builds there too
