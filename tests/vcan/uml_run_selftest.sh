#!/usr/bin/env bash
# Self-test of tools/uml-run (one boot): the guest sees vcan0 with MTU 72, the caller's
# working directory and environment, and the command's exit status, stdout and stderr come back.
# shellcheck disable=SC2016  # the $-strings are meant literally
set -euo pipefail
uml_run=${1:?usage: uml_run_selftest.sh path/to/uml-run}
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
cd "$work"
out=$work/out
err=$work/err
set +e
STAGECTL_SELFTEST_VALUE='a b "c" $d' "$uml_run" --timeout 300 -- bash -c '
  echo "cwd=$PWD"
  echo "value=$STAGECTL_SELFTEST_VALUE"
  ip link show vcan0 | grep -o "mtu [0-9]*"
  echo "to-stderr" >&2
  exit 7' >"$out" 2>"$err"
rc=$?
set -e
fail() {
  echo "uml_run_selftest: $*" >&2
  echo "--- stdout" >&2; cat "$out" >&2
  echo "--- stderr" >&2; cat "$err" >&2
  exit 1
}
((rc == 7)) || fail "exit status $rc, expected 7"
grep -qx "cwd=$work" "$out" || fail "working directory not passed through"
grep -qxF 'value=a b "c" $d' "$out" || fail "environment not passed through verbatim"
grep -qx "mtu 72" "$out" || fail "vcan0 missing or MTU not 72"
grep -qx "to-stderr" "$err" || fail "stderr not captured"
echo "uml_run_selftest: ok"
