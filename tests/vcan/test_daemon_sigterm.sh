#!/usr/bin/env bash
# vcan test: SIGTERM to stagectld mid-move is a controlled stop (decelerate, hold stop.hold_s,
# disable), then exit 0 with stop_reason "stopped"; the last actuator frame on the bus, as
# candump sees it, has enable = 0 and zero force (protocol v2: force bytes 0–3, control byte 6).
# Usage: test_daemon_sigterm.sh STAGECTLD STAGECTL_EMU STAGECTL SOURCE_DIR
here=$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)
source "$here/daemon_lib.sh"

start_candump "$work/candump.log" 201:7FF
start_emu
"$stagectld" --config "$config" --profile "$source_dir/config/profiles/three-body.yaml" \
  >"$work/daemon.json" 2>"$work/daemon.log" &
daemon_pid=$!
pids+=("$daemon_pid")
# Mid-move: wait until the loop has closed some cycles (the first move lasts ~1000 cycles; UML
# runs 700–1600 cycles/s, less on a loaded machine), rather than a fixed time that a slow
# User-Mode Linux may not fill.
for _ in $(seq 1 600); do
  (($(grep -c ' vcan0 201#' "$work/candump.log" || true) > 200)) && break
  sleep 0.1
done
sigterm_daemon "$daemon_pid" ""
sleep 0.3
kill -INT "$dump_pid" 2>/dev/null || true
wait "$dump_pid" 2>/dev/null || true
kill -TERM "$emu_pid" 2>/dev/null || true
wait "$emu_pid" 2>/dev/null || true

[ "$(json_get "$work/daemon.json" stop_reason)" = stopped ] || fail "not stopped by SIGTERM"
[ "$(json_get "$work/daemon.json" safety.state)" = operational ] || fail "a safety trip"
json_get "$work/daemon.json" stop.rest_position_m >/dev/null || fail "no stop object in the JSON"
frames=$(grep -c ' vcan0 201#' "$work/candump.log" || true)
((frames > 20)) || fail "only $frames actuator frames seen"
last=$(grep ' vcan0 201#' "$work/candump.log" | tail -n 1)
p=$(payload "$last")
force=${p:0:8}
control=${p:12:2}
echo "last actuator frame: $last (force $force, control $control)"
[ "$force" = 00000000 ] || fail "last actuator frame has force $force"
[ "$control" = 00 ] || fail "last actuator frame has control bits $control"
# The moves before it were real: some frame was enabled with a nonzero force.
enabled_force=0
while read -r line; do
  [[ $line == *' vcan0 201#'* ]] || continue
  q=$(payload "$line")
  [ "${q:12:2}" = 01 ] && [ "${q:0:8}" != 00000000 ] && { enabled_force=1; break; }
done <"$work/candump.log"
((enabled_force)) || fail "no enabled frame with a nonzero force seen"
echo "test_daemon_sigterm: ok"
