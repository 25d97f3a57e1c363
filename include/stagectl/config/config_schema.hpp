#pragma once
// The controller file, described once (stagectl/schema/field.hpp): every section and key of
// ControllerConfig in file order. Cross-field rules (ranges that depend on other keys) are
// the named checks of the loader (src/io/config_rules.cpp).

#include "stagectl/config/config.hpp"
#include "stagectl/control/control_schema.hpp"
#include "stagectl/learning/learning_schema.hpp"
#include "stagectl/schema/field.hpp"
#include "stagectl/trajectory/trajectory_schema.hpp"

namespace stagectl {

inline constexpr std::array<std::string_view, 2> kClockWords = {"timer", "encoder"};
inline constexpr std::array<std::string_view, 2> kClockSyncWords = {"pll", "free"};

template <class A, schema::Is<LoopParams> P>
void visit_fields(A& a, P& p) {
  // 1 MHz is far above anything a CAN bus can carry; it only guards against typos.
  a.number({"rate_hz", "Hz", "loop rate 1/Ts"}, p.rate_hz, schema::above_upto(0.0, 1.0e6));
  a.choice({"clock", "", "timer: CLOCK_MONOTONIC deadlines; encoder: paced by encoder frames"},
           p.clock, kClockWords);
  // SCHED_FIFO priorities are 1..99 on Linux; 0 selects SCHED_OTHER.
  a.integer({"priority", "", "SCHED_FIFO priority of the loop thread; 0: SCHED_OTHER"}, p.priority,
            schema::IntRange{0, 99});
  a.integer({"cpu", "", "CPU affinity of the loop (the other threads keep off it); -1: none"},
            p.cpu, schema::IntRange{-1, 4095});
  // Timer clock: a cycle whose frame is not in yet waits this long for it (the frame is then
  // used at once). config_rules.cpp: below the period, and with the PLL rx_phase_us +
  // rx_window_us below it too.
  a.number({"rx_window_us", "µs", "timer clock: wait this long for a late encoder frame", false,
            "< 1e6 / rate_hz"},
           p.rx_window_us, schema::nonnegative());
  // docs/clock_sync.md. pll: a second-order DPLL (control/clock_pll.hpp, 10 Hz, ζ 0.707) on the
  // frames' receive times; free: the host's grid n·T, which slips one period against a drive
  // ε ppm off every 1 / (ε·1e-6) periods.
  a.choice({"clock_sync", "",
            "timer clock: pll: deadlines phase-locked to the encoder frames (no sample slips "
            "against a drive whose clock is off the host's); free: the host's grid"},
           p.clock_sync, kClockSyncWords);
  // The encoder→actuator latency is rx_phase_us + the loop's wake-up latency + its compute
  // time, and must end inside the drive's answer window (the emulator's 0.75 T = 75 µs at
  // 10 kHz). The default, 20 µs, from what was measured on this machine (docs/clock_sync.md):
  // the cycle's compute time is p50 5-8 µs (SCHED_OTHER and SCHED_FIFO alike); its p99 under
  // SCHED_OTHER on the loaded 2-core VM, 60-160 µs, is preemption, not work, and no phase
  // covers it. With SCHED_FIFO (docs/daemon.md: wake-up p99 ≈ 35 µs) the answer leaves at
  // 20 + 35 + ~10 = 65 µs < 75 µs. Less phase leaves the frame's own arrival jitter less room
  // before the deadline (a late frame costs the rx_window_us wait), more pushes the answer
  // out of the drive's window.
  a.number({"rx_phase_us", "µs",
            "timer clock, pll: the loop's deadline this long after the encoder frame's arrival",
            false, "< 1e6 / rate_hz; + rx_window_us < 1e6 / rate_hz"},
           p.rx_phase_us, schema::nonnegative());
  a.boolean({"require_realtime", "", "refuse to start without SCHED_FIFO and mlockall"},
            p.require_realtime);
}

template <class A, schema::Is<CanParams> P>
void visit_fields(A& a, P& p) {
  a.text({"interface", "", "network interface (1..15 characters), or virtual (in-process bus)"},
         p.interface);
  // The bus-load check (docs/bus.md): every bus must carry its frames of one cycle within
  // the cycle at these rates, in the worst case of bit stuffing.
  a.boolean({"fd", "", "CAN FD frames; false: classic CAN (too slow for 10 kHz, docs/bus.md)"},
            p.fd);
  // 0x180 + node_id and 0x200 + node_id must be 11-bit identifiers; CANopen node ids are
  // 0..127 (0x200 + 127 = 0x27F < 0x800).
  a.integer({"node_id", "", "node id of the drive"}, p.node_id, schema::IntRange{0, 127});
  // ISO 11898-1 nominal bit rates go up to 1 Mbit/s.
  a.integer({"bitrate", "bit/s",
             "nominal bit rate, as the interface is set up (the daemon never sets it)", false,
             "bus load ≤ 100 % (docs/bus.md)"},
            p.bitrate, schema::IntRange{1, 1000000});
  // CAN FD data phases run up to 8-12 Mbit/s in practice; 20 Mbit/s guards typos.
  a.integer({"data_bitrate", "bit/s", "CAN FD data-phase bit rate, as the interface is set up",
             false, ">= bitrate; bus load ≤ 100 % (docs/bus.md)"},
            p.data_bitrate, schema::IntRange{1, 20000000});
  a.boolean(
      {"brs", "", "CAN FD bit-rate switch: the data phase at data_bitrate; false: all at bitrate"},
      p.brs);
  a.text({"tx_interface", "",
          "actuator frames' interface (a second bus: can1, virtual1); empty: interface"},
         p.tx_interface);
  a.text({"rx_interface", "",
          "encoder frames' interface (a second bus: can1, virtual1); empty: interface"},
         p.rx_interface);
}

// position = counts / counts_per_meter + offset_m, force = counts · newton_per_count
// (stagectl/protocol/scaling.hpp, docs/protocol.md). A negative scale is a reversed sign (an
// encoder or an actuator counting the other way); zero is no scale.
template <class A, schema::Is<EncoderParams> P>
void visit_fields(A& a, P& p) {
  a.number(
      {"counts_per_meter", "1/m", "encoder counts per metre; negative: the encoder counts down",
       false, "|·| <= (2³⁹ − 1) / max(|limits.position − offset_m|)"},
      p.counts_per_meter, schema::nonzero());
  a.number({"offset_m", "m", "the position at count 0 (added after the scaling)", false,
            "limits.position − offset_m in counts fits the 40-bit position field"},
           p.offset_m, schema::any());
}

template <class A, schema::Is<ActuatorParams> P>
void visit_fields(A& a, P& p) {
  a.number(
      {"newton_per_count", "N",
       "force per count of the 32-bit force field; negative: the actuator pushes the other way",
       false, "|·| >= feedback.force_limit / (2³¹ − 1)"},
      p.newton_per_count, schema::nonzero());
}

inline constexpr std::array<std::string_view, 2> kLearningDivergenceWords = {"freeze", "stop"};

template <class A, schema::Is<SafetyParams> P>
void visit_fields(A& a, P& p) {
  // Cycle counts: at least one frame; 10⁶ (100 s at 10 kHz) only guards against typos.
  constexpr schema::IntRange kCycles{1, 1000000};
  // Below half the 16-bit sequence's range (docs/protocol.md): a longer gap would read as a
  // frame behind the newest instead of as lost samples.
  a.integer({"encoder_timeout_cycles", "cycles", "missing encoder frames before the trip"},
            p.encoder_timeout_cycles, schema::IntRange{1, 32767});
  a.number({"following_error_limit", "m", "|e| above this trips (category 0: force off)"},
           p.following_error_limit, schema::positive());
  a.number({"following_error_warning", "m",
            "|e| above this starts a controlled stop (category 1); 0: off", false,
            "< following_error_limit when > 0"},
           p.following_error_warning, schema::nonnegative());
  a.integer({"enable_confirm_cycles", "cycles",
             "the drive must report enabled within this many frames after enable"},
            p.enable_confirm_cycles, kCycles);
  a.integer({"disable_confirm_cycles", "cycles",
             "the drive must report disabled within this many frames after disable"},
            p.disable_confirm_cycles, kCycles);
  a.integer({"max_consecutive_overruns", "cycles",
             "loop.clock timer: this many overrun periods in a row trip"},
            p.max_consecutive_overruns, kCycles);
  // More than 1000 periods is no longer a freshness test; the bound guards typos.
  a.number({"max_frame_age_periods", "periods",
            "loop.clock timer: an encoder frame older than this many periods is stale"},
           p.max_frame_age_periods, schema::above_upto(0.0, 1000.0));
  // An hour without the peer is a dead setup; the bound guards typos.
  a.number({"peer_timeout_s", "s",
            "loop.clock encoder (lockstep): no frame from the peer for this long trips"},
           p.peer_timeout_s, schema::above_upto(0.0, 3600.0));
  a.choice({"on_learning_divergence", "",
            "freeze: the learner freezes θ and the axis moves on; stop: also a controlled stop"},
           p.on_learning_divergence, kLearningDivergenceWords);
}

template <class A, schema::Is<LimitsParams> P>
void visit_fields(A& a, P& p) {
  a.custom({"position", "m", "travel [min, max], min < max"}, p, schema::Custom::kInterval);
}

inline constexpr std::array<std::string_view, 2> kEnableWords = {"command", "on_start"};

template <class A, schema::Is<StartParams> P>
void visit_fields(A& a, P& p) {
  a.choice({"enable", "",
            "command: the drive stays disabled until the enable command; on_start: enabled at "
            "start"},
           p.enable, kEnableWords);
  // Up to 1 mm (the default following-error limit): beyond that a "tolerance" is a jump.
  a.number({"position_tolerance", "m",
            "at the profile's start within this: no approach move (a noise-level step)"},
           p.position_tolerance, schema::closed(0.0, 1.0e-3));
  // The speed over the last 16 encoder samples (1.6 ms at 10 kHz): a 10 nm encoder resolves
  // 6 µm/s there, so 1 mm/s is far above the noise of a stage at rest and far below a
  // stage coasting after an immediate stop. Above 1 m/s the check would let a coasting
  // stage through.
  a.number(
      {"standstill_velocity", "m/s", "an enable is refused while the stage moves faster than this"},
      p.standstill_velocity, schema::above_upto(0.0, 1.0));
}

template <class A, schema::Is<StopParams> P>
void visit_fields(A& a, P& p) {
  // A hold of more than a minute is a typo: the drive would stand energised doing nothing.
  a.number({"hold_s", "s", "hold at rest after a controlled stop, then disable"}, p.hold_s,
           schema::closed(0.0, 60.0));
}

template <class A, schema::Is<DriveParams> P>
void visit_fields(A& a, P& p) {
  // As the safety cycle counts: at least one frame, 10⁶ guards typos.
  a.integer({"command_timeout_cycles", "cycles",
             "actuator frames the drive may miss in a row before it removes the force itself"},
            p.command_timeout_cycles, schema::IntRange{1, 1000000});
}

template <class A, schema::Is<LearningThreadParams> P>
void visit_fields(A& a, P& p) {
  a.integer({"priority", "", "learning thread priority; 0: SCHED_OTHER"}, p.priority,
            schema::IntRange{0, 99});
  // At least a few samples; at most 2^24 entries (hundreds of MiB would be a typo).
  a.integer({"ring_capacity", "samples", "loop → learning ring"}, p.ring_capacity,
            schema::IntRange{16, 1 << 24});
}

template <class A, schema::Is<LearningStateParams> P>
void visit_fields(A& a, P& p) {
  // A day between saves would lose a day of learning at a power cut; the bound guards typos.
  a.number({"save_interval_s", "s",
            "θ is written to state_dir this often (and on save, stop); 0: never"},
           p.save_interval_s, schema::closed(0.0, 86400.0));
}

template <class A, schema::Is<ControlParams> P>
void visit_fields(A& a, P& p) {
  a.text({"socket", "", "the control socket (JSON lines, mode 0660); empty: none"}, p.socket);
  a.text({"group", "", "the control socket's group; empty: the daemon's group"}, p.group);
}

template <class A, schema::Is<MetricsParams> P>
void visit_fields(A& a, P& p) {
  a.text(
      {"textfile", "", "Prometheus text file for node_exporter (written atomically); empty: none"},
      p.textfile);
  // node_exporter scrapes every 15 s by default: faster than 0.1 s is only disk traffic.
  a.number({"interval_s", "s", "how often metrics.textfile is written"}, p.interval_s,
           schema::closed(0.1, 3600.0));
}

template <class A, schema::Is<TraceParams> P>
void visit_fields(A& a, P& p) {
  // Up to 10 s (10⁵ samples at 10 kHz) is preallocated; longer windows belong to a trace file.
  a.number({"pre_trigger_s", "s", "full-rate capture kept before a trigger (fault, command)"},
           p.pre_trigger_s, schema::closed(0.0, 10.0));
  a.number({"post_trigger_s", "s", "full-rate capture recorded after a trigger"}, p.post_trigger_s,
           schema::closed(0.0, 10.0));
  // A capture of 0.1 s at 10 kHz is ~200 kB of CSV: 100 of them are 20 MB, months of faults
  // without an operator's cleanup.
  a.integer({"keep_captures", "", "capture files kept (the newest); older ones are removed"},
            p.keep_captures, schema::IntRange{1, 100000});
}

// The YAML nests learning.thread inside learning; the struct keeps it apart.
template <class L, class T, class S>
struct LearningSection {
  L& learning;
  T& thread;
  S& state;
};
template <class A, class L, class T, class S>
void visit_fields(A& a, LearningSection<L, T, S>& s) {
  visit_fields(a, s.learning);
  visit_fields(a, s.state);
  a.section({"thread", "", "the learning thread"}, s.thread);
}

// run: {plant, profile}, relative to the configuration file's folder.
template <class S>
struct RunSection {
  S& plant;
  S& profile;
};
template <class A, class S>
void visit_fields(A& a, RunSection<S>& s) {
  a.text({"plant", "", "plant file of the embedded emulator (can.interface: virtual)"}, s.plant);
  a.text({"profile", "",
          "profile a finite run plays when the command line names none (a --run-forever "
          "service plays nothing; both derive a default lowpass gain C from it)"},
         s.profile);
}

template <class A, schema::Is<ControllerConfig> P>
void visit_fields(A& a, P& p) {
  a.section({"loop", "", "the servo loop"}, p.loop);
  a.section({"trajectory", "", "default motion bounds", true}, p.trajectory);
  // Live: a reload swaps the loop's feedback controller at a cycle boundary, bumplessly
  // (FeedbackController::rt_take_over, docs/feedback.md). Everything else needs a restart: the
  // rate, the bus and the threads are set up once, and the schedule, learner and safety
  // monitor are built from their sections at start-up.
  a.section({"feedback", "", "PID, low-pass, notches", true, {}, schema::Apply::kLive}, p.feedback);
  a.section({"feedforward", "", "ζ̂ s + m̂ s² + Σ θᵢ ψᵢ", true}, p.feedforward);
  LearningSection<std::remove_reference_t<decltype((p.learning))>,
                  std::remove_reference_t<decltype((p.learning_thread))>,
                  std::remove_reference_t<decltype((p.learning_state))>>
      learning{p.learning, p.learning_thread, p.learning_state};
  a.section({"learning", "", "online feedforward learning"}, learning);
  a.section({"can", "", "the CAN bus"}, p.can);
  a.section({"encoder", "", "encoder scaling"}, p.encoder);
  a.section({"actuator", "", "actuator scaling"}, p.actuator);
  a.section({"safety", "", "trips"}, p.safety);
  a.section({"limits", "", "travel"}, p.limits);
  a.section({"start", "", "how the drive gets enabled"}, p.start);
  a.section({"stop", "", "the controlled (category 1) stop"}, p.stop);
  a.section({"drive", "", "what the drive is programmed with (the emulator plays it)"}, p.drive);
  RunSection<std::remove_reference_t<decltype((p.run_plant))>> run{p.run_plant, p.run_profile};
  a.section({"run", "", "files the daemon runs when the command line names none"}, run);
  a.section({"control", "", "the control socket"}, p.control);
  a.section({"metrics", "", "Prometheus metrics for node_exporter"}, p.metrics);
  a.section({"trace", "", "signal traces and the capture around a trigger"}, p.trace);
  a.text({"state_dir", "", "where the learned θ is kept across restarts"}, p.state_dir);
}

}  // namespace stagectl
