#!/usr/bin/env bash
# The paced interactive mode (stagectld --pace realtime) beside a CPU hog: the demo (embedded
# drive in lockstep, learning on) runs for a few seconds of wall time while two busy loops keep
# both of the machine's cores (this test's usual 2) loaded. The emulated drive and the loop
# share one clock, so load only makes cycles late: no safety trip, the stage's time (the drive's
# samples / loop.rate_hz) never ahead of the wall time it ran and not far behind, and the
# daemon's CPU use below one core (at most 0.8: it sleeps between cycles instead of
# spinning). How far behind depends on the scheduler's wake-up latency beside the hogs (every
# cycle is two wake-ups, the loop's and the drive's): 0.99 of wall time on this project's
# development VM, 0.82 on a CI machine; a pacing that lost its grid or spun would be far from
# both (a restarted grid after each stall, or a burst ahead of the wall clock).
# That the threads sleep is asserted by their voluntary context switches (a thread that blocks
# in a wait switches voluntarily; one that spins never does): at least one per cycle. The CPU
# time itself is mostly the kernel's cost of those wake-ups (the compute is ~0.5 µs of a 100 µs
# cycle, bench_sim), which beside the hogs depends on the machine: 31-49 % of a core on the
# development VM, 57 % on a CI machine; a spinning drive alone would take a whole core.
# Usage: paced_beside_hog.sh STAGECTLD SOURCE_DIR
set -u
stagectld=$1 src=$2
source "$(dirname "$0")/check_lib.sh"
unset JOURNAL_STREAM INVOCATION_ID  # messages on stderr (os/logging.hpp)
pid= hogs=()
cleanup() {
  [ -n "$pid" ] && kill -KILL "$pid" 2>/dev/null
  for h in "${hogs[@]}"; do kill -KILL "$h" 2>/dev/null; done
  rm -rf "$work"
}
trap cleanup EXIT

sed -e "s#^  plant: plant/#  plant: $src/config/plant/#" \
  -e "s#^  profile: profiles/#  profile: $src/config/profiles/#" \
  "$src/config/demo.yaml" >"$work/demo.yaml"

for _ in 1 2; do
  (while :; do :; done) &
  hogs+=($!)
done
"$stagectld" --config "$work/demo.yaml" --socket "" --state-dir "$work/state" --no-realtime \
  --pace realtime --run-forever --profile "$src/config/profiles/three-body.yaml" \
  >"$work/summary.json" 2>"$work/daemon.log" &
pid=$!
ticks_per_s=$(getconf CLK_TCK)
started=$(date +%s.%N)
sleep 6
# utime + stime of the daemon's threads, fields 14 and 15 of /proc/PID/stat (after the comm
# field, which may hold spaces).
cpu_ticks=$(sed -e 's/^.*) //' "/proc/$pid/stat" | awk '{print $12 + $13}')
voluntary=$(cat /proc/"$pid"/task/*/status | awk '/^voluntary_ctxt_switches/ {n += $2} END {print n}')
ended=$(date +%s.%N)
kill -TERM "$pid"
wait "$pid"
status=$?
pid=
for h in "${hogs[@]}"; do kill -KILL "$h" 2>/dev/null; done
hogs=()

check "the daemon exits 0 on SIGTERM" test "$status" = 0 || tail -n 20 "$work/daemon.log"
check "paced: no trip, stage time keeps to wall time, the threads sleep between cycles" python3 - \
  "$work/summary.json" "$cpu_ticks" "$ticks_per_s" "$started" "$ended" "$voluntary" <<'PY'
import json, sys
s = json.load(open(sys.argv[1]))
cpu_s = float(sys.argv[2]) / float(sys.argv[3])
wall_s = float(sys.argv[5]) - float(sys.argv[4])
voluntary = int(sys.argv[6])
loop = s["loop"]
rate = s["rate_hz"]
stage_s = loop["fresh_cycles"] / rate
# The daemon's own run (start to the summary) includes the controlled stop after SIGTERM,
# which runs paced too: compare the stage's time with it.
run_s = s["wall_s"]
print(f"stage {stage_s:.3f} s in {run_s:.3f} s of the daemon's wall time "
      f"(ratio {stage_s / run_s:.4f}); cpu {cpu_s:.2f} s in {wall_s:.2f} s "
      f"({100 * cpu_s / wall_s:.0f} % of a core); trips {s['safety']['trips']}; "
      f"learner waits {loop['learner_waits']}; voluntary context switches "
      f"{voluntary / loop['fresh_cycles']:.2f} per cycle")
ok = s["safety"]["trips"] == 0 and s["stop_reason"] == "stopped"
ok = ok and 0.6 < stage_s / run_s < 1.02
ok = ok and cpu_s < 0.8 * wall_s
ok = ok and voluntary >= loop["fresh_cycles"]
ok = ok and s["learning"]["samples"] > 0
sys.exit(0 if ok else 1)
PY
checks_done paced_beside_hog
