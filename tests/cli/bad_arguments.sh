#!/usr/bin/env bash
# The command lines of the three binaries: per-command --help exits 0 and names the command's
# options, --version prints the project version, --opt=value equals --opt value, and bad input
# (unknown options, missing values, non-numbers, out of range, not whole where a count is
# expected) exits 2 with a message that names what is wrong.
# Usage: bad_arguments.sh STAGECTL STAGECTLD STAGECTL_EMU SOURCE_DIR VERSION
set -u
stagectl=$1 stagectld=$2 emu=$3 src=$4 version=$5
# Messages go to stderr unless the process runs under systemd (os/logging.hpp); this test reads
# stderr, so it must not inherit a unit's environment.
unset JOURNAL_STREAM INVOCATION_ID
cfg=$src/config/three-body.yaml plant=$src/config/plant/three-body.yaml
profile=$src/config/profiles/three-body.yaml demo=$src/config/demo.yaml
failures=0 passed=0
fail() {
  echo "FAIL: $*"
  failures=$((failures + 1))
}
expect() {  # expected-substring command...: exit status 2 and the substring on stderr
  local want=$1; shift
  local err status
  err=$("$@" 2>&1 >/dev/null </dev/null); status=$?
  if [ "$status" -eq 2 ] && [[ "$err" == *"$want"* ]]; then
    passed=$((passed + 1))
  else
    fail "$* -> status $status, stderr: ${err:0:300}"
  fi
}
expect_help() {  # command... --help: exit 0, usage on stdout naming every given option
  local -a cmd=()
  while [ "$1" != "--" ]; do cmd+=("$1"); shift; done
  shift
  local out status
  out=$("${cmd[@]}" --help 2>/dev/null </dev/null); status=$?
  local missing=""
  for opt in "$@"; do [[ "$out" == *"$opt"* ]] || missing+=" $opt"; done
  if [ "$status" -eq 0 ] && [[ "$out" == *Usage:* ]] && [ -z "$missing" ]; then
    passed=$((passed + 1))
  else
    fail "${cmd[*]} --help -> status $status, missing:$missing"
  fi
}
expect_version() {  # binary: --version prints exactly the version, exit 0
  local out status
  out=$("$1" --version 2>&1 </dev/null); status=$?
  if [ "$status" -eq 0 ] && [ "$out" = "$version" ]; then
    passed=$((passed + 1))
  else
    fail "$1 --version -> status $status, output '$out' (want '$version')"
  fi
}
expect_same() {  # description, then two commands separated by --: same status and stdout
  local what=$1; shift
  local -a a=()
  while [ "$1" != "--" ]; do a+=("$1"); shift; done
  shift
  local out_a out_b status_a status_b
  out_a=$("${a[@]}" 2>/dev/null </dev/null); status_a=$?
  out_b=$("$@" 2>/dev/null </dev/null); status_b=$?
  if [ "$status_a" -eq "$status_b" ] && [ "$out_a" = "$out_b" ] && [ -n "$out_a" ]; then
    passed=$((passed + 1))
  else
    fail "$what: status $status_a vs $status_b, stdout differs or empty"
  fi
}

# --help per command, --version.
expect_help "$stagectl" -- plan analyze sim busload check-config --version
expect_help "$stagectl" plan -- --config --distance --csv
expect_help "$stagectl" analyze -- --config --plant
expect_help "$stagectl" sim -- --config --plant --profile --json --trace --trace-decimation \
  --duration --no-learning --theta-optimal --estimator
expect_help "$stagectl" busload -- --config --json
expect_help "$stagectl" check-config -- FILE
expect_help "$stagectl" -- status enable disable clear-fault stop move profile params \
  reset-learning restore-learning freeze-learning resume-learning save config reload trace \
  watch metrics
expect_help "$stagectl" move -- --to --velocity --socket --config
expect_help "$stagectl" trace start -- FILE --decimate --socket
expect_help "$stagectl" watch -- --interval --count --socket
expect_help "$stagectld" -- --config --profile --plant --run-forever --no-realtime --tail \
  --socket --state-dir \
  --fault-after-cycles --fault --version
expect_help "$emu" -- --plant --interface --lockstep --config --node-id --classic \
  --counts-per-meter --newton-per-count --rate-hz --cycles --resend-timeout-ms --max-rate-hz \
  --fault-after-cycles --fault --jitter-us --version
expect_help "$emu" -- --tx-interface --rx-interface --clock-ppm --command-timeout-cycles \
  --burst-frames
expect_help "$stagectld" -- --emulator-clock-ppm
expect_help "$stagectld" -- --pace
for b in "$stagectl" "$stagectld" "$emu"; do expect_version "$b"; done

# --opt=value is --opt value.
expect_same "stagectl plan --opt=value" "$stagectl" plan --config "$cfg" --distance 0.05 -- \
  "$stagectl" plan --config="$cfg" --distance=0.05
expect_same "stagectl analyze --opt=value" "$stagectl" analyze --config "$cfg" --plant "$plant" -- \
  "$stagectl" analyze --config="$cfg" --plant="$plant"
expect_same "stagectl busload --opt=value" "$stagectl" busload --config "$cfg" -- \
  "$stagectl" busload --config="$cfg"
# stagectld and stagectl-emu: the value is taken (and refused) the same way in both forms.
expect "--tail: '-3'" "$stagectld" --config="$demo" --tail=-3
expect "--pace: slow not in {fast,realtime}" "$stagectld" --config "$demo" --pace slow
expect "needs can.interface: virtual and loop.clock: encoder" "$stagectld" --config "$cfg" \
  --plant "$plant" --pace realtime --no-realtime --socket ""
expect "--cycles: '0'" "$emu" --plant="$plant" --cycles=0

# stagectl: unknown commands and options, missing values, non-numbers, out of range.
expect "unknown command 'frobnicate'" "$stagectl" frobnicate
expect "A subcommand is required" "$stagectl"
expect "not expected: --bogus" "$stagectl" plan --config "$cfg" --distance 0.1 --bogus
expect "--distance: 1 required" "$stagectl" plan --config "$cfg" --distance
expect "--distance is required" "$stagectl" plan --config "$cfg"
expect "--distance: 'abc'" "$stagectl" plan --config "$cfg" --distance abc
expect "--distance: 'nan'" "$stagectl" plan --config "$cfg" --distance nan
expect "--distance: 'inf'" "$stagectl" plan --config "$cfg" --distance=inf
expect "--distance must be non-zero" "$stagectl" plan --config "$cfg" --distance 0
expect "limits.position" "$stagectl" plan --config "$cfg" --distance 1e9
expect "--config is required" "$stagectl" analyze --plant "$plant"
expect "not expected: --bogus" "$stagectl" analyze --config "$cfg" --plant "$plant" --bogus
expect "cannot open" "$stagectl" sim --config /nonexistent.yaml --plant "$plant" --profile "$profile"
expect "--duration: '-1'" "$stagectl" sim --config "$cfg" --plant "$plant" --profile "$profile" --duration -1
expect "--duration: 'x'" "$stagectl" sim --config "$cfg" --plant "$plant" --profile "$profile" --duration=x
expect "--trace-decimation: '2.5'" "$stagectl" sim --config "$cfg" --plant "$plant" --profile "$profile" --trace /dev/null --trace-decimation 2.5
expect "--trace-decimation: '0'" "$stagectl" sim --config "$cfg" --plant "$plant" --profile "$profile" --trace /dev/null --trace-decimation 0
expect "--trace-decimation requires --trace" "$stagectl" sim --config "$cfg" --plant "$plant" --profile "$profile" --trace-decimation 2
expect "--estimator: fast" "$stagectl" sim --config "$cfg" --plant "$plant" --profile "$profile" --estimator fast
expect "--profile is required" "$stagectl" sim --config "$cfg" --plant "$plant"
expect "masses" "$stagectl" sim --config "$cfg" --plant "$cfg" --profile "$profile"
# A profile outside the travel: the target itself, and a target inside that a controlled stop
# at the config's 1 m/s overshoots.
travel_dir=$(mktemp -d)
trap 'rm -rf "$travel_dir"' EXIT
printf 'moves: [{to: 0.1}, {to: 0.6}]\n' >"$travel_dir/far.yaml"
printf 'moves: [{to: 0.499}]\n' >"$travel_dir/edge.yaml"
expect "far.yaml: move 1 (to 0.6 m): the target is outside limits.position [-0.5, 0.5]" \
  "$stagectl" sim --config "$cfg" --plant "$plant" --profile "$travel_dir/far.yaml"
expect "edge.yaml: move 0 (to 0.499 m): a controlled stop begun" \
  "$stagectl" sim --config "$cfg" --plant "$plant" --profile "$travel_dir/edge.yaml"
expect "outside limits.position [-0.5, 0.5] ($cfg (limits.position: default))" \
  "$stagectl" sim --config "$cfg" --plant "$plant" --profile "$travel_dir/edge.yaml"
expect "--config is required" "$stagectl" busload
expect "--config: 1 required" "$stagectl" busload --config
expect "not expected: --bogus" "$stagectl" busload --config "$cfg" --bogus
expect "cannot open" "$stagectl" busload --config /nonexistent.yaml
expect "FILE is required" "$stagectl" check-config
expect "not expected: extra.yaml" "$stagectl" check-config "$cfg" extra.yaml
# The client commands (docs/control.md): refused before any connection is tried.
nosock=/nonexistent/control.sock
expect "--to is required" "$stagectl" move --socket "$nosock"
expect "--to: 'far'" "$stagectl" move --to far --socket "$nosock"
expect "--velocity: '-1'" "$stagectl" move --to 0.01 --velocity -1 --socket "$nosock"
expect "FILE is required" "$stagectl" profile --socket "$nosock"
expect "not expected: --json" "$stagectl" params --json --socket "$nosock"
expect "A subcommand is required" "$stagectl" trace
expect "FILE is required" "$stagectl" trace start --socket "$nosock"
expect "--decimate: '0'" "$stagectl" trace start /tmp/t.csv --decimate 0 --socket "$nosock"
expect "--decimate: '2.5'" "$stagectl" trace start /tmp/t.csv --decimate 2.5 --socket "$nosock"
expect "--interval: '0'" "$stagectl" watch --interval 0 --socket "$nosock"
expect "--count: '-1'" "$stagectl" watch --count -1 --socket "$nosock"
expect "--socket: 1 required" "$stagectl" status --socket
expect "not expected: --frobnicate" "$stagectl" status --frobnicate
expect "cannot open" "$stagectl" status --config /nonexistent.yaml

# stagectld.
expect "--config is required" "$stagectld"
expect "--config: 1 required" "$stagectld" --config
expect "not expected: --frobnicate" "$stagectld" --config "$cfg" --frobnicate
expect "--tail: '-3'" "$stagectld" --config "$demo" --tail -3
expect "--tail: 'inf'" "$stagectld" --config "$demo" --tail inf
expect "--tail: '3601'" "$stagectld" --config "$demo" --tail 3601
expect "--fault-after-cycles: '2.5'" "$stagectld" --config "$demo" --fault-after-cycles 2.5
expect "--fault: unknown fault 'melt'" "$stagectld" --config "$demo" --fault melt

# stagectl-emu.
expect "--plant is required" "$emu"
expect "not expected: --bogus" "$emu" --plant "$plant" --bogus
expect "--node-id: '1.9'" "$emu" --plant "$plant" --node-id 1.9
expect "--node-id: '128'" "$emu" --plant "$plant" --node-id 128
expect "--cycles: '-1'" "$emu" --plant "$plant" --cycles -1
expect "--cycles: 1 required" "$emu" --plant "$plant" --cycles
expect "--jitter-us: 'nan'" "$emu" --plant "$plant" --jitter-us nan
expect "--rate-hz: 'fast'" "$emu" --plant "$plant" --rate-hz fast
expect "--resend-timeout-ms: '0'" "$emu" --plant "$plant" --resend-timeout-ms 0
expect "--fault: unknown fault 'melt'" "$emu" --plant "$plant" --fault melt
expect "--fault: unknown fault 'melt'" "$emu" --plant "$plant" --fault drop,melt
expect "--burst-frames: '0'" "$emu" --plant "$plant" --burst-frames 0
expect "--burst-frames: '65536'" "$emu" --plant "$plant" --burst-frames 65536
expect "--burst-frames: '1.5'" "$emu" --plant "$plant" --burst-frames 1.5
expect "--clock-ppm: 'fast'" "$emu" --plant "$plant" --clock-ppm fast
expect "--clock-ppm: '2e5'" "$emu" --plant "$plant" --clock-ppm 2e5
expect "--tx-interface: 1 required" "$emu" --plant "$plant" --tx-interface
expect "--rx-interface: 1 required" "$emu" --plant "$plant" --rx-interface
expect "--emulator-clock-ppm: 'nan'" "$stagectld" --config "$demo" --emulator-clock-ppm nan
expect "--emulator-clock-ppm: '-1e6'" "$stagectld" --config "$demo" --emulator-clock-ppm -1e6
echo "$passed passed, $failures failed"
[ "$failures" -eq 0 ]
