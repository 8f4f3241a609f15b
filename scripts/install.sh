#!/usr/bin/env bash
# Install what bedload needs, skipping whatever is already there:
#   1. the Debian LIGGGHTS packages (apt-get, as root or through sudo),
#   2. a virtual environment .venv with bedload and its Python dependencies (incl. mpi4py, pytest).
# Safe to run repeatedly: a second run installs nothing.
set -euo pipefail
cd "$(dirname "$0")/.."

PACKAGES="liggghts libliggghts3 libliggghts-dev liggghts-doc"
missing=""
for p in $PACKAGES; do
    dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing="$missing $p"
done
if [ -n "$missing" ]; then
    echo "bedload install: apt-get install$missing"
    SUDO=""
    [ "$(id -u)" -ne 0 ] && SUDO="sudo"
    $SUDO apt-get update -qq
    DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq $missing
fi

PYTHON="${PYTHON:-python3}"
if [ ! -x .venv/bin/python ]; then
    echo "bedload install: creating .venv"
    "$PYTHON" -m venv .venv
fi
# reinstall only when the package definition or the compiled kernels' source changed
stamp=".venv/.bedload-installed"
want="$(cat pyproject.toml setup.py coupling/kernels/_native.c cfd/_native.c | sha256sum | cut -d' ' -f1)"
if [ ! -f "$stamp" ] || [ "$(cat "$stamp")" != "$want" ]; then
    echo "bedload install: pip install -e .[mpi,test]"
    .venv/bin/python -m pip install -q --disable-pip-version-check -e ".[mpi,test]"
    echo "$want" > "$stamp"
fi
