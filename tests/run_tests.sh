#!/usr/bin/env bash
# Build and run every test of flexdlcc, as a new user would on a fresh machine:
#   1. a virtual environment .venv at the repository root (python3 -m venv), reused later;
#   2. pip install ".[test]" into it (builds the C++ extension), plus cmeel-eigen for step 3;
#   3. the C++ unit tests (GoogleTest) configured with CMake in build/cpp-tests and run by CTest;
#   4. the Python tests (pytest on tests/python) with the venv's interpreter.
# Missing system pieces (GoogleTest, and on Debian the venv module or Python headers) are
# installed with apt-get when running as root; otherwise the script says what to install.
# cmake and ninja come from pip into the venv when the machine has none (or cmake < 3.18).
#
# Usage, from anywhere:   bash tests/run_tests.sh [extra pytest arguments]
# Environment (all optional):
#   PYTHON=python3          interpreter that creates the venv
#   FLEXDLCC_VENV=<repo>/.venv
#   FLEXDLCC_SKIP_CPP=1     do not build/run the C++ tests
#   FLEXDLCC_SKIP_PYTHON=1  do not run pytest
#   JOBS=<n>                build/test parallelism (default: number of cores)
#   FLEXDLCC_NO_BUILD_ISOLATION=1  build the extension against the venv's own build
#                           requirements (pip --no-build-isolation): repeated runs then
#                           rebuild incrementally instead of recompiling everything (pip's
#                           isolated build environment lives at a new path each time).
#                           The default (isolated, as a user's `pip install .`) is what CI runs.
# Exit status: 0 only if every step passed.
set -u -o pipefail

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT" || exit 1
# shellcheck source=tests/build_common.sh
. "$ROOT/tests/build_common.sh"

PYTHON="${PYTHON:-python3}"
VENV="${FLEXDLCC_VENV:-$ROOT/.venv}"
VPY="$VENV/bin/python"
BUILD="$ROOT/build/cpp-tests"
JOBS="${JOBS:-$(nproc 2>/dev/null || echo 2)}"
export PIP_DISABLE_PIP_VERSION_CHECK=1
export DEBIAN_FRONTEND=noninteractive

T_START=$SECONDS
FAILED=()
RESULTS=()

say() { printf '\n==> %s\n' "$*"; }
warn() { printf '\n!!! %s\n' "$*" >&2; }
elapsed() { echo "$((SECONDS - $1)) s"; }

is_root() { [ "$(id -u)" = 0 ]; }
APT_UPDATED=0
# apt_install PKG...: only as root on an apt system; returns non-zero otherwise.
apt_install() {
  is_root && command -v apt-get >/dev/null 2>&1 || return 1
  if [ "$APT_UPDATED" = 0 ]; then
    apt-get update -qq || return 1
    APT_UPDATED=1
  fi
  apt-get install -y -qq --no-install-recommends "$@" </dev/null
}

version_ge() {  # version_ge A B: A >= B
  [ "$(printf '%s\n%s\n' "$2" "$1" | sort -V | head -n1)" = "$2" ]
}

fail_setup() {
  warn "$1"
  echo "run_tests.sh: setup failed after $(elapsed "$T_START")" >&2
  exit 1
}

# ---------------------------------------------------------------------------------------
say "flexdlcc tests in $ROOT (CI=${CI:-false}, jobs=$JOBS)"

command -v "$PYTHON" >/dev/null 2>&1 || fail_setup "$PYTHON not found: install Python 3 (>= 3.9) or set PYTHON=/path/to/python3"
"$PYTHON" -c 'import sys; sys.exit(0 if sys.version_info >= (3, 9) else 1)' ||
  fail_setup "flexdlcc needs Python >= 3.9; $PYTHON is $("$PYTHON" --version 2>&1)"

if ! command -v c++ >/dev/null 2>&1 && ! command -v g++ >/dev/null 2>&1 && ! command -v clang++ >/dev/null 2>&1; then
  say "no C++ compiler found: installing g++"
  apt_install g++ || fail_setup "no C++ compiler (c++, g++ or clang++): install one, e.g. 'sudo apt-get install g++'"
fi

# --- 1. virtual environment --------------------------------------------------------------
T=$SECONDS
if [ -x "$VPY" ] && "$VPY" -c 'import sys' >/dev/null 2>&1 && "$VPY" -m pip --version >/dev/null 2>&1; then
  say "reusing virtual environment $VENV ($("$VPY" --version 2>&1))"
else
  if [ -e "$VENV" ]; then
    [ -f "$VENV/pyvenv.cfg" ] || fail_setup "$VENV exists and is not a virtual environment: move it away or set FLEXDLCC_VENV"
    say "virtual environment $VENV is broken: recreating it"
    rm -rf "$VENV"
  fi
  say "creating virtual environment $VENV with $("$PYTHON" --version 2>&1)"
  if ! "$PYTHON" -m venv "$VENV"; then
    rm -rf "$VENV"
    # Debian/Ubuntu ship the venv module (and ensurepip) separately.
    pyver="$("$PYTHON" -c 'import sys; print("%d.%d" % sys.version_info[:2])')"
    say "python -m venv failed: installing python3-venv / python$pyver-venv"
    if apt_install python3-venv || apt_install "python$pyver-venv"; then
      "$PYTHON" -m venv "$VENV" || fail_setup "cannot create a virtual environment with $PYTHON"
    else
      fail_setup "cannot create a virtual environment: install the venv module, e.g. 'sudo apt-get install python3-venv'"
    fi
  fi
fi
export PATH="$VENV/bin:$PATH"
export VIRTUAL_ENV="$VENV"

# Python headers are needed to compile the extension (Debian: python3-dev).
if ! "$VPY" -c 'import os, sys, sysconfig; sys.exit(0 if os.path.exists(os.path.join(sysconfig.get_paths()["include"], "Python.h")) else 1)'; then
  pyver="$("$VPY" -c 'import sys; print("%d.%d" % sys.version_info[:2])')"
  say "Python.h not found: installing python3-dev"
  apt_install python3-dev || apt_install "python$pyver-dev" ||
    fail_setup "Python headers (Python.h) missing: install them, e.g. 'sudo apt-get install python3-dev'"
fi

# --- 2. pip install the package (builds the extension) -------------------------------------
EXTRA=(cmeel-eigen)  # Eigen for the C++ tests' own CMake build
if ! command -v cmake >/dev/null 2>&1 || ! version_ge "$(cmake --version 2>/dev/null | head -n1 | awk '{print $3}')" 3.18; then
  EXTRA+=("cmake>=3.18")
fi
command -v ninja >/dev/null 2>&1 || EXTRA+=(ninja)
PIP_OPTS=(--progress-bar off)
if [ "${FLEXDLCC_NO_BUILD_ISOLATION:-0}" = 1 ]; then
  # The [build-system] requirements of pyproject.toml, installed into the venv.
  mapfile -t BUILD_REQS < <("$VPY" - <<'PYEOF'
import re
text = open("pyproject.toml").read()
try:
    import tomllib
    reqs = tomllib.loads(text)["build-system"]["requires"]
except ImportError:  # Python < 3.11
    m = re.search(r"\[build-system\][^\[]*?requires\s*=\s*\[(.*?)\]", text, re.S)
    reqs = re.findall(r'"([^"]+)"', m.group(1))
print("\n".join(reqs))
PYEOF
  )
  say "pip install build requirements: ${BUILD_REQS[*]}"
  "$VPY" -m pip install --progress-bar off "${BUILD_REQS[@]}" </dev/null ||
    fail_setup "cannot install the build requirements"
  PIP_OPTS+=(--no-build-isolation)
fi
say "pip install ${PIP_OPTS[*]} \".[test]\" ${EXTRA[*]}"
"$VPY" -m pip install "${PIP_OPTS[@]}" ".[test]" "${EXTRA[@]}" </dev/null ||
  fail_setup "pip install \".[test]\" failed (see the output above)"
RESULTS+=("install: ok ($(elapsed "$T"))")

# The installed package must import from outside the source tree.
(cd / && "$VPY" -c 'import flexdlcc, flexdlcc._core as c; print("flexdlcc", getattr(flexdlcc, "__version__", "?"), "from", flexdlcc.__file__)') ||
  fail_setup "the installed flexdlcc does not import"

# --- 3. C++ unit tests -----------------------------------------------------------------------
have_gtest() {
  local d
  for d in "${GTest_DIR:-}" "${GTEST_ROOT:-}"; do [ -n "$d" ] && [ -e "$d" ] && return 0; done
  for d in /usr/lib/*/cmake/GTest /usr/lib/cmake/GTest /usr/lib64/cmake/GTest /usr/local/lib/cmake/GTest \
           /usr/local/lib/*/cmake/GTest /usr/local/lib64/cmake/GTest; do
    [ -f "$d/GTestConfig.cmake" ] && return 0
  done
  return 1
}

run_cpp_tests() {
  if ! have_gtest; then
    say "GoogleTest not found: installing libgtest-dev"
    if ! apt_install libgtest-dev; then
      warn "GoogleTest (GTestConfig.cmake) not found and it cannot be installed here (needs root and apt-get)."
      warn "Install it, e.g. 'sudo apt-get install libgtest-dev', or set GTest_DIR=<prefix>/lib/cmake/GTest;"
      warn "FLEXDLCC_SKIP_CPP=1 runs only the Python tests."
      return 1
    fi
  fi
  local eigen_prefix
  eigen_prefix="$("$VPY" -c 'import os, sysconfig; print(os.path.join(sysconfig.get_paths()["purelib"], "cmeel.prefix"))')"
  [ -d "$eigen_prefix" ] || { warn "cmeel-eigen is not installed in $VENV ($eigen_prefix missing)"; return 1; }
  prepare_build_dir "$BUILD"
  say "configuring the C++ tests in $BUILD ($(cmake --version | head -n1))"
  cmake -S "$ROOT" -B "$BUILD" "${GEN[@]}" -DCMAKE_BUILD_TYPE=Release \
    -DFLEXDLCC_BUILD_TESTS=ON -DFLEXDLCC_BUILD_PYTHON=OFF \
    -DCMAKE_PREFIX_PATH="$eigen_prefix" -DPython_EXECUTABLE="$VPY" || return 1
  say "building the C++ tests"
  cmake --build "$BUILD" --parallel "$JOBS" || return 1
  say "running the C++ tests (ctest)"
  (cd "$BUILD" && ctest --output-on-failure --timeout 300 -j "$JOBS")
}

if [ "${FLEXDLCC_SKIP_CPP:-0}" = 1 ]; then
  RESULTS+=("C++ tests: skipped (FLEXDLCC_SKIP_CPP=1)")
else
  T=$SECONDS
  if run_cpp_tests; then
    RESULTS+=("C++ tests: passed ($(elapsed "$T"))")
  else
    RESULTS+=("C++ tests: FAILED ($(elapsed "$T"))")
    FAILED+=("C++ tests")
  fi
fi

# --- 4. Python tests -------------------------------------------------------------------------
if [ "${FLEXDLCC_SKIP_PYTHON:-0}" = 1 ]; then
  RESULTS+=("Python tests: skipped (FLEXDLCC_SKIP_PYTHON=1)")
else
  T=$SECONDS
  say "running the Python tests (pytest tests/python)"
  "$VPY" -m pytest tests/python "$@" </dev/null
  rc=$?
  if [ "$rc" = 5 ] && [ -z "$(find tests/python -name 'test_*.py' -o -name '*_test.py' 2>/dev/null | head -n1)" ]; then
    # pytest's "no tests collected": acceptable only when there is no Python test file at all.
    RESULTS+=("Python tests: none present ($(elapsed "$T"))")
  elif [ "$rc" = 0 ]; then
    RESULTS+=("Python tests: passed ($(elapsed "$T"))")
  else
    RESULTS+=("Python tests: FAILED, pytest exit code $rc ($(elapsed "$T"))")
    FAILED+=("Python tests")
  fi
fi

# ---------------------------------------------------------------------------------------
say "summary ($(elapsed "$T_START") in all)"
printf '    %s\n' "${RESULTS[@]}"
if [ "${#FAILED[@]}" -gt 0 ]; then
  echo "run_tests.sh: FAILED: ${FAILED[*]}"
  exit 1
fi
echo "run_tests.sh: all steps passed"
exit 0
