#!/usr/bin/env bash
# vcan test: the drive reports a fault (status bit 1) from sample 2000 on. drive_fault is
# category 0: the actuator frame answering sample 2000 already has enable = 0 and zero force,
# and the finite run ends there (stop_reason "fault", exit status 3) once the drive confirms
# the disable, within a few cycles.
# Usage: test_daemon_fault_exit.sh STAGECTLD STAGECTL_EMU STAGECTL SOURCE_DIR
here=$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)
source "$here/daemon_lib.sh"
fault_cycle=2000

start_candump "$work/candump.log" 201:7FF
# The first move of the three-body profile is under way at sample 2000 (0.2 s); the profile is
# far longer, so only the fault can end the run.
start_emu --fault fault-bit --fault-after-cycles "$fault_cycle"
"$stagectld" --config "$config" --profile "$source_dir/config/profiles/three-body.yaml" \
  >"$work/daemon.json" 2>"$work/daemon.log" &
daemon_pid=$!
pids+=("$daemon_pid")
# 2000 lockstep cycles take 3–20 s under UML; 120 s means it did not end.
for _ in $(seq 1 1200); do
  kill -0 "$daemon_pid" 2>/dev/null || break
  sleep 0.1
done
if kill -0 "$daemon_pid" 2>/dev/null; then
  kill -TERM "$daemon_pid"
  fail "the daemon did not end its run at the drive fault"
fi
set +e
wait "$daemon_pid"
rc=$?
set -e
sleep 0.3
kill -INT "$dump_pid" 2>/dev/null || true
wait "$dump_pid" 2>/dev/null || true
kill -TERM "$emu_pid" 2>/dev/null || true
wait "$emu_pid" 2>/dev/null || true
((rc == 3)) || fail "stagectld exited $rc, expected 3 (a finite run ended at a fault)"

python3 - "$work/daemon.json" "$fault_cycle" <<'PY' || fail "wrong fault behaviour"
import json, sys
d = json.load(open(sys.argv[1]))
k = int(sys.argv[2])
ok = True
def check(what, cond, detail):
    global ok
    print(("ok   " if cond else "FAIL ") + what + ": " + detail)
    ok = ok and cond
s = d["safety"]
check("ended at the fault", d["stop_reason"] == "fault", d["stop_reason"])
check("cause", s["cause"] == "drive_fault", s["cause"])
check("category 0", s["category"] == 0, str(s["category"]))
check("one trip", s["trips"] == 1, str(s["trips"]))
check("tripped on the faulty sample", s["trip_cycle"] == k, str(s["trip_cycle"]))
# It ends when the drive confirms the disable (the next sample) or after
# disable_confirm_cycles + 1 cycles at most; 30 is a generous bound on "at once".
check("stopped shortly after", k <= d["last_cycle"] <= k + 30, str(d["last_cycle"]))
check("moved before", d["loop"]["closed_cycles"] >= k // 2, str(d["loop"]["closed_cycles"]))
sys.exit(0 if ok else 1)
PY

# The bus: every actuator frame echoing sample 2000 (bytes 4–5, little-endian: d0 07) has
# enable 0 and force 0; the one echoing sample 1999 was still enabled (so the check can fail).
python3 - "$work/candump.log" "$fault_cycle" <<'PY' || fail "the drive was not disabled in the detection cycle"
import sys
k = int(sys.argv[2])
at, before = [], []
for line in open(sys.argv[1]):
    parts = line.split()
    if len(parts) < 3 or not parts[2].upper().startswith("201#"):
        continue
    p = parts[2].split("#")[-1]
    if parts[2].startswith("201##"):
        p = p[1:]  # the FD flags digit
    b = bytes.fromhex(p)
    seq = b[4] | b[5] << 8
    force = int.from_bytes(b[0:4], "little", signed=True)
    if seq == k:
        at.append((line.strip(), force, b[6]))
    elif seq == k - 1:
        before.append(b[6])
ok = True
for line, force, control in at:
    good = control & 1 == 0 and force == 0
    print(("ok   " if good else "FAIL ") + f"answer to sample {k}: {line} (force {force}, control {control:#04x})")
    ok = ok and good
if not at:
    print(f"FAIL no actuator frame echoes sample {k}")
    ok = False
if not any(c & 1 for c in before):
    print(f"FAIL the answer to sample {k - 1} was not enabled: {before}")
    ok = False
sys.exit(0 if ok else 1)
PY
echo "test_daemon_fault_exit: ok"
