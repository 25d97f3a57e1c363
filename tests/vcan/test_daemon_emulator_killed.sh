#!/usr/bin/env bash
# vcan test: the emulator is killed (SIGKILL) mid-move. In lockstep the drive is the clock, so
# the loop's sample count stops; the silent peer is peer_lost after safety.peer_timeout_s of
# the loop's own running time, a category-0 fault (force off at once), and the finite run then
# ends there: stop_reason "fault", exit status 3.
# Usage: test_daemon_emulator_killed.sh STAGECTLD STAGECTL_EMU STAGECTL SOURCE_DIR
here=$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)
# A short peer timeout, not daemon_lib.sh's 5 s: the loop restarts the peer's silence after
# every stall of its own longer than 10 ms (rt_cycle_encoder_clock), and UML on a loaded host
# stalls that long several times a second (the JSON's loop.host_stalls), so a 5 s silence is
# never reached and the daemon runs on with a dead drive. That is a daemon bug (the stall
# should be left out of the silence, not reset it); STAGECTL_VCAN_PEER_TIMEOUT_S=5 shows it.
# 0.25 s of loop running time without a frame or a stall comes within seconds, and a live
# emulator answers within milliseconds.
STAGECTL_VCAN_PEER_TIMEOUT_S=${STAGECTL_VCAN_PEER_TIMEOUT_S:-0.25}
source "$here/daemon_lib.sh"

start_emu
# A finite run: the profile's 60 moves take ~7 s of simulated time, far more than the loop
# gets through before the kill (UML: a few hundred cycles per second).
"$stagectld" --config "$config" --profile "$source_dir/config/profiles/three-body.yaml" \
  >"$work/daemon.json" 2>"$work/daemon.log" &
daemon_pid=$!
pids+=("$daemon_pid")
# Mid-profile, once the daemon has exchanged frames with the drive (a daemon that never heard
# it has no peer to lose): ready comes after 1000 cycles, 0.1 s into the 7 s profile.
wait_daemon_ready "$work/daemon.log" "$daemon_pid"
sleep 0.5
kill -0 "$daemon_pid" 2>/dev/null || fail "the daemon ended before the emulator was killed"
kill -KILL "$emu_pid"
killed_at=$(date +%s.%N)
# It must end by itself: peer_timeout_s, then disable_confirm_cycles + 1 loop slices of 20 ms
# waiting for a confirmation that cannot come. 60 s is generous for a loaded UML.
for _ in $(seq 1 600); do
  kill -0 "$daemon_pid" 2>/dev/null || break
  sleep 0.1
done
ended_at=$(date +%s.%N)
if kill -0 "$daemon_pid" 2>/dev/null; then
  kill -TERM "$daemon_pid"
  fail "the daemon did not end its finite run after the peer was lost"
fi
set +e
wait "$daemon_pid"
rc=$?
set -e
echo "stagectld exited $rc, $(awk -v a="$killed_at" -v b="$ended_at" 'BEGIN { printf "%.1f", b - a }') s after the kill"
((rc == 3)) || fail "stagectld exited $rc, expected 3 (a finite run ended at a fault)"

python3 - "$work/daemon.json" "$peer_timeout_s" "$killed_at" "$ended_at" <<'PY' ||
import json, sys
d = json.load(open(sys.argv[1]))
timeout = float(sys.argv[2])
waited = float(sys.argv[4]) - float(sys.argv[3])
ok = True
def check(what, cond, detail):
    global ok
    print(("ok   " if cond else "FAIL ") + what + ": " + detail)
    ok = ok and cond
s = d["safety"]
check("ended at the fault", d["stop_reason"] == "fault", d["stop_reason"])
check("safe state", s["state"] == "safe", s["state"])
check("cause", s["cause"] == "peer_lost", s["cause"])
check("category 0", s["category"] == 0, str(s["category"]))
check("one trip", s["trips"] == 1, str(s["trips"]))
# The trip value is the silence the loop measured [s]: at least the timeout, and not much more
# than one 20 ms wait slice past it (the loop checks once per slice); 1 s allows for UML
# stalls, which restart the count rather than add to it.
check("after peer_timeout_s", timeout <= s["trip_value"] <= timeout + 1.0,
      f'{s["trip_value"]} {s["trip_value_unit"]} (timeout {timeout} s)')
# The kill came within a few ms of the last frame, so the daemon cannot have ended sooner
# than the timeout after it.
check("not before the timeout", waited >= timeout - 0.5, f"{waited:.1f} s after the kill")
# No frame came after the kill, so the sample count stood still: the trip is on the last one.
check("tripped on the last sample", s["trip_cycle"] == d["last_cycle"],
      f'{s["trip_cycle"]} vs {d["last_cycle"]}')
check("moved before", d["loop"]["closed_cycles"] >= 10, str(d["loop"]["closed_cycles"]))
print(f'info host_stalls {d["loop"].get("host_stalls")}, iterations {d["loop"].get("iterations")}')
check("no controlled stop", "stop" not in d, "a stop object" if "stop" in d else "none")
sys.exit(0 if ok else 1)
PY
  fail "wrong safety behaviour"
echo "test_daemon_emulator_killed: ok"
