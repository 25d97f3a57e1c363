#!/usr/bin/env bash
# vcan soak: stagectld (run-forever, learning on) and stagectl-emu over vcan0 in lockstep for
# STAGECTL_SOAK_S seconds of wall time (default 600), operated by tests/vcan/soak_driver.py:
# random moves and profiles, control-socket traffic, and a fault every STAGECTL_SOAK_FAULT_EVERY_S
# (default 30) s, in turn a drop burst, a corrupt burst and the drive-fault bit, each recovered
# by the drive's reset, clear-fault and enable. At the end:
# - every fault was detected with its cause, and its safe state held (no closed cycle, the
#   loop still answering) until it was cleared;
# - θ stayed inside learning.trust_region throughout;
# - the counters add up: every encoder frame the emulator sent was received and classified
#   once; the fresh ones are the cycles, the rest ignored or rejected; the samples lost are
#   exactly the bursts';
# - nothing leaked: with memory locked as on a stage, the daemon's RSS at the end equals that at
#   ready within 1 %, and that once every path has run once (each fault kind tripped and
#   recovered, a move and a profile played) within 1 %; its threads and file descriptors are
#   those at the start.
# Usage: test_daemon_soak.sh STAGECTLD STAGECTL_EMU STAGECTL SOURCE_DIR
here=$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)
soak_s=${STAGECTL_SOAK_S:-600}
fault_every_s=${STAGECTL_SOAK_FAULT_EVERY_S:-30}
# A burst of 50 frames against an encoder timeout of 20 lost samples: each burst must trip.
burst_frames=50
export STAGECTL_VCAN_TIMEOUT_CYCLES=20
source "$here/daemon_lib.sh"
# Memory locked as on a stage, where loop.priority > 0 locks it; here the loop runs SCHED_OTHER
# (no SCHED_FIFO in CI), and require_realtime asks for the mlockall alone and makes its failure
# a start-up error. Every mapped page is then resident from start-up, code included, so that
# the RSS compares what the daemon holds rather than what it has touched so far
# (docs/testing.md, "the soak's memory").
sed -i -e 's/^loop: {rate_hz: 10000, clock: encoder, priority: 0}$/loop: {rate_hz: 10000, clock: encoder, priority: 0, require_realtime: true}/' \
  "$config"
grep -q "require_realtime: true" "$config" || fail "could not lock the soak's memory"
# The three-body plant with viscous friction (40 N s/m on the force body, τ = m/c ≈ 0.1 s with
# the chain's 4 kg): a category-0 stop at 1 m/s coasts ~0.1 m and comes to rest, where the
# frictionless chain would coast into its end stop. The operator enables again at rest.
plant=$work/plant.yaml
sed -e 's/^viscous_friction: 0.0$/viscous_friction: 40.0/' "$source_dir/config/plant/three-body.yaml" \
  >"$plant"
grep -q "^viscous_friction: 40.0$" "$plant" || fail "could not derive the plant"

# The start-up profile: more random moves than the soak can play, so that it runs until the
# first fault (the learner learns from it; docs/stops.md, "Learning").
startup=$work/startup.yaml
sed -e 's/count: 60,/count: 5000,/' "$source_dir/config/profiles/three-body.yaml" >"$startup"
grep -q "count: 5000," "$startup" || fail "could not derive the start-up profile"
# The profile the operator plays now and then (the daemon reads it at each request).
cat >"$work/moves.yaml" <<'EOF'
random: {count: 5, min_distance: 0.001, max_distance: 0.1, min_dwell: 0.01, max_dwell: 0.05, seed: 3, limit: 0.15}
repeat: 1
EOF

start_emu --fault drop,corrupt,fault-bit --burst-frames "$burst_frames"
"$stagectld" --config "$config" --profile "$startup" --run-forever \
  >"$work/daemon.json" 2>"$work/daemon.log" &
daemon_pid=$!
pids+=("$daemon_pid")

python3 "$here/soak_driver.py" --socket "$work/control.sock" --daemon-pid "$daemon_pid" \
  --emu-pid "$emu_pid" --duration "$soak_s" --fault-every "$fault_every_s" \
  --burst-frames "$burst_frames" --profile "$work/moves.yaml" --limit 0.15 \
  --report "$work/soak.json" >"$work/driver.log" 2>&1 || {
  cat "$work/driver.log" >&2
  fail "the soak's operator stopped"
}

# The daemon first: its controlled stop (decelerate, hold, disable) needs the drive. Then the
# emulator, which has received every actuator frame the daemon sent.
sigterm_daemon "$daemon_pid" ""
sleep 0.2
kill -TERM "$emu_pid"
wait "$emu_pid" || fail "stagectl-emu exited $?"

python3 - "$work/soak.json" "$work/daemon.json" "$work/emu.json" "$burst_frames" \
  "$soak_s" "$fault_every_s" "$source_dir/tests/vcan" <<'PY' || fail "the soak's checks"
import json, sys
sys.dont_write_bytecode = True
sys.path.insert(0, sys.argv[-1])
import daemon_checks
soak = json.load(open(sys.argv[1]))
d = json.load(open(sys.argv[2]))
emu = json.load(open(sys.argv[3]))
burst = int(sys.argv[4])
soak_s, every_s = float(sys.argv[5]), float(sys.argv[6])
check = daemon_checks.Checks()

faults = soak["faults"]
expected_faults = int(soak_s // every_s) - (1 if soak_s % every_s == 0 else 0)
check("faults injected", len(faults) >= max(1, expected_faults - 1) and
      emu["faults_injected"] == len(faults), f"{len(faults)} by the operator, "
      f"{emu['faults_injected']} by the emulator, ~{expected_faults} planned")
for i, f in enumerate(faults):
    what = f"fault {i} ({f['kind']} at {f['t']:.0f} s)"
    check(what + ": cause", f["cause"] == f["expected_cause"], f["cause"])
    check(what + ": one trip", f["trips_after"] == f["trips_before"] + 1,
          f"{f['trips_before']} -> {f['trips_after']}")
    # The safe state: 0.5 s later still latched, no servo cycle closed, the loop running on.
    check(what + ": held", f["state_later"] == "fault" and f["closed_later"] == f["closed_at_trip"]
          and f["cycle_later"] > f["cycle_at_trip"],
          f"state {f['state_later']}, closed {f['closed_at_trip']} -> {f['closed_later']}, "
          f"cycle {f['cycle_at_trip']} -> {f['cycle_later']}")
    lost = burst if f["kind"] in ("drop", "corrupt") else 0
    rejected = burst if f["kind"] == "corrupt" else 0
    check(what + ": the burst's frames", f["lost_frames_added"] == lost and
          f["reserved_bits_added"] == rejected,
          f"lost {f['lost_frames_added']} (expected {lost}), reserved bits "
          f"{f['reserved_bits_added']} (expected {rejected})")
check("trips", d["safety"]["trips"] == len(faults), str(d["safety"]["trips"]))
check("ended stopped", d["stop_reason"] == "stopped", d["stop_reason"])

check("θ inside the trust region", not soak["theta_outside"],
      f"{len(soak['theta_outside'])} outside; range {soak['theta_range']}, "
      f"region {soak['trust_region']}")
check("learned", d["theta"]["acceleration"] != 0.0, f"θa {d['theta']['acceleration']}")

loop, enc, tr = d["loop"], d["frames"]["encoder"], d["frames"]["transport"]
kinds = ["ok", "wrong_length", "wrong_flags", "reserved_bits", "sequence_jump", "duplicate",
         "other_id", "behind"]
classified = sum(enc[k] for k in kinds)
rejected = enc["wrong_length"] + enc["wrong_flags"] + enc["reserved_bits"] + enc["other_id"]
# Actuator frames: the emulator outlived the daemon, so it received every one.
check("every actuator frame sent was received", emu["transport"]["rx_frames"] == tr["tx_frames"],
      f"daemon sent {tr['tx_frames']}, emulator received {emu['transport']['rx_frames']}")
# Encoder frames: the emulator, started first, sent sample 0 before the daemon's socket was
# open and resent it every 20 ms (its lockstep timeout) until the daemon answered; after the
# daemon's last answer it sent the next sample, and resent that until it was stopped. Those
# are the only frames the daemon may not have read: at most every resend plus these two (the
# resends during the run, after a stall of the daemon, were read: they are its retransmits).
unread = emu["encoder_frames"] - tr["rx_frames"]
check("every encoder frame sent while the daemon ran was received",
      0 <= unread <= emu["resends"] + 2,
      f"emulator sent {emu['encoder_frames']}, daemon received "
      f"{tr['rx_frames']}: {unread} unread, {emu['resends']} resends in all")
check("every frame received was classified once", classified == tr["rx_frames"],
      f"classified {classified}, received {tr['rx_frames']}")
# Each frame in is a cycle (a fresh sample), a lockstep retransmit (a duplicate of the sample
# last answered), ignored (another duplicate, or behind the newest), too old (timer clock),
# rejected (malformed), or read at shutdown.
ignored = (loop["retransmits"] + loop["ignored_frames"] + loop["stale_frames"] +
           loop["shutdown_reads"])
check("frames in = cycles + ignored + rejected",
      tr["rx_frames"] == loop["fresh_cycles"] + ignored + rejected,
      f"{tr['rx_frames']} = {loop['fresh_cycles']} + {ignored} + {rejected}")
check("fresh = in order + forward jumps (but those read at shutdown)",
      loop["fresh_cycles"] + loop["shutdown_reads"] == enc["ok"] + enc["sequence_jump"],
      f"{loop['fresh_cycles']} + {loop['shutdown_reads']} = {enc['ok']} + {enc['sequence_jump']}")
# Each actuator frame out answers a cycle or a retransmit, or is one of the shutdown frames, or
# went out in an iteration without a fresh sample (a wait that ended with a command or a trip,
# such as SIGTERM's stop: at most one per such iteration).
answered = loop["fresh_cycles"] + loop["retransmits"] + loop["shutdown_frames"]
unprompted = tr["tx_frames"] - answered
check("frames out = cycles + retransmits + shutdown frames (+ iterations without a sample)",
      0 <= unprompted <= loop["iterations"] - loop["fresh_cycles"],
      f"{tr['tx_frames']} = {loop['fresh_cycles']} + {loop['retransmits']} + "
      f"{loop['shutdown_frames']} + {unprompted} (of {loop['iterations'] - loop['fresh_cycles']} "
      f"iterations without a sample)")
bursts = sum(1 for f in faults if f["kind"] in ("drop", "corrupt"))
corrupts = sum(1 for f in faults if f["kind"] == "corrupt")
check("samples lost = the bursts'", loop["lost_samples"] == enc["lost_frames"] == bursts * burst,
      f"lost_samples {loop['lost_samples']}, lost_frames {enc['lost_frames']}, "
      f"{bursts} bursts of {burst}")
check("rejected = the corrupt bursts'", rejected == enc["reserved_bits"] == corrupts * burst,
      f"{rejected} rejected, {corrupts} corrupt bursts of {burst}")
check("no ring overflow", d["learning"]["ring_overflows"] == 0, str(d["learning"]["ring_overflows"]))
check("control traffic", soak["requests"] > 1000 and soak["bad_requests_answered"] > 0,
      f"{soak['requests']} requests, {soak['bad_requests_answered']} bad ones answered")
check("motion", soak["moves"] > 0 and soak["profiles"] > 0,
      f"{soak['moves']} moves, {soak['profiles']} profiles; refused: "
      f"{soak['refused_motion'][:3]}")

proc = {p["label"]: p for p in soak["proc"]}
start, end = proc["ready"], proc["end"]
warm = proc.get("after every path ran once")
if warm is None:
    check("RSS", False, "the soak ended before every fault kind, a move and a profile had run")
else:
    # From ready: the daemon holds at the end what it held at start-up. From once every path
    # has run: the same after the first uses (malloc's arenas grown once), which a leak of one
    # allocation per request, cycle or fault would fail by much more.
    from_ready = (end["rss_kb"] - start["rss_kb"]) / start["rss_kb"]
    from_warm = (end["rss_kb"] - warm["rss_kb"]) / warm["rss_kb"]
    check("memory locked", start["locked_kb"] >= start["rss_kb"] * 0.9,
          f"at ready VmLck {start['locked_kb']} kB (malloc's reserved arenas included), "
          f"VmRSS {start['rss_kb']} kB")
    check("RSS", abs(from_ready) <= 0.01 and abs(from_warm) <= 0.01,
          f"ready {start['rss_kb']} kB, after every path ran once ({warm['t']:.0f} s) "
          f"{warm['rss_kb']} kB, end {end['rss_kb']} kB: {from_ready:+.2%} from ready, "
          f"{from_warm:+.2%} from every path run (anonymous {start['rss_anon_kb']} -> "
          f"{end['rss_anon_kb']} kB, file {start['rss_file_kb']} -> {end['rss_file_kb']} kB)")
check("threads and file descriptors", end["threads"] == start["threads"] and
      end["fds"] <= start["fds"], f"threads {start['threads']} -> {end['threads']}, "
      f"fds {start['fds']} -> {end['fds']}")
series = [(round(p["t"]), p["rss_kb"], p["rss_anon_kb"], p["rss_file_kb"]) for p in soak["proc"]]
step = max(1, len(series) // 12)
print("RSS [kB] over the soak (s, total, anonymous, file):", series[::step] + [series[-1]])
cpu = end["cpu_ticks"]
total = sum(cpu.values())
print("cpu ticks by thread:", {k: f"{v} ({v / max(1, total):.0%})" for k, v in cpu.items()})
print("closed cycles:", loop["closed_cycles"], "over", f"{d['wall_s']:.0f} s")
sys.exit(0 if check.ok else 1)
PY
echo "test_daemon_soak: ok"
