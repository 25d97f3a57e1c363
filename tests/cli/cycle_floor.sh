#!/usr/bin/env bash
# tools/cycle-floor.c, the baseline of tools/bench-loop's compute time: it builds with the
# project's warnings as errors, its calibration makes the fixed computation take the median it
# was asked for (within a factor of 2 either way, at SCHED_OTHER on a busy machine), it keeps
# the period (at least a third of the periods served in 2 s: late wake-ups skip periods, but
# a timer that drifted or a loop that never slept would not fit), its stretched cycles are
# all in the slots of its frame (one per period), and it refuses bad options.
# Usage: cycle_floor.sh SOURCE_DIR
set -u
src=$1
source "$(dirname "$0")/check_lib.sh"
check "it builds with -Wall -Wextra -Wpedantic -Wshadow -Wconversion -Werror" \
  cc -O2 -Wall -Wextra -Wpedantic -Wshadow -Wconversion -Werror -o "$work/cycle-floor" \
  "$src/tools/cycle-floor.c"
[ -x "$work/cycle-floor" ] || { echo "FAIL: no binary"; exit 1; }
for work_ns in 2000 8000; do
  "$work/cycle-floor" --period-us 200 --seconds 2 --work-ns "$work_ns" --grid-phase-us 50 \
    >"$work/out.json" ||
    echo "FAIL: cycle-floor exited $?"
  check "--work-ns $work_ns: the report" python3 - "$work/out.json" "$work_ns" <<'PY'
import json, sys
r = json.load(open(sys.argv[1]))
target_us = int(sys.argv[2]) / 1e3
p50, cycles = r["work_us"]["p50"], r["cycles"]
print(f"work {target_us} us asked: p50 {p50} us, p99.9 {r['work_us']['p99.9']} us; "
      f"{cycles} cycles of 10000; wake p50 {r['wake_us']['p50']} us")
ok = 0.5 * target_us <= p50 <= 2.0 * target_us and 10000 / 3 <= cycles <= 10001
ok = ok and r["work_us"]["p50"] <= r["work_us"]["p99.9"] <= r["work_us"]["max"]
# The 4 ms frame at 200 us: 20 slots, holding every stretched cycle; a stretch is more than
# the calibrated median + 5 us.
slots = r["stretch_slots"]
print(f"stretched {r['stretched']} (over {r['stretch_threshold_us']} us), by slot: {slots}")
ok = ok and r["frame_us"] == 4000 and len(slots) == 20 and sum(slots) == r["stretched"]
ok = ok and 0.5 * target_us + 5 <= r["stretch_threshold_us"] <= 2.0 * target_us + 5
sys.exit(0 if ok else 1)
PY
done
"$work/cycle-floor" --period-us 0 >/dev/null 2>"$work/err.txt"
check "a zero period is refused (exit 2)" test $? -eq 2
check "and said so" grep -q "must be positive" "$work/err.txt"
for bad in "--grid-phase-us 200" "--frame-us 300" "--frame-us 400000"; do
  # shellcheck disable=SC2086  # the option and its value, split on purpose
  "$work/cycle-floor" --period-us 200 $bad >/dev/null 2>"$work/err.txt"
  check "$bad at a 200 us period is refused (exit 2)" test $? -eq 2
  check "and said so" grep -q "must be below the period" "$work/err.txt"
done
"$work/cycle-floor" --bogus 1 >/dev/null 2>"$work/err.txt"
check "an unknown option is refused (exit 2)" test $? -eq 2
check "by name" grep -q -- "--bogus" "$work/err.txt"
checks_done
