#!/usr/bin/env bash
# vcan test: the drive's own command watchdog. stagectld is killed (SIGKILL: no last frame)
# while the drive is enabled; stagectl-emu must then disable itself after
# --command-timeout-cycles missed periods (lockstep: resend timeouts without an answer).
# Lockstep with a short resend timeout rather than the real-time mode: under UML the timer
# clock's 10 kHz periods are ~1 ms ticks, which would read as missed commands while the daemon
# is alive. The drive's actual state is status bit 2 of its encoder frames (docs/protocol.md);
# the emulator's JSON has watchdog_trips and last_enable (the last accepted command) but no
# field for the actual enabled state, so the bus tells it.
# Usage: test_daemon_drive_watchdog.sh STAGECTLD STAGECTL_EMU STAGECTL SOURCE_DIR
here=$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)
# 5 resend timeouts of 100 ms: the drive disables itself 0.5 s after the last command. A live
# daemon under UML answers within tens of ms, so 0.5 s of silence is the kill, not a stall.
watchdog_cycles=5
resend_ms=100
STAGECTL_VCAN_EMU_COMMAND_TIMEOUT=$watchdog_cycles
source "$here/daemon_lib.sh"

start_candump "$work/candump.log" 181:7FF,201:7FF
start_emu --resend-timeout-ms "$resend_ms"
"$stagectld" --config "$config" --profile "$source_dir/config/profiles/three-body.yaml" \
  >"$work/daemon.json" 2>"$work/daemon.log" &
daemon_pid=$!
pids+=("$daemon_pid")
# Mid-move (the first move lasts ~1000 cycles), the drive enabled.
for _ in $(seq 1 600); do
  (($(grep -c ' vcan0 201#' "$work/candump.log" || true) > 200)) && break
  sleep 0.1
done
kill -0 "$daemon_pid" 2>/dev/null || fail "the daemon ended before it was killed"
kill -KILL "$daemon_pid"
wait "$daemon_pid" 2>/dev/null || true
# The trip comes 0.5 s after the last command; 2 s leaves room for more resends after it.
sleep 2
kill -TERM "$emu_pid"
wait "$emu_pid" || fail "stagectl-emu exited $?"
sleep 0.3
kill -INT "$dump_pid" 2>/dev/null || true
wait "$dump_pid" 2>/dev/null || true

python3 - "$work/emu.json" "$work/candump.log" "$watchdog_cycles" <<'PY' || fail "the drive did not disable itself"
import json, sys
e = json.load(open(sys.argv[1]))
n = int(sys.argv[3])
ok = True
def check(what, cond, detail):
    global ok
    print(("ok   " if cond else "FAIL ") + what + ": " + detail)
    ok = ok and cond
check("watchdog tripped once", e["watchdog_trips"] == 1, str(e["watchdog_trips"]))
# The last command the drive accepted was an enable: the disable was the drive's own.
check("last command was enable", e["last_enable"] is True, str(e["last_enable"]))
check("resent after the kill", e["resends"] >= n + 1, str(e["resends"]))

encoder, actuator = [], []
for line in open(sys.argv[2]):
    parts = line.split()
    if len(parts) < 3:
        continue
    ident, _, data = parts[2].partition("#")
    if data.startswith("#"):
        data = data[2:]  # CAN FD: "##<flags digit><payload>"
    b = bytes.fromhex(data)
    if ident.upper() == "181":
        encoder.append((b[5] | b[6] << 8, b[7]))
    elif ident.upper() == "201":
        actuator.append((b[4] | b[5] << 8, b[6]))
check("frames seen", len(encoder) > 200 and len(actuator) > 200,
      f"{len(encoder)} encoder, {len(actuator)} actuator")
if encoder and actuator:
    check("the daemon's last frame enabled the drive", actuator[-1][1] & 1 == 1,
          f"sample {actuator[-1][0]}, control {actuator[-1][1]:#04x}")
    # The last sample the drive sent, then resent every resend timeout: the first n of its
    # frames (the original and n − 1 resends) still report the drive enabled (bit 2); the
    # n-th timeout trips the watchdog, so from the n-th resend on the bit is clear.
    last_seq = encoder[-1][0]
    same = [status for seq, status in encoder if seq == last_seq]
    bits = "".join("1" if s & 4 else "0" for s in same)
    check("enabled for n frames, then disabled",
          len(same) > n and all(s & 4 for s in same[:n]) and not any(s & 4 for s in same[n:]),
          f"sample {last_seq}: drive-enabled bit per frame {bits}")
sys.exit(0 if ok else 1)
PY
echo "test_daemon_drive_watchdog: ok"
