#!/usr/bin/env bash
# vcan test: two buses. stagectld sends its actuator frames on vcan1 (can.tx_interface) and
# receives the encoder frames on vcan0 (can.rx_interface); stagectl-emu, the other way round,
# receives on vcan1 (its --rx-interface) and sends on vcan0 (its --tx-interface). Lockstep, the
# 60-move three-body profile once (11.4 s simulated) with learning: the run ends profile_done,
# θ agrees with `stagectl sim` within 1 % and the errors within 10 % (the single-bus learning
# test's criteria), every actuator frame is on vcan1 and every encoder frame on vcan0 (candump
# sees none on the other bus; the per-bus counters of the JSON summary agree), and the start-up
# check reports both interfaces as vcan (bit timing not checked).
# Usage: test_daemon_two_buses.sh STAGECTLD STAGECTL_EMU STAGECTL SOURCE_DIR
here=$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)
source "$here/daemon_lib.sh"

ip link show vcan1 >/dev/null 2>&1 ||
  fail "no vcan1 (tools/uml-run creates it; on a host: ip link add dev vcan1 type vcan && ip link set vcan1 mtu 72 up)"

two_bus=$work/three-body-two-buses.yaml
sed -e 's/^can: {interface: vcan0, fd: true, node_id: 1}$/can: {interface: vcan0, fd: true, node_id: 1, tx_interface: vcan1, rx_interface: vcan0}/' \
  "$config" >"$two_bus"
grep -q "tx_interface: vcan1" "$two_bus" || fail "could not derive the two-bus config"

profile=$source_dir/config/profiles/three-body.yaml
"$stagectl" sim --config "$two_bus" --plant "$plant" --profile "$profile" --json \
  >"$work/sim.json" 2>"$work/sim.log" || fail "stagectl sim failed"

# Frames on the wrong bus: actuator frames (0x201) on vcan0, encoder frames (0x181) on vcan1.
stdbuf -oL candump -L "vcan0,201:7FF" >"$work/wrong_vcan0.log" 2>"$work/candump0.err" &
dump0_pid=$!
pids+=("$dump0_pid")
stdbuf -oL candump -L "vcan1,181:7FF" >"$work/wrong_vcan1.log" 2>"$work/candump1.err" &
dump1_pid=$!
pids+=("$dump1_pid")
sleep 0.2

"$stagectl_emu" --plant "$plant" --config "$two_bus" --tx-interface vcan0 --rx-interface vcan1 \
  --lockstep "${emu_watchdog_args[@]}" >"$work/emu.json" 2>"$work/emu.log" &
emu_pid=$!
pids+=("$emu_pid")
start=$(date +%s)
"$stagectld" --config "$two_bus" --profile "$profile" >"$work/daemon.json" 2>"$work/daemon.log" ||
  fail "stagectld exited $?"
kill -TERM "$emu_pid" 2>/dev/null || true
wait "$emu_pid" 2>/dev/null || true
echo "two-bus run: $(($(date +%s) - start)) s of wall time"

grep -q "can.tx_interface: vcan1 is a virtual CAN interface (kind vcan)" "$work/daemon.log" ||
  fail "the start-up check did not report vcan1"
grep -q "can.rx_interface: vcan0 is a virtual CAN interface (kind vcan)" "$work/daemon.log" ||
  fail "the start-up check did not report vcan0"
# An empty dump proves something only from a candump that ran all along.
kill -0 "$dump0_pid" 2>/dev/null || fail "candump on vcan0 is not running: $(cat "$work/candump0.err")"
kill -0 "$dump1_pid" 2>/dev/null || fail "candump on vcan1 is not running: $(cat "$work/candump1.err")"
[ ! -s "$work/wrong_vcan0.log" ] || fail "actuator frames on vcan0: $(head -n 3 "$work/wrong_vcan0.log")"
[ ! -s "$work/wrong_vcan1.log" ] || fail "encoder frames on vcan1: $(head -n 3 "$work/wrong_vcan1.log")"

python3 - "$work/daemon.json" "$work/sim.json" "$work/emu.json" "$source_dir/tests/vcan" <<'PY' || fail "two-bus run wrong"
import json, sys
sys.dont_write_bytecode = True  # no __pycache__ in the source tree
sys.path.insert(0, sys.argv[-1])
import daemon_checks
d = json.load(open(sys.argv[1]))
s = json.load(open(sys.argv[2]))
e = json.load(open(sys.argv[3]))
check = daemon_checks.Checks()
check("profile done", d["stop_reason"] == "profile_done", d["stop_reason"])
check("simulated >= 10 s", d["simulated_s"] >= 10.0, d["simulated_s"])
check("no safety trip", d["safety"]["trips"] == 0, d["safety"]["cause"])
check("no ring overflow", d["learning"]["ring_overflows"] == 0, d["learning"]["ring_overflows"])
check("interfaces", (d["tx_interface"], d["rx_interface"]) == ("vcan1", "vcan0"),
      (d["tx_interface"], d["rx_interface"]))
tx, rx = d["frames"]["transport_tx"], d["frames"]["transport_rx"]
closed = d["loop"]["closed_cycles"]
check("tx side is vcan1", tx["interface"] == "vcan1", tx["interface"])
check("rx side is vcan0", rx["interface"] == "vcan0", rx["interface"])
check("actuator frames sent on vcan1", tx["tx_frames"] >= closed, (tx["tx_frames"], closed))
check("nothing received on vcan1", tx["rx_frames"] == 0, tx["rx_frames"])
check("encoder frames received on vcan0", rx["rx_frames"] >= closed, (rx["rx_frames"], closed))
check("nothing sent on vcan0", rx["tx_frames"] == 0, rx["tx_frames"])
check("both links ok", tx["link_state"] == "ok" and rx["link_state"] == "ok",
      (tx["link_state"], rx["link_state"]))
check("emulator sides", (e["tx_interface"], e["rx_interface"]) == ("vcan0", "vcan1"),
      (e["tx_interface"], e["rx_interface"]))
daemon_checks.agrees_with_sim(check, d, s)
# Learning converged: the last tenth's error well below the first's, as in `stagectl sim`.
check("learning converges", d["error"]["last10"]["rms_m"] < 0.5 * d["error"]["first10"]["rms_m"],
      (d["error"]["first10"]["rms_m"], d["error"]["last10"]["rms_m"]))
print("lockstep frames/s:", closed / d["wall_s"])
sys.exit(0 if check.ok else 1)
PY
echo "test_daemon_two_buses: ok"
