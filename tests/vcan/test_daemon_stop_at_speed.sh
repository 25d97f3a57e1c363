#!/usr/bin/env bash
# vcan test: SIGTERM at full speed. One long move (0.4 m, trajectory velocity 1 m/s) is
# interrupted during its cruise; the controlled stop begins at the cruise velocity, the
# set-point comes to rest inside limits.position, the stage is measured there after
# stop.hold_s, the drive is disabled (the last actuator frame has enable 0 and force 0) and
# stagectld exits 0 with stop_reason "stopped".
# Usage: test_daemon_stop_at_speed.sh STAGECTLD STAGECTL_EMU STAGECTL SOURCE_DIR
here=$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)
source "$here/daemon_lib.sh"

# Travel narrower than the default [-0.5, 0.5] m, so "inside the limits" is a real bound.
limit_min=-0.05
limit_max=0.45
echo "limits: {position: [$limit_min, $limit_max]}" >>"$config"
target=0.4
profile=$work/profile.yaml
cat >"$profile" <<YAML
moves:
  - {to: $target, dwell: 0.05}
YAML

# Where the move cruises, from the planner: the first and last samples at ≥ 99.9 % of its
# peak velocity.
"$stagectl" plan --config "$config" --distance "$target" --csv "$work/plan.csv" \
  >"$work/plan.json" 2>"$work/plan.log" || fail "stagectl plan failed"
# (No process substitution: the UML guest has no /dev/fd.)
cruise=$(python3 - "$work/plan.json" "$work/plan.csv" <<'PY'
import csv, json, sys
v_peak = json.load(open(sys.argv[1]))["peak"]["velocity_m_per_s"]
rows = [r for r in csv.DictReader(open(sys.argv[2])) if float(r["velocity"]) >= 0.999 * v_peak]
print(v_peak, rows[0]["position"], rows[-1]["position"])
PY
)
read -r v_peak p_cruise p_decel <<<"$cruise"
echo "planner: cruise at $v_peak m/s from $p_cruise m to $p_decel m"
python3 -c "import sys; sys.exit(0 if abs($v_peak - 1.0) < 0.01 else 1)" ||
  fail "the move does not cruise at the trajectory's 1 m/s ($v_peak m/s)"
# SIGTERM a quarter into the cruise: the detection lags the bus by the poll interval and
# candump's output (tens of cycles under UML), and there are thousands of cycles of cruise left.
trigger=$(python3 -c "print($p_cruise + 0.25 * ($p_decel - $p_cruise))")
cpm=$(grep -Eo 'counts_per_meter: *[0-9.eE+-]+' "$config" | head -n 1 | sed 's/.*: *//')
[ -n "$cpm" ] || fail "no encoder.counts_per_meter in $config"
trigger_counts=$(python3 -c "print(round($trigger * $cpm))")

start_candump "$work/candump.log" 181:7FF,201:7FF
start_emu
"$stagectld" --config "$config" --profile "$profile" >"$work/daemon.json" 2>"$work/daemon.log" &
daemon_pid=$!
pids+=("$daemon_pid")
# The encoder frames' position (bytes 0–4, signed 40-bit little-endian counts).
position=0
for _ in $(seq 1 1200); do
  last=$(tail -n 4 "$work/candump.log" | grep ' vcan0 181#' | tail -n 1 || true)
  p=$(payload "$last")
  # A line candump is still writing is skipped.
  if [[ $p =~ ^[0-9A-Fa-f]{16}$ ]]; then
    position=$((16#$(le_hex "$p" 0 5)))
    ((position >= 1 << 39)) && position=$((position - (1 << 40)))
    ((position >= trigger_counts)) && break
  fi
  kill -0 "$daemon_pid" 2>/dev/null || fail "the daemon ended before the stop"
  sleep 0.1
done
((position >= trigger_counts)) || fail "the stage never reached $trigger m (at $position counts)"
kill -TERM "$daemon_pid"
echo "SIGTERM at $position counts (trigger $trigger m)"
set +e
wait "$daemon_pid"
rc=$?
set -e
sleep 0.3
kill -INT "$dump_pid" 2>/dev/null || true
wait "$dump_pid" 2>/dev/null || true
kill -TERM "$emu_pid" 2>/dev/null || true
wait "$emu_pid" 2>/dev/null || true
((rc == 0)) || fail "stagectld exited $rc after SIGTERM, expected 0 (a controlled stop)"

python3 - "$work/daemon.json" "$v_peak" "$p_cruise" "$p_decel" "$limit_min" "$limit_max" \
  <<'PY' || fail "wrong controlled stop"
import json, sys
d = json.load(open(sys.argv[1]))
v_peak, p_cruise, p_decel, lo, hi = map(float, sys.argv[2:7])
ok = True
def check(what, cond, detail):
    global ok
    print(("ok   " if cond else "FAIL ") + what + ": " + detail)
    ok = ok and cond
check("stopped by SIGTERM", d["stop_reason"] == "stopped", d["stop_reason"])
check("no safety trip", d["safety"]["trips"] == 0, d["safety"]["cause"])
if "stop" not in d:
    check("stop object", False, "missing")
    sys.exit(1)
s = d["stop"]
check("began in the cruise", p_cruise <= s["begin_position_m"] <= p_decel,
      f'{s["begin_position_m"]:.6f} m (cruise {p_cruise:.4f} … {p_decel:.4f} m)')
check("began at full speed", s["begin_velocity_m_per_s"] >= 0.99 * v_peak,
      f'{s["begin_velocity_m_per_s"]:.6f} m/s (cruise {v_peak:.6f} m/s)')
check("decelerated forward", s["distance_m"] > 0,
      f'{s["distance_m"]:.6f} m to rest at {s["rest_position_m"]:.6f} m')
check("rest inside limits.position", lo <= s["rest_position_m"] <= hi,
      f'{s["rest_position_m"]:.6f} m in [{lo}, {hi}]')
err = abs(s["final_measured_position_m"] - s["rest_position_m"])
check("stage at rest where the set-point stopped", err <= 0.01 * abs(s["distance_m"]),
      f'|{s["final_measured_position_m"]:.9f} − {s["rest_position_m"]:.9f}| = {err:.3g} m '
      f'(1 % of the stop distance: {0.01 * abs(s["distance_m"]):.3g} m)')
sys.exit(0 if ok else 1)
PY

last=$(grep ' vcan0 201#' "$work/candump.log" | tail -n 1)
p=$(payload "$last")
echo "last actuator frame: $last (force ${p:0:8}, control ${p:12:2})"
[ "${p:0:8}" = 00000000 ] || fail "last actuator frame has force ${p:0:8}"
[ "${p:12:2}" = 00 ] || fail "last actuator frame has control bits ${p:12:2}"
echo "test_daemon_stop_at_speed: ok"
