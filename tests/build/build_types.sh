#!/usr/bin/env bash
# The build a C++ user types: `cmake -S . -B build && cmake --build build`, with or without
# CMAKE_BUILD_TYPE. A full build of each type takes a quarter of an hour here, so this test
# checks what can go wrong in a few minutes:
#   - a plain configure leaves warnings warnings (STAGECTL_WERROR defaults to OFF: a newer
#     compiler's new warning must not stop a consumer's build) and picks RelWithDebInfo;
#   - each of Debug, Release, RelWithDebInfo and MinSizeRel, with warnings as errors, compiles
#     the sources where GCC 12's optimiser found warnings the other types did not (-Wrestrict
#     at -O3 from libstdc++'s char_traits.h, reached from string building), with GCC; and
#     Release with Clang where it is installed (Clang warns in its front end, whatever the
#     optimisation level, so one type stands for the four).
# tools/test's release stage builds everything at Release (-O3) with warnings as errors.
# Usage: build_types.sh SOURCE_DIR
set -u
src=${1:?usage: $0 SOURCE_DIR}
source "$(dirname "$0")/../cli/check_lib.sh"

# The sources compiled per build type: the two that GCC 12 refused at -O3 (string building in
# the metrics writer and the configuration's docs table) and the bus budget's messages.
objects=(CMakeFiles/stagectl_shell.dir/src/io/prometheus.cpp.o
         CMakeFiles/stagectl_shell.dir/src/io/config_json.cpp.o
         CMakeFiles/stagectl_core.dir/src/config/derived.cpp.o)

cache_value() {  # build_dir NAME: the value in CMakeCache.txt
  sed -n "s/^$2:[A-Z]*=//p" "$1/CMakeCache.txt"
}
# The compile command of src/io/prometheus.cpp in a build folder.
compile_command() {
  python3 -c 'import json, sys
for c in json.load(open(sys.argv[1] + "/compile_commands.json")):
    if c["file"].endswith("src/io/prometheus.cpp"):
        print(c["command"])' "$1"
}

# --- A plain configure, as the README's user types it (no option at all).
if cmake -S "$src" -B "$work/plain" >"$work/plain.log" 2>&1; then
  passed=$((passed + 1))
  check "plain configure: STAGECTL_WERROR is OFF (got '$(cache_value "$work/plain" STAGECTL_WERROR)')" \
    [ "$(cache_value "$work/plain" STAGECTL_WERROR)" = OFF ]
  check "plain configure: build type RelWithDebInfo (got '$(cache_value "$work/plain" CMAKE_BUILD_TYPE)')" \
    [ "$(cache_value "$work/plain" CMAKE_BUILD_TYPE)" = RelWithDebInfo ]
  cmd=$(compile_command "$work/plain")
  check "plain configure: the warnings on, not as errors: $cmd" \
    bash -c '[[ $1 == *" -Wall "* && $1 == *" -Wconversion"* && $1 != *"-Werror"* ]]' _ "$cmd"
else
  echo "FAIL: plain configure: $(tail -n 20 "$work/plain.log")"
  failures=$((failures + 1))
fi

# --- Each build type with warnings as errors, GCC and Clang.
runs=("g++ Debug" "g++ Release" "g++ RelWithDebInfo" "g++ MinSizeRel")
command -v clang++ >/dev/null && runs+=("clang++ Release")
declare -A type_flag=([Debug]=-g [Release]=-O3 [RelWithDebInfo]=-O2 [MinSizeRel]=-Os)
for run in "${runs[@]}"; do
  read -r cxx type <<<"$run"
  dir=$work/$cxx-$type
  if ! cmake -S "$src" -B "$dir" -G Ninja -DCMAKE_CXX_COMPILER="$cxx" -DCMAKE_BUILD_TYPE="$type" \
    -DSTAGECTL_WERROR=ON -DSTAGECTL_TESTS=OFF -DSTAGECTL_BENCHMARKS=OFF >"$dir.log" 2>&1; then
    echo "FAIL: $cxx $type: configure: $(tail -n 20 "$dir.log")"
    failures=$((failures + 1))
    continue
  fi
  cmd=$(compile_command "$dir")
  check "$cxx $type: ${type_flag[$type]} and -Werror in the compile command: $cmd" \
    bash -c '[[ $1 == *" $2 "* && $1 == *" -Werror "* ]]' _ "$cmd" "${type_flag[$type]}"
  start=$(date +%s)
  # One job: ctest runs other tests beside this one, some of them timing-sensitive.
  if ninja -C "$dir" -j1 "${objects[@]}" >>"$dir.log" 2>&1; then
    passed=$((passed + 1))
    echo "$cxx $type: ${#objects[@]} sources compiled without a warning in $(($(date +%s) - start)) s"
  else
    echo "FAIL: $cxx $type: a warning or an error:"
    grep -E 'error|warning' "$dir.log" | head -n 20
    failures=$((failures + 1))
  fi
done
checks_done build_types
