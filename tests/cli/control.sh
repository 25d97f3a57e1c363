#!/usr/bin/env bash
# stagectl's client commands against a running stagectld (the demo's set-up on the in-process
# bus, disabled until `enable`, its socket in a temp dir): status, enable (the loop reports
# enabled), watch --count 3 and its servo columns, status as JSON and on a terminal, metrics
# (Prometheus text), --config finding control.socket, a
# daemon error (exit 1), bad arguments (exit 2), a missing socket (exit 3); then SIGTERM ends
# the daemon with status 0 and the socket removed.
# Usage: control.sh STAGECTL STAGECTLD SOURCE_DIR
set -euo pipefail
stagectl=$1 stagectld=$2 src=$3
unset JOURNAL_STREAM INVOCATION_ID  # messages on stderr (os/logging.hpp)
work=$(mktemp -d)
pid=
cleanup() {
  [ -n "$pid" ] && kill -KILL "$pid" 2>/dev/null || true
  rm -rf "$work"
}
trap cleanup EXIT
fail() {
  echo "control.sh: FAIL: $*" >&2
  [ -f "$work/daemon.log" ] && tail -n 30 "$work/daemon.log" >&2
  exit 1
}
sock=$work/control.sock
# The demo, waiting for the enable command, with its socket here and its files made absolute.
sed -e 's/^start: {enable: on_start}/start: {enable: command}/' \
  -e "s#^  plant: plant/#  plant: $src/config/plant/#" \
  -e "s#^  profile: profiles/#  profile: $src/config/profiles/#" \
  -e "s#^control: {socket: [^}]*}#control: {socket: $work/config.sock}#" \
  -e "s#^state_dir: .*#state_dir: $work/state#" \
  "$src/config/demo.yaml" >"$work/demo.yaml"
grep -q "enable: command" "$work/demo.yaml" || fail "could not derive the config from demo.yaml"
grep -q "socket: $work/config.sock" "$work/demo.yaml" ||
  fail "demo.yaml has no control: {socket: ...} line"

# --socket overrides the config's control.socket.
"$stagectld" --config "$work/demo.yaml" --socket "$sock" --run-forever --no-realtime \
  >"$work/summary.json" 2>"$work/daemon.log" &
pid=$!
for _ in $(seq 1 400); do [ -S "$sock" ] && break; sleep 0.05; done
[ -S "$sock" ] || fail "no socket at $sock"
[ ! -e "$work/config.sock" ] || fail "the daemon bound the config's socket despite --socket"
[ "$(stat -c %a "$sock")" = 660 ] || fail "socket mode $(stat -c %a "$sock"), want 660"

json() { python3 -c 'import json,sys; d=json.load(sys.stdin); print(eval("d"+sys.argv[1]))' "$1"; }

state=$("$stagectl" status --socket "$sock" | json '["state"]') || fail "status failed"
[ "$state" = disabled ] || fail "state '$state' before enable, want disabled"
"$stagectl" enable --socket "$sock" >/dev/null || fail "enable failed"
for _ in $(seq 1 200); do
  state=$("$stagectl" status --socket "$sock" | json '["state"]')
  [ "$state" = enabled ] && break
  sleep 0.05
done
[ "$state" = enabled ] || fail "state '$state' after enable"

lines=$("$stagectl" watch --socket "$sock" --count 3 --interval 0.05)
[ "$(printf '%s\n' "$lines" | grep -c '^state=enabled cycle=')" -eq 3 ] ||
  fail "watch --count 3 printed: $lines"
# The servo columns: set-point and position in mm, the following error's last value, peak and
# RMS scaled to nm or µm, the force's in N (a holding stage: its error within a micrometre).
unit='-?[0-9]+\.[0-9]+(nm|um)'
servo="sp=-?[0-9.]+mm pos=-?[0-9.]+mm err=$unit err_pk=$unit err_rms=$unit F=-?[0-9.]+N F_pk=[0-9.]+N F_rms=[0-9.]+N"
[ "$(printf '%s\n' "$lines" | grep -cE " $servo ")" -eq 3 ] || fail "watch: no servo columns: $lines"

# status: JSON when stdout is not a terminal (scripts), with the servo values; on a terminal a
# dozen lines for a person, and --json the whole reply there too.
"$stagectl" status --socket "$sock" >"$work/status.json" || fail "status failed"
python3 - "$work/status.json" <<'PY' || fail "status JSON without the servo values"
import json, sys
s = json.load(open(sys.argv[1]))["servo"]
for key in ("setpoint_m", "position_m", "error_m", "force_n"):
    assert isinstance(s[key], float), key
w = s["window"]
assert w["cycles"] > 0 and w["error_rms_m"] <= w["error_peak_m"], w
assert abs(s["error_m"] - (s["setpoint_m"] - s["position_m"])) < 1e-12, s
PY
if command -v script >/dev/null; then
  script -qec "$stagectl status --socket $sock" /dev/null | tr -d '\r' >"$work/status.txt" ||
    fail "status on a terminal failed"
  for row in state fault set-point position error force 'θ applied' learning loop link pll; do
    grep -q "^$row  *[^ ]" "$work/status.txt" ||
      fail "status on a terminal: no '$row' row: $(cat "$work/status.txt")"
  done
  [ "$(wc -l <"$work/status.txt")" -le 12 ] ||
    fail "status on a terminal: $(wc -l <"$work/status.txt") lines"
  grep -qE "^error +$unit +last 1\.0[01] s: rms $unit, peak $unit$" "$work/status.txt" ||
    fail "status on a terminal: error row: $(grep '^error' "$work/status.txt")"
  script -qec "$stagectl status --json --socket $sock" /dev/null | tr -d '\r' |
    python3 -c 'import json,sys; json.load(sys.stdin)["servo"]' || fail "status --json on a terminal"
fi

"$stagectl" metrics --socket "$sock" >"$work/metrics.txt" || fail "metrics failed"
grep -q '^# TYPE stagectl_loop_closed_cycles_total counter$' "$work/metrics.txt" ||
  fail "metrics: no closed-cycles counter"
bad=$(grep -Ev '^(# (HELP|TYPE) .*|[a-zA-Z_:][a-zA-Z0-9_:]*(\{.*\})? [-+0-9.eEInfNa]+)$' \
  "$work/metrics.txt" || true)
[ -z "$bad" ] || fail "metrics: not Prometheus text: $bad"

# The daemon's error: exit 1 and its message.
set +e
err=$("$stagectl" clear-fault --socket "$sock" 2>&1 >/dev/null); status=$?
[ "$status" -eq 1 ] && [[ "$err" == *"no fault is latched"* ]] ||
  fail "clear-fault without a fault: status $status, '$err'"
# Bad arguments: exit 2, no connection tried.
err=$("$stagectl" move --socket "$sock" 2>&1); status=$?
[ "$status" -eq 2 ] && [[ "$err" == *"--to is required"* ]] || fail "move without --to: $status"
err=$("$stagectl" trace start --socket "$sock" 2>&1); status=$?
[ "$status" -eq 2 ] || fail "trace start without FILE: $status"
# A trigger capture on command: the reply says the window and where the capture goes (state_dir,
# with no trace running).
out=$("$stagectl" trace trigger --socket "$sock"); status=$?
[ "$status" -eq 0 ] && [[ "$out" == *pre_trigger_s* ]] && [[ "$out" == *"$work/state"* ]] ||
  fail "trace trigger: status $status, '$out'"
# No daemon there: exit 3, naming the path.
err=$("$stagectl" status --socket "$work/none.sock" 2>&1); status=$?
[ "$status" -eq 3 ] && [[ "$err" == *"$work/none.sock"* ]] && [[ "$err" == *"stagectld running"* ]] ||
  fail "a missing socket: status $status, '$err'"
# --config: the client takes that file's control.socket (where no daemon listens here).
err=$("$stagectl" status --config "$work/demo.yaml" 2>&1); status=$?
[ "$status" -eq 3 ] && [[ "$err" == *"$work/config.sock"* ]] ||
  fail "status --config: status $status, '$err'"
set -e

kill -TERM "$pid"
set +e
wait "$pid"; status=$?
set -e
pid=
[ "$status" -eq 0 ] || fail "stagectld exit status $status after SIGTERM"
[ ! -e "$sock" ] || fail "the socket stays after the daemon ended"
python3 -c 'import json,sys; json.load(open(sys.argv[1]))' "$work/summary.json" ||
  fail "no JSON summary"
echo "control.sh: ok"
