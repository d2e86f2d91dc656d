#!/usr/bin/env bash
# Installs everything jetx needs on a fresh Debian machine: system packages (Graphviz's `dot`,
# Chromium for the browser tests, python3-venv), torch, and jetx itself with its test extras, into a
# virtual environment. Safe to re-run.
#
# Where it installs: into the active virtual environment ($VIRTUAL_ENV) if there is one, else into
# .venv in the repository (made here, with the `python3` first on PATH; $PYTHON picks another). Debian's
# own python3 refuses `pip install` into itself (PEP 668, "externally-managed-environment"), so the
# install never runs pip with a system Python: that Python only makes the environment. `.venv` always
# leads to the environment used (a link when it was an active one), so the README's commands name
# `.venv/bin/jetx` and `.venv/bin/python` and run there whatever python3 is first on PATH.
set -euo pipefail
cd "$(dirname "$0")/.."
ROOT=$PWD

if [ -n "${VIRTUAL_ENV:-}" ] && [ -x "$VIRTUAL_ENV/bin/python" ]; then
  VENV=$VIRTUAL_ENV
else
  VENV=$ROOT/.venv
fi
BASE_PY=${PYTHON:-python3}

need_apt=()
command -v dot >/dev/null 2>&1 || need_apt+=(graphviz)
command -v chromium >/dev/null 2>&1 || need_apt+=(chromium)
if [ ! -x "$VENV/bin/python" ] && ! "$BASE_PY" -c "import ensurepip, venv" >/dev/null 2>&1; then
  need_apt+=(python3-venv)  # Debian ships venv's pip bootstrap separately
fi
if [ ${#need_apt[@]} -gt 0 ]; then
  if [ "$(id -u)" = 0 ]; then SUDO=""; elif command -v sudo >/dev/null 2>&1; then SUDO="sudo"; else SUDO=none; fi
  if [ "$SUDO" = none ]; then
    echo "jetx install: please install these system packages: ${need_apt[*]}" >&2
  else
    echo "jetx install: installing system packages: ${need_apt[*]}"
    $SUDO apt-get update -qq
    DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq "${need_apt[@]}" >/dev/null
  fi
fi

if [ ! -x "$VENV/bin/python" ]; then
  echo "jetx install: creating the virtual environment $VENV"
  "$BASE_PY" -m venv "$VENV"
fi
PY=$VENV/bin/python

# torch first, pinned: a bare `torch` requirement on a machine with no torch would pull a multi-GB
# CUDA build; here torch==2.13.0 resolves to the CPU build on local disk. An existing torch is kept.
if ! "$PY" -c "import torch" >/dev/null 2>&1; then
  "$PY" -m pip install -q "torch==2.13.0"
fi
# Ray (the `cluster` extra behind `jetx sweep --ray`) is one ~80 MB wheel (~250 MB installed, ~30 s), so
# it is installed by default and its tests run; JETX_NO_RAY=1 leaves it out (those tests then skip).
extras="test"
if [ "${JETX_NO_RAY:-0}" != 1 ]; then extras="test,cluster"; fi
"$PY" -m pip install -q -e ".[$extras]"

# Compile the numba kernels into numba's cache now, so the first `jetx fit` / `jetx train` does not sit
# ~30 s compiling; a failure (no writable cache, say) only means the first run compiles them itself.
"$PY" scripts/warm_numba.py || echo "jetx install: numba warm-up failed; the first fit will compile its kernels" >&2

# .venv is where the README's commands find the environment: a link to the active one, if that was used.
if [ "$VENV" != "$ROOT/.venv" ]; then
  if [ -L "$ROOT/.venv" ] || [ ! -e "$ROOT/.venv" ]; then
    ln -sfn "$VENV" "$ROOT/.venv"
  else
    echo "jetx install: installed into the active $VENV; $ROOT/.venv is another environment" >&2
  fi
fi
echo "jetx install: done; run jetx as .venv/bin/jetx (or activate it: source .venv/bin/activate)"
