// Commanded motion through the in-process daemon (Daemon::move_to, play_profile, stop_motion;
// docs/stops.md, "Commanded motion") over the VirtualBus with the embedded emulator in lockstep
// on the three-body case, started with start.enable: command and no profile (a service): the
// requests refused while disabled, a move whose measured position reaches its target, the
// travel checks (a target outside, a stop that would overshoot), a profile file played to its
// end, a bad profile file named by file:line, and a stop of a move at speed after which the
// stage holds, enabled.

#include <gtest/gtest.h>
#include <unistd.h>

#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <fstream>
#include <functional>
#include <string>
#include <thread>

#include "stagectl/runtime/daemon.hpp"
#include "support/daemon_fixture.hpp"

namespace stagectl {
namespace {

using test::three_body_lockstep;

std::string write_file(const std::string& name, const std::string& text) {
  const std::string path = ::testing::TempDir() + "/" + name + "-" + std::to_string(getpid());
  std::ofstream(path) << text;
  return path;
}

bool wait_for(const std::function<bool()>& condition, std::chrono::seconds limit) {
  const auto t0 = std::chrono::steady_clock::now();
  while (!condition()) {
    if (std::chrono::steady_clock::now() - t0 > limit) return false;
    std::this_thread::sleep_for(std::chrono::milliseconds(1));
  }
  return true;
}

bool contains(const std::string& text, const std::string& part) {
  return text.find(part) != std::string::npos;
}

TEST(DaemonMotion, MovesProfilesAndStopsOnCommand) {
  DaemonOptions o = three_body_lockstep();
  o.config.start.enable = StartParams::Enable::kCommand;
  o.profile.reset();
  o.run_forever = true;
  const double limit = o.config.limits.position_max;
  const std::string good = write_file("motion-good.yaml",
                                      "# three moves\n"
                                      "moves:\n"
                                      "  - {to: 0.02, dwell: 0.01}\n"
                                      "  - {to: -0.01, dwell: 0.01}\n"
                                      "  - {to: 0.03}\n");
  const std::string bad = write_file("motion-bad.yaml",
                                     "moves:\n"
                                     "  - {to: 0.02}\n"
                                     "  - {to: fast}\n");
  Daemon daemon(o);
  const RtStats& s = daemon.loop_stats();
  std::atomic<bool> stop{false};
  ControlOutcome disabled_move, disabled_stop, outside, overshoot, too_fast, move, busy, profile,
      bad_profile, missing_profile, long_move, halt, after_halt;
  std::uint8_t state_after_halt = 0;
  double measured_after_move = 0.0, rest_after_move = 0.0, rest_after_profile = 0.0,
         rest_after_halt = 0.0;
  bool moved = false, played = false, halted = false;
  std::thread operator_thread([&] {
    const auto idle = [&] {
      return static_cast<MotionState>(s.motion_state.load()) == MotionState::kIdle;
    };
    wait_for([&] { return s.fresh_cycles.load() > 200; }, std::chrono::seconds(20));
    disabled_move = daemon.move_to(0.02, std::nullopt);
    disabled_stop = daemon.stop_motion();
    daemon.command(LoopCommand::kEnable);
    wait_for(
        [&] {
          return static_cast<MachineState>(s.machine_state.load()) == MachineState::kEnabled &&
                 std::isfinite(s.motion_rest_position.load());
        },
        std::chrono::seconds(20));
    outside = daemon.move_to(limit + 0.1, std::nullopt);
    // From ~0 at full speed to just inside the travel: a stop begun while braking overshoots.
    overshoot = daemon.move_to(limit - 1e-5, std::nullopt);
    too_fast = daemon.move_to(0.02, 2.0 * o.config.trajectory.velocity);

    // Slow (1 s of the drive's time, ~10 000 cycles): the next request comes while it runs
    // even if this thread is descheduled for tens of milliseconds of lockstep.
    move = daemon.move_to(0.02, 0.02);
    busy = daemon.move_to(0.0, std::nullopt);
    moved = wait_for([&] { return s.moves_done.load() >= 1 && idle(); }, std::chrono::seconds(30));
    rest_after_move = s.motion_rest_position.load();
    const std::uint64_t c0 = s.closed_cycles.load();
    wait_for([&] { return s.closed_cycles.load() > c0 + 1000; }, std::chrono::seconds(20));
    measured_after_move = s.measured_position.load();  // 0.1 s after the move ended

    bad_profile = daemon.play_profile(bad);
    missing_profile = daemon.play_profile(bad + ".missing");
    profile = daemon.play_profile(good);
    played =
        wait_for([&] { return s.profiles_done.load() >= 1 && idle(); }, std::chrono::seconds(30));
    rest_after_profile = s.motion_rest_position.load();

    // 0.23 m at 0.1 m/s: ~2.3 s. Halted mid-move at speed, 1 s after it began, past 0 (at
    // ~-0.07 m); the 1.3 s left (~13 000 cycles) cover a descheduled operator thread.
    long_move = daemon.move_to(-0.2, 0.1);
    const std::uint64_t c1 = s.closed_cycles.load();
    wait_for([&] { return s.closed_cycles.load() > c1 + 10000; }, std::chrono::seconds(20));
    halt = daemon.stop_motion();
    halted = wait_for(idle, std::chrono::seconds(30));
    rest_after_halt = s.motion_rest_position.load();
    const std::uint64_t c2 = s.closed_cycles.load();
    // Held, enabled, for 0.5 s of the drive's time (longer than stop.hold_s).
    wait_for([&] { return s.closed_cycles.load() > c2 + 5000; }, std::chrono::seconds(30));
    state_after_halt = s.machine_state.load();
    after_halt = daemon.stop_motion();  // at rest: nothing to stop
    stop = true;
  });
  const DaemonSummary d = daemon.run(stop);
  operator_thread.join();

  EXPECT_FALSE(disabled_move.ok);
  EXPECT_EQ(disabled_move.error, "not enabled");
  EXPECT_FALSE(disabled_stop.ok);
  EXPECT_EQ(disabled_stop.error, "not enabled");

  EXPECT_FALSE(outside.ok);
  EXPECT_TRUE(contains(outside.error, "outside limits.position [-0.5, 0.5]")) << outside.error;
  EXPECT_FALSE(overshoot.ok);
  EXPECT_TRUE(contains(overshoot.error, "controlled stop")) << overshoot.error;
  std::printf("%s\n", overshoot.error.c_str());
  EXPECT_FALSE(too_fast.ok);
  EXPECT_TRUE(contains(too_fast.error, "trajectory.velocity")) << too_fast.error;

  ASSERT_TRUE(move.ok) << move.error;
  EXPECT_EQ(move.data["to"].get<double>(), 0.02);
  EXPECT_EQ(move.data["velocity"].get<double>(), 0.02);
  EXPECT_FALSE(busy.ok);
  EXPECT_EQ(busy.error, "busy: a move is running");
  EXPECT_TRUE(moved);
  EXPECT_EQ(rest_after_move, 0.02);
  EXPECT_NEAR(measured_after_move, 0.02, 1e-6) << "the stage reached the target";

  EXPECT_FALSE(bad_profile.ok);
  EXPECT_TRUE(contains(bad_profile.error, bad + ":3:")) << bad_profile.error;
  EXPECT_FALSE(missing_profile.ok);
  EXPECT_TRUE(contains(missing_profile.error, bad + ".missing")) << missing_profile.error;
  ASSERT_TRUE(profile.ok) << profile.error;
  EXPECT_EQ(profile.data["moves"].get<int>(), 3);
  EXPECT_TRUE(played);
  EXPECT_NEAR(rest_after_profile, 0.03, 1e-15);  // chained from each move's end()

  ASSERT_TRUE(long_move.ok) << long_move.error;
  ASSERT_TRUE(halt.ok) << halt.error;
  EXPECT_EQ(halt.data["motion"].get<std::string>(), "halting");
  EXPECT_TRUE(halted);
  EXPECT_LT(rest_after_halt, 0.0) << "stopped on the way";
  EXPECT_GT(rest_after_halt, -0.2) << "before the target";
  EXPECT_EQ(static_cast<MachineState>(state_after_halt), MachineState::kEnabled);
  ASSERT_TRUE(after_halt.ok) << after_halt.error;
  EXPECT_EQ(after_halt.data["motion"].get<std::string>(), "idle");

  EXPECT_EQ(d.safety_trips, 0u) << safety_cause_name(d.safety_cause);
  EXPECT_EQ(d.loop.moves_started, 2u);
  EXPECT_EQ(d.loop.moves_done, 1u);
  EXPECT_EQ(d.loop.profiles_started, 1u);
  EXPECT_EQ(d.loop.profiles_done, 1u);
  EXPECT_EQ(d.loop.motion_halts, 1u);
  // The run ended (SIGTERM) with the stage held at the halt's rest: the measured position.
  std::printf("halt rest %.9f m, measured at the end %.9f m\n", rest_after_halt, d.final_position);
  EXPECT_NEAR(d.final_position, rest_after_halt, 1e-6);
  // Commanded motion does not reach the learning side (docs/stops.md, "Commanded motion").
  EXPECT_EQ(d.learning.samples, 0u);
}

}  // namespace
}  // namespace stagectl
