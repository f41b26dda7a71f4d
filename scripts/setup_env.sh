#!/usr/bin/env bash
# Idempotent set-up of a fresh Debian machine for ffdem: system libraries, then .venv.
# - libsuitesparse-dev: CHOLMOD headers/libraries that scikit-sparse 0.4.16 builds against.
# - libopenblas-dev: without it CHOLMOD runs on Debian's reference BLAS (about 20x slower).
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-python3}

need_apt=0
for pkg in libsuitesparse-dev libopenblas-dev; do
    dpkg -s "$pkg" >/dev/null 2>&1 || need_apt=1
done
if [ "$need_apt" = 1 ]; then
    if [ "$(id -u)" != 0 ]; then
        echo "setup_env: libsuitesparse-dev and libopenblas-dev are missing; run as root" >&2
        exit 1
    fi
    apt-get update -qq
    DEBIAN_FRONTEND=noninteractive apt-get install -y -qq libsuitesparse-dev libopenblas-dev
fi

if [ ! -x .venv/bin/python ]; then
    "$PY" -m venv .venv
fi
# Reinstall only when the project's dependency list changed since the last install.
stamp=.venv/.ffdem-installed
if [ ! -f "$stamp" ] || [ pyproject.toml -nt "$stamp" ]; then
    # The SPDX license field needs setuptools >= 77, in .venv too: the wheel check
    # (scripts/check_wheel.sh) builds without build isolation.
    .venv/bin/pip install -q "setuptools>=77"
    .venv/bin/pip install -q -e ".[test]"
    touch "$stamp"
fi
