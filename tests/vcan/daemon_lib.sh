#!/usr/bin/env bash
# Shared set-up for the daemon-over-vcan0 tests (tests/vcan/test_daemon_*.sh). Sourced, not run.
# Usage in a test: source daemon_lib.sh STAGECTLD STAGECTL_EMU STAGECTL SOURCE_DIR
# Runs inside tools/uml-run (vcan0 exists, MTU 72). Provides:
#   $work        a temporary directory (removed at exit, with every process started here)
#   $config      the three-body controller config on vcan0, lockstep (loop.clock: encoder)
#   $plant       the three-body plant
#   start_emu    starts stagectl-emu in lockstep in the background (pid in $emu_pid)
#   json_get F K prints key path K (dot separated) of JSON file F
#   fail MSG     prints MSG and the logs, exits 1
set -euo pipefail
stagectld=${1:?usage: $0 STAGECTLD STAGECTL_EMU STAGECTL SOURCE_DIR}
stagectl_emu=${2:?}
stagectl=${3:?}
source_dir=${4:?}
work=$(mktemp -d)
pids=()
cleanup() {
  for p in "${pids[@]}"; do kill -KILL "$p" 2>/dev/null || true; done
  rm -rf "$work"
}
trap cleanup EXIT

plant=$source_dir/config/plant/three-body.yaml
config=$work/three-body-vcan.yaml
# The repository's three-body case, on vcan0, lockstep. No SCHED_FIFO in CI. The encoder
# timeout is 1000 cycles (100 ms of wall time): under User-Mode Linux a process can be
# descheduled for tens of milliseconds, which must not read as a dead drive; the count is
# exact either way (the tests check it).
timeout_cycles=${STAGECTL_VCAN_TIMEOUT_CYCLES:-1000}
sed -e "s/^loop: {rate_hz: 10000}.*/loop: {rate_hz: 10000, clock: encoder, priority: 0}\ncan: {interface: vcan0, fd: true, node_id: 1}\nsafety: {encoder_timeout_cycles: $timeout_cycles, following_error_limit: 1.0e-3}/" \
  "$source_dir/config/three-body.yaml" >"$config"
grep -q "clock: encoder" "$config" || { echo "daemon_lib: could not derive the vcan config" >&2; exit 1; }

fail() {
  echo "$(basename "$0"): FAIL: $*" >&2
  for f in "$work"/*.log "$work"/*.json; do
    [ -f "$f" ] || continue
    echo "--- $f" >&2
    tail -n 60 "$f" >&2
  done
  exit 1
}

start_emu() {
  "$stagectl_emu" --plant "$plant" --config "$config" --interface vcan0 --lockstep "$@" \
    >"$work/emu.json" 2>"$work/emu.log" &
  emu_pid=$!
  pids+=("$emu_pid")
}

json_get() {
  python3 - "$1" "$2" <<'PY'
import json, sys
v = json.load(open(sys.argv[1]))
for k in sys.argv[2].split("."):
    v = v[int(k)] if isinstance(v, list) else v[k]
print(v)
PY
}
