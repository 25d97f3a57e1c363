#!/usr/bin/env bash
# Lockstep runs are reproducible: stagectld runs the demo (the embedded drive in lockstep on the
# in-process bus, learning on) three times from the same configuration and profile, the third
# stopped with SIGSTOP for 500 ms in the middle of its run. θ, the error metrics and the
# learning counters of the three JSON summaries are equal bit for bit (the summary writes
# doubles so that they read back exactly). The learning thread's publications reach
# the loop at fixed sample counts (docs/daemon.md, "The cycle contract"), so neither the
# threads' scheduling nor a stopped process moves them.
# Usage: lockstep_reproducible.sh STAGECTLD SOURCE_DIR
set -u
stagectld=$1 src=$2
source "$(dirname "$0")/check_lib.sh"
unset JOURNAL_STREAM INVOCATION_ID  # messages on stderr (os/logging.hpp)
pid=
trap '[ -n "$pid" ] && kill -KILL "$pid" 2>/dev/null; rm -rf "$work"' EXIT

# The demo with its files made absolute, no control socket; each run gets its own state_dir
# (--state-dir), so that none resumes from another's θ.
sed -e "s#^  plant: plant/#  plant: $src/config/plant/#" \
  -e "s#^  profile: profiles/#  profile: $src/config/profiles/#" \
  "$src/config/demo.yaml" >"$work/demo.yaml"
grep -q "clock: encoder" "$work/demo.yaml" || { echo "FAIL: demo.yaml is not lockstep"; exit 1; }

run() {  # name [stall]
  "$stagectld" --config "$work/demo.yaml" --socket "" --state-dir "$work/state-$1" \
    --no-realtime >"$work/$1.json" 2>"$work/$1.log" &
  pid=$!
  if [ -n "${2:-}" ]; then
    # Into the run: its profile takes a second or more of wall time (11.5 s of the drive's).
    sleep 0.3
    kill -STOP "$pid" && echo "$1: stopped" >"$work/$1.stall"
    sleep 0.5
    kill -CONT "$pid"
  fi
  wait "$pid"
  echo $? >"$work/$1.status"
  pid=
}
run a
run b
run c stall

for r in a b c; do
  check "run $r exits 0" test "$(cat "$work/$r.status")" = 0 ||
    tail -n 20 "$work/$r.log"
done
check "the SIGSTOP hit run c" test -f "$work/c.stall"

check "θ, errors and learning counters are equal bit for bit" python3 - "$work" <<'PY'
import json, sys
work = sys.argv[1]
runs = {r: json.load(open(f"{work}/{r}.json")) for r in "abc"}
def view(d):
    # The counters; not the lag, which is the threads' timing.
    learning = {k: v for k, v in d["learning"].items()
                if isinstance(v, int) and not k.endswith("lag_cycles")}
    return {"theta": d["theta"], "error": d["error"], "learning": learning,
            "stop_reason": d["stop_reason"]}
a = view(runs["a"])
print(f"θ {a['theta']}")
ok = a["stop_reason"] == "profile_done" and a["learning"].get("publications", 0) > 0
for r in "bc":
    v = view(runs[r])
    for key in a:
        if v[key] != a[key]:
            print(f"run {r} differs from run a in {key}: {v[key]} vs {a[key]}")
            ok = False
# The stall was inside the run: the loop saw it (a wait for the drive or for the learning
# thread that ended long past its slice).
stalls = runs["c"]["loop"]["host_stalls"]
print(f"run c: {stalls} host stalls; learner waits a {runs['a']['loop']['learner_waits']}, "
      f"b {runs['b']['loop']['learner_waits']}, c {runs['c']['loop']['learner_waits']}")
ok = ok and stalls >= 1
sys.exit(0 if ok else 1)
PY
checks_done lockstep_reproducible
