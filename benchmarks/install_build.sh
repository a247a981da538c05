#!/usr/bin/env bash
# An installed build of another commit, for `pyexp bench --ab`:
#
#     bash benchmarks/install_build.sh b44f1a5 /tmp/b44f1a5     # then:
#     .venv/bin/pyexp bench --ab /tmp/b44f1a5/venv/bin/python --pairs 6
#
# Clones this repository at COMMIT into DIR/src and installs it (not editable, the same build
# flags as `make`: native unless PORTABLE=1) into the virtual environment DIR/venv, so that its
# compiled kernels stay what that commit built while this checkout changes.
set -euo pipefail
COMMIT=${1:?usage: install_build.sh COMMIT DIR}
DIR=${2:?usage: install_build.sh COMMIT DIR}
HERE=$(cd "$(dirname "$0")/.." && pwd)
if [ "${PORTABLE:-0}" = 1 ]; then ARGS=-Csetup-args=-Dportable=true; else ARGS=-Csetup-args=-Dnative=true; fi
rm -rf "$DIR/src"
git clone -q "$HERE" "$DIR/src"
git -C "$DIR/src" checkout -q "$COMMIT"
python3 -m venv "$DIR/venv"
"$DIR/venv/bin/pip" install -q 'numpy<2.4'
"$DIR/venv/bin/pip" install -q "$ARGS" "$DIR/src"
echo "installed $(git -C "$DIR/src" rev-parse --short HEAD) into $DIR/venv: $DIR/venv/bin/python"
