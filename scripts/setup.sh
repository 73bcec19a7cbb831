#!/usr/bin/env bash
# Set up the project's virtual environment in .venv (idempotent; fast when already set up).
#
#   bash scripts/setup.sh            # then: .venv/bin/zerowbc demo, .venv/bin/python -m pytest
#
# Installs torch==2.13.0 first (the CPU build pip finds on this machine; a bare `torch`
# would pull a multi-GB CUDA build), then the package in editable mode with the rl, rsl_rl, skrl, test,
# generation and serve extras. Skips the installs when the imports below work and setup.cfg/pyproject.toml
# are unchanged since the last successful run (their hash is kept in .venv/).
# PYTHON=python3.12 bash scripts/setup.sh picks another interpreter for a new .venv.
set -euo pipefail

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"

TORCH_SPEC="torch==2.13.0"
VENV="$ROOT/.venv"
VENV_PY="$VENV/bin/python"
HASH_FILE="$VENV/.zerowbc-setup-hash"
PYTHON="${PYTHON:-python3}"

log() { echo "setup: $*" >&2; }

if [[ ! -x "$VENV_PY" ]]; then
    log "creating $VENV with $("$PYTHON" --version 2>&1)"
    "$PYTHON" -m venv "$VENV"
fi

want_hash="$("$VENV_PY" -c 'import hashlib, sys; print(hashlib.sha256(b"".join(open(f, "rb").read() for f in sys.argv[1:])).hexdigest())' \
    setup.cfg pyproject.toml)"
have_hash="$(cat "$HASH_FILE" 2>/dev/null || true)"

installed() {
    # Run outside the repo so that the source tree on sys.path cannot stand in for the installed package.
    (cd / && "$VENV_PY" -c "import zerowbc_envs, torch, torchrl, stable_baselines3, rsl_rl, skrl, numba, datasets, transformers, fastapi, mujoco_warp, sys
sys.exit(zerowbc_envs.__file__ != sys.argv[1])" "$ROOT/zerowbc_envs/__init__.py") >/dev/null 2>&1 \
        && [[ -x "$VENV/bin/zerowbc" ]]
}

if [[ "$want_hash" == "$have_hash" ]] && installed; then
    log "up to date ($VENV)"
    exit 0
fi

export PIP_DISABLE_PIP_VERSION_CHECK=1
log "upgrading pip"
"$VENV_PY" -m pip install --quiet --upgrade pip
log "installing $TORCH_SPEC"
"$VENV_PY" -m pip install --quiet "$TORCH_SPEC"
log "installing zerowbc (editable, extras rl,rsl_rl,skrl,test,generation,serve,warp)"
# torch stays pinned so that no dependency can swap in another build.
"$VENV_PY" -m pip install --quiet -e ".[rl,rsl_rl,skrl,test,generation,serve,warp]" "$TORCH_SPEC"

if ! installed; then
    log "the installed environment does not import (zerowbc_envs, torch, torchrl, stable_baselines3, rsl_rl, skrl, numba, datasets, transformers, fastapi, mujoco_warp)"
    exit 1
fi
echo "$want_hash" > "$HASH_FILE"
log "done: $("$VENV_PY" --version 2>&1), $("$VENV_PY" -c 'import torch; print("torch", torch.__version__)')"
