#!/usr/bin/env bash
# Every C and C++ file of src/, include/, tests/ and bench/ (*.cpp, *.hpp, *.c) is formatted as
# the repository's .clang-format says: clang-format --dry-run --Werror lists each line it would
# change and exits non-zero. First the check itself is checked: a copy of a file with one line
# broken must fail it, so a clang-format that finds nothing (or no .clang-format) cannot pass.
# Usage: check_format.sh SOURCE_DIR
set -u
src=${1:?usage: $0 SOURCE_DIR}
source "$(dirname "$0")/../cli/check_lib.sh"
clang_format=${CLANG_FORMAT:-clang-format}
command -v "$clang_format" >/dev/null || { echo "FAIL: $clang_format not installed (tools/setup)"; exit 1; }

mapfile -d '' files < <(cd "$src" && find src include tests bench -type f \
  \( -name '*.cpp' -o -name '*.hpp' -o -name '*.c' \) -print0 | sort -z)
check "found the sources (${#files[@]})" [ "${#files[@]}" -ge 100 ]

# The check refuses a misformatted file, checked beside a copy of the repository's
# .clang-format (clang-format reads the nearest one).
check "the repository has a .clang-format" cp "$src/.clang-format" "$work/.clang-format"
printf 'int  probe( ) { int a=1;return a; }\n' >"$work/probe.cpp"
check "a misformatted file fails the check" \
  bash -c '! "$1" --dry-run --Werror "$2" 2>/dev/null' _ "$clang_format" "$work/probe.cpp"

if (cd "$src" && "$clang_format" --dry-run --Werror "${files[@]}") >"$work/out" 2>&1; then
  passed=$((passed + 1))
else
  echo "FAIL: files not formatted (clang-format -i FILE; the first lines of its report):"
  grep -E '^[^ ].*: error:' "$work/out" | cut -d: -f1 | sort -u | sed 's/^/  /'
  head -n 40 "$work/out"
  failures=$((failures + 1))
fi
checks_done format
