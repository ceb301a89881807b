#!/usr/bin/env bash
# Set up gidrmbo on a fresh Debian 12 machine: the system packages EGL needs (only those missing),
# a virtual environment in .venv, the project with its test extras, and the scorer's compiled kernels.
# Safe to run again.
set -euo pipefail
cd "$(dirname "$0")/.."

APT_PACKAGES=(python3-venv libegl1 libgl1 libgl1-mesa-dri libegl-mesa0 libosmesa6 assimp-testmodels)
missing=()
for p in "${APT_PACKAGES[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
# python3-venv is only needed when the interpreter lacks a working venv module
if python3 -c "import venv, ensurepip" 2>/dev/null; then
  missing=("${missing[@]/python3-venv}")
fi
missing=($(printf '%s\n' "${missing[@]}" | grep -v '^$' || true))
if [ ${#missing[@]} -gt 0 ]; then
  SUDO=""; [ "$(id -u)" -eq 0 ] || SUDO="sudo"
  echo "installing system packages: ${missing[*]}"
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq "${missing[@]}"
fi

PY=${PYTHON:-python3}
[ -x .venv/bin/python ] || "$PY" -m venv .venv
.venv/bin/python -m pip install -q --upgrade pip
.venv/bin/python -m pip install -q -e '.[test,reference]'
# the reference scorer backend (pyrender) needs a newer PyOpenGL than pyrender pins (EGL); pip warns, it works
if ! log=$(.venv/bin/python -m pip install -q -U 'PyOpenGL>=3.1.7,<3.2' 2>&1); then
  echo "$log" >&2; exit 1
fi
# compile the scorer's numba kernels now (and measure the auto backend), not on the first estimate's first frame
.venv/bin/python -m render.warmup
echo "gidrmbo is set up in .venv ($(.venv/bin/python -c 'import tools; print(tools.__version__)'))"
