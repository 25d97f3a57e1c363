#!/usr/bin/env bash
# tools/plot renders a short trace: a `stagectl sim --trace` of the three-body case (a few
# moves, learning on) and the same rows in the daemon's trace format (k, state and fault added,
# a disabled stretch with NaN set-point, error and feedforward). Every figure must be written, be
# a PNG, and hold a drawing (not an empty canvas: a blank 990x660 PNG is ~5 kB, a plotted one
# tens of kB). A trace without columns t, r, e is refused. From --check's JSON (what each figure
# shows): time runs from the trace's start, also for a daemon trace whose t is the loop's
# (hundreds of seconds) and for a baseline that started at another time; the |e| axis keeps to
# the range that holds information (not down to a 1e-16 crossing); the θ figure shows the
# learned parameters, and with θ constant the non-zero one, never a constant zero one; a trace
# with a fault gets a fault figure with a force panel, the limit and the trip; axes carry SI
# prefixes (nm, µm, mm), not metres.
# Usage: plot.sh STAGECTL SOURCE_DIR
set -u
stagectl=$1 src=$2
source "$(dirname "$0")/check_lib.sh"
is_drawn_png() {  # file: exists, PNG signature, over 15 kB
  [ -f "$1" ] && [ "$(head -c 8 "$1" | od -An -tx1 | tr -d ' \n')" = 89504e470d0a1a0a ] &&
    [ "$(stat -c %s "$1")" -gt 15000 ]
}

(cd "$src" && "$stagectl" sim --config config/three-body.yaml --plant config/plant/three-body.yaml \
  --profile config/profiles/three-body.yaml --duration 3 --json --trace "$work/sim.csv" \
  --trace-decimation 2 >"$work/sim.json") || { echo "FAIL: stagectl sim"; exit 1; }

"$src/tools/plot" "$work/sim.csv" --out "$work/fig" --theta-star "$work/sim.json" \
  --title "three-body" --check "$work/sim-check.json" >"$work/plot.out" 2>&1
check "tools/plot on a sim trace exits 0 ($(cat "$work/plot.out"))" test $? -eq 0
for figure in error theta moves settling cpsd; do
  check "sim-$figure.png drawn" is_drawn_png "$work/fig/sim-$figure.png"
done

# The daemon's format: the sim columns, then k, state, fault; rows 100-199 disabled; t the
# loop's, 665 s on (a daemon that ran for a while before the trace started); one |e| of 1e-16.
awk -F, 'BEGIN { CONVFMT = "%.12g" } NR == 1 { print $0 ",k,state,fault"; next }
         { k = (NR - 2) * 2; state = "enabled"; $1 = $1 + 665
           if (NR >= 102 && NR < 202) { $2 = "nan"; $4 = "nan"; $6 = "nan"; state = "disabled" }
           if (NR == 300) $4 = 1e-16
           OFS = ","; $1 = $1; print $0 "," k "," state ",none" }' "$work/sim.csv" >"$work/daemon.csv"
"$src/tools/plot" "$work/daemon.csv" --baseline "$work/sim.csv" --out "$work/fig" \
  --prefix daemon --theta-star acceleration=-0.08,snap=-2.5e-7 --settling-window 0.01 \
  --check "$work/daemon-check.json" >"$work/plot2.out" 2>&1
check "tools/plot on a daemon trace with a baseline exits 0 ($(cat "$work/plot2.out"))" test $? -eq 0
for figure in error theta moves settling cpsd; do
  check "daemon-$figure.png drawn" is_drawn_png "$work/fig/daemon-$figure.png"
done

# The figures' facts (--check).
figure_facts() {  # check.json python-expression: true when the expression holds
  python3 - "$1" "$2" <<'PY'
import json, sys
c = json.load(open(sys.argv[1]))["figures"]
def axes(name, i): return c[name]["axes"][i]
sys.exit(0 if eval(sys.argv[2]) else 1)
PY
}
for run in sim daemon; do
  facts=$work/$run-check.json
  check "$run: the error figure's time starts at the trace's start, not the loop's t" \
    figure_facts "$facts" "abs(axes('error', 1)['xlim'][0]) < 0.01 and 2.9 < axes('error', 1)['xlim'][1] < 3.1"
  check "$run: the time axis says so" \
    figure_facts "$facts" "axes('error', 1)['xlabel'] == \"time from the trace's start [s]\""
  check "$run: |e| is drawn in nm on a log axis" \
    figure_facts "$facts" "axes('error', 1)['yscale'] == 'log' and '[nm]' in axes('error', 1)['ylabel']"
  # The trace's smallest non-zero |e| is ~1e-12 m (1e-16 m in the daemon copy); the axis keeps
  # above the 1st percentile's ~0.1 nm and reaches the peak (2.4 µm).
  check "$run: the |e| axis holds the information, not decades below it" \
    figure_facts "$facts" "0.05 < axes('error', 1)['ylim'][0] < 1 and 2000 < axes('error', 1)['ylim'][1] < 4000"
  check "$run: the θ figure shows the learned parameters (config/three-body.yaml)" \
    figure_facts "$facts" "c['theta']['names'] == ['acceleration', 'snap']"
  check "$run: the set-point in mm, the moves' error in µm, the settling in nm, the cPSD in nm²" \
    figure_facts "$facts" "'[mm]' in axes('error', 0)['ylabel'] and '[µm]' in axes('moves', 0)['ylabel'] and '[nm]' in axes('settling', 0)['ylabel'] and '[nm²]' in axes('cpsd', 0)['ylabel']"
  check "$run: no fault, no fault figure" figure_facts "$facts" "'fault' not in c"
done
check "the baseline is aligned with the trace (both from 0, not 665 s apart)" \
  figure_facts "$work/daemon-check.json" "c['error']['t_start_s'] == [0.0, 0.0]"

# θ constant (a fixed feedforward): the non-zero θ, not the first column (velocity, zero).
awk -F, 'BEGIN { OFS = "," } NR == 1 { print; next } { $7 = 0; $8 = -0.08; $9 = 0; $10 = 0; print }' \
  "$work/sim.csv" >"$work/fixed.csv"
"$src/tools/plot" "$work/fixed.csv" --out "$work/fig" --check "$work/fixed-check.json" \
  >"$work/plot3.out" 2>&1
check "tools/plot on a constant-θ trace exits 0 ($(cat "$work/plot3.out"))" test $? -eq 0
check "constant θ: the θ figure shows the one in use (acceleration), not velocity" \
  figure_facts "$work/fixed-check.json" "c['theta']['names'] == ['acceleration']"

# A fault capture: the daemon's format, a force_limit trip at row 400 (t = 79.6 ms), the force
# held at the 150 N limit for the ten cycles before, then the machine in fault (force 0, NaN).
awk -F, 'BEGIN { OFS = "," } NR == 1 { print $0 ",k,state,fault"; next }
         { k = NR - 2; state = "enabled"; fault = "none"
           if (NR >= 390 && NR < 400) $5 = 150
           if (NR >= 400) { $2 = "nan"; $4 = "nan"; $5 = 0; $6 = "nan"; state = "fault"; fault = "force_limit" }
           print $0, k, state, fault }' "$work/sim.csv" >"$work/capture.csv"
"$src/tools/plot" "$work/capture.csv" --out "$work/fig" --force-limit 150 \
  --check "$work/capture-check.json" >"$work/plot4.out" 2>&1
check "tools/plot on a fault capture exits 0 ($(cat "$work/plot4.out"))" test $? -eq 0
check "capture-fault.png drawn" is_drawn_png "$work/fig/capture-fault.png"
check "the fault figure names the cause and has the error and the force panels" \
  figure_facts "$work/capture-check.json" "c['fault']['cause'] == 'force_limit' and c['fault']['panels'] == ['e', 'u'] and len(c['fault']['axes']) == 2 and 'force' in axes('fault', 1)['ylabel']"
check "the force panel holds the ±150 N limit" \
  figure_facts "$work/capture-check.json" "axes('fault', 1)['ylim'][0] < -150 and axes('fault', 1)['ylim'][1] > 150 and c['fault']['force_limit_n'] == 150"
check "the trip is at 0 on the fault figure's time axis (from the trip)" \
  figure_facts "$work/capture-check.json" "abs(c['fault']['trip_t_s'] - 0.0796) < 1e-9 and axes('fault', 1)['xlim'][0] < 0 < axes('fault', 1)['xlim'][1] and 'from the trip' in axes('fault', 1)['xlabel']"

# Disabled throughout (a capture while idle): no r, e, u_ff. The error figure shows the position,
# and there is no move, settling or spectrum to draw; no crash.
awk -F, 'BEGIN { OFS = "," } NR == 1 { print $0 ",k,state,fault"; next }
         NR < 500 { $2 = "nan"; $4 = "nan"; $6 = "nan"; print $0, NR - 2, "disabled", "none" }' \
  "$work/sim.csv" >"$work/idle.csv"
"$src/tools/plot" "$work/idle.csv" --out "$work/fig" --check "$work/idle-check.json" \
  >"$work/plot5.out" 2>&1
check "tools/plot on a trace disabled throughout exits 0 ($(cat "$work/plot5.out"))" test $? -eq 0
# (θ is drawn only where it is not zero throughout: in these first samples the window
# estimator is still warming up from θ = 0.)
check "its error figure shows the position y, and no move, settling or spectrum figure is drawn" \
  figure_facts "$work/idle-check.json" "axes('error', 0)['ylabel'].startswith('position y') and 'error' in c and not set(c) - {'error', 'theta'}"

printf 'a,b\n1,2\n' >"$work/bad.csv"
"$src/tools/plot" "$work/bad.csv" --out "$work/fig" >"$work/bad.out" 2>&1
check "a file without t, r, e is refused" test $? -ne 0
check "the refusal names the columns" grep -q "needs columns t, r, e" "$work/bad.out"
"$src/tools/plot" "$work/sim.csv" --out "$work/fig" --theta-star bogus=1 >"$work/bad2.out" 2>&1
check "an unknown θ* name is refused" test $? -ne 0
"$src/tools/plot" "$work/sim.csv" --out "$work/fig" --learned bogus >"$work/bad3.out" 2>&1
check "an unknown --learned name is refused" test $? -ne 0
"$src/tools/plot" "$work/sim.csv" --out "$work/fig" --force-limit -1 >"$work/bad4.out" 2>&1
check "a force limit ≤ 0 is refused" test $? -ne 0

checks_done plot
