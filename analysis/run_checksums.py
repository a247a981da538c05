"""Checksums of what a run computed, to show that a change of the code left the numbers alone.

    python analysis/run_checksums.py WORKSPACE/RUN_ID [WORKSPACE/RUN_ID ...]

Prints, per run directory, the sha256 (16 hex digits) of every dataset of every snapshot and of
the checkpoint (the /Code and /Parameters provenance left out: they name the build), and of
outcomes.json and conserved.csv (every chunk's conserved quantities, to 17 digits: the whole
trajectory). Two builds gave the same numbers when `diff` of their outputs is empty.

The references used for refactorings (one run each, in a fresh workspace, 2 threads):

    pyexp run --quiet --threads 2 --workspace WS --v-imp 200 --theta 15 --n 2000 --t-end 3000 --snapshots 3
    pyexp run --quiet --threads 2 --workspace WS --v-imp 200 --theta 15 --n 2000 --t-end 100000 \\
        --snapshots 21 --set early_stop.enabled=true --set late_phase.enabled=true
"""

import hashlib
import json
import sys
from pathlib import Path

import h5py
import numpy as np


def hdf5_digest(path: Path) -> str:
    digest = hashlib.sha256()
    with h5py.File(path, "r") as f:
        def visit(name, obj):
            if isinstance(obj, h5py.Dataset) and not name.startswith(("Code", "Parameters")):
                digest.update(name.encode())
                digest.update(np.ascontiguousarray(obj[()]).tobytes())
        f.visititems(visit)
    return digest.hexdigest()[:16]


def checksums(run_dir: Path) -> list:
    lines = []
    for snap in sorted(run_dir.glob("snapshots/snap_*.hdf5")):
        if ".tmp" in snap.name:
            continue
        with h5py.File(snap, "r") as f:
            t = float(np.ravel(f["Header"].attrs["Time"])[0])
        lines.append(f"{snap.name} t={t!r} {hdf5_digest(snap)}")
    if (run_dir / "checkpoint.hdf5").exists():
        lines.append(f"checkpoint {hdf5_digest(run_dir / 'checkpoint.hdf5')}")
    for name in ("outcomes.json", "conserved.csv"):
        if (run_dir / name).exists():
            lines.append(f"{name} {hashlib.sha256((run_dir / name).read_bytes()).hexdigest()[:16]}")
    record = json.loads((run_dir / "run.json").read_text())
    lines.append(f"steps {record.get('steps')} | scheme: {record.get('scheme')} | "
                 f"stop: {record.get('stop_reason')}")
    return lines


if __name__ == "__main__":
    if len(sys.argv) < 2:
        raise SystemExit(__doc__)
    for arg in sys.argv[1:]:
        print(f"== {Path(arg).name}")
        print("\n".join(checksums(Path(arg))))
