# Shared by run_tests.sh and run_sanitizers.sh (sourced, not run): CMake generator choice and
# the reuse check of a build directory.

# prepare_build_dir DIR: sets GEN (array of cmake generator arguments) and removes DIR when
# its cache belongs to another checkout or generator (such a cache cannot be reused).
prepare_build_dir() {
  local dir="$1" want cached_home cached_gen
  if command -v ninja >/dev/null 2>&1; then GEN=(-G Ninja); want=Ninja; else GEN=(-G "Unix Makefiles"); want="Unix Makefiles"; fi
  if [ -f "$dir/CMakeCache.txt" ]; then
    cached_home="$(sed -n 's/^CMAKE_HOME_DIRECTORY:INTERNAL=//p' "$dir/CMakeCache.txt")"
    cached_gen="$(sed -n 's/^CMAKE_GENERATOR:INTERNAL=//p' "$dir/CMakeCache.txt")"
    if [ "$cached_home" != "$ROOT" ] || [ "$cached_gen" != "$want" ]; then
      say "discarding $dir (configured for $cached_home with $cached_gen)"
      rm -rf "$dir"
    fi
  fi
}
