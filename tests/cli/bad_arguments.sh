#!/usr/bin/env bash
# Bad command-line input to every binary: exit status 2 and a message that names what is
# wrong. Usage: bad_arguments.sh STAGECTL STAGECTLD STAGECTL_EMU SOURCE_DIR
set -u
stagectl=$1 stagectld=$2 emu=$3 src=$4
cfg=$src/config/three-body.yaml plant=$src/config/plant/three-body.yaml
profile=$src/config/profiles/three-body.yaml
failures=0 passed=0
expect() {  # expected-substring command...
  local want=$1; shift
  local err status
  err=$("$@" 2>&1 >/dev/null </dev/null); status=$?
  if [ "$status" -eq 2 ] && [[ "$err" == *"$want"* ]]; then
    passed=$((passed + 1))
  else
    echo "FAIL: $* -> status $status, stderr: ${err:0:300}"
    failures=$((failures + 1))
  fi
}
expect "unknown command" "$stagectl" frobnicate
expect "unknown argument '--bogus'" "$stagectl" plan --config "$cfg" --distance 0.1 --bogus
expect "--distance needs a value" "$stagectl" plan --config "$cfg" --distance
expect "--distance: 'abc'" "$stagectl" plan --config "$cfg" --distance abc
expect "--distance: 'nan'" "$stagectl" plan --config "$cfg" --distance nan
expect "missing --config" "$stagectl" analyze --plant "$plant"
expect "cannot open" "$stagectl" sim --config /nonexistent.yaml --plant "$plant" --profile "$profile"
expect "--duration: '-1'" "$stagectl" sim --config "$cfg" --plant "$plant" --profile "$profile" --duration -1
expect "--trace-decimation: '2.5'" "$stagectl" sim --config "$cfg" --plant "$plant" --profile "$profile" --trace /dev/null --trace-decimation 2.5
expect "--trace-decimation needs --trace" "$stagectl" sim --config "$cfg" --plant "$plant" --profile "$profile" --trace-decimation 2
expect "--estimator: 'fast'" "$stagectl" sim --config "$cfg" --plant "$plant" --profile "$profile" --estimator fast
expect "masses" "$stagectl" sim --config "$cfg" --plant "$cfg" --profile "$profile"
expect "--config is required" "$stagectld"
expect "unknown argument" "$stagectld" --config "$cfg" --frobnicate
expect "--tail: '-3'" "$stagectld" --config "$src/config/demo.yaml" --tail -3
expect "--tail: 'inf'" "$stagectld" --config "$src/config/demo.yaml" --tail inf
expect "--fault-after-cycles: '2.5'" "$stagectld" --config "$src/config/demo.yaml" --fault-after-cycles 2.5
expect "--node-id: '1.9'" "$emu" --plant "$plant" --node-id 1.9
expect "--cycles: '-1'" "$emu" --plant "$plant" --cycles -1
expect "--jitter-us: 'nan'" "$emu" --plant "$plant" --jitter-us nan
expect "--resend-timeout-ms: '0'" "$emu" --plant "$plant" --resend-timeout-ms 0
echo "$passed passed, $failures failed"
[ "$failures" -eq 0 ]
