"""Writes pyexp/_build_info.py from its template at build time (meson.build runs it at every
build; not installed).

    python _write_build_info.py TEMPLATE OUTPUT SOURCE_ROOT KEY=VALUE ...

The version and build options come as KEY=VALUE arguments; this adds the git revision of the
source tree, whether tracked files had uncommitted changes, and a digest of those changes (so
two dirty builds can be told apart). git runs with --no-optional-locks: a build, which an
editable install runs at every import, never holds .git/index.lock while the user commits.
The output is rewritten only when its content changes."""

import hashlib
import pathlib
import subprocess
import sys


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
    text = pathlib.Path(template).read_text()
    for key, value in values.items():
        text = text.replace("@" + key + "@", value)
    out = pathlib.Path(output)
    if not out.exists() or out.read_text() != text:
        out.write_text(text)


if __name__ == "__main__":
    main(sys.argv[1:])
