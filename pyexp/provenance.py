"""Which code made a result: the version, git revision, compiler, flags and build options of
this installation (from ``pyexp._build_info``, written by meson at build time), and the format
version of the checkpoints it writes.

Every ``run.json``, snapshot (``/Code``), checkpoint and catalogue row records ``code_info()``.
Two builds are the same code when the digest of the sources that make results agrees
(``source_sha256``: the Fortran kernels, the Python package and the build definition, computed
at build time by ``pyexp/_write_build_info.py``; documentation, tests and data do not enter, and
no git is needed). A checkpoint written by other code is not resumed unless the user allows it
(``pyexp run --allow-code-change``): the new code may integrate differently, and a run whose
first half came from other physics could not be told apart from one that did not.
"""

from __future__ import annotations

import json

__all__ = ["CHECKPOINT_FORMAT", "checkpoint_attributes", "checkpoint_provenance", "code_info",
           "code_revision", "code_source", "revision_label", "same_code"]

#: Version of the checkpoint file layout (``/Checkpoint`` in pyexp.snapshots). Bump it whenever
#: a checkpoint written before could not be read back bit for bit by the new code.
#: 1: unversioned checkpoints before provenance (read as 1); 2: provenance and format recorded.
CHECKPOINT_FORMAT = 2


def code_info() -> dict:
    """The build of this installation: ``version``, ``git_revision`` (40 hex digits, or
    "unknown" outside a git checkout), ``git_dirty`` (True when the tree had uncommitted changes
    to tracked files at build time, None when unknown), ``compiler``, ``flags``, ``buildtype``,
    ``optimization``, ``git_diff_sha256`` (of the uncommitted changes, "" when clean),
    ``source_sha256`` (of the sources that make results: what ``same_code`` compares),
    ``native`` (built with -march=native) and ``portable`` (-ffp-contract=off, no
    -march=native)."""
    try:
        from . import _build_info as b  # noqa: PLC0415 (written by meson)
    except ImportError:
        return {"version": "0+unknown", "git_revision": "unknown", "git_dirty": None,
                "compiler": "unknown", "flags": "unknown", "buildtype": "unknown",
                "optimization": "unknown", "git_diff_sha256": "", "source_sha256": "",
                "native": None, "portable": None}
    return {"version": b.VERSION, "git_revision": b.GIT_REVISION, "git_dirty": b.GIT_DIRTY,
            "compiler": b.FORTRAN_COMPILER, "flags": b.FORTRAN_FLAGS, "buildtype": b.BUILDTYPE,
            "optimization": b.OPTIMIZATION, "git_diff_sha256": b.GIT_DIFF_SHA256,
            "source_sha256": b.SOURCE_SHA256, "native": b.NATIVE, "portable": b.PORTABLE}


def revision_label(info: dict | None) -> str:
    """A short label of a ``code_info()`` dict: ``0.2.0+g1234abcd`` (``.dirty`` appended when the
    tree had uncommitted changes); "unknown" for a result that recorded no revision."""
    if not info or not info.get("git_revision"):
        return "unknown"
    rev = info["git_revision"]
    label = f"{info.get('version', '?')}+g{rev[:8]}" if rev != "unknown" else f"{info.get('version', '?')}+unknown"
    if info.get("git_dirty"):
        label += f".dirty{info.get('git_diff_sha256', '')[:8]}"
    return label


def code_revision() -> str:
    """``revision_label(code_info())``: what the catalogue's ``code_revision`` column holds."""
    return revision_label(code_info())


def same_code(recorded: dict | None, current: dict | None = None) -> bool:
    """Whether a result's recorded ``code_info()`` names the same code as ``current`` (default:
    this installation): the same ``source_sha256``, the digest of the sources that make results
    (so a commit of documentation or tests changes nothing, and a tree without git still
    resumes its own runs). A result that recorded no digest (made before provenance) is never
    the same. Compiler flags are not compared: they are recorded (a change of build within the
    same code is listed in run.json's ``code_changes``)."""
    current = current or code_info()
    digest = (recorded or {}).get("source_sha256")
    return bool(digest) and digest == current.get("source_sha256")


def code_source() -> str:
    """``code_info()["source_sha256"]``: what the catalogue's ``code_source`` column holds."""
    return code_info()["source_sha256"]


def checkpoint_provenance(path) -> tuple:
    """(format version, ``code_info()`` of the writer or None) of a checkpoint file. A
    checkpoint from before provenance (no ``format`` attribute on ``/Checkpoint``) is format 1
    with an unknown writer."""
    import h5py  # noqa: PLC0415

    with h5py.File(path, "r") as f:
        attrs = f["Checkpoint"].attrs if "Checkpoint" in f else {}
        fmt = int(attrs["format"]) if "format" in attrs else 1
        code = json.loads(attrs["code_json"]) if "code_json" in attrs else None
    return fmt, code


def checkpoint_attributes() -> dict:
    """What ``checkpoint_provenance`` reads, for the writer of ``/Checkpoint``."""
    return {"format": CHECKPOINT_FORMAT, "code_json": json.dumps(code_info())}
