#!/usr/bin/env bash
# Build the C++ unit tests with AddressSanitizer + UndefinedBehaviorSanitizer and run them.
# A second, documented test command (not part of .ci/run): run it after changing C++ code.
#
#   bash tests/run_sanitizers.sh [extra ctest arguments, e.g. -R Dynamics]
#
# Configures in build/sanitize with -DFLEXDLCC_SANITIZE=ON -DFLEXDLCC_BUILD_TESTS=ON
# -DFLEXDLCC_BUILD_PYTHON=OFF at -O1 -g1 (sanitizer builds at -O3 take several times longer to
# compile and find nothing more), builds only the test executable and runs CTest with
#   ASAN_OPTIONS=detect_leaks=1:abort_on_error=1   UBSAN_OPTIONS=print_stacktrace=1:halt_on_error=1
# (the build also uses -fno-sanitize-recover=all, so any report aborts its test and fails it).
# The CTest log (with the output of failing tests) is kept in build/sanitize/ctest-full.log; the
# script fails if a test fails *or* that log holds a sanitizer report ("runtime error:",
# "ERROR: AddressSanitizer/LeakSanitizer"), and then prints the reports.
# Checked by mutation: a test with a signed overflow makes the script fail and print the report.
#
# Eigen: the cmeel-eigen wheel of a virtual environment, as tests/run_tests.sh does. The venv is
# $FLEXDLCC_VENV (default <repo>/.venv); an existing one is reused (cmeel-eigen is pip-installed
# into it when missing); when none exists one is created with $PYTHON (python3). Alternatively
# FLEXDLCC_EIGEN_PREFIX=<prefix containing share/eigen3/cmake> skips the venv entirely.
# GoogleTest must be installed (e.g. apt-get install libgtest-dev), as for run_tests.sh.
# Environment: JOBS=<n> (default: number of cores), FLEXDLCC_SANITIZE_OPT (default "-O1 -g1").
# Exit status: 0 only if the build succeeded, every test passed and no sanitizer reported.
set -u -o pipefail

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT" || exit 1
# shellcheck source=tests/build_common.sh
. "$ROOT/tests/build_common.sh"
PYTHON="${PYTHON:-python3}"
VENV="${FLEXDLCC_VENV:-$ROOT/.venv}"
VPY="$VENV/bin/python"
BUILD="$ROOT/build/sanitize"
FULL_LOG="$BUILD/ctest-full.log"
JOBS="${JOBS:-$(nproc 2>/dev/null || echo 2)}"
OPT="${FLEXDLCC_SANITIZE_OPT:--O1 -g1}"
export PIP_DISABLE_PIP_VERSION_CHECK=1
T_START=$SECONDS

say() { printf '\n==> %s\n' "$*"; }
die() { printf '\n!!! %s\n' "$*" >&2; echo "run_sanitizers.sh: FAILED after $((SECONDS - T_START)) s" >&2; exit 1; }

# --- Eigen ----------------------------------------------------------------------------------
if [ -n "${FLEXDLCC_EIGEN_PREFIX:-}" ]; then
  EIGEN_PREFIX="$FLEXDLCC_EIGEN_PREFIX"
else
  if [ -x "$VPY" ] && "$VPY" -c 'import sys' >/dev/null 2>&1; then
    say "reusing virtual environment $VENV"
  else
    [ -e "$VENV" ] && [ ! -f "$VENV/pyvenv.cfg" ] && die "$VENV exists and is not a virtual environment: set FLEXDLCC_VENV"
    say "creating virtual environment $VENV"
    "$PYTHON" -m venv "$VENV" || die "cannot create a virtual environment with $PYTHON (install python3-venv)"
  fi
  EIGEN_PREFIX="$("$VPY" -c 'import os, sysconfig; print(os.path.join(sysconfig.get_paths()["purelib"], "cmeel.prefix"))')"
  if [ ! -d "$EIGEN_PREFIX" ]; then
    say "pip install cmeel-eigen into $VENV"
    "$VPY" -m pip install --progress-bar off cmeel-eigen </dev/null || die "pip install cmeel-eigen failed"
  fi
fi
[ -d "$EIGEN_PREFIX" ] || die "Eigen prefix $EIGEN_PREFIX does not exist"

# --- configure and build ---------------------------------------------------------------------
prepare_build_dir "$BUILD"
say "configuring $BUILD (ASan + UBSan, $OPT)"
# Build type "Sanitize": no -DNDEBUG (Eigen's assertions stay on) and only $OPT as flags.
cmake -S "$ROOT" -B "$BUILD" "${GEN[@]}" -DCMAKE_BUILD_TYPE=Sanitize \
  -DCMAKE_CXX_FLAGS_SANITIZE="$OPT" \
  -DFLEXDLCC_SANITIZE=ON -DFLEXDLCC_BUILD_TESTS=ON -DFLEXDLCC_BUILD_PYTHON=OFF \
  -DCMAKE_PREFIX_PATH="$EIGEN_PREFIX" >/dev/null || die "cmake configure failed"

export ASAN_OPTIONS="detect_leaks=1:abort_on_error=1"
export UBSAN_OPTIONS="print_stacktrace=1:halt_on_error=1"

T=$SECONDS
say "building flexdlcc_tests (-j $JOBS)"
# The build also runs the test binary once (gtest_discover_tests), under the sanitizers.
cmake --build "$BUILD" --target flexdlcc_tests --parallel "$JOBS" || die "build failed"
echo "build: $((SECONDS - T)) s"

# --- run ---------------------------------------------------------------------------------------
T=$SECONDS
say "running the C++ tests (ctest) with ASAN_OPTIONS=$ASAN_OPTIONS UBSAN_OPTIONS=$UBSAN_OPTIONS"
rm -f "$FULL_LOG"
(cd "$BUILD" && ctest --output-on-failure --output-log "$FULL_LOG" --timeout 900 -j "$JOBS" "$@")
rc=$?
echo "ctest: exit $rc, $((SECONDS - T)) s (full output: $FULL_LOG)"
[ -s "$FULL_LOG" ] || die "ctest wrote no log $FULL_LOG"
PATTERN='runtime error:|ERROR: AddressSanitizer|ERROR: LeakSanitizer|SUMMARY: (Address|Undefined|Leak)[A-Za-z]*Sanitizer'
if grep -Eq "$PATTERN" "$FULL_LOG"; then
  say "sanitizer reports:"
  grep -En -A12 "$PATTERN" "$FULL_LOG" | head -n 200
  die "sanitizer reported errors ($(grep -Ec "$PATTERN" "$FULL_LOG") report line(s) in $FULL_LOG)"
fi
[ "$rc" = 0 ] || die "ctest failed (exit $rc)"
echo "run_sanitizers.sh: all C++ tests passed under ASan + UBSan, no reports ($((SECONDS - T_START)) s)"
exit 0
