"""Writes pyexp/_build_info.py from its template at build time (meson.build runs it at every
build; not installed).

    python _write_build_info.py TEMPLATE OUTPUT SOURCE_ROOT KEY=VALUE ...

The version and build options come as KEY=VALUE arguments; this adds the git revision of the
source tree, whether tracked files had uncommitted changes, a digest of those changes (so two
dirty builds can be told apart), and SOURCE_SHA256, a digest of the files that make the
results (RESULT_SOURCES: the Fortran kernels, the Python package, the build definition), which
needs no git and ignores documentation and tests: it decides whether two builds are the same
code (pyexp.provenance.same_code). git runs with --no-optional-locks: a build, which an
editable install runs at every import, never holds .git/index.lock while the user commits.
The output is rewritten only when its content changes."""

import hashlib
import os
import pathlib
import subprocess
import sys

#: what makes a result, relative to the source root (glob patterns)
RESULT_SOURCES = ("fortran/*.f90", "fortran/f2cmap", "pyexp/**/*.py", "meson.build", "meson.options")


def source_digest(source_root) -> str:
    """sha256 (16 hex digits) over the names and bytes of RESULT_SOURCES, in sorted order."""
    root = pathlib.Path(source_root)
    digest = hashlib.sha256()
    for path in sorted({p for pattern in RESULT_SOURCES for p in root.glob(pattern)}):
        digest.update(path.relative_to(root).as_posix().encode() + b"\0")
        digest.update(path.read_bytes() + b"\0")
    return digest.hexdigest()[:16]


def git(source_root, *args):
    """git's output, or None outside a checkout or without git."""
    try:
        return subprocess.run(["git", "--no-optional-locks", "-C", source_root, *args],
                              capture_output=True, text=True, check=True, timeout=30).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return None


def main(argv):
    template, output, source_root = argv[:3]
    values = dict(arg.split("=", 1) for arg in argv[3:])
    revision = git(source_root, "rev-parse", "HEAD")
    status = git(source_root, "status", "--porcelain", "--untracked-files=no") if revision else None
    diff = git(source_root, "diff", "HEAD") if status else ""
    values["GIT_REVISION"] = revision or "unknown"
    values["GIT_DIRTY"] = "None" if revision is None else str(bool(status))
    values["GIT_DIFF_SHA256"] = hashlib.sha256(diff.encode()).hexdigest()[:16] if diff else ""
    values["SOURCE_SHA256"] = source_digest(source_root)
    text = pathlib.Path(template).read_text()
    for key, value in values.items():
        text = text.replace("@" + key + "@", value)
    out = pathlib.Path(output)
    if not out.exists() or out.read_text() != text:
        # atomic: a process importing pyexp meanwhile sees the old file or the new, never half
        tmp = out.with_name(f"{out.name}.{os.getpid()}.tmp")
        tmp.write_text(text)
        os.replace(tmp, out)


if __name__ == "__main__":
    main(sys.argv[1:])
