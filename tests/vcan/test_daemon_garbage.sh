#!/usr/bin/env bash
# vcan test: garbage from cansend and cangen — wrong lengths and flags on our IDs, random IDs
# other than ours, a flood of about 10 000 frames — is counted and ignored; the loop's results are
# unchanged (θ and the errors agree with `stagectl sim` as in test 1, on a shorter profile).
# Usage: test_daemon_garbage.sh STAGECTLD STAGECTL_EMU STAGECTL SOURCE_DIR
here=$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)
# No safety trip wanted here. A UML stall of > 100 ms is no fault in lockstep: the encoder
# timeout counts samples lost in the drive's sequence (none on vcan), and the silent-peer
# timeout is daemon_lib.sh's 5 s (test_daemon_emulator_killed.sh tests it).
source "$here/daemon_lib.sh"

# Six short moves and a 1.5 s dwell (1.9 s simulated, 19 300 cycles): the garbage must
# arrive while the loop runs (checked by the counts). It is all out about 6 s after the daemon
# starts (3 s wait, 20 cansend processes, the flood), and lockstep under User-Mode Linux runs
# at 700–1600 cycles/s (docs/vcan-harness.md), so the loop runs for 12–28 s. Six, not three:
# the window estimator holds θ until it has averaged 1/ω_F of updating windows
# (docs/learning.md, 4.1), which three moves of 5 mm do not reach (θa stays 0).
profile=$work/profile.yaml
cat >"$profile" <<'YAML'
moves:
  - {to: 0.005, dwell: 0.02}
  - {to: -0.002, dwell: 0.02}
  - {to: 0.0, dwell: 0.02}
  - {to: 0.005, dwell: 0.02}
  - {to: -0.002, dwell: 0.02}
  - {to: 0.0, dwell: 1.5}
YAML
"$stagectl" sim --config "$config" --plant "$plant" --profile "$profile" --json \
  >"$work/sim.json" 2>"$work/sim.log" || fail "stagectl sim failed"
start_emu
"$stagectld" --config "$config" --profile "$profile" >"$work/daemon.json" 2>"$work/daemon.log" &
daemon_pid=$!
pids+=("$daemon_pid")
# The daemon must have its socket open before the garbage goes out, or the kernel has no one
# to deliver it to: ready means it has exchanged frames with the drive. The profile runs for
# 11 s or more under UML, so the garbage comes mid-profile.
wait_daemon_ready "$work/daemon.log" "$daemon_pid"
# On our encoder ID: wrong lengths (classic and FD), an RTR frame, an extended-ID frame.
for i in $(seq 1 5); do
  cansend vcan0 181#0102 || true
  cansend vcan0 181##10102030405060708090A0B0C || true
  cansend vcan0 181#R || true
  cansend vcan0 00000181#0000000000000000 || true
done
# A flood of 10 000 random frames, no gap: 20 random IDs (500 frames each), random lengths and
# data. Never our two IDs: a random frame there can be well formed (the right length, no
# reserved bits; about once in a hundred runs with per-frame random IDs) and is then a second
# drive with a random sequence or a second controller with a random force, which is a bus
# fault, not garbage (test_daemon_fault_exit.sh and the sequence tests cover those).
for id in $(shuf -i 0-2047 -n 22); do
  ((id == 0x181 || id == 0x201)) && continue
  cangen vcan0 -g 0 -n 500 -I "$(printf '%03X' "$id")" -L r -D r -p 10 >/dev/null 2>&1 || true
done
wait "$daemon_pid" || fail "stagectld exited $?"
kill -TERM "$emu_pid" 2>/dev/null || true
wait "$emu_pid" 2>/dev/null || true

python3 - "$work/daemon.json" "$work/sim.json" <<'PY' || fail "garbage changed the results"
import json, sys
d = json.load(open(sys.argv[1]))
s = json.load(open(sys.argv[2]))
ok = True
def check(what, cond, detail):
    global ok
    print(("ok   " if cond else "FAIL ") + what + ": " + detail)
    ok = ok and cond
e = d["frames"]["encoder"]
check("profile done", d["stop_reason"] == "profile_done", d["stop_reason"])
check("no safety trip", d["safety"]["trips"] == 0, d["safety"]["cause"])
check("wrong lengths counted", e["wrong_length"] >= 10, str(e["wrong_length"]))
check("wrong flags counted", e["wrong_flags"] >= 10, str(e["wrong_flags"]))
# θa as in test 1 (1 %); θd is far from converged after six moves and as sensitive to the
# publication timing as the simulator is to learning.publish_hz (docs/daemon.md): not compared.
a, b = d["theta"]["acceleration"], s["theta"]["acceleration"]
rel = abs(a - b) / abs(b)
check("theta.acceleration", rel < 0.01, f"daemon {a:.6g} sim {b:.6g} rel {rel:.2%}")
for stat in ("rms_m", "peak_m"):
    a, b = d["error"]["all"][stat], s["error"]["all"][stat]
    rel = abs(a - b) / abs(b)
    check("error.all." + stat, rel < 0.10, f"daemon {a:.4g} sim {b:.4g} rel {rel:.1%}")
sys.exit(0 if ok else 1)
PY
echo "test_daemon_garbage: ok"
