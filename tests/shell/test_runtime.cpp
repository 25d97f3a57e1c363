// The daemon runtime end to end over the in-process VirtualBus: the RT loop thread, the
// learning thread and the embedded emulator thread run the three-body case in lockstep
// (loop.clock: encoder). Checks: the learned θ and the error metrics agree with `stagectl sim`
// (the same code in simulated time, with the θ handover at the same sample counts), the emulator
// going silent trips the safe state after exactly encoder_timeout_cycles missed cycles, a drive
// fault bit trips and freezes learning, and a stop request ends with enable = 0, zero force.

#include <gtest/gtest.h>

#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <functional>
#include <nlohmann/json.hpp>
#include <string>
#include <thread>

#include "stagectl/io/config_loader.hpp"
#include "stagectl/io/summary_json.hpp"
#include "stagectl/runtime/daemon.hpp"
#include "stagectl/sim/simulator.hpp"
#include "support/daemon_fixture.hpp"

namespace stagectl {
namespace {

using test::short_profile;
using test::source;
using test::three_body_lockstep;

std::uint64_t hold_cycles(const ControllerConfig& c) {
  return static_cast<std::uint64_t>(std::llround(c.stop.hold_s * c.loop.rate_hz));
}

double relative(double a, double b) {
  return std::fabs(a - b) / std::max(std::fabs(b), 1e-300);
}

// In lockstep the loop applies each θ publication at the sample count `stagectl sim` applies
// it (RtLoop::set_lockstep_handover): the daemon's run must reproduce the simulator to
// rounding. This proves the cycle contract (sample k, quantisation, LearningSample, publication
// schedule, handover).
TEST(Runtime, LockstepReproducesTheSimulatorExactly) {
  DaemonOptions o = three_body_lockstep();
  o.profile = short_profile();
  Daemon daemon(o);
  std::atomic<bool> stop{false};
  const DaemonSummary d = daemon.run(stop);
  SimOptions so;
  so.tail = o.tail_s;
  const SimResult sim = simulate(o.config, *o.plant, *o.profile, so);
  // The profile's cycles, then the finishing hold of stop.hold_s (closed, not learned from).
  EXPECT_EQ(static_cast<double>(d.learning.samples), sim.samples);
  EXPECT_EQ(d.loop.closed_cycles, d.learning.samples + hold_cycles(o.config));
  for (std::size_t i = 0; i < kBasisCount; ++i) {
    EXPECT_NEAR(d.theta[i], sim.theta_final[i], 1e-9 * std::fabs(sim.theta_final[i]) + 1e-300)
        << kBasisNames[i];
  }
  // Measured (daemon) against true (sim) error: equal up to the 0.1 nm encoder quantisation.
  EXPECT_NEAR(d.metrics.last10.rms, sim.metrics.last10.rms, 1e-10);
  EXPECT_NEAR(d.metrics.first10.peak, sim.metrics.first10.peak, 2e-10);

  // The two JSON summaries: schema 1, every key both have with the same type, numbers that
  // read back exactly, every counter of the tables under its own name.
  const auto dj = nlohmann::json::parse(daemon_summary_json(d, o.config));
  const auto sj = nlohmann::json::parse(sim_summary_json(sim, o.config, 1.0));
  EXPECT_EQ(dj.at("schema_version"), 1);
  EXPECT_EQ(sj.at("schema_version"), 1);
  int shared = 0;
  std::function<void(const nlohmann::json&, const nlohmann::json&, const std::string&)> walk =
      [&](const nlohmann::json& a, const nlohmann::json& b, const std::string& path) {
        ASSERT_EQ(a.type_name(), std::string(b.type_name())) << path;
        if (!a.is_object()) {
          ++shared;
          return;
        }
        for (const auto& [key, value] : a.items()) {
          if (b.contains(key)) walk(value, b.at(key), path + "." + key);
        }
      };
  walk(dj, sj, "");
  EXPECT_GE(shared, 40);
  EXPECT_TRUE(dj.at("learning").at("frozen").is_boolean());
  EXPECT_TRUE(dj.at("learning").at("events").is_array());
  EXPECT_EQ(dj.at("error").at("last10").at("rms_m").get<double>(), d.metrics.last10.rms);
  for (std::size_t i = 0; i < kBasisCount; ++i) {
    const std::string name(kBasisNames[i]);
    // The summaries list the bases in use (listed_bases); the others are 0.
    if (!dj.at("theta").contains(name)) {
      EXPECT_EQ(d.theta[i], 0.0) << name;
      EXPECT_FALSE(sj.at("theta").contains(name)) << name;
      continue;
    }
    EXPECT_EQ(dj.at("theta").at(name).get<double>(), d.theta[i]) << name;
    EXPECT_EQ(sj.at("theta").at(name).get<double>(), sim.theta_final[i]) << name;
    EXPECT_EQ(dj.at("theta_units").at(name), sj.at("theta_units").at(name));
  }
  d.loop.visit([&](const char* key, std::uint64_t value) {
    EXPECT_EQ(dj.at("loop").at(key).get<std::uint64_t>(), value) << key;
  });
  d.learning.visit([&](const char* key, std::uint64_t value) {
    EXPECT_EQ(dj.at("learning").at(key).get<std::uint64_t>(), value) << key;
  });
  ASSERT_TRUE(d.emulator.has_value());
  int emulator_keys = 0;
  d.emulator->visit([&](const char* key, const auto& value) {
    EXPECT_EQ(dj.at("emulator").at(key), nlohmann::json(value)) << key;
    ++emulator_keys;
  });
  EXPECT_EQ(dj.at("emulator").size(), static_cast<std::size_t>(emulator_keys));
  EXPECT_TRUE(dj.at("emulator").contains("tx_failures"));
}

// The whole 60-move profile at the machine's full speed, where the learning thread lags the
// loop and the loop waits for its publications: the handover keeps θ the simulator's to
// rounding, the errors to the encoder's quantisation.
TEST(Runtime, LockstepLearningMatchesTheSimulator) {
  DaemonOptions o = three_body_lockstep();
  // The whole 60-move profile: θ converges, so the comparison measures the daemon's fidelity,
  // not how far an unconverged θ moves with the learning thread's lag (which grows on a loaded
  // machine; on the 12-move profile it moved θ by several percent).
  o.profile = load_profile(source("config/profiles/three-body.yaml"));
  Daemon daemon(o);
  std::atomic<bool> stop{false};
  const DaemonSummary d = daemon.run(stop);

  SimOptions so;
  so.tail = o.tail_s;
  const SimResult sim = simulate(o.config, *o.plant, *o.profile, so);

  EXPECT_EQ(d.stop_reason, "profile_done");
  std::printf(
      "learner lag: max %lld mean %.1f cycles; %llu waits for it; wall %.2f s for %.2f s "
      "simulated\n",
      static_cast<long long>(d.learner_lag.max_cycles), d.learner_lag.mean_cycles,
      static_cast<unsigned long long>(d.loop.learner_waits), d.wall_s, d.simulated_s);
  for (std::size_t i = 0; i < kBasisCount; ++i)
    std::printf("theta %s: daemon %.9g sim %.9g\n", std::string(kBasisNames[i]).c_str(), d.theta[i],
                sim.theta_final[i]);
  std::printf("rms first10 %.4g/%.4g last10 %.4g/%.4g\n", d.metrics.first10.rms,
              sim.metrics.first10.rms, d.metrics.last10.rms, sim.metrics.last10.rms);
  EXPECT_EQ(d.safety_trips, 0u) << safety_cause_name(d.safety_cause);
  EXPECT_EQ(static_cast<double>(d.learning.samples), sim.samples) << "one cycle per sim sample";
  EXPECT_EQ(d.ring_overflows, 0u);
  EXPECT_EQ(d.loop.closed_cycles, d.learning.samples + hold_cycles(o.config));
  EXPECT_EQ(d.encoder_frames.wrong_length + d.encoder_frames.reserved_bits, 0u);
  ASSERT_TRUE(d.learning_enabled);

  // θ moved (learning happened) and is the simulator's to rounding on every learned parameter.
  for (std::size_t i = 0; i < kBasisCount; ++i) {
    if (!o.config.learning.learn[i]) {
      EXPECT_EQ(d.theta[i], o.config.feedforward.theta[i]) << kBasisNames[i];
      continue;
    }
    EXPECT_NE(sim.theta_final[i], o.config.feedforward.theta[i]) << kBasisNames[i];
    EXPECT_LT(relative(d.theta[i], sim.theta_final[i]), 1e-9)
        << kBasisNames[i] << ": daemon " << d.theta[i] << " sim " << sim.theta_final[i];
  }
  // The daemon's errors are from the measured error, the simulator's from the true one: they
  // differ by the 0.1 nm encoder quantisation.
  EXPECT_NEAR(d.metrics.first10.rms, sim.metrics.first10.rms, 1e-10);
  EXPECT_NEAR(d.metrics.last10.rms, sim.metrics.last10.rms, 1e-10);
  EXPECT_NEAR(d.metrics.last10.peak, sim.metrics.last10.peak, 2e-10);
  EXPECT_EQ(d.metrics.moves, sim.metrics.moves);
  // Statistics were recorded per cycle.
#define STAGECTL_X(name, lo, hi, doc) +1
  constexpr std::size_t kHistograms = 0 STAGECTL_RT_HISTOGRAMS(STAGECTL_X);
#undef STAGECTL_X
  ASSERT_EQ(d.histograms.size(), kHistograms);
  for (const auto& h : d.histograms) {
    if (h.name == "sequence_gap") {
      EXPECT_EQ(h.summary.max, 1.0) << "lockstep loses no frame";
    } else {
      EXPECT_GT(h.summary.count, d.loop.closed_cycles / 2) << h.name;
    }
  }
  // The drive received a disable at the end (shutdown).
  ASSERT_TRUE(d.emulator.has_value());
  EXPECT_FALSE(d.emulator->last_enable);
  EXPECT_EQ(d.emulator->last_force_counts, 0);
}

TEST(Runtime, SilentEmulatorIsALostPeerAndEndsTheRunAtTheFault) {
  DaemonOptions o = three_body_lockstep();
  // 0.2 s of the loop's own running time without a frame (its stalls do not count).
  o.config.safety.peer_timeout_s = 0.2;
  o.profile = short_profile();
  o.emulator_fault_after_cycles = 3000;  // mid-move (the first move starts at t = 0)
  o.emulator_fault = EmulatorFault::kStop;
  Daemon daemon(o);
  std::atomic<bool> stop{false};
  const auto t0 = std::chrono::steady_clock::now();
  const DaemonSummary d = daemon.run(stop);  // a finite run ends at the fault by itself
  const double wall = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();

  EXPECT_EQ(d.stop_reason, "fault");
  EXPECT_TRUE(d.safe_state);
  EXPECT_EQ(d.safety_cause, SafetyCause::kPeerLost);
  EXPECT_EQ(d.safety_trips, 1u);
  EXPECT_GE(d.safety_trip_value, 0.2);
  EXPECT_EQ(d.safety_trip_cycle, 2999);  // the last sample it had
  EXPECT_EQ(d.loop.closed_cycles, 3000u);
  EXPECT_LT(wall, 20.0);
  ASSERT_TRUE(d.emulator.has_value());
  EXPECT_EQ(d.emulator->cycles, 3000u);
}

TEST(Runtime, DriveFaultBitTripsAndFreezesLearning) {
  DaemonOptions o = three_body_lockstep();
  o.profile = short_profile();
  o.emulator_fault_after_cycles = 2000;
  o.emulator_fault = EmulatorFault::kFaultBit;
  Daemon daemon(o);
  std::atomic<bool> stop{false};
  const DaemonSummary d = daemon.run(stop);  // the run ends at the fault
  EXPECT_EQ(d.stop_reason, "fault");
  EXPECT_EQ(d.machine_state, MachineState::kFinished);
  EXPECT_LE(d.last_cycle, 2000 + o.config.safety.disable_confirm_cycles + 2)
      << "nothing more is played against a disabled plant";
  EXPECT_TRUE(d.safe_state);
  EXPECT_EQ(d.safety_cause, SafetyCause::kDriveFault);
  EXPECT_EQ(d.safety_trip_cycle, 2000);
  EXPECT_EQ(d.loop.closed_cycles, 2000u);
  EXPECT_TRUE(d.learner_status.frozen);
  EXPECT_EQ(d.learning.samples, 2000u) << "no sample is learned from in the safe state";
  bool frozen_event = false;
  for (const auto& e : d.learning_events) frozen_event |= e.event == LearnerEvent::kFrozenExternal;
  EXPECT_TRUE(frozen_event);
  // Category 0: the frame answering the sample that carried the fault bit disabled the drive.
  ASSERT_TRUE(d.emulator.has_value());
  EXPECT_GE(d.emulator->disabled_cycles, 1u);
  EXPECT_FALSE(d.emulator->last_enable);
}

TEST(Runtime, StopMidMoveEndsWithZeroForceDisabled) {
  DaemonOptions o = three_body_lockstep();
  o.profile = short_profile();
  Daemon daemon(o);
  std::atomic<bool> stop{false};
  std::thread stopper([&] {
    while (daemon.loop_stats().closed_cycles.load() < 1500) {
      std::this_thread::sleep_for(std::chrono::microseconds(200));
    }
    stop = true;  // what the SIGTERM handler does
  });
  const DaemonSummary d = daemon.run(stop);
  stopper.join();
  EXPECT_EQ(d.stop_reason, "stopped");
  EXPECT_GE(d.loop.closed_cycles, 1500u);
  EXPECT_FALSE(d.safe_state);
  EXPECT_EQ(d.loop.shutdown_frames, 3u);
  ASSERT_TRUE(d.emulator.has_value());
  // The drive applied the shutdown frame (it echoed the sample it was waiting on).
  EXPECT_FALSE(d.emulator->last_enable);
  EXPECT_EQ(d.emulator->last_force_counts, 0);
  EXPECT_GE(d.emulator->disabled_cycles, 1u);
}

// loop.clock timer against the embedded drive on its own 10 kHz clock (phased to the daemon's
// grid). Without SCHED_FIFO on a shared machine wake-ups can be late by milliseconds, so the
// stage holds its position (no profile) and the timeout is 20 ms; the count is exact anyway.
TEST(Runtime, TimerClockWithRealTimeEmulatorDetectsSilence) {
  DaemonOptions o = three_body_lockstep();
  o.config.loop.clock = LoopParams::Clock::kTimer;
  o.config.safety.encoder_timeout_cycles = 200;
  // A thread starved on a busy machine (a sanitizer build beside other tests) can overrun ten
  // periods in a row; that trip is tested elsewhere, the silence here.
  o.config.safety.max_consecutive_overruns = 1000;
  // Such a starved loop also sends no actuator frame for a few periods, and the drive then
  // removes its force itself (drive.command_timeout_cycles, 3 by default) and the loop trips
  // drive_not_enabled: right for a machine, tested elsewhere, and not the silence here.
  o.config.drive.command_timeout_cycles = 100000;
  o.config.learning.enabled = false;
  o.profile.reset();  // hold the start position until stopped
  o.emulator_fault_after_cycles = 3000;
  o.emulator_fault = EmulatorFault::kStop;
  Daemon daemon(o);
  std::atomic<bool> stop{false};
  std::thread stopper([&] {
    const auto t0 = std::chrono::steady_clock::now();
    while (!daemon.loop_stats().safe_state.load() &&
           std::chrono::steady_clock::now() - t0 < std::chrono::seconds(10)) {
      std::this_thread::sleep_for(std::chrono::milliseconds(2));
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
    stop = true;
  });
  const DaemonSummary d = daemon.run(stop);
  stopper.join();
  const bool ok = d.safety_cause == SafetyCause::kEncoderTimeout;
  if (!ok) std::printf("%s\n", daemon_summary_json(d, o.config).c_str());
  EXPECT_TRUE(d.safe_state);
  EXPECT_EQ(d.safety_cause, SafetyCause::kEncoderTimeout);
  EXPECT_EQ(d.safety_trips, 1u);
  // 200 periods, more when the loop thread (SCHED_OTHER here) overran: skipped periods count,
  // so at most the run's skipped periods more.
  EXPECT_GE(d.safety_trip_value, 200.0);
  EXPECT_LE(d.safety_trip_value, 200.0 + static_cast<double>(d.loop.skipped_periods) + 1.0);
  // The drive sent exactly its 3000 samples before it fell silent; each one reached the loop's
  // classifier or was counted dropped by a full receive queue. How many the loop used (fresh)
  // rather than found too old (stale) or drained behind a newer one depends on how late a starved
  // loop thread woke, but none was used twice. The loop was closed before the trip (a starved
  // thread can overrun the timeout before the silence: the fresh cycles after that early trip
  // are not closed, so closed ≤ fresh).
  ASSERT_TRUE(d.emulator.has_value());
  EXPECT_EQ(d.emulator->encoder_frames, 3000u);
  EXPECT_EQ(d.encoder_frames.total() + d.transport.rx_dropped, 3000u);
  EXPECT_GE(d.loop.closed_cycles, 1u);
  EXPECT_LE(d.loop.closed_cycles, d.loop.fresh_cycles);
  EXPECT_LE(d.loop.fresh_cycles + d.loop.stale_frames, d.encoder_frames.total());
  EXPECT_GE(d.histograms[0].summary.count, d.loop.fresh_cycles);  // a wake-up latency per tick
  EXPECT_EQ(d.stop_reason, "stopped");
}

}  // namespace
}  // namespace stagectl
