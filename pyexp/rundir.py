"""The workspace and its run directories: where a run's files are, how they are written.

A workspace (``$PYEXP_WORKSPACE`` or ``./runs``, or any folder given) holds one directory per
run id and the catalogue ``catalog.sqlite``. A run directory ``WORKSPACE/RUN_ID/`` is the
source of truth of its run (the catalogue indexes it):

    config.toml, config.json   the fully resolved configuration (json: with run id and version)
    run.json                   status record: status, times, steps, wall time, error, the code
    conserved.csv              the conserved-quantity log, one row per chunk (SI)
    snapshots/snap_KKKK.hdf5   snapshots (SWIFT format) with their XDMF side files
    checkpoint.hdf5            the state to continue from, bit for bit
    outcomes.json              the outcome at each configured time
    .lock                      held (flock) by the process computing the run

Every file is written atomically (a temporary name, then a rename), so a run killed at any
moment leaves each file either as it was or complete.
"""

from __future__ import annotations

import json
import os
import re
from pathlib import Path

from .config import ConfigError

__all__ = ["workspace_path", "check_workspace", "atomic_write_text", "temporary_name", "is_temporary",
           "RunBusy", "RunDirectory",
           "find_run_dir", "done_record", "set_aside", "CONSERVED_COLUMNS", "CONSERVED_UNITS"]

CONSERVED_COLUMNS = ("t", "steps", "dt", "mass", "px", "py", "pz", "lx", "ly", "lz", "kinetic",
                     "internal", "elastic", "potential", "max_damage")
CONSERVED_UNITS = ("s", "1", "s", "kg", "kg m/s", "kg m/s", "kg m/s", "kg m^2/s", "kg m^2/s",
                   "kg m^2/s", "J", "J", "J", "J", "1")


def temporary_name(path: Path) -> Path:
    """The name a file is written under before it is renamed to ``path``: ``NAME.tmp.SUFFIX``."""
    return path.with_name(path.stem + ".tmp" + path.suffix)


def is_temporary(path) -> bool:
    """Whether ``path`` is a file still being written (or left by a killed writer)."""
    return ".tmp" in Path(path).name


class RunBusy(RuntimeError):
    """Another live process is running the same configuration."""


def workspace_path(workspace=None) -> Path:
    """The workspace folder: ``workspace``, else ``$PYEXP_WORKSPACE``, else ``./runs`` (an
    empty ``$PYEXP_WORKSPACE`` counts as unset, not as the working folder)."""
    return Path(workspace or os.environ.get("PYEXP_WORKSPACE") or "runs")


def check_workspace(workspace: Path) -> None:
    """Creates ``workspace`` if needed and proves it writable; ConfigError (bad input) if not."""
    workspace = Path(workspace)
    try:
        workspace.mkdir(parents=True, exist_ok=True)
        probe = workspace / f".write-test-{os.getpid()}"
        probe.write_text("")
        probe.unlink()
    except OSError as exc:
        raise ConfigError(f"workspace {workspace} is not writable: {exc.strerror or exc}") from exc


def atomic_write_text(path: Path, text: str) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


class RunDirectory:
    """The files of one run directory (``path``, named by the run id)."""

    def __init__(self, path):
        self.path = Path(path)
        self.record_path = self.path / "run.json"
        self.outcomes_path = self.path / "outcomes.json"
        self.conserved_path = self.path / "conserved.csv"
        self.checkpoint_path = self.path / "checkpoint.hdf5"
        self.snapshot_dir = self.path / "snapshots"

    @property
    def run_id(self) -> str:
        return self.path.name

    def create(self) -> None:
        self.snapshot_dir.mkdir(parents=True, exist_ok=True)

    def lock(self):
        """An exclusive lock on the run directory, held until the returned handle is closed
        (released when the process dies, even by kill -9). RunBusy if another process holds it."""
        import fcntl  # noqa: PLC0415

        handle = (self.path / ".lock").open("a+")
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError as exc:
            handle.close()
            raise RunBusy(f"run {self.run_id} is being computed by another process right now "
                          f"(lock {self.path / '.lock'})") from exc
        return handle

    # -- run.json and outcomes.json ------------------------------------------------------------
    def read_record(self) -> dict:
        """run.json ({} when there is none yet)."""
        return json.loads(self.record_path.read_text()) if self.record_path.exists() else {}

    def write_record(self, record: dict) -> None:
        atomic_write_text(self.record_path, json.dumps(record, indent=1))

    def read_outcomes(self) -> list:
        if not self.outcomes_path.exists():
            return []
        try:
            return json.loads(self.outcomes_path.read_text())
        except ValueError as exc:
            raise ValueError(f"{self.outcomes_path} cannot be read ({exc}); `pyexp run` of the "
                             "run's configuration sets it aside and computes the run again") from exc

    def write_outcomes(self, outcomes: list) -> None:
        atomic_write_text(self.outcomes_path, json.dumps(outcomes, indent=1))

    def write_config(self, toml_text: str, resolved: dict) -> None:
        atomic_write_text(self.path / "config.toml", toml_text)
        atomic_write_text(self.path / "config.json", json.dumps(resolved, indent=1))

    def read_config(self) -> dict:
        path = self.path / "config.json"
        try:
            return json.loads(path.read_text())
        except ValueError as exc:
            raise ValueError(f"{path} cannot be read ({exc}); it is rewritten when the run's "
                             "configuration is run again") from exc

    def damage(self) -> list:
        """What cannot be read of run.json, outcomes.json and checkpoint.hdf5 (a killed disk, a
        truncated copy): one line per damaged file, naming it."""
        found = [_damage_of_json(self.record_path), _damage_of_json(self.outcomes_path),
                 _damage_of_checkpoint(self.checkpoint_path)]
        return [d for d in found if d]

    def set_aside_for_restart(self) -> list:
        """Sets aside the damaged files and the checkpoint (whose outcomes and log would be
        lost with a damaged outcomes.json or run.json), so that the run is computed again from
        its initial conditions: the same numbers, since a run is deterministic. Returns the
        files moved, as (old, new) pairs."""
        moved = []
        damaged = self.damage()
        for path in (self.record_path, self.outcomes_path, self.checkpoint_path):
            if path.exists() and (any(str(path) in d for d in damaged) or path == self.checkpoint_path):
                moved.append((path, set_aside(path)))
        return moved

    # -- snapshots -------------------------------------------------------------------------------
    def snapshot_path(self, k: int) -> Path:
        return self.snapshot_dir / f"snap_{k:04d}.hdf5"

    def snapshots(self) -> list:
        """The complete snapshots, in order (files still being written are left out)."""
        return sorted(p for p in self.snapshot_dir.glob("snap_*.hdf5") if not is_temporary(p))

    # -- conserved.csv ---------------------------------------------------------------------------
    def start_conserved(self) -> None:
        atomic_write_text(self.conserved_path, "# units: " + ", ".join(CONSERVED_UNITS) + "\n"
                          + ",".join(CONSERVED_COLUMNS) + "\n")

    def append_conserved(self, row) -> None:
        with self.conserved_path.open("a") as f:
            f.write(",".join(repr(float(v)) for v in row) + "\n")

    def truncate_conserved(self, t_max: float) -> None:
        """Drops log rows written after the checkpoint being resumed from (a killed run's tail)."""
        if not self.conserved_path.exists():
            return
        lines = self.conserved_path.read_text(errors="replace").splitlines(keepends=True)
        keep = [ln for ln in lines if ln.startswith(("#", "t,")) or _time_of_row(ln) <= t_max]
        atomic_write_text(self.conserved_path, "".join(keep))


def _time_of_row(line: str) -> float:
    """The time of a conserved.csv row; +inf for a row that cannot be read (the torn last line
    of a killed write, a damaged file), so that it is dropped with the rows past a checkpoint."""
    cells = line.split(",")
    try:
        values = [float(c) for c in cells]          # every cell a number, or the row is torn
    except ValueError:
        return float("inf")
    return values[0] if len(values) == len(CONSERVED_COLUMNS) else float("inf")


def _damage_of_json(path: Path) -> str | None:
    if not path.exists():
        return None
    try:
        json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        return f"{path} cannot be read ({exc})"
    return None


def _damage_of_checkpoint(path: Path) -> str | None:
    if not path.exists():
        return None
    import h5py  # noqa: PLC0415

    try:
        with h5py.File(path, "r") as f:
            f["Checkpoint"].attrs["t"]
            f["PartType0/Coordinates"].shape
    except (OSError, KeyError, ValueError) as exc:
        return f"{path} cannot be read ({exc})"
    return None


def set_aside(path: Path) -> Path:
    """Renames a damaged file to ``NAME.damaged-YYYYMMDDTHHMMSS`` (UTC) beside it, ``-2``,
    ``-3`` ... where that is taken: nothing is deleted or overwritten. Returns the new name."""
    from datetime import datetime, timezone  # noqa: PLC0415

    stamp = datetime.now(timezone.utc).strftime("%Y%m%dT%H%M%S")
    target, k = path.with_name(f"{path.name}.damaged-{stamp}"), 1
    while target.exists():
        k += 1
        target = path.with_name(f"{path.name}.damaged-{stamp}-{k}")
    os.rename(path, target)
    return target


def done_record(run_dir: Path):
    """(run.json record, outcomes) of a run directory whose run is done, else None."""
    rd = RunDirectory(run_dir)
    if not rd.record_path.exists():
        return None
    try:
        record = rd.read_record()
    except ValueError:                  # damaged: not done (a run sets it aside and recomputes)
        return None
    if record.get("status") != "done":
        return None
    try:
        return record, rd.read_outcomes()
    except ValueError:
        return None


def find_run_dir(run, workspace=None) -> Path:
    """The directory of run id ``run`` (or a unique prefix of one) in the workspace. Anything
    but hex digits is a ValueError, so that no path or glob pattern reaches outside it."""
    ws = workspace_path(workspace)
    if not re.fullmatch(r"[0-9a-fA-F]{1,16}", str(run)):
        raise ValueError(f"run {run!r} is not a run id (16 hex digits, or the first few of them)")
    run = str(run).lower()                      # run ids are written in lower case
    exact = ws / run
    if (exact / "run.json").exists():
        return exact
    matches = [p.parent for p in ws.glob(f"{run}*/run.json")] if run else []
    if len(matches) != 1:
        raise FileNotFoundError(f"no run {run!r} in {ws}" if not matches else
                                f"run id prefix {run!r} is ambiguous in {ws}")
    return matches[0]
