#!/usr/bin/env bash
# vcan test: the learned θ survives a SIGTERM and a restart, bit for bit (docs/state.md).
# stagectld learns over vcan0 against stagectl-emu (lockstep) with state_dir in the work
# folder, is stopped by SIGTERM mid-profile (a controlled stop, exit 0, θ saved at the stop),
# then starts again on the same state_dir: its JSON summary's theta_initial must be the θ the
# first run's loop applied last (theta_applied, the one persisted: never a learner's θ the loop
# did not run with) exactly, and state.loaded_from the file.
# Usage: test_daemon_restart.sh STAGECTLD STAGECTL_EMU STAGECTL SOURCE_DIR
here=$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)
source "$here/daemon_lib.sh"

state=$work/state  # daemon_lib.sh's state_dir
grep -q "^state_dir: $state\$" "$config" || fail "the derived config's state_dir is not $state"

# One run: emulator, candump (to see the loop's progress), stagectld; SIGTERM once the loop
# has sent $1 actuator frames (one per cycle). Its JSON summary goes to $2.
run_once() {
  local cycles=$1 out=$2
  start_emu
  start_candump "$work/candump-$out.log" 201:7FF
  "$stagectld" --config "$config" --profile "$source_dir/config/profiles/three-body.yaml" \
    >"$work/$out.json" 2>"$work/$out.log" &
  local daemon_pid=$!
  pids+=("$daemon_pid")
  for _ in $(seq 1 900); do
    (($(grep -c ' vcan0 201#' "$work/candump-$out.log" || true) > cycles)) && break
    sleep 0.1
  done
  sigterm_daemon "$daemon_pid" "$out: "
  kill -INT "$dump_pid" 2>/dev/null || true
  wait "$dump_pid" 2>/dev/null || true
  kill -TERM "$emu_pid" 2>/dev/null || true
  wait "$emu_pid" 2>/dev/null || true
  [ "$(json_get "$work/$out.json" stop_reason)" = stopped ] || fail "$out: not stopped by SIGTERM"
}

# ~0.8 s of moves at 10 kHz: the adaptation (ω_F = 2 rad/s) has moved θ by then.
run_once 8000 first
[ "$(json_get "$work/first.json" state.saved_to)" = "$state/theta.json" ] ||
  fail "the first run did not save θ to $state/theta.json"
[ -f "$state/theta.json" ] || fail "no $state/theta.json"
run_once 300 second
[ "$(json_get "$work/second.json" state.loaded_from)" = "$state/theta.json" ] ||
  fail "the second run did not load $state/theta.json"

python3 - "$work/first.json" "$work/second.json" <<'PY' || fail "theta_initial is not the first run's θ"
import json, struct, sys
first = json.load(open(sys.argv[1]))
second = json.load(open(sys.argv[2]))
bits = lambda x: struct.pack("<d", x)  # -0.0 and 0.0 differ here, as they do in the loop
saved = first["theta_applied"]
resumed = second["theta_initial"]
print("first run's applied theta:", saved)
print("second run's initial theta:", resumed)
learned = [k for k in saved if bits(saved[k]) != bits(first["theta_initial"][k])]
if not learned:
    sys.exit("the first run learned nothing: the test would prove nothing")
bad = [k for k in saved if bits(saved[k]) != bits(resumed[k])]
if bad:
    sys.exit("differ in " + ", ".join(bad))
PY
echo "test_daemon_restart: ok"
