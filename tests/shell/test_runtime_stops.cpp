// Stops of the in-process daemon (stagectl/runtime/daemon.hpp) over the VirtualBus with the
// embedded emulator in lockstep on the three-body case (docs/stops.md): a SIGTERM at 1 m/s
// ends in a controlled stop where StopProfile predicts, a category-0 drive fault disables in
// the frame answering the faulty sample, a host stall (the whole process stopped) changes
// nothing in virtual lockstep, and with start.enable: command the drive stays disabled until
// the enable command. Named test_runtime_* so that tools/test runs it under TSan too (it runs
// the daemon's threads).

#include <gtest/gtest.h>
#include <signal.h>
#include <sys/types.h>
#include <sys/wait.h>
#include <time.h>
#include <unistd.h>

#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <string>
#include <thread>

#include "stagectl/can/linux/virtual_bus.hpp"
#include "stagectl/io/config_loader.hpp"
#include "stagectl/runtime/daemon.hpp"
#include "stagectl/trajectory/profile.hpp"
#include "stagectl/trajectory/stop_profile.hpp"
#include "support/daemon_fixture.hpp"

namespace stagectl {
namespace {

using test::short_profile;
using test::source;
using test::three_body_lockstep;

// One long move from 0 (where the plant starts): at v̄ = 1 m/s it cruises for ~0.35 s.
ProfileSpec long_move() {
  ProfileSpec p;
  p.start_position = 0.0;
  p.moves = {MoveCommand{0.45, 0.05, std::nullopt}};
  return p;
}

TEST(RuntimeStops, SigtermAtFullSpeedStopsWhereTheStopProfileSays) {
  DaemonOptions o = three_body_lockstep();
  o.profile = long_move();
  o.config.learning.enabled = false;
  // At a quarter of the speed the cruise lasts ~1.7 s (17 000 cycles, ~0.15 s of lockstep):
  // the stopper below, polling from another thread, lands in it even when a busy machine
  // deschedules it for tens of milliseconds. The stop's physics is the same at any speed.
  o.config.trajectory.velocity = 0.25;
  // The cycle at which the planner's set-point cruises at v̄, plus 1000 cycles (0.1 s) of
  // margin: the stopper polls, so the stop lands somewhat later, still in the cruise.
  const SetpointSchedule schedule(*o.profile, o.config.trajectory);
  const double ts = o.config.loop.sample_time();
  std::int64_t k_full = 0;
  while (schedule.sample(static_cast<double>(k_full) * ts).velocity <
         0.999 * o.config.trajectory.velocity) {
    ++k_full;
    ASSERT_LT(static_cast<double>(k_full) * ts, schedule.duration()) << "never at full speed";
  }
  const auto k_stop = static_cast<std::uint64_t>(k_full + 1000);
  Daemon daemon(o);
  std::atomic<bool> stop{false};
  std::thread stopper([&] {
    while (daemon.loop_stats().closed_cycles.load() < k_stop &&
           !daemon.loop_stats().finished.load()) {
      std::this_thread::sleep_for(std::chrono::microseconds(100));
    }
    stop = true;  // what the SIGTERM handler does
  });
  const DaemonSummary d = daemon.run(stop);
  stopper.join();
  EXPECT_EQ(d.stop_reason, "stopped");
  EXPECT_FALSE(d.safe_state) << safety_cause_name(d.safety_cause);
  ASSERT_TRUE(d.stopped_controlled);
  // The stop began at full speed, mid-move.
  EXPECT_GE(d.stop_begin_velocity, 0.99 * o.config.trajectory.velocity);
  EXPECT_LT(d.stop_begin_position, 0.45);
  // The prediction from the set-point's state at the stop (cruise: a = j = 0).
  SetpointSample at_stop;
  at_stop.position = d.stop_begin_position;
  at_stop.velocity = d.stop_begin_velocity;
  const double distance = StopProfile::plan(at_stop, o.config.trajectory).stopping_distance();
  ASSERT_GT(distance, 0.0);
  std::printf("stop at %.6f m, %.6f m/s: predicted %.6f m, set-point %.6f m, stage %.6f m\n",
              d.stop_begin_position, d.stop_begin_velocity, distance,
              d.stop_rest_position - d.stop_begin_position,
              d.final_position - d.stop_begin_position);
  EXPECT_NEAR(d.stop_rest_position - d.stop_begin_position, distance, 0.01 * distance);
  EXPECT_NEAR(d.final_position - d.stop_begin_position, distance, 0.01 * distance);
  EXPECT_GE(d.final_position, o.config.limits.position_min);
  EXPECT_LE(d.final_position, o.config.limits.position_max);
  ASSERT_TRUE(d.emulator.has_value());
  EXPECT_FALSE(d.emulator->last_enable);
  EXPECT_EQ(d.emulator->last_force_counts, 0);
  EXPECT_EQ(d.safety_trips, 0u);
}

TEST(RuntimeStops, DriveFaultBitDisablesInTheAnsweringFrame) {
  DaemonOptions o = three_body_lockstep();
  o.profile = short_profile();
  constexpr std::int64_t kFaultCycle = 3000;
  o.emulator_fault_after_cycles = kFaultCycle;
  o.emulator_fault = EmulatorFault::kFaultBit;
  Daemon daemon(o);
  std::atomic<bool> stop{false};
  const DaemonSummary d = daemon.run(stop);  // a finite run ends at the fault
  EXPECT_EQ(d.stop_reason, "fault");
  EXPECT_EQ(d.safety_cause, SafetyCause::kDriveFault);
  EXPECT_EQ(d.safety_trip_cycle, kFaultCycle);
  EXPECT_EQ(d.loop.closed_cycles, static_cast<std::uint64_t>(kFaultCycle));
  ASSERT_TRUE(d.emulator.has_value());
  // Every plant step from sample K on ran with enable = 0: the frame answering sample K
  // already disabled the drive.
  EXPECT_GE(d.emulator->disabled_cycles, 1u);
  EXPECT_EQ(d.emulator->disabled_cycles,
            d.emulator->cycles - static_cast<std::uint64_t>(kFaultCycle));
  EXPECT_FALSE(d.emulator->last_enable);
  EXPECT_EQ(d.emulator->last_force_counts, 0);
}

// Bus-off is category 0; the recovery of the bus (restart-ms) does not re-enable anything: the
// loop stays in the fault until the clear command, and then comes up disabled.
TEST(RuntimeStops, BusOffTripsAndRecoveryComesBackDisabled) {
  DaemonOptions o = three_body_lockstep();
  o.profile.reset();
  o.run_forever = true;  // a service: hold where the stage is once enabled
  Daemon daemon(o);
  std::atomic<bool> stop{false};
  std::uint64_t closed_after_trip = 0, closed_after_clear = 0;
  std::uint8_t state_after_recovery = 0, state_after_clear = 0;
  std::thread operator_thread([&] {
    const RtStats& s = daemon.loop_stats();
    auto wait_for = [&](auto condition) {
      const auto t0 = std::chrono::steady_clock::now();
      while (!condition() && std::chrono::steady_clock::now() - t0 < std::chrono::seconds(20)) {
        std::this_thread::sleep_for(std::chrono::milliseconds(1));
      }
    };
    wait_for([&] { return s.closed_cycles.load() > 500; });
    VirtualBus::inject_link_state(daemon.loop_transport_for_test(), LinkState::kBusOff);
    wait_for([&] { return s.safe_state.load(); });
    closed_after_trip = s.closed_cycles.load();
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
    VirtualBus::inject_link_state(daemon.loop_transport_for_test(), LinkState::kOk);  // recovered
    std::this_thread::sleep_for(std::chrono::milliseconds(100));
    state_after_recovery = s.machine_state.load();
    daemon.command(LoopCommand::kClear);
    std::this_thread::sleep_for(std::chrono::milliseconds(100));
    state_after_clear = s.machine_state.load();
    closed_after_clear = s.closed_cycles.load();
    stop = true;
  });
  const DaemonSummary d = daemon.run(stop);
  operator_thread.join();
  EXPECT_EQ(d.safety_cause, SafetyCause::kBusOff);
  EXPECT_EQ(stop_category(d.safety_cause), StopCategory::kImmediate);
  EXPECT_EQ(static_cast<MachineState>(state_after_recovery), MachineState::kFault);
  EXPECT_EQ(static_cast<MachineState>(state_after_clear), MachineState::kDisabled);
  EXPECT_EQ(closed_after_clear, closed_after_trip) << "no enabled frame after the trip";
  EXPECT_EQ(d.stop_reason, "stopped");
  ASSERT_TRUE(d.emulator.has_value());
  EXPECT_FALSE(d.emulator->last_enable);
}

// The adapter going away (ENODEV) ends the process: the loop disables at once (category 0),
// finishes, and the summary says device_lost (stagectld exits 4 on it).
TEST(RuntimeStops, ADeviceThatGoesAwayEndsTheRun) {
  DaemonOptions o = three_body_lockstep();
  o.profile.reset();
  o.run_forever = true;  // even a service ends: there is no bus to stay up on
  Daemon daemon(o);
  std::atomic<bool> stop{false};
  std::thread unplug([&] {
    const auto t0 = std::chrono::steady_clock::now();
    while (daemon.loop_stats().closed_cycles.load() < 500 &&
           std::chrono::steady_clock::now() - t0 < std::chrono::seconds(20)) {
      std::this_thread::sleep_for(std::chrono::milliseconds(1));
    }
    VirtualBus::inject_link_state(daemon.loop_transport_for_test(), LinkState::kNoDevice);
  });
  const DaemonSummary d = daemon.run(stop);  // ends by itself
  unplug.join();
  EXPECT_EQ(d.stop_reason, "device_lost");
  EXPECT_EQ(d.safety_cause, SafetyCause::kNoDevice);
  EXPECT_EQ(d.machine_state, MachineState::kFinished);
  ASSERT_TRUE(d.emulator.has_value());
  EXPECT_FALSE(d.emulator->last_enable);
}

// The child's stall lies inside the run when the run ends after fork + 0.8 s (the parent's
// steady clock runs on while it is stopped) and the child exited normally.
struct LockstepRun {
  DaemonSummary summary;
  bool stall_inside = false;
};

LockstepRun lockstep_run(bool stall) {
  DaemonOptions o = three_body_lockstep();
  o.profile = short_profile();
  Daemon daemon(o);
  std::atomic<bool> stop{false};
  pid_t child = -1;
  const auto forked = std::chrono::steady_clock::now();
  if (stall) {
    const pid_t parent = getpid();
    child = fork();
    if (child == 0) {
      // Async-signal-safe calls only (the parent has threads).
      struct timespec before {
        0, 300'000'000
      };
      nanosleep(&before, nullptr);
      kill(parent, SIGSTOP);
      struct timespec stalled {
        0, 500'000'000
      };
      nanosleep(&stalled, nullptr);
      kill(parent, SIGCONT);
      _exit(0);
    }
  }
  LockstepRun r;
  r.summary = daemon.run(stop);
  const double ran_s =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - forked).count();
  if (child > 0) {
    int status = 0;
    waitpid(child, &status, 0);
    r.stall_inside = ran_s > 0.8 && WIFEXITED(status) && WEXITSTATUS(status) == 0;
  }
  return r;
}

TEST(RuntimeStops, AHostStallChangesNothingInVirtualLockstep) {
  const DaemonSummary a = lockstep_run(false).summary;
  const LockstepRun stalled = lockstep_run(true);
  const DaemonSummary& b = stalled.summary;
  ASSERT_TRUE(stalled.stall_inside) << "the run must outlast the stall: make the profile longer";
  std::printf("host stalls %llu, wall %.2f s (unstalled %.2f s)\n",
              static_cast<unsigned long long>(b.loop.host_stalls), b.wall_s, a.wall_s);
  // The loop saw its own stall (and left it out of the drive's silence).
  EXPECT_GE(b.loop.host_stalls, 1u);
  EXPECT_GT(b.wall_s, 0.8);
  EXPECT_EQ(a.safety_trips, 0u) << safety_cause_name(a.safety_cause);
  EXPECT_EQ(b.safety_trips, 0u) << safety_cause_name(b.safety_cause);
  EXPECT_EQ(a.stop_reason, "profile_done");
  EXPECT_EQ(b.stop_reason, "profile_done");
  ASSERT_TRUE(a.learning_enabled);
  // Bit for bit: in lockstep θ reaches the loop at fixed sample counts (the handover), so
  // neither the stall nor the threads' scheduling can move it.
  for (std::size_t i = 0; i < kBasisCount; ++i) {
    EXPECT_EQ(b.theta[i], a.theta[i]) << kBasisNames[i];
  }
  EXPECT_EQ(b.metrics.first10.rms, a.metrics.first10.rms);
  EXPECT_EQ(b.metrics.last10.rms, a.metrics.last10.rms);
  EXPECT_EQ(b.metrics.first10.peak, a.metrics.first10.peak);
  EXPECT_EQ(b.metrics.last10.peak, a.metrics.last10.peak);
  EXPECT_EQ(a.learning.samples, b.learning.samples);
  EXPECT_EQ(a.learning.publications, b.learning.publications);
}

TEST(RuntimeStops, TheDriveWaitsForTheEnableCommand) {
  DaemonOptions o = three_body_lockstep();
  o.config.start.enable = StartParams::Enable::kCommand;
  o.profile = short_profile();
  o.profile->random->count = 3;
  Daemon daemon(o);
  std::atomic<bool> stop{false};
  std::uint64_t closed_before = 1;
  std::uint64_t fresh_before = 0;
  bool accepted = false;
  std::thread commander([&] {
    // Disabled while frames flow: until 1000 have come (0.1 s of the drive's time; 10 s at
    // most, a start-up slowed by a busy machine or a sanitizer), then 0.1 s more.
    for (int i = 0; i < 2000 && daemon.loop_stats().fresh_cycles.load() < 1000; ++i) {
      std::this_thread::sleep_for(std::chrono::milliseconds(5));
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(100));
    closed_before = daemon.loop_stats().closed_cycles.load();
    fresh_before = daemon.loop_stats().fresh_cycles.load();
    accepted = daemon.command(LoopCommand::kEnable);
    // A guard against a run that never begins: stop after 120 s.
    const auto t0 = std::chrono::steady_clock::now();
    while (!daemon.loop_stats().finished.load() &&
           std::chrono::steady_clock::now() - t0 < std::chrono::seconds(120)) {
      std::this_thread::sleep_for(std::chrono::milliseconds(5));
    }
    stop = true;
  });
  const DaemonSummary d = daemon.run(stop);
  commander.join();
  EXPECT_EQ(closed_before, 0u) << "nothing closed before the enable command";
  EXPECT_GT(fresh_before, 0u) << "frames flowed while disabled";
  EXPECT_TRUE(accepted);
  EXPECT_EQ(d.stop_reason, "profile_done");
  EXPECT_EQ(d.safety_trips, 0u) << safety_cause_name(d.safety_cause);
  EXPECT_GT(d.loop.closed_cycles, 0u);
  // The whole profile played after the enable.
  const SetpointSchedule schedule(*o.profile, o.config.trajectory);
  const auto profile_cycles = static_cast<std::uint64_t>(
      std::ceil((schedule.duration() + o.tail_s) * o.config.loop.rate_hz));
  EXPECT_NEAR(static_cast<double>(d.learning.samples), static_cast<double>(profile_cycles), 1.0);
  EXPECT_GT(d.loop.fresh_cycles, d.loop.closed_cycles) << "the disabled cycles before";
}

}  // namespace
}  // namespace stagectl
