# Sourced by the cli test scripts: a scratch folder removed at exit, and check(), which runs a
# condition and counts it passed or failed (failures printed). The script ends with
# `checks_done`, which prints the counts and returns non-zero on any failure.
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
failures=0 passed=0
check() {  # description condition...
  local what=$1; shift
  if "$@"; then passed=$((passed + 1)); else echo "FAIL: $what"; failures=$((failures + 1)); fi
}
checks_done() {  # [label]
  echo "${1:+$1: }$passed passed, $failures failed"
  [ "$failures" -eq 0 ]
}
