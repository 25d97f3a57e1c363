#!/usr/bin/env bash
# vcan test: live retuning over vcan0 (docs/reload.md). stagectld and stagectl-emu in lockstep;
# mid-profile the YAML's kp is raised by 25 % (and loop.priority changed, restart-only) and
# the daemon gets SIGHUP: the log names feedback.pid.kp as changed and applied at a cycle
# boundary with its force step, and loop.priority as refused. Then an invalid file (kp: -3) and
# SIGHUP: the log has the error with file:line:col, nothing is applied, the run goes on; at
# SIGTERM the summary counts 2 SIGHUPs and 1 retune, no safety trip. The force step at the switch
# is checked against its bound, and over the control socket the running kp and θ after the
# invalid file (`stagectl config`, `params`, `status`).
# Usage: test_daemon_reload.sh STAGECTLD STAGECTL_EMU STAGECTL SOURCE_DIR
here=$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)
source "$here/daemon_lib.sh"

live=$work/reload.yaml
# The shared config already keeps the control socket and θ in the test's folder.
cp "$config" "$live"
grep -q 'kp: 5.9218e5' "$live" || fail "three-body.yaml no longer has kp: 5.9218e5"

frames() { grep -c ' vcan0 201#' "$work/candump.log" || true; }
wait_frames() {  # wait_frames N: until N actuator frames were seen (≤ 60 s)
  for _ in $(seq 1 600); do
    (($(frames) > $1)) && return 0
    sleep 0.1
  done
  fail "fewer than $1 actuator frames after 60 s"
}
wait_log() {  # wait_log REGEX: until the daemon's log has a matching line (≤ 30 s)
  for _ in $(seq 1 300); do
    grep -Eq "$1" "$work/daemon.log" && return 0
    sleep 0.1
  done
  fail "no log line matching '$1'"
}

start_candump "$work/candump.log" 201:7FF
start_emu
"$stagectld" --config "$live" --profile "$source_dir/config/profiles/three-body.yaml" \
  >"$work/daemon.json" 2>"$work/daemon.log" &
daemon_pid=$!
pids+=("$daemon_pid")
wait_frames 1500

sed -i -e 's/kp: 5.9218e5/kp: 7.40225e5/' -e 's/priority: 0}/priority: 1}/' "$live"
kill -HUP "$daemon_pid"
wait_log 'reload 1: changed feedback\.pid\.kp \(applied at cycle [0-9]+; force step'
grep -q 'loop.priority changed but takes effect only at a restart' "$work/daemon.log" ||
  fail "loop.priority not refused by name"
grep -E 'reload 1: changed' "$work/daemon.log"
# The stated bound (docs/reload.md): the force step at the switch is within twice the recent
# per-cycle peak plus |ΔD|·|Δe| (ΔD 1.5e5 N/m at most here, |Δe| far below 1 µm: < 0.15 N).
python3 - "$work/daemon.log" <<'PY' || fail "the switch's force step exceeds its bound"
import re, sys
m = re.search(r"reload 1: changed .*force step ([0-9.eE+-]+) N, recent peak ([0-9.eE+-]+) N",
              open(sys.argv[1]).read())
step, peak = float(m.group(1)), float(m.group(2))
bound = 2.0 * peak + 0.15
print(f"force step at the switch {step:.4g} N, bound {bound:.4g} N (recent peak {peak:.4g} N)")
sys.exit(0 if step <= bound else 1)
PY
sock=$work/control.sock
"$stagectl" config --socket "$sock" | grep -Eq 'kp: 740225(\.0*)?([eE][+]?0*)?( |$)' ||
  fail "the running kp is not the reloaded 7.40225e5: $("$stagectl" config --socket "$sock" | grep kp)"
theta_before=$("$stagectl" status --socket "$sock" |
  python3 -c 'import json, sys; print(json.load(sys.stdin)["theta"]["applied"])') ||
  fail "status failed"

n=$(frames)
sed -i -e 's/kp: 7.40225e5/kp: -3/' "$live"
kill -HUP "$daemon_pid"
wait_log "reload: $live:[0-9]+:[0-9]+: feedback\.pid\.kp: .*the running configuration is unchanged"
grep -E "reload: $live:" "$work/daemon.log"
kill -0 "$daemon_pid" 2>/dev/null || fail "stagectld exited after an invalid reload"
wait_frames $((n + 1000))
grep -q 'reload 2:' "$work/daemon.log" && fail "the invalid file was applied"
# The running gains and θ untouched: kp still the reloaded value, the learning state carried on
# (θ neither reset to its initial value nor frozen), and status names the reload's error.
"$stagectl" config --socket "$sock" | grep -Eq 'kp: 740225(\.0*)?([eE][+]?0*)?( |$)' ||
  fail "the invalid file changed the running kp"
"$stagectl" status --socket "$sock" >"$work/status.json" || fail "status failed"
python3 - "$work/status.json" "$theta_before" <<'PY' || fail "θ or the learning state changed"
import json, sys, ast
s = json.load(open(sys.argv[1]))
before = ast.literal_eval(sys.argv[2])
after = s["theta"]["applied"]
print("theta applied before the invalid reload", before, "after", after)
assert s["reload"]["failed"] == 1 and s["reload"]["generation"] == 1, s["reload"]
assert "kp" in s["reload"]["last_error"], s["reload"]
assert s["theta"]["learning"] and not s["theta"]["held"]
# Learning went on: θa stays on the learned side, far from its initial 0.
assert abs(after["acceleration"]) > 0.5 * abs(before["acceleration"]) > 0, (before, after)
PY

sigterm_daemon "$daemon_pid" ""
kill -INT "$dump_pid" 2>/dev/null || true
kill -TERM "$emu_pid" 2>/dev/null || true
wait "$emu_pid" 2>/dev/null || true

[ "$(json_get "$work/daemon.json" sighups)" = 2 ] || fail "summary: sighups is not 2"
[ "$(json_get "$work/daemon.json" loop.retunes)" = 1 ] || fail "summary: loop.retunes is not 1"
[ "$(json_get "$work/daemon.json" safety.state)" = operational ] || fail "a safety trip"
[ "$(json_get "$work/daemon.json" stop_reason)" = stopped ] || fail "not stopped by SIGTERM"
echo "test_daemon_reload: ok"
