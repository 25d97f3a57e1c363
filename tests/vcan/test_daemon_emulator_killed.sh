#!/usr/bin/env bash
# vcan test: the emulator is killed (SIGKILL) mid-move; the daemon enters the safe
# state after exactly encoder_timeout_cycles missed cycles, keeps running (disable frames every
# period) and reports the cause.
# Usage: test_daemon_emulator_killed.sh STAGECTLD STAGECTL_EMU STAGECTL SOURCE_DIR
here=$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)
source "$here/daemon_lib.sh"

start_emu
"$stagectld" --config "$config" --profile "$source_dir/config/profiles/three-body.yaml" \
  --run-forever >"$work/daemon.json" 2>"$work/daemon.log" &
daemon_pid=$!
pids+=("$daemon_pid")
# Mid-move: the first move starts at t = 0 and lasts ~100 ms (1000 cycles). Under User-Mode
# Linux lockstep runs at only ~200 cycles/s (frames are delivered on the 1 ms tick).
sleep 3
kill -KILL "$emu_pid"
sleep 4 # the timeout (1000 periods = 0.1 s), then the loop keeps iterating in the safe state
kill -0 "$daemon_pid" 2>/dev/null || fail "the daemon died with the emulator"
kill -TERM "$daemon_pid"
wait "$daemon_pid" || fail "stagectld exited $?"

python3 - "$work/daemon.json" "$timeout_cycles" <<'PY' || fail "wrong safety behaviour"
import json, sys
d = json.load(open(sys.argv[1]))
timeout = int(sys.argv[2])
ok = True
def check(what, cond, detail):
    global ok
    print(("ok   " if cond else "FAIL ") + what + ": " + detail)
    ok = ok and cond
check("stopped by SIGTERM", d["stop_reason"] == "stopped", d["stop_reason"])
check("safe state", d["safety"]["state"] == "safe", d["safety"]["state"])
check("cause", d["safety"]["cause"] == "encoder_timeout", d["safety"]["cause"])
check("one trip", d["safety"]["trips"] == 1, str(d["safety"]["trips"]))
# The trip comes when encoder_timeout_cycles periods have passed without a frame; the value is
# the periods counted then (more only if the loop itself woke late: allow 10 %).
check("within encoder_timeout_cycles", timeout <= d["safety"]["trip_value"] <= 1.1 * timeout,
      f'{d["safety"]["trip_value"]} missed cycles')
check("tripped on the last sample", d["safety"]["trip_cycle"] == d["last_cycle"],
      f'{d["safety"]["trip_cycle"]} vs {d["last_cycle"]}')
# Under UML the safe-state loop wakes on the 1 ms tick at best (~500/s seen): "kept running"
# means it went on iterating for hundreds of periods after the trip, not a particular rate.
check("kept running", d["loop"]["safe_cycles"] > 200, str(d["loop"]["safe_cycles"]))
check("moved before", d["loop"]["closed_cycles"] >= 10, str(d["loop"]["closed_cycles"]))
sys.exit(0 if ok else 1)
PY
echo "test_daemon_emulator_killed: ok"
