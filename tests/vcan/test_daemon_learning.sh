#!/usr/bin/env bash
# vcan test: stagectld and stagectl-emu as separate processes over vcan0 in
# lockstep, ≥ 20 s of simulated three-body moves with learning. The learned θ agrees with
# `stagectl sim` on the same config and profile within 1 % relative, the error metrics within
# 10 %. (The only difference allowed is when the learning thread publishes θ.)
# Usage: test_daemon_learning.sh STAGECTLD STAGECTL_EMU STAGECTL SOURCE_DIR
here=$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)
# No safety trip wanted here. A UML stall of > 100 ms is no fault in lockstep: the encoder
# timeout counts samples lost in the drive's sequence (none on vcan), and the silent-peer
# timeout is daemon_lib.sh's 5 s (test_daemon_emulator_killed.sh tests it).
source "$here/daemon_lib.sh"

# The 60-move three-body profile (11.4 s) twice: ≈ 23 s simulated.
profile=$work/profile.yaml
sed -e 's/^repeat: 1/repeat: 2/' "$source_dir/config/profiles/three-body.yaml" >"$profile"
grep -q "repeat: 2" "$profile" || fail "could not derive the profile"

"$stagectl" sim --config "$config" --plant "$plant" --profile "$profile" --json \
  >"$work/sim.json" 2>"$work/sim.log" || fail "stagectl sim failed"
start_emu
"$stagectld" --config "$config" --profile "$profile" >"$work/daemon.json" 2>"$work/daemon.log" ||
  fail "stagectld exited $?"
kill -TERM "$emu_pid" 2>/dev/null || true
wait "$emu_pid" 2>/dev/null || true

python3 - "$work/daemon.json" "$work/sim.json" "$source_dir/tests/vcan" <<'PY' || fail "daemon and sim disagree"
import json, sys
sys.dont_write_bytecode = True  # no __pycache__ in the source tree
sys.path.insert(0, sys.argv[-1])
import daemon_checks
d = json.load(open(sys.argv[1]))
s = json.load(open(sys.argv[2]))
check = daemon_checks.Checks()
check("profile done", d["stop_reason"] == "profile_done", d["stop_reason"])
check("simulated >= 20 s", d["simulated_s"] >= 20.0, str(d["simulated_s"]))
check("no safety trip", d["safety"]["trips"] == 0, d["safety"]["cause"])
check("no ring overflow", d["learning"]["ring_overflows"] == 0, str(d["learning"]["ring_overflows"]))
daemon_checks.agrees_with_sim(check, d, s)
print("lockstep frames/s:", d["loop"]["closed_cycles"] / d["wall_s"])
sys.exit(0 if check.ok else 1)
PY
echo "test_daemon_learning: ok"
