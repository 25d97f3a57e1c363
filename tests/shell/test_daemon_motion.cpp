// Commanded motion through the in-process daemon (the move, profile and stop commands;
// docs/stops.md, "Commanded motion") over the VirtualBus with the embedded emulator in lockstep
// on the three-body case, started with start.enable: command and no profile (a service): the
// requests refused while disabled, a move whose measured position reaches its target, the
// travel checks (a target outside, a stop that would overshoot), a profile file played to its
// end, a bad profile file named by file:line, and a stop of a move at speed after which the
// stage holds, enabled.

#include <gtest/gtest.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <fstream>
#include <functional>
#include <string>
#include <thread>

#include "stagectl/io/config_loader.hpp"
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
    disabled_move = daemon.request("move", {{"to", 0.02}});
    disabled_stop = daemon.request("stop");
    daemon.command(LoopCommand::kEnable);
    wait_for(
        [&] {
          return static_cast<MachineState>(s.machine_state.load()) == MachineState::kEnabled &&
                 std::isfinite(s.motion_rest_position.load());
        },
        std::chrono::seconds(20));
    outside = daemon.request("move", {{"to", limit + 0.1}});
    // From ~0 at full speed to just inside the travel: a stop begun while braking overshoots.
    overshoot = daemon.request("move", {{"to", limit - 1e-5}});
    too_fast =
        daemon.request("move", {{"to", 0.02}, {"velocity", 2.0 * o.config.trajectory.velocity}});

    // Slow (1 s of the drive's time, ~10 000 cycles): the next request comes while it runs
    // even if this thread is descheduled for tens of milliseconds of lockstep.
    move = daemon.request("move", {{"to", 0.02}, {"velocity", 0.02}});
    busy = daemon.request("move", {{"to", 0.0}});
    moved = wait_for([&] { return s.moves_done.load() >= 1 && idle(); }, std::chrono::seconds(30));
    rest_after_move = s.motion_rest_position.load();
    const std::uint64_t c0 = s.closed_cycles.load();
    wait_for([&] { return s.closed_cycles.load() > c0 + 1000; }, std::chrono::seconds(20));
    measured_after_move = s.measured_position.load();  // 0.1 s after the move ended

    bad_profile = daemon.request("profile", {{"file", bad}});
    missing_profile = daemon.request("profile", {{"file", bad + ".missing"}});
    profile = daemon.request("profile", {{"file", good}});
    played =
        wait_for([&] { return s.profiles_done.load() >= 1 && idle(); }, std::chrono::seconds(30));
    rest_after_profile = s.motion_rest_position.load();

    // 0.23 m at 0.1 m/s: ~2.3 s. Halted mid-move at speed, 1 s after it began, past 0 (at
    // ~-0.07 m); the 1.3 s left (~13 000 cycles) cover a descheduled operator thread.
    long_move = daemon.request("move", {{"to", -0.2}, {"velocity", 0.1}});
    const std::uint64_t c1 = s.closed_cycles.load();
    wait_for([&] { return s.closed_cycles.load() > c1 + 10000; }, std::chrono::seconds(20));
    halt = daemon.request("stop");
    halted = wait_for(idle, std::chrono::seconds(30));
    rest_after_halt = s.motion_rest_position.load();
    const std::uint64_t c2 = s.closed_cycles.load();
    // Held, enabled, for 0.5 s of the drive's time (longer than stop.hold_s).
    wait_for([&] { return s.closed_cycles.load() > c2 + 5000; }, std::chrono::seconds(30));
    state_after_halt = s.machine_state.load();
    after_halt = daemon.request("stop");  // at rest: nothing to stop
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
  // Commanded motion reaches the learning side, by default (docs/learning.md, "Learning from
  // the production moves"); with learning.from_commanded_motion: false it does not
  // (LoopMachine.AFaultLatchesAndClearComesUpDisabledHoldingWhereTheStageIs,
  // test_commanded_motion).
  EXPECT_GT(d.learning.samples, 0u);
}

}  // namespace
}  // namespace stagectl

namespace stagectl {
namespace {

// Which profile a stagectld run plays: only what it is told (an explicit --profile, or
// run.profile on a finite run); --profile none or "" and a --run-forever service hold, with
// run.profile kept as the learner's nominal profile.
TEST(DaemonProfileChoice, AProfilePlaysOnlyWhenTold) {
  const std::string run_profile = "config/profiles/three-body.yaml";
  const RunProfileChoice service = choose_run_profile(std::nullopt, run_profile, true);
  EXPECT_EQ(service.play, "");
  EXPECT_EQ(service.nominal, run_profile);
  EXPECT_EQ(choose_run_profile(std::nullopt, run_profile, false).play, run_profile);
  for (const bool forever : {false, true}) {
    for (const char* hold : {"none", ""}) {
      const RunProfileChoice c = choose_run_profile(std::string(hold), run_profile, forever);
      EXPECT_EQ(c.play, "") << hold << forever;
      EXPECT_EQ(c.nominal, run_profile) << hold << forever;
    }
    EXPECT_EQ(choose_run_profile(std::string("p.yaml"), run_profile, forever).play, "p.yaml");
  }
  EXPECT_EQ(choose_run_profile(std::nullopt, "", false).play, "");
}

// A --run-forever service with run.profile in its file: enable enables and holds. The set-point
// and the stage stay where the stage was for thousands of closed cycles (the profile's first
// move would carry it millimetres at up to 1 m/s), the motion stays idle, and nothing is
// played (no move handed to the learning side).
TEST(DaemonProfileChoice, EnableInARunForeverServiceHoldsWhereTheStageIs) {
  DaemonOptions o = test::three_body_lockstep();
  o.config.start.enable = StartParams::Enable::kCommand;
  const RunProfileChoice choice = choose_run_profile(
      std::nullopt, test::source("config/profiles/three-body.yaml"), /*run_forever=*/true);
  ASSERT_EQ(choice.play, "");
  o.profile.reset();
  o.nominal_profile = load_profile(choice.nominal);
  o.run_forever = true;
  Daemon daemon(o);
  const RtStats& s = daemon.loop_stats();
  std::atomic<bool> stop{false};
  ControlOutcome enabled;
  double start = 0.0, deviation = 0.0;
  std::uint64_t closed = 0;
  bool idle = true, reached = false;
  std::thread operator_thread([&] {
    const auto wait = [](const std::function<bool()>& c) {
      const auto t0 = std::chrono::steady_clock::now();
      while (!c()) {
        if (std::chrono::steady_clock::now() - t0 > std::chrono::seconds(30)) return false;
        std::this_thread::sleep_for(std::chrono::microseconds(200));
      }
      return true;
    };
    wait([&] { return s.fresh_cycles.load() > 200; });
    start = s.measured_position.load();
    enabled = daemon.request("enable");
    wait([&] {
      return static_cast<MachineState>(s.machine_state.load()) == MachineState::kEnabled;
    });
    const std::uint64_t closed0 = s.closed_cycles.load();
    reached = wait([&] {
      deviation = std::max(deviation, std::fabs(s.measured_position.load() - start));
      idle = idle && static_cast<MotionState>(s.motion_state.load()) == MotionState::kIdle;
      return s.closed_cycles.load() > closed0 + 5000;
    });
    closed = s.closed_cycles.load() - closed0;
    stop = true;
  });
  const DaemonSummary summary = daemon.run(stop);
  operator_thread.join();
  ASSERT_TRUE(enabled.ok) << enabled.error;
  ASSERT_TRUE(reached) << "the loop closed only " << closed << " cycles";
  EXPECT_EQ(summary.safety_trips, 0u);
  // One encoder count of the three-body case is 0.1 nm: the hold keeps it within 100 counts.
  EXPECT_LT(deviation, 1e-8) << "the stage moved " << deviation << " m after enable";
  EXPECT_TRUE(idle);
  EXPECT_EQ(summary.metrics.moves, 0) << "a profile played";
}

// The nominal profile is what a service's learner derives its default lowpass gain C from: the
// same daemon without it cannot build a lowpass learner (nothing moves), with it it can.
TEST(DaemonProfileChoice, AServiceDerivesTheLowpassGainFromRunProfileWithoutPlayingIt) {
  DaemonOptions o = test::three_body_lockstep();
  o.config.start.enable = StartParams::Enable::kCommand;
  o.config.learning.estimator = EstimatorKind::kLowpass;
  o.config.learning.lowpass_gain.clear();
  o.profile.reset();
  o.run_forever = true;
  try {
    Daemon without(o);
    ADD_FAILURE() << "a lowpass learner without a gain and without a profile was built";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("lowpass gain C"), std::string::npos) << e.what();
  }
  o.nominal_profile = load_profile(test::source("config/profiles/three-body.yaml"));
  EXPECT_NO_THROW({ Daemon with(o); });
}

}  // namespace
}  // namespace stagectl
