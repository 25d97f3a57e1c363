#!/usr/bin/env bash
# stagectl's client commands against a running stagectld (the demo's set-up on the in-process
# bus, disabled until `enable`, its socket in a temp dir): status, enable (the loop reports
# enabled, and holds: run.profile does not play under --run-forever), watch --count 3 and its
# servo columns, status as JSON and on a terminal, metrics (Prometheus text), --config finding
# control.socket (STAGECTL_SOCKET first; a file broken elsewhere still gives it, so disable
# reaches the daemon; reload is validated by the daemon), a daemon error (exit 1), bad
# arguments (exit 2), a missing socket (exit 3); then SIGTERM ends the daemon with status 0 and
# the socket removed. Last, --profile none holds.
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

# A service's enable only enables: demo.yaml's run.profile (60 moves at up to 1 m/s) does not
# play under --run-forever. The stage stays where it was, the motion idle, while the loop
# closes thousands of cycles.
hold_view() {
  "$stagectl" status --socket "$sock" | python3 -c '
import json, sys
d = json.load(sys.stdin)
print(d["motion"]["measured_position_m"], d["loop"]["closed_cycles"], d["motion"]["state"])'
}
read -r p0 c0 m0 <<<"$(hold_view)" || fail "status failed"
for _ in $(seq 1 400); do
  read -r p1 c1 m1 <<<"$(hold_view)"
  [ "$m1" = idle ] || fail "motion '$m1' after a service's enable: something plays"
  [ "$c1" -gt $((c0 + 5000)) ] && break
  sleep 0.05
done
[ "$c1" -gt $((c0 + 5000)) ] || fail "the loop closed only $((c1 - c0)) cycles"
python3 -c 'import sys; sys.exit(abs(float(sys.argv[1]) - float(sys.argv[2])) > 1e-8)' "$p0" "$p1" ||
  fail "the stage moved from $p0 m to $p1 m after enable"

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

# config: a controller file of what runs (the --socket in use), which check-config accepts.
"$stagectl" config --socket "$sock" >"$work/run.yaml" || fail "config failed"
grep -q "^  socket: \"$sock\"$" "$work/run.yaml" || fail "config: not the socket in use"
(cd / && "$stagectl" check-config "$work/run.yaml" >/dev/null 2>&1) ||
  [ $? -eq 1 ] || fail "check-config refuses the output of config"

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
# STAGECTL_SOCKET comes before --config.
STAGECTL_SOCKET=$sock "$stagectl" status --config "$work/demo.yaml" >/dev/null ||
  fail "STAGECTL_SOCKET not used"
# A file that is not YAML: exit 2, naming the file.
printf 'control: {socket: [\n' >"$work/garbage.yaml"
err=$("$stagectl" status --config "$work/garbage.yaml" 2>&1); status=$?
[ "$status" -eq 2 ] && [[ "$err" == *"$work/garbage.yaml"* ]] && [[ "$err" == *YAML* ]] ||
  fail "status --config garbage.yaml: status $status, '$err'"
# A typo and a bad value elsewhere in the file do not lock the operator out: only
# control.socket is read. disable reaches the daemon (the loop reports it), stop and status too.
sed -e "s#^control: {socket: [^}]*}#control: {socket: $sock}#" \
  -e 's/kp: 5.9218e5/kp: -3/' "$work/demo.yaml" >"$work/broken.yaml"
printf 'feedbak: {pid: {kp: 1}}\n' >>"$work/broken.yaml"
grep -q 'kp: -3' "$work/broken.yaml" || fail "could not break the file"
"$stagectl" check-config "$work/broken.yaml" >/dev/null 2>&1 && fail "broken.yaml passes check-config"
"$stagectl" status --config "$work/broken.yaml" >/dev/null || fail "status --config broken.yaml"
"$stagectl" stop --config "$work/broken.yaml" >/dev/null 2>&1
[ $? -le 1 ] || fail "stop --config broken.yaml did not reach the daemon"
"$stagectl" disable --config "$work/broken.yaml" >/dev/null || fail "disable --config broken.yaml"
for _ in $(seq 1 200); do
  state=$("$stagectl" status --socket "$sock" | json '["state"]')
  [ "$state" = disabled ] && break
  sleep 0.05
done
[ "$state" = disabled ] || fail "state '$state' after disable --config broken.yaml"
# reload leaves the validation to the daemon: with its own file broken, the daemon refuses the
# reload (exit 1, its reason) and records it in status.
cp "$work/demo.yaml" "$work/demo.yaml.good"
sed -i 's/kp: 5.9218e5/kp: -3/' "$work/demo.yaml"
err=$("$stagectl" reload --config "$work/broken.yaml" 2>&1); status=$?
[ "$status" -eq 1 ] && [[ "$err" == *"feedback.pid.kp"* ]] ||
  fail "reload of a broken file: status $status, '$err'"
last=$("$stagectl" status --socket "$sock" | json '["reload"]["last_error"]')
[[ "$last" == *"feedback.pid.kp"* ]] || fail "the daemon did not record the failed reload: '$last'"
mv "$work/demo.yaml.good" "$work/demo.yaml"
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

# --profile none holds (it is no file name): a finite run that plays nothing, enabled at start
# here, the stage where it was; SIGTERM ends it with status 0.
sed -i 's/^start: {enable: command}/start: {enable: on_start}/' "$work/demo.yaml"
"$stagectld" --config "$work/demo.yaml" --socket "$sock" --profile none --no-realtime \
  >"$work/summary.json" 2>"$work/daemon.log" &
pid=$!
for _ in $(seq 1 400); do [ -S "$sock" ] && break; sleep 0.05; done
[ -S "$sock" ] || fail "--profile none: no socket (the daemon did not start)"
for _ in $(seq 1 200); do
  read -r p0 c0 m0 <<<"$(hold_view)"
  [ "$c0" -gt 100 ] && break
  sleep 0.05
done
for _ in $(seq 1 400); do
  read -r p1 c1 m1 <<<"$(hold_view)"
  [ "$m1" = idle ] || fail "--profile none: motion '$m1'"
  [ "$c1" -gt $((c0 + 5000)) ] && break
  sleep 0.05
done
[ "$c1" -gt $((c0 + 5000)) ] || fail "--profile none: the loop closed only $((c1 - c0)) cycles"
python3 -c 'import sys; sys.exit(abs(float(sys.argv[1]) - float(sys.argv[2])) > 1e-8)' "$p0" "$p1" ||
  fail "--profile none: the stage moved from $p0 m to $p1 m"
kill -TERM "$pid"
set +e
wait "$pid"; status=$?
set -e
pid=
[ "$status" -eq 0 ] || fail "stagectld --profile none: exit status $status after SIGTERM"
echo "control.sh: ok"
