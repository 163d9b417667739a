#!/usr/bin/env bash
# The test command. On a fresh machine it sets up everything the tests need, then runs them:
#   - Debian's libLLVM 15 (Mitsuba's llvm_ad_rgb variant), installed with apt-get when missing;
#   - .venv: the project and its pinned test dependencies;
#   - Debian's chromium (apt-get, when missing and run as root), for the viewer's browser tests;
#   - .venv-bpy: Blender's bpy 4.5 LTS wheel in a venv of its own (bpy needs numpy < 2, jax needs numpy >= 2).
# Locally it runs the default suite (slow tests left out); with CI=true, or with --all, every test.
# Tests run on SHADINGRIG_TEST_WORKERS pytest-xdist workers (default 2; 0 runs them in this process),
# sharing one JAX compilation cache, .cache/jax-tests (SHADINGRIG_JAX_CACHE overrides it), with the
# CLI and batch processes they start. Extra arguments go to pytest.
set -euo pipefail
cd "$(dirname "$0")/.."
root=$(pwd)
py=${SHADINGRIG_PYTHON:-python3.11}
bpy_version=4.5.15

# libLLVM 15 and .venv with the project and its test dependencies, as the install command does
if ! ldconfig -p 2>/dev/null | grep -q 'libLLVM-15\.so' && [ "$(id -u)" != 0 ]; then
  echo "tests/run.sh: libLLVM 15 is missing: run 'sudo apt-get install libllvm15' (Mitsuba needs it)" >&2
  exit 2
fi
bash ./install.sh --no-demo --extras=test

# Debian's Chromium for the viewer's browser tests (tests/test_view.py: WebGL2 on SwiftShader, driven by
# Playwright), installed with apt-get when missing, as install.sh does libLLVM
if [ -z "${SHADINGRIG_CHROMIUM:-}" ] && ! command -v chromium >/dev/null 2>&1; then
  if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null; then
    echo "tests/run.sh: installing Debian's chromium for the viewer tests" >&2
    apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium >/dev/null
  else
    echo "tests/run.sh: chromium is missing (sudo apt-get install chromium): the viewer tests need it" >&2
  fi
fi

if ! { [ -x .venv-bpy/bin/python ] && .venv-bpy/bin/python -c "import bpy" >/dev/null 2>&1; }; then
  echo "tests/run.sh: creating .venv-bpy with bpy==$bpy_version (about 950 MB)" >&2
  rm -rf .venv-bpy
  "$py" -m venv .venv-bpy
  .venv-bpy/bin/python -m pip install -q --upgrade pip >/dev/null
  .venv-bpy/bin/python -m pip install -q "bpy==$bpy_version"
fi
export SHADINGRIG_BPY_PYTHON="$root/.venv-bpy/bin/python"
export OMP_NUM_THREADS=${OMP_NUM_THREADS:-2}
export SHADINGRIG_JAX_CACHE=${SHADINGRIG_JAX_CACHE:-$root/.cache/jax-tests}
workers=${SHADINGRIG_TEST_WORKERS:-2}

marker=(-m "not slow")
args=()
for a in "$@"; do
  if [ "$a" = "--all" ]; then marker=(); else args+=("$a"); fi
done
if [ "${CI:-}" = "true" ] || [ "${CI:-}" = "1" ]; then marker=(); fi
parallel=()
if [ "$workers" != 0 ]; then parallel=(-n "$workers" --dist loadgroup); fi
exec .venv/bin/python -m pytest "${marker[@]}" "${parallel[@]}" --durations=25 "${args[@]}"
