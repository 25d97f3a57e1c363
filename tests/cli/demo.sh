#!/usr/bin/env bash
# tools/demo with the built programs (STAGECTL_BIN): it exits 0 with profile_done and writes
# into the user's own folder, $XDG_RUNTIME_DIR/stagectl-demo (here a scratch folder), which it
# names: the JSON summary, the run's trace from its first cycle, the learned state and the
# figures of tools/plot, each drawn. To a pipe it prints the JSON summary; on a terminal (a pty
# from script(1)) the daemon's report of at most 20 lines, which names that folder.
# Usage: demo.sh BIN_DIR SOURCE_DIR
set -u
bin=$1 src=$2
source "$(dirname "$0")/check_lib.sh"
is_drawn_png() {  # file: exists, PNG signature, over 15 kB (as plot.sh)
  [ -f "$1" ] && [ "$(head -c 8 "$1" | od -An -tx1 | tr -d ' \n')" = 89504e470d0a1a0a ] &&
    [ "$(stat -c %s "$1")" -gt 15000 ]
}
json_value() {
  python3 -c 'import json, sys
v = json.load(open(sys.argv[1]))
for k in sys.argv[2].split("."): v = v[k]
print(v)' "$1" "$2"
}
export STAGECTL_BIN=$bin XDG_RUNTIME_DIR=$work/run
mkdir -p "$XDG_RUNTIME_DIR"
out=$XDG_RUNTIME_DIR/stagectl-demo

"$src/tools/demo" --no-realtime >"$work/demo.json" 2>"$work/demo.err"
status=$?
check "tools/demo exits 0 ($(tail -n 5 "$work/demo.err"))" test "$status" -eq 0
check "to a pipe it prints the JSON summary, profile_done" \
  test "$(json_value "$work/demo.json" stop_reason)" = profile_done
check "it names its folder" grep -qF "tools/demo: files in $out" "$work/demo.err"
check "the folder holds the summary, the same JSON" cmp -s "$work/demo.json" "$out/summary.json"
check "the learned state" test -s "$out/theta.json"
# The daemon trace's header: the simulator's columns, one θ per row of the basis table, then
# k, state and fault.
k_column=$(head -n 1 "$out/trace.csv" | tr ',' '\n' | grep -nx k | cut -d: -f1)
check "the trace, from the first cycle (k = 0)" \
  test "$(sed -n 2p "$out/trace.csv" | cut -d, -f"${k_column:-0}")" = 0
check "the trace's header is the daemon trace's" \
  python3 -c 'import sys; h = open(sys.argv[1]).readline().strip().split(",")
sys.exit(not (h[:10] == "t,r,y,e,u,u_ff,theta_velocity,theta_acceleration,theta_jerk,theta_snap".split(",")
              and all(c.startswith("theta_") for c in h[6:-3]) and h[-3:] == ["k", "state", "fault"]))' \
  "$out/trace.csv"
for figure in error theta moves settling cpsd; do
  check "demo-$figure.png drawn" is_drawn_png "$out/demo-$figure.png"
done
check "the figures are named on the terminal" \
  grep -qF "tools/demo: figures in $out: demo-cpsd.png demo-error.png" "$work/demo.err"

script -qefc "$(printf %q "$src/tools/demo") --no-realtime 2>$(printf %q "$work/tty.err")" \
  /dev/null | tr -d '\r' >"$work/tty.out"
check "on a terminal it exits 0" test "${PIPESTATUS[0]}" -eq 0
check "and shows the report (at most 20 lines: $(wc -l <"$work/tty.out"))" \
  test "$(wc -l <"$work/tty.out")" -le 20 -a "$(head -c 1 "$work/tty.out")" != "{"
check "which names the folder with the summary, the trace and the learned state" \
  grep -qF "files    $out/ (summary.json, trace.csv, theta.json)" "$work/tty.out"
check "the report's θ resumed from the first run's state" \
  grep -qF "resumed from $out/theta.json" "$work/tty.out"

checks_done demo
