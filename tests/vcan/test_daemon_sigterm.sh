#!/usr/bin/env bash
# vcan test: SIGTERM to stagectld mid-move; the last actuator frame on the bus, as
# candump sees it, has enable = 0 and zero force.
# Usage: test_daemon_sigterm.sh STAGECTLD STAGECTL_EMU STAGECTL SOURCE_DIR
here=$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)
# No safety trip wanted here: under User-Mode Linux a process can stall for > 100 ms, so the
# encoder timeout is 2 s of wall time (test_daemon_emulator_killed.sh tests the timeout).
STAGECTL_VCAN_TIMEOUT_CYCLES=${STAGECTL_VCAN_TIMEOUT_CYCLES:-20000}
source "$here/daemon_lib.sh"

candump -L vcan0,201:7FF >"$work/candump.log" 2>"$work/candump.err" &
dump_pid=$!
pids+=("$dump_pid")
sleep 0.2
start_emu
"$stagectld" --config "$config" --profile "$source_dir/config/profiles/three-body.yaml" \
  >"$work/daemon.json" 2>"$work/daemon.log" &
daemon_pid=$!
pids+=("$daemon_pid")
# Mid-move: wait until the loop has closed some cycles (the first move lasts ~1000 cycles; UML
# runs ~200 cycles/s, much less on a loaded machine), rather than a fixed time that a slow
# User-Mode Linux may not fill.
for _ in $(seq 1 600); do
  (($(grep -c ' vcan0 201#' "$work/candump.log" || true) > 200)) && break
  sleep 0.1
done
kill -TERM "$daemon_pid"
wait "$daemon_pid" || fail "stagectld exited $?"
sleep 0.3
kill -INT "$dump_pid" 2>/dev/null || true
wait "$dump_pid" 2>/dev/null || true
kill -TERM "$emu_pid" 2>/dev/null || true
wait "$emu_pid" 2>/dev/null || true

[ "$(json_get "$work/daemon.json" stop_reason)" = stopped ] || fail "not stopped by SIGTERM"
frames=$(grep -c ' vcan0 201#' "$work/candump.log" || true)
((frames > 20)) || fail "only $frames actuator frames seen"
last=$(grep ' vcan0 201#' "$work/candump.log" | tail -n 1)
# candump -L: "(t) vcan0 201#<16 hex>" (classic) or "(t) vcan0 201##<flags><16 hex>" (FD).
payload=${last##*#}
[[ $last == *"##"* ]] && payload=${payload:1}
force=${payload:0:8}
control=${payload:10:2}
echo "last actuator frame: $last (force $force, control $control)"
[ "$force" = 00000000 ] || fail "last actuator frame has force $force"
[ "$control" = 00 ] || fail "last actuator frame has control bits $control"
# The moves before it were real: some frame was enabled with a nonzero force.
grep ' vcan0 201#' "$work/candump.log" | grep -qv '#\(1\)\?00000000' || fail "no nonzero force seen"
echo "test_daemon_sigterm: ok"
