#!/usr/bin/env bash
# Shared set-up for the daemon-over-vcan0 tests (tests/vcan/test_daemon_*.sh). Sourced, not run.
# Usage in a test: source daemon_lib.sh STAGECTLD STAGECTL_EMU STAGECTL SOURCE_DIR
# Runs inside tools/uml-run (vcan0 exists, MTU 72). Provides:
#   $work        a temporary directory (removed at exit, with every process started here)
#   $config      the three-body controller config on vcan0, lockstep (loop.clock: encoder)
#   $plant       the three-body plant
#   start_emu    starts stagectl-emu in lockstep in the background (pid in $emu_pid)
#   start_candump FILE FILTER   candump -L (line-buffered) in the background (pid in $dump_pid)
#   payload LINE prints the 16 hex digits of a candump -L line's payload (classic or FD)
#   json_get F K prints key path K (dot separated) of JSON file F
#   fail MSG     prints MSG and the logs, exits 1
#   sigterm_daemon PID WHAT  SIGTERM to stagectld PID; fails unless it exits 0 (a controlled stop)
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
# The repository's three-body case, on vcan0, lockstep. No SCHED_FIFO in CI.
# - encoder_timeout_cycles counts samples lost in the drive's sequence (a forward jump), not
#   wall time: vcan loses none, so 1000 only guards against a broken bus.
# - peer_timeout_s: a silent drive is peer_lost after this much of the loop's own running
#   time. UML delivers frames on its 1 ms tick and can stall a process for tens of
#   milliseconds (docs/vcan-harness.md), so 5 s, not the default 0.5 s; the emulator-killed test
#   measures the trip against it.
# Every top-level key of three-body.yaml is kept except `loop:` and `can:` (the file's two
# buses; the tests run on vcan0 alone, test_daemon_two_buses.sh splits it), which are replaced,
# and `safety:`, which this file writes (a second one would be a duplicate key).
timeout_cycles=${STAGECTL_VCAN_TIMEOUT_CYCLES:-1000}
peer_timeout_s=${STAGECTL_VCAN_PEER_TIMEOUT_S:-5}
grep -Eq '^safety:' "$source_dir/config/three-body.yaml" && {
  echo "daemon_lib: config/three-body.yaml now has a safety: section; merge it here" >&2
  exit 1
}
sed -e '/^can: /d' -e "s/^loop: {rate_hz: 10000}.*/loop: {rate_hz: 10000, clock: encoder, priority: 0}\ncan: {interface: vcan0, fd: true, node_id: 1}\nsafety: {encoder_timeout_cycles: $timeout_cycles, peer_timeout_s: $peer_timeout_s, following_error_limit: 1.0e-3}/" \
  "$source_dir/config/three-body.yaml" >"$config"
grep -q "clock: encoder" "$config" || { echo "daemon_lib: could not derive the vcan config" >&2; exit 1; }
# The tests play their profile at start: the drive must be enabled without the enable command.
grep -q '^start: {enable: on_start}' "$config" ||
  { echo "daemon_lib: three-body.yaml no longer has start: {enable: on_start}" >&2; exit 1; }
# The learned θ is kept in this test's folder: a run never starts from another run's θ (the
# default /var/lib/stagectl is the host's, through hostfs).
echo "state_dir: $work/state" >>"$config"
# Its control socket too: tests run side by side, each in its own guest on the host's /run.
echo "control: {socket: $work/control.sock}" >>"$config"
dups=$(grep -Eo '^[A-Za-z_]+:' "$config" | sort | uniq -d)
[ -z "$dups" ] || { echo "daemon_lib: duplicate top-level keys in $config: $dups" >&2; exit 1; }

fail() {
  echo "$(basename "$0"): FAIL: $*" >&2
  for f in "$work"/*.log "$work"/*.json; do
    [ -f "$f" ] || continue
    echo "--- $f" >&2
    tail -n 60 "$f" >&2
  done
  exit 1
}

# The drive's command watchdog counts lockstep resend timeouts (20 ms each by default). Under
# UML the daemon can be descheduled for longer than 3 of them (the emulator's default), which
# would disable the drive under a live controller; 100 (2 s) unless a test sets its own
# (test_daemon_drive_watchdog.sh tests the watchdog itself).
emu_watchdog_args=(--command-timeout-cycles "${STAGECTL_VCAN_EMU_COMMAND_TIMEOUT:-100}")
start_emu() {
  "$stagectl_emu" --plant "$plant" --config "$config" --interface vcan0 --lockstep \
    "${emu_watchdog_args[@]}" "$@" \
    >"$work/emu.json" 2>"$work/emu.log" &
  emu_pid=$!
  pids+=("$emu_pid")
}

sigterm_daemon() {
  kill -TERM "$1"
  set +e
  wait "$1"
  local rc=$?
  set -e
  ((rc == 0)) || fail "$2stagectld exited $rc after SIGTERM, expected 0 (a controlled stop)"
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

# Waits until the daemon's log (stderr) says it is ready: the drive answers and the loop has
# kept its deadlines for the readiness count of cycles (src/runtime/daemon.cpp). Under a loaded
# UML that can take seconds; a fixed sleep either wastes them or is too short.
wait_daemon_ready() {
  local log=$1 pid=$2
  for _ in $(seq 1 600); do
    grep -q 'ready: the drive answers' "$log" 2>/dev/null && return 0
    kill -0 "$pid" 2>/dev/null || fail "the daemon ended before it was ready"
    sleep 0.1
  done
  fail "the daemon was not ready within 60 s"
}

start_candump() {
  stdbuf -oL candump -L "vcan0,$2" >"$1" 2>"$work/candump.err" &
  dump_pid=$!
  pids+=("$dump_pid")
  sleep 0.2
}

# candump -L: "(t) vcan0 201#<16 hex>" (classic) or "(t) vcan0 201##<flags><16 hex>" (FD).
payload() {
  local p=${1##*#}
  [[ $1 == *"##"* ]] && p=${p:1}
  printf '%s\n' "$p"
}

# Little-endian field of a payload: le_hex PAYLOAD FIRST_BYTE NBYTES prints it as hex, MSB first.
le_hex() {
  local p=$1 i out=""
  for ((i = $2 + $3 - 1; i >= $2; i--)); do out+=${p:$((2 * i)):2}; done
  printf '%s\n' "$out"
}
