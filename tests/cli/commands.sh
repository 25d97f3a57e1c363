#!/usr/bin/env bash
# What the commands do, beyond argument checking: `stagectl check-config` on a good and a broken
# configuration, `stagectl plan` answering from the closed form (quickly, for any distance
# within the travel range, and refusing one beyond it), and where the log goes (stderr, or the
# journal when stderr is the journal stream systemd names).
# Usage: commands.sh STAGECTL SOURCE_DIR
set -u
stagectl=$1 src=$2
unset JOURNAL_STREAM INVOCATION_ID
cfg=$src/config/three-body.yaml
source "$(dirname "$0")/check_lib.sh"
pycheck() {  # description args...: the Python program on stdin must exit 0
  local what=$1; shift
  if python3 - "$@"; then passed=$((passed + 1)); else echo "FAIL: $what"; failures=$((failures + 1)); fi
}
json() {  # file key.path: prints the value
  python3 -c "import json,sys; v=json.load(open(sys.argv[1]))
for k in sys.argv[2].split('.'): v=v[k]
print(v)" "$1" "$2"
}

# --- check-config: every shipped controller file exits 0 with no warning (at 10 kHz each has
# a bus per direction, docs/bus.md); a broken one exits 2 naming file:line:col.
shipped=0
for good in "$src"/config/*.yaml; do
  out=$("$stagectl" check-config "$good" 2>&1); status=$?
  others=$(grep -v -e ': OK$' <<<"$out")
  check "check-config $good: status $status (want 0), output: $out" \
    [ "$status" -eq 0 -a -z "$others" ]
  shipped=$((shipped + 1))
done
check "check-config checked the shipped files ($shipped)" [ "$shipped" -ge 3 ]
sed 's/jerk: 2000.0/jerk: -2000.0/' "$cfg" >"$work/bad.yaml"
line=$(grep -n 'jerk: -2000.0' "$work/bad.yaml" | head -n 1 | cut -d: -f1)
check "the broken config differs from the good one" [ -n "$line" ]
out=$("$stagectl" check-config "$work/bad.yaml" 2>&1); status=$?
check "check-config bad.yaml: status $status (want 2)" [ "$status" -eq 2 ]
check "check-config bad.yaml names $work/bad.yaml:$line:<col> and trajectory.jerk: $out" \
  grep -Eq "$work/bad.yaml:$line:[0-9]+: trajectory.jerk" <<<"$out"
out=$("$stagectl" check-config "$work/missing.yaml" 2>&1); status=$?
check "check-config of a missing file: status $status (want 2), output: $out" \
  [ "$status" -eq 2 -a -n "$out" ]

# --- plan: closed form, within the travel range (limits.position, 1 m by default).
start=$(date +%s%N)
timeout 10 "$stagectl" plan --config "$cfg" --distance 1e9 >/dev/null 2>"$work/err"; status=$?
ms=$((($(date +%s%N) - start) / 1000000))
check "plan --distance 1e9: status $status (want 2) after $ms ms" [ "$status" -eq 2 ]
check "plan --distance 1e9 names limits.position: $(cat "$work/err")" \
  grep -q "limits.position" "$work/err"
# The largest allowed distance, the whole travel range: all four bounds are reached.
start=$(date +%s%N)
timeout 10 "$stagectl" plan --config "$cfg" --distance -1 >"$work/plan.json"; status=$?
ms=$((($(date +%s%N) - start) / 1000000))
check "plan --distance -1: status $status after $ms ms" [ "$status" -eq 0 ]
check "plan --distance -1 within 2 s (took $ms ms)" [ "$ms" -lt 2000 ]
check "plan JSON schema_version 1" [ "$(json "$work/plan.json" schema_version)" = 1 ]
# config/three-body.yaml: trajectory {velocity: 1.0, acceleration: 20.0, jerk: 2000.0, snap: 5e5}.
pycheck "plan peaks and timing identities" "$work/plan.json" <<'PY'
import json, sys
j = json.load(open(sys.argv[1]))
p = j["peak"]
bounds = {"velocity_m_per_s": 1.0, "acceleration_m_per_s2": 20.0, "jerk_m_per_s3": 2000.0,
          "snap_m_per_s4": 5e5}
for k, b in bounds.items():
    assert abs(p[k] - b) <= 1e-9 * b, (k, p[k], b)
# The distance identity of the family, x = v_p (4 t_d + 2 t_j + t_a + t_v) (docs/planner.md).
x = p["velocity_m_per_s"] * (4 * j["t_d_s"] + 2 * j["t_j_s"] + j["t_a_s"] + j["t_v_s"])
assert abs(x - abs(j["distance_m"])) <= 1e-12, x
assert abs(j["duration_s"] - (8 * j["t_d_s"] + 4 * j["t_j_s"] + 2 * j["t_a_s"] + j["t_v_s"])) <= 1e-12
PY
# --csv still samples at the loop rate (10 kHz): one row per sample over [0, T], never above
# the closed-form peaks.
"$stagectl" plan --config "$cfg" --distance 0.1 --csv "$work/move.csv" >"$work/short.json"
pycheck "plan --csv rows and peaks" "$work/short.json" "$work/move.csv" <<'PY'
import csv, json, math, sys
j = json.load(open(sys.argv[1]))
rows = list(csv.DictReader(open(sys.argv[2])))
assert len(rows) == math.ceil(j["duration_s"] / 1e-4 - 1e-9) + 1, len(rows)
for name, key in (("velocity", "velocity_m_per_s"), ("acceleration", "acceleration_m_per_s2")):
    top = max(abs(float(r[name])) for r in rows)
    assert top <= j["peak"][key] * (1 + 1e-9), (name, top)
assert abs(float(rows[-1]["position"]) - 0.1) <= 1e-12
PY

# --- busload: config/three-body.yaml has the CAN defaults (CAN FD, 1/8 Mbit/s) on vcan0 at
# 10 kHz: per 8-byte frame 30 nominal + 96 data bits, worst case 34 + 113 (docs/bus.md).
# The file as shipped: a bus per direction, vcan0 and vcan1, 48.125 % each.
"$stagectl" busload --config "$cfg" --json >"$work/shipped.json"; status=$?
check "busload --json of the shipped file: status $status" [ "$status" -eq 0 ]
pycheck "busload: the shipped file's two buses" "$work/shipped.json" <<'PY'
import json, sys
j = json.load(open(sys.argv[1]))
assert [(b["interface"], b["key"], [f["name"] for f in b["frames"]]) for b in j["buses"]] == [
    ("vcan0", "can.interface", ["encoder"]), ("vcan1", "can.tx_interface", ["actuator"])], j
assert all(b["verdict"] == "ok" and abs(b["load_worst_case"] - 0.48125) < 1e-12 for b in j["buses"])
PY
# The defaults on one bus: both frames, 96.25 %.
sed 's/^can: .*/can: {interface: vcan0}/' "$cfg" >"$work/one.yaml"
"$stagectl" busload --config "$work/one.yaml" --json >"$work/bus.json"; status=$?
check "busload --json: status $status" [ "$status" -eq 0 ]
pycheck "busload: the defaults on one bus" "$work/bus.json" <<'PY'
import json, sys
j = json.load(open(sys.argv[1]))
assert j["schema_version"] == 1 and j["rate_hz"] == 10000, j
assert (j["warning_load"], j["limit_load"]) == (0.7, 1.0), j
(bus,) = j["buses"]
assert bus["interface"] == "vcan0" and bus["key"] == "can.interface" and bus["zero_time"], bus
assert [f["name"] for f in bus["frames"]] == ["encoder", "actuator"], bus
for f in bus["frames"]:
    assert f["payload_bytes"] == 8, f
    assert (f["nominal_bits"], f["data_bits"]) == (30, 96), f
    w = f["worst_case"]
    assert (w["nominal_bits"], w["data_bits"]) == (34, 113), f
    for k in (f, w):
        assert abs(k["time_s"] - (k["nominal_bits"] / 1e6 + k["data_bits"] / 8e6)) < 1e-15, k
load = sum(f["time_s"] for f in bus["frames"]) * 1e4
worst = sum(f["worst_case"]["time_s"] for f in bus["frames"]) * 1e4
assert abs(bus["load"] - load) < 1e-12 and abs(bus["load_worst_case"] - worst) < 1e-12, bus
assert abs(worst - 0.9625) < 1e-12 and bus["verdict"] == "warning", bus
assert j["transport_delay_s"] == 0, j  # vcan carries frames in zero time
PY
out=$("$stagectl" busload --config "$work/one.yaml" 2>&1); status=$?
check "busload table: status $status, names the bus and its load: $out" \
  grep -q "96.25 % worst case: warning" <<<"$out"
# Two buses on can0/can1: one frame each, and the transport delay of a real bus:
# 48.125 us + loop.rx_phase_us 20 us (timer clock) + 48.125 us.
sed 's/^can: .*/can: {interface: can0, tx_interface: can1}/' "$cfg" >"$work/two.yaml"
"$stagectl" busload --config "$work/two.yaml" --json >"$work/two.json"; status=$?
check "busload two buses: status $status" [ "$status" -eq 0 ]
pycheck "busload: two buses" "$work/two.json" <<'PY'
import json, sys
j = json.load(open(sys.argv[1]))
assert [(b["interface"], b["key"], [f["name"] for f in b["frames"]]) for b in j["buses"]] == [
    ("can0", "can.interface", ["encoder"]), ("can1", "can.tx_interface", ["actuator"])], j
assert all(b["verdict"] == "ok" and abs(b["load_worst_case"] - 0.48125) < 1e-12 for b in j["buses"])
assert abs(j["transport_delay_s"] - 116.25e-6) < 1e-15, j
PY
# A bus that cannot carry the cycle: loading refuses it (status 2), naming the numbers.
sed 's/^can: .*/can: {interface: can0, fd: false, bitrate: 125000}/' "$cfg" >"$work/slow.yaml"
can_line=$(grep -n '^can: ' "$work/slow.yaml" | cut -d: -f1)
"$stagectl" busload --config "$work/slow.yaml" >/dev/null 2>"$work/err"; status=$?
check "busload of an overloaded bus: status $status (want 2)" [ "$status" -eq 2 ]
check "the refusal names the key and the load: $(cat "$work/err")" \
  grep -q "slow.yaml:$can_line:[0-9]*: can.interface: bus can0 (can.interface) needs 2160 %" "$work/err"

# --- analyze: with the transport delay of a real bus, the second analysis loses phase.
plant=$src/config/plant/three-body.yaml
"$stagectl" analyze --config "$work/two.yaml" --plant "$plant" >"$work/an.json"; status=$?
check "analyze on can0: status $status" [ "$status" -eq 0 ]
pycheck "analyze: the transport delay's margins" "$work/an.json" <<'PY'
import json, sys
j = json.load(open(sys.argv[1]))
d = j["with_transport_delay"]
assert abs(j["transport_delay_s"] - 116.25e-6) < 1e-15, j
assert abs(j["transport_delay_samples"] - 1.1625) < 1e-9, j
assert d["phase_margin_deg"] < j["phase_margin_deg"], j
assert d["modulus_margin"] < j["modulus_margin"], j
assert abs(d["gain_crossover_hz"] - j["gain_crossover_hz"]) < 0.01 * j["gain_crossover_hz"], j
PY
"$stagectl" analyze --config "$cfg" --plant "$plant" >"$work/an0.json"
pycheck "analyze on vcan0: no transport delay, the same margins twice" "$work/an0.json" <<'PY'
import json, sys
j = json.load(open(sys.argv[1]))
assert j["transport_delay_s"] == 0, j
for k, v in j["with_transport_delay"].items():
    assert j[k] == v, (k, j[k], v)
PY

# --- sim on a machine of several axes (docs/machine.md): per-axis objects in the JSON, the trace's
# columns per axis; both axes learn.
m=$src/config/machine
"$stagectl" sim --config "$m/xy-table.yaml" --plant "$m/plant/xy-table.yaml" \
  --profile "$m/profiles/xy-table.yaml" --trace "$work/xy.csv" --trace-decimation 100 \
  >"$work/xy.json" 2>"$work/xy.err"
status=$?
check "machine sim exits 0 (status $status): $(cat "$work/xy.err")" test "$status" -eq 0
pycheck "machine sim JSON: axes x and y, each learned θa towards θa* (−0.08 kg)" "$work/xy.json" <<'PY'
import json, sys
j = json.load(open(sys.argv[1]))
assert j["schema_version"] == 1 and j["stop_reason"] == "profile_done", j
assert list(j["axes"]) == ["x", "y"], list(j["axes"])
assert j["safety"]["axis"] is None, j["safety"]
for name, a in j["axes"].items():
    assert -0.1 < a["theta"]["acceleration"] < -0.04, (name, a["theta"])
    assert "schema_version" not in a and "rate_hz" not in a, name
PY
check "machine trace columns per axis: $(head -1 "$work/xy.csv")" \
  grep -q "^t,x.r,x.y,x.e,x.u,x.u_ff,.*,y.r,y.y,y.e" "$work/xy.csv"

# --- Logging: stderr normally; the journal when JOURNAL_STREAM names stderr's file. There is
# no journald here, so the journal sink's records come back on stderr marked as such.
"$stagectl" frobnicate 2>"$work/plain.log"
check "plain stderr log line: $(cat "$work/plain.log")" \
  grep -q "^stagectl: error: unknown command 'frobnicate'" "$work/plain.log"
INVOCATION_ID=0123 "$stagectl" frobnicate 2>"$work/unit.log"
check "INVOCATION_ID alone with stderr to a file keeps stderr: $(cat "$work/unit.log")" \
  grep -q "^stagectl: error: unknown command" "$work/unit.log"
JOURNAL_STREAM=1:1 "$stagectl" frobnicate 2>"$work/other.log"
check "JOURNAL_STREAM of another file keeps stderr: $(cat "$work/other.log")" \
  grep -q "^stagectl: error: unknown command" "$work/other.log"
: >"$work/journal.log"
JOURNAL_STREAM=$(stat -c %d:%i "$work/journal.log") "$stagectl" frobnicate 2>>"$work/journal.log"
status=$?
check "JOURNAL_STREAM naming stderr: journal sink (status $status): $(cat "$work/journal.log")" \
  test "$status" -eq 2 -a \( ! -s "$work/journal.log" -o \
  "$(grep -c 'unknown command.*\[journal unavailable\]$' "$work/journal.log")" -eq 1 \)

checks_done
