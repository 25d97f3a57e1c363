#!/usr/bin/env bash
# tools/plot renders a short trace: a `stagectl sim --trace` of the three-body case (a few
# moves, learning on) and the same rows in the daemon's trace format (k, state and fault added,
# a disabled stretch with NaN set-point, error and feedforward). Every figure must be written, be
# a PNG, and hold a drawing (not an empty canvas: a blank 990x660 PNG is ~5 kB, a plotted one
# tens of kB). A trace without columns t, r, e is refused.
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
  --title "three-body" >"$work/plot.out" 2>&1
check "tools/plot on a sim trace exits 0 ($(cat "$work/plot.out"))" test $? -eq 0
for figure in error theta moves settling cpsd; do
  check "sim-$figure.png drawn" is_drawn_png "$work/fig/sim-$figure.png"
done

# The daemon's format: the sim columns, then k, state, fault; rows 100-199 disabled.
awk -F, 'NR == 1 { print $0 ",k,state,fault"; next }
         { k = (NR - 2) * 2; state = "enabled"
           if (NR >= 102 && NR < 202) { $2 = "nan"; $4 = "nan"; $6 = "nan"; state = "disabled" }
           OFS = ","; $1 = $1; print $0 "," k "," state ",none" }' "$work/sim.csv" >"$work/daemon.csv"
"$src/tools/plot" "$work/daemon.csv" --baseline "$work/sim.csv" --out "$work/fig" \
  --prefix daemon --theta-star acceleration=-0.08,snap=-2.5e-7 --settling-window 0.01 \
  >"$work/plot2.out" 2>&1
check "tools/plot on a daemon trace with a baseline exits 0 ($(cat "$work/plot2.out"))" test $? -eq 0
for figure in error theta moves settling cpsd; do
  check "daemon-$figure.png drawn" is_drawn_png "$work/fig/daemon-$figure.png"
done

printf 'a,b\n1,2\n' >"$work/bad.csv"
"$src/tools/plot" "$work/bad.csv" --out "$work/fig" >"$work/bad.out" 2>&1
check "a file without t, r, e is refused" test $? -ne 0
check "the refusal names the columns" grep -q "needs columns t, r, e" "$work/bad.out"
"$src/tools/plot" "$work/sim.csv" --out "$work/fig" --theta-star bogus=1 >"$work/bad2.out" 2>&1
check "an unknown θ* name is refused" test $? -ne 0

checks_done plot
