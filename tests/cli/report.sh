#!/usr/bin/env bash
# The summary of a finite run for a person (src/io/summary_report.cpp): on a terminal (a pty
# from script(1)), `stagectl sim` and stagectld end with a report of at most 20 lines that names
# what ran, θ against θ*, the first and last 10 moves' RMS error in nm and their ratio, the
# settling peak-to-peak, the faults and the files' folder; the numbers are the JSON summary's.
# With --json, or with stdout a pipe, they print the JSON summary as before. `stagectl sim`
# exits 3 when its run ends in a fault (stop_reason "fault"), and its report names the cause.
# Usage: report.sh STAGECTL STAGECTLD SOURCE_DIR
set -u
stagectl=$1 stagectld=$2 src=$3
source "$(dirname "$0")/check_lib.sh"
command -v script >/dev/null || { echo "report.sh: needs script(1) (util-linux)"; exit 1; }

on_terminal() {  # out-file command...: runs the command with stdout a pty (stderr: out-file.err)
  local out=$1; shift
  local cmd
  printf -v cmd '%q ' "$@"
  script -qefc "$cmd 2>$(printf %q "$out.err")" /dev/null | tr -d '\r' >"$out"
  return "${PIPESTATUS[0]}"
}
is_json() { python3 -c 'import json, sys; json.load(open(sys.argv[1]))' "$1" 2>/dev/null; }
lines() { wc -l <"$1"; }
# The value of a key path in a JSON file, e.g. json_value f.json error.first10.rms_m
json_value() {
  python3 -c 'import json, sys
v = json.load(open(sys.argv[1]))
for k in sys.argv[2].split("."): v = v[k]
print(v)' "$1" "$2"
}
# What the report prints for a length [m]: three significant digits in nm (summary_report.cpp).
as_nm() {
  python3 -c 'import sys
v = float(sys.argv[1]) * 1e9
a = abs(v)
print(("%.3g" % v) if a < 0.01 or a >= 1e9 else "%.*f" % (0 if a >= 100 else 1 if a >= 10 else 2 if a >= 1 else 3, v))' "$1"
}

cfg=$src/config/three-body.yaml plant=$src/config/plant/three-body.yaml
profile=$src/config/profiles/three-body.yaml
sim=("$stagectl" sim --config "$cfg" --plant "$plant" --profile "$profile" --duration 3)

# --- stagectl sim ---------------------------------------------------------------------------
"${sim[@]}" --trace "$work/sim-trace.csv" --trace-decimation 10 >"$work/sim.json" 2>"$work/sim.err"
check "sim to a pipe exits 0" test $? -eq 0
check "sim to a pipe prints the JSON summary" is_json "$work/sim.json"
on_terminal "$work/sim.report" "${sim[@]}" --trace "$work/sim-trace.csv" --trace-decimation 10
check "sim on a terminal exits 0" test $? -eq 0
check "sim on a terminal prints a report, not JSON" test "$(head -c 1 "$work/sim.report")" != "{"
check "the report has at most 20 lines ($(lines "$work/sim.report"))" \
  test "$(lines "$work/sim.report")" -le 20 -a "$(lines "$work/sim.report")" -ge 8
check "the report says what ran: config and plant" \
  grep -qE "^ran +config .*three-body.yaml, plant .*plant/three-body.yaml$" "$work/sim.report"
moves=$(json_value "$work/sim.json" moves)
check "and profile and moves ($moves)" \
  grep -qE "^ +profile .*profiles/three-body.yaml, $moves moves$" "$work/sim.report"
# Each bus with its load (config/three-body.yaml: one per direction, docs/bus.md).
check "the report says the bus and how it is simulated" \
  grep -qE "^bus +vcan0 [0-9]+ %(, vcan1 [0-9]+ %)? worst-case load \(CAN FD\); simulated as (a [0-9.]+ us transport delay|no transport delay)$" \
  "$work/sim.report"
# θ: the learned set of config/three-body.yaml (acceleration, snap), each with its unit and
# θ*; velocity and jerk, not learned, are not listed.
check "the report gives θ learned against θ*, and when it settled" \
  grep -qE "^θ learned \(settled after [0-9.]+ s\), against the plant model's optimum θ\*:$" \
  "$work/sim.report"
for name in acceleration snap; do
  check "θ $name with its unit and θ*" \
    grep -qE "^  $name +-[0-9.e+-]+ +N s\^[24]/m +θ\* -[0-9.e+-]+ +\([0-9.e+-]+ % off\)$" \
    "$work/sim.report"
done
check "parameters that are not learned are left out" \
  bash -c "! grep -qE '^  (velocity|jerk) ' '$work/sim.report'"
first=$(as_nm "$(json_value "$work/sim.json" error.first10.rms_m)")
last=$(as_nm "$(json_value "$work/sim.json" error.last10.rms_m)")
check "the first and last 10 moves' RMS error in nm are the JSON's ($first, $last)" \
  grep -qF "RMS during the first 10 moves $first nm, the last 10 $last nm:" "$work/sim.report"
# Learning lowers the error over the run (docs/results.md: about 10x in these 3 s).
ratio=$(sed -n 's/.*: \([0-9.e+]*\) x lower$/\1/p' "$work/sim.report")
check "their ratio: the error is lower at the end (${ratio:-none})" \
  python3 -c "import sys; sys.exit(0 if float('${ratio:-0}') > 3 else 1)"
settle=$(as_nm "$(json_value "$work/sim.json" settle.p2p_last100_m)")
check "the settling peak-to-peak ($settle nm)" \
  grep -qF "settling peak-to-peak $settle nm in [5, 15] ms" "$work/sim.report"
check "faults: none" grep -qx "faults   none" "$work/sim.report"
check "the folder the trace went to" grep -qF "files    $work/ (sim-trace.csv)" "$work/sim.report"
on_terminal "$work/sim-json.out" "${sim[@]}" --json
check "sim --json on a terminal prints the JSON summary" is_json "$work/sim-json.out"

# A fault: the force limit below the first move's force (about 80 N) trips force_limit.
sed 's/force_limit: [0-9.e+]*/force_limit: 40/' "$cfg" >"$work/weak.yaml"
grep -q "force_limit: 40" "$work/weak.yaml" || echo "FAIL: no force_limit in $cfg to lower"
fault_sim=("$stagectl" sim --config "$work/weak.yaml" --plant "$plant" --profile "$profile"
           --duration 1)
"${fault_sim[@]}" >"$work/fault.json" 2>"$work/fault.err"
status=$?
check "sim exits 3 when its run ends in a fault (got $status)" test "$status" -eq 3
check "its JSON says stop_reason fault" \
  test "$(json_value "$work/fault.json" stop_reason)" = fault
check "the log names the cause" grep -q "ended in a fault: force_limit" "$work/fault.err"
on_terminal "$work/fault.report" "${fault_sim[@]}"
check "on a terminal too (exit 3)" test $? -eq 3
check "the report names the fault's cause" grep -qE "^faults   force_limit at cycle [0-9]+" \
  "$work/fault.report"
check "and the stop reason" grep -q "^stagectl sim: fault after" "$work/fault.report"
# It stopped in its first move: no first and last ten to compare, no settling window.
check "a run of fewer than 11 moves gives one RMS, no ratio" \
  grep -qE "^error +(RMS during the [0-9] moves? [0-9.]+ nm|no move ended)$" "$work/fault.report"
check "and says no settling window was observed" grep -q "^settling none:" "$work/fault.report"

# --- stagectld: a finite run of the demo's set-up, files here ---------------------------------
sed -e "s#plant/three-body.yaml#$src/config/plant/three-body.yaml#" \
  -e "s#profiles/three-body.yaml#$src/config/profiles/three-body.yaml#" \
  "$src/config/demo.yaml" >"$work/demo.yaml"
daemon=("$stagectld" --config "$work/demo.yaml" --no-realtime --socket ""
        --state-dir "$work/state" --summary "$work/run/summary.json"
        --trace "$work/run/trace.csv" --trace-decimation 10)
mkdir -p "$work/run"
on_terminal "$work/daemon.report" "${daemon[@]}"
check "stagectld on a terminal exits 0 ($(tail -n 3 "$work/daemon.report.err"))" test $? -eq 0
check "it prints a report, not JSON" test "$(head -c 1 "$work/daemon.report")" != "{"
check "the report has at most 20 lines ($(lines "$work/daemon.report"))" \
  test "$(lines "$work/daemon.report")" -le 20 -a "$(lines "$work/daemon.report")" -ge 8
check "--summary holds the JSON summary" is_json "$work/run/summary.json"
check "the run ended with the profile" \
  test "$(json_value "$work/run/summary.json" stop_reason)" = profile_done
check "the report says how it ended" grep -q "^stagectld: profile_done after" "$work/daemon.report"
moves=$(json_value "$work/run/summary.json" moves)
check "the report says what ran ($moves moves)" \
  grep -qE "^ +profile .*profiles/three-body.yaml, $moves moves$" "$work/daemon.report"
check "the plant the emulator ran" grep -qE "^ran +config .*, plant .*plant/three-body.yaml$" \
  "$work/daemon.report"
check "the bus: the virtual bus's load, lockstep" \
  grep -qE "^bus +virtual [0-9]+ %(, virtual1 [0-9]+ %)? worst-case load \(CAN FD\); clock encoder" "$work/daemon.report"
for name in acceleration snap; do
  check "θ $name against the plant model's θ*" \
    grep -qE "^  $name +-[0-9.e+-]+ +N s\^[24]/m +θ\* -" "$work/daemon.report"
done
first=$(as_nm "$(json_value "$work/run/summary.json" error.first10.rms_m)")
last=$(as_nm "$(json_value "$work/run/summary.json" error.last10.rms_m)")
check "the daemon's first and last 10 moves' RMS in nm ($first, $last)" \
  grep -qF "RMS during the first 10 moves $first nm, the last 10 $last nm:" "$work/daemon.report"
check "faults: none" grep -qx "faults   none" "$work/daemon.report"
check "the files: summary and trace in one folder" \
  grep -qF "files    $work/run/ (summary.json, trace.csv)" "$work/daemon.report"
check "and the learned state's" grep -qF "$work/state/ (theta.json)" "$work/daemon.report"
check "the trace holds the run from its first cycle" \
  test "$(sed -n 2p "$work/run/trace.csv" | cut -d, -f11)" = 0
check "the trace's rows: every 10th cycle to the end" python3 -c "
import csv, sys
rows = list(csv.DictReader(open('$work/run/trace.csv')))
last = $(json_value "$work/run/summary.json" last_cycle)
sys.exit(0 if len(rows) > 100 and abs(int(rows[-1]['k']) - last) < 20 else 1)"

# The second run resumes from the learned state, and says so; its stdout is a pipe: JSON.
"${daemon[@]}" >"$work/daemon.json" 2>"$work/daemon.err"
check "stagectld to a pipe exits 0" test $? -eq 0
check "stagectld to a pipe prints the JSON summary" is_json "$work/daemon.json"
check "the same as --summary wrote" cmp -s "$work/daemon.json" "$work/run/summary.json"
on_terminal "$work/daemon-json.out" "${daemon[@]}" --json
check "stagectld --json on a terminal prints the JSON summary" is_json "$work/daemon-json.out"
on_terminal "$work/daemon2.report" "${daemon[@]}"
check "a resumed run's report says where θ came from" \
  grep -qF "resumed from $work/state/theta.json" "$work/daemon2.report"

# The new options' bad input: exit 2 with the option named, nothing run.
"$stagectld" --config "$work/demo.yaml" --no-realtime --socket "" --state-dir "$work/state" \
  --trace "$work/no/such/folder/t.csv" >"$work/bad1.out" 2>&1
check "--trace into a folder that does not exist: exit 2" test $? -eq 2
check "and the refusal names --trace and the file" grep -q -- "--trace: trace start: cannot write '$work/no/such/folder/t.csv'" "$work/bad1.out"
"$stagectld" --config "$work/demo.yaml" --no-realtime --socket "" --state-dir "$work/state" \
  --summary "$work/no/such/folder/s.json" >"$work/bad5.out" 2>&1
check "--summary into a folder that does not exist: exit 2 at start" test $? -eq 2
check "and the refusal names --summary" grep -q -- "--summary: cannot write '$work/no/such/folder/s.json'" "$work/bad5.out"
"$stagectld" --config "$work/demo.yaml" --trace-decimation 2 >"$work/bad2.out" 2>&1
check "--trace-decimation without --trace: exit 2" test $? -eq 2
check "and says it needs --trace" grep -q -- "--trace-decimation requires --trace" "$work/bad2.out"
"$stagectld" --config "$work/demo.yaml" --trace "$work/t.csv" --trace-decimation 0 >"$work/bad3.out" 2>&1
check "--trace-decimation 0: exit 2" test $? -eq 2

checks_done report
