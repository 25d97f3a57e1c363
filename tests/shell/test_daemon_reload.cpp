// The reload and config commands (Daemon::request) on the in-process daemon (the three-body case on
// the virtual bus, the embedded drive in lockstep): a changed PID gain in the file is applied by
// the loop at a cycle boundary with a bounded force step; restart-only keys are refused by
// name; an invalid file changes nothing and names file:line:col (docs/reload.md).

#include <gtest/gtest.h>
#include <unistd.h>

#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <functional>
#include <sstream>
#include <string>
#include <thread>

#include "support/daemon_fixture.hpp"
#include "support/text_match.hpp"

namespace stagectl {
namespace {

std::string read(const std::string& path) {
  std::ifstream in(path);
  std::ostringstream s;
  s << in.rdbuf();
  return s.str();
}

std::string replaced(std::string text, const std::string& from, const std::string& to) {
  const auto at = text.find(from);
  EXPECT_NE(at, std::string::npos) << from;
  if (at != std::string::npos) text.replace(at, from.size(), to);
  return text;
}

void write(const std::string& path, const std::string& text) {
  // Written whole and renamed, as an editor saving the file: a reload never sees half of it.
  const std::string tmp = path + ".tmp";
  std::ofstream(tmp) << text;
  std::filesystem::rename(tmp, path);
}

bool wait_for(const std::function<bool()>& done, std::chrono::seconds limit) {
  const auto until = std::chrono::steady_clock::now() + limit;
  while (!done()) {
    if (std::chrono::steady_clock::now() > until) return false;
    std::this_thread::sleep_for(std::chrono::milliseconds(2));
  }
  return true;
}

class DaemonReloadTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = std::filesystem::temp_directory_path() /
           ("stagectl_daemon_reload_" + std::to_string(::getpid()));
    std::filesystem::create_directories(dir_);
    path_ = (dir_ / "stage.yaml").string();
    // The three-body file as the daemon fixture runs it, but all in the file (a reload reads
    // the file): virtual bus, lockstep, no SCHED_FIFO, enabled at start; learning off, so that θ
    // stays what the file's feedforward.theta says and any change of it would show.
    base_ = read(test::source("config/three-body.yaml"));
    base_ = replaced(base_, "can: {interface: vcan0, tx_interface: vcan1}",
                     "can: {interface: virtual}");
    base_ = replaced(base_, "loop: {rate_hz: 10000}",
                     "loop: {rate_hz: 10000, clock: encoder, priority: 0}\n"
                     "safety: {encoder_timeout_cycles: 2000}\n"
                     "control: {socket: \"\"}\n"
                     "state_dir: " +
                         (dir_ / "state").string());
    base_ = replaced(base_, "  enabled: true", "  enabled: false");
    base_ = replaced(base_, "theta: {velocity: 0, acceleration: 0,",
                     "theta: {velocity: 0, acceleration: 0.05,");
    write(path_, base_);
  }
  void TearDown() override { std::filesystem::remove_all(dir_); }

  DaemonOptions options() const {
    DaemonOptions o;
    o.config = load_controller_config(path_);
    o.plant = load_plant_config(test::source("config/plant/three-body.yaml"));
    // 5000 random moves (~800 s of motion): the reloads (each a full validation, ~0.1 s of wall
    // time on a quiet machine, 2 s on a loaded one, while the lockstep loop runs on at several
    // times real time) land mid-motion. With 100 moves a loaded CI machine let the profile end
    // before the gain change.
    o.profile = test::short_profile();
    if (o.profile->random) o.profile->random->count = 5000;
    o.run_forever = true;
    o.apply_realtime = false;
    o.systemd_notify = false;
    o.control_socket = "";
    o.state_dir = (dir_ / "state").string();
    return o;
  }

  std::filesystem::path dir_;
  std::string path_;
  std::string base_;
};

TEST_F(DaemonReloadTest, GainChangeAppliesBumplesslyAndAnInvalidFileChangesNothing) {
  Daemon daemon(options());
  std::atomic<bool> stop{false};
  DaemonSummary summary;
  std::thread runner([&] { summary = daemon.run(stop); });
  const RtStats& stats = daemon.loop_stats();
  // Mid-motion: the first move takes ~1000 cycles.
  ASSERT_TRUE(
      wait_for([&] { return stats.closed_cycles.load() > 1500; }, std::chrono::seconds(60)));

  // Nothing changed yet: a reload is a no-op.
  const ControlOutcome same = daemon.request("reload");
  ASSERT_TRUE(same.ok) << same.error;
  EXPECT_TRUE(same.data["changed"].empty());
  EXPECT_EQ(stats.counters().retunes, 0u);

  // kp ×1.25, and θ (restart-only) changed in the same file: the gain is applied, θ refused.
  std::string tuned = replaced(base_, "kp: 5.9218e5", "kp: 7.40225e5");
  tuned = replaced(tuned, "acceleration: 0.05,", "acceleration: 0.5,");
  write(path_, tuned);
  const std::int64_t before = stats.last_cycle.load();
  const ControlOutcome r = daemon.request("reload");
  ASSERT_TRUE(r.ok) << r.error;
  EXPECT_EQ(r.data["changed"], nlohmann::ordered_json::array({"feedback.pid.kp"}));
  // θ's trust region follows θ₀ when not given: refused with it.
  bool theta_refused = false;
  for (const auto& key : r.data["refused"]) {
    EXPECT_EQ(key.get<std::string>().rfind("feedback", 0), std::string::npos) << key;
    theta_refused = theta_refused || key == "feedforward.theta.acceleration";
  }
  EXPECT_TRUE(theta_refused) << r.data["refused"].dump();
  EXPECT_EQ(stats.counters().retunes, 1u);
  EXPECT_EQ(stats.retune_generation.load(), 1u);
  EXPECT_GE(stats.retune_cycle.load(), before);
  EXPECT_EQ(r.data["applied_cycle"].get<std::int64_t>(), stats.retune_cycle.load());
  // The force step at the switch: what the motion makes per cycle anyway (the recent peak, and
  // as much again for this cycle's own change) plus (D_new − D_old)(e_k − e_{k−1}), the part a
  // bumpless switch leaves (docs/feedback.md). D_new − D_old = 0.25 D_old > 0.
  const double step = r.data["force_step_n"].get<double>();
  const double prior = r.data["prior_force_step_n"].get<double>();
  const double dd = r.data["direct_gain_change_n_per_m"].get<double>();
  const double de = r.data["error_step_m"].get<double>();
  std::printf(
      "switch at cycle %lld: force step %.4g N, recent peak %.4g N, ΔD %.4g N/m, Δe %.3g m\n",
      static_cast<long long>(stats.retune_cycle.load()), step, prior, dd, de);
  EXPECT_GT(dd, 0.0);
  EXPECT_GT(prior, 0.0);  // mid-motion: the force moves every cycle
  // e_k − e_{k−1} is a difference of quantised encoder readings: it can be exactly 0 for one
  // cycle (in a dwell, or when the reference moves less than a count), so only its sign is fixed.
  EXPECT_GE(de, 0.0);
  EXPECT_LE(step, 2.0 * prior + std::abs(dd) * de);

  // The running configuration: the new gain, marked; θ the running one.
  const ControlOutcome shown = daemon.request("config");
  ASSERT_TRUE(shown.ok);
  const std::string yaml = shown.data["yaml"].get<std::string>();
  EXPECT_NE(yaml.find("kp: 740225  # changed by the last reload"), std::string::npos) << yaml;
  EXPECT_NE(yaml.find("acceleration: 0.05"), std::string::npos) << yaml;
  EXPECT_EQ(shown.data["generation"].get<std::uint64_t>(), 1u);

  // An invalid file: refused with its place, nothing applied, the status field says why.
  write(path_, replaced(tuned, "kp: 7.40225e5", "kp: -3"));
  const ControlOutcome bad = daemon.request("reload");
  EXPECT_FALSE(bad.ok);
  EXPECT_TRUE(test_support::starts_with_place(bad.error, path_, "feedback.pid.kp")) << bad.error;
  EXPECT_EQ(stats.counters().retunes, 1u);
  const ControlOutcome after = daemon.request("config");
  EXPECT_NE(after.data["yaml"].get<std::string>().find("kp: 740225"), std::string::npos);
  EXPECT_EQ(after.data["last_error"].get<std::string>(), bad.error);

  // A file that loads but whose loop the plant cannot take (kp ×100: unstable with the
  // three-body chain): refused by the same check as at start-up.
  write(path_, replaced(tuned, "kp: 7.40225e5", "kp: 5.9218e7"));
  const ControlOutcome unstable = daemon.request("reload");
  EXPECT_FALSE(unstable.ok);
  EXPECT_TRUE(unstable.error.find("unstable") != std::string::npos ||
              unstable.error.find("stabilise") != std::string::npos)
      << unstable.error;
  EXPECT_EQ(stats.counters().retunes, 1u);

  // The loop runs on: no trip, and it keeps closing cycles.
  const auto closed = stats.closed_cycles.load();
  EXPECT_TRUE(wait_for([&] { return stats.closed_cycles.load() > closed + 500; },
                       std::chrono::seconds(30)));
  stop = true;
  runner.join();
  EXPECT_EQ(summary.safety_trips, 0u);
  EXPECT_EQ(summary.theta[1], 0.05);  // θ: the running one, never the refused file's
  EXPECT_EQ(summary.loop.retunes, 1u);
}

TEST_F(DaemonReloadTest, MissingFileIsAnErrorAndRunningConfigNeedsNoReload) {
  Daemon daemon(options());
  const ControlOutcome shown = daemon.request("config");
  ASSERT_TRUE(shown.ok);
  EXPECT_TRUE(shown.data["changed"].empty());
  EXPECT_NE(shown.data["yaml"].get<std::string>().find("kp: 592180"), std::string::npos);
  std::filesystem::remove(path_);
  const ControlOutcome r =
      daemon.request("reload");  // the loop has not started: fails on the file first
  EXPECT_FALSE(r.ok);
  EXPECT_NE(r.error.find(path_), std::string::npos) << r.error;
}

}  // namespace
}  // namespace stagectl
