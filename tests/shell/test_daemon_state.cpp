// The daemon's persisted θ end to end, in-process (virtual bus, lockstep, the three-body short
// profile): a run that learns and is stopped by the stop flag (SIGTERM's path) saves the
// learner's final θ; a restart on the same state_dir starts the loop and the learner from it,
// bit for bit; a configuration whose θ means something else refuses the file (moved aside);
// saves at the interval and on request; freeze-learning holds θ and resume-learning ends the
// hold; reset-learning drops θ, keeping it as theta.json.prev, and restore-learning brings it
// back.

#include <gtest/gtest.h>

#include <atomic>
#include <chrono>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <functional>
#include <string>
#include <thread>

#include "stagectl/io/theta_store.hpp"
#include "stagectl/os/atomic_file.hpp"
#include "stagectl/runtime/daemon.hpp"
#include "support/daemon_fixture.hpp"

namespace stagectl {
namespace {

namespace fs = std::filesystem;

bool same_bits(const Theta& a, const Theta& b) {
  return a.size() == b.size() && std::memcmp(a.data(), b.data(), a.size() * sizeof(double)) == 0;
}

Theta theta_of(const nlohmann::ordered_json& j) {
  Theta t{};
  // An unlisted basis (listed_bases) is 0.
  for (std::size_t i = 0; i < kBasisCount; ++i) {
    const std::string name(kBasisNames[i]);
    t[i] = j.contains(name) ? j.at(name).get<double>() : 0.0;
  }
  return t;
}

class TempDir {
 public:
  TempDir() {
    char tmpl[] = "/tmp/stagectl-state-XXXXXX";
    path_ = ::mkdtemp(tmpl);
  }
  ~TempDir() { fs::remove_all(path_); }
  const std::string& path() const { return path_; }

 private:
  std::string path_;
};

DaemonOptions options_in(const std::string& dir) {
  DaemonOptions o = test::three_body_lockstep();
  o.profile = test::short_profile();
  o.state_dir = dir;
  return o;
}

// Runs until the loop has closed `cycles` cycles, calling `during` (if any) from this thread
// meanwhile, then sets the stop flag: the path SIGTERM takes in stagectld.
DaemonSummary run_and_stop(Daemon& daemon, std::int64_t cycles,
                           const std::function<void()>& during = {}) {
  std::atomic<bool> stop{false};
  std::thread stopper([&] {
    const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(60);
    while (daemon.loop_stats().last_cycle.load() < cycles &&
           std::chrono::steady_clock::now() < deadline) {
      std::this_thread::sleep_for(std::chrono::milliseconds(1));
    }
    if (during) during();
    stop.store(true);
  });
  DaemonSummary s = daemon.run(stop);
  stopper.join();
  return s;
}

TEST(DaemonState, StopThenRestartResumesWithTheSameThetaBitForBit) {
  TempDir dir;
  const std::string file = dir.path() + "/theta.json";
  DaemonSummary first;
  {
    Daemon daemon(options_in(dir.path()));
    first = run_and_stop(daemon, 8000);
  }
  EXPECT_EQ(first.stop_reason, "stopped");
  EXPECT_TRUE(first.state.loaded_from.empty());
  EXPECT_EQ(first.state.saved_to, file);
  // Learning moved θ away from the configuration's zeros (otherwise this proves nothing).
  ASSERT_FALSE(same_bits(first.theta_learner, first.theta_initial));
  const ThetaRecord saved = parse_theta_file(read_file(file));
  // The θ the loop applied last (docs/state.md), at most a publication behind the learner's.
  EXPECT_TRUE(same_bits(saved.theta, first.theta_applied));
  EXPECT_EQ(saved.cycle, first.last_cycle);
  EXPECT_EQ(saved.saved_by, "stop");

  // The restart: the loop's θ (the publication it reads before any learning, params' "theta")
  // and the learner's are the saved θ, before the loop has run a cycle.
  DaemonOptions o = options_in(dir.path());
  Daemon daemon(o);
  const ControlOutcome before = daemon.request("params");
  ASSERT_TRUE(before.ok) << before.error;
  EXPECT_TRUE(same_bits(theta_of(before.data["theta"]), saved.theta));
  EXPECT_TRUE(same_bits(theta_of(before.data["theta_learner"]), saved.theta));
  EXPECT_TRUE(same_bits(theta_of(before.data["theta_initial"]), saved.theta));
  EXPECT_EQ(before.data["state"]["loaded_from"], file);
  const DaemonSummary second = run_and_stop(daemon, 500);
  EXPECT_TRUE(same_bits(second.theta_initial, saved.theta));
  EXPECT_EQ(second.state.loaded_from, file);
  EXPECT_TRUE(second.state.refused.empty()) << second.state.refused;
  // The JSON summary says it too.
  const auto j = nlohmann::json::parse(daemon_summary_json(second, o.config));
  EXPECT_EQ(j["state"]["loaded_from"], file);
  EXPECT_EQ(j["state"]["saved_to"], file);
  EXPECT_TRUE(j["state"]["refused"].is_null());
}

TEST(DaemonState, AMismatchedConfigurationRefusesTheFileAndMovesItAside) {
  TempDir dir;
  const std::string file = dir.path() + "/theta.json";
  {
    Daemon daemon(options_in(dir.path()));
    run_and_stop(daemon, 3000);
  }
  ASSERT_TRUE(fs::exists(file));
  const std::string saved_bytes = read_file(file);
  DaemonOptions o = options_in(dir.path());
  o.config.feedforward.mass = 4.0;  // θa* = m − m̂: another m̂, another θ
  Daemon daemon(o);
  const ControlOutcome p = daemon.request("params");
  ASSERT_TRUE(p.ok) << p.error;
  EXPECT_TRUE(same_bits(theta_of(p.data["theta_initial"]), o.config.feedforward.theta));
  EXPECT_TRUE(p.data["state"]["loaded_from"].is_null());
  EXPECT_FALSE(fs::exists(file));
  std::string aside;
  for (const auto& e : fs::directory_iterator(dir.path())) {
    if (e.path().filename().string().rfind("theta.json.rejected-", 0) == 0) aside = e.path();
  }
  ASSERT_FALSE(aside.empty());
  EXPECT_EQ(read_file(aside), saved_bytes);
  const DaemonSummary s = run_and_stop(daemon, 300);
  EXPECT_NE(s.state.refused.find("feedforward.mass is 4.08 in the file, 4.0 in the configuration"),
            std::string::npos)
      << s.state.refused;
  EXPECT_EQ(s.state.moved_aside_to, aside);
  EXPECT_TRUE(same_bits(s.theta_initial, o.config.feedforward.theta));
  // The run saved its own θ, under the new fingerprint; the rejected file is still there.
  EXPECT_EQ(check_theta_file(read_file(file), o.config).refusal, "");
  EXPECT_TRUE(fs::exists(aside));
}

TEST(DaemonState, SavesAtTheIntervalAndOnRequest) {
  TempDir dir;
  DaemonOptions o = options_in(dir.path());
  o.config.learning_state.save_interval_s = 0.02;
  Daemon daemon(o);
  ControlOutcome requested;
  const DaemonSummary s = run_and_stop(daemon, 6000, [&] { requested = daemon.request("save"); });
  ASSERT_TRUE(requested.ok) << requested.error;
  EXPECT_EQ(requested.data["path"], dir.path() + "/theta.json");
  // interval saves (the lockstep run is slower than 20 ms; θ changes between them), the
  // requested one and the one at the stop.
  EXPECT_GE(s.state.saves, 3u);
  EXPECT_TRUE(s.state.save_error.empty()) << s.state.save_error;
}

TEST(DaemonState, LearningOffPersistsNothing) {
  TempDir dir;
  DaemonOptions o = options_in(dir.path());
  o.config.learning.enabled = false;
  Daemon daemon(o);
  EXPECT_FALSE(daemon.request("save").ok);
  EXPECT_FALSE(daemon.request("reset-learning").ok);
  EXPECT_FALSE(daemon.request("freeze-learning").ok);
  const DaemonSummary s = run_and_stop(daemon, 300);
  EXPECT_EQ(s.state.saves, 0u);
  EXPECT_FALSE(s.state.disabled.empty());
  EXPECT_TRUE(fs::is_empty(dir.path()));
}

TEST(DaemonState, AnUnwritableStateDirIsAWarningNotAFailure) {
  DaemonOptions o = options_in("/proc/stagectl-no-such-dir");
  Daemon daemon(o);
  const ControlOutcome saved = daemon.request("save");
  EXPECT_FALSE(saved.ok);
  EXPECT_NE(saved.error.find("not persisted"), std::string::npos) << saved.error;
  const DaemonSummary s = run_and_stop(daemon, 300);
  EXPECT_NE(s.state.disabled.find("/proc/stagectl-no-such-dir"), std::string::npos)
      << s.state.disabled;
}

TEST(DaemonState, FreezeHoldsThetaAndResetReturnsToTheConfiguration) {
  DaemonOptions o = test::three_body_lockstep();
  o.profile = test::short_profile();
  Daemon daemon(o);
  ControlOutcome frozen, frozen_again, reset, after_hold, after_reset;
  Theta held{};
  const DaemonSummary s = run_and_stop(daemon, 6000, [&] {
    frozen = daemon.request("freeze-learning");
    frozen_again = daemon.request("freeze-learning");
    held = theta_of(frozen.data["theta"]);
    // Several publication periods and moves later θ is still the held one, bit for bit.
    const std::int64_t k = daemon.loop_stats().last_cycle.load();
    while (daemon.loop_stats().last_cycle.load() < k + 3000) {
      std::this_thread::sleep_for(std::chrono::milliseconds(1));
    }
    after_hold = daemon.request("params");
    reset = daemon.request("reset-learning");
    after_reset = daemon.request("params");
  });
  ASSERT_TRUE(frozen.ok) << frozen.error;
  EXPECT_EQ(frozen.data["frozen"], true);
  EXPECT_NE(frozen_again.data["message"].get<std::string>().find("frozen already"),
            std::string::npos);
  ASSERT_FALSE(same_bits(held, o.config.feedforward.theta));  // something was learned first
  EXPECT_TRUE(same_bits(theta_of(after_hold.data["theta"]), held));
  EXPECT_TRUE(same_bits(theta_of(after_hold.data["theta_learner"]), held));
  EXPECT_EQ(after_hold.data["learner"]["held"], true);
  ASSERT_TRUE(reset.ok) << reset.error;
  EXPECT_EQ(reset.data["reset"], true);
  // The fresh learner starts at the configuration's θ and learns again (no hold), on a fresh
  // window: within its hold-off θ is the configuration's still, and far from the held one.
  EXPECT_EQ(after_reset.data["learner"]["held"], false);
  EXPECT_EQ(after_reset.data["learner"]["resets"], 1);
  const Theta now = theta_of(after_reset.data["theta_learner"]);
  for (std::size_t i = 0; i < kBasisCount; ++i) {
    EXPECT_LE(std::fabs(now[i] - o.config.feedforward.theta[i]),
              0.5 * std::fabs(held[i] - o.config.feedforward.theta[i]))
        << kBasisNames[i];
  }
  EXPECT_FALSE(s.learner_status.frozen);
}

// reset-learning keeps the θ it drops as theta.json.prev (even after the interval save wrote
// the reset θ over theta.json), restore-learning brings that θ back to the learner and the loop
// bit for bit, a second reset with nothing learned in between leaves the kept θ alone, and a
// missing or corrupt .prev is refused with the reason, changing nothing.
TEST(DaemonState, ResetKeepsThePreviousThetaAndRestoreBringsItBack) {
  TempDir dir;
  DaemonOptions o = options_in(dir.path());
  o.config.learning_state.save_interval_s = 0.01;
  const std::string prev = dir.path() + "/theta.json.prev";
  Daemon daemon(o);
  ControlOutcome none, reset, reset_again, restored, truncated, after_reset, after_restore,
      after_truncated;
  std::string kept_bytes, kept_after_second_reset;
  const DaemonSummary s = run_and_stop(daemon, 6000, [&] {
    none = daemon.request("restore-learning");
    reset = daemon.request("reset-learning");
    kept_bytes = fs::exists(prev) ? read_file(prev) : std::string();
    after_reset = daemon.request("params");
    reset_again = daemon.request("reset-learning");
    kept_after_second_reset = fs::exists(prev) ? read_file(prev) : std::string();
    // The interval save runs meanwhile and writes the reset θ into theta.json.
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
    restored = daemon.request("restore-learning");
    after_restore = daemon.request("params");
    // A .prev cut in half: refused, and neither θ nor the file changes.
    write_file_atomic(prev, kept_bytes.substr(0, kept_bytes.size() / 2));
    truncated = daemon.request("restore-learning");
    after_truncated = daemon.request("params");
  });
  ASSERT_FALSE(none.ok);
  EXPECT_NE(none.error.find("no previous θ: " + prev + " does not exist"), std::string::npos)
      << none.error;

  ASSERT_TRUE(reset.ok) << reset.error;
  EXPECT_EQ(reset.data["reset"], true);
  EXPECT_EQ(reset.data["previous"], "kept in " + prev);
  const Theta dropped = theta_of(reset.data["theta_previous"]);
  ASSERT_FALSE(same_bits(dropped, o.config.feedforward.theta));  // something was learned first
  ASSERT_FALSE(kept_bytes.empty()) << "no " << prev;
  const ThetaRecord kept = parse_theta_file(kept_bytes);
  EXPECT_TRUE(same_bits(kept.theta, dropped));
  EXPECT_EQ(kept.saved_by, "reset-learning");
  EXPECT_EQ(check_theta_file(kept_bytes, o.config).refusal, "");
  EXPECT_TRUE(same_bits(theta_of(after_reset.data["theta"]), o.config.feedforward.theta));

  ASSERT_TRUE(reset_again.ok) << reset_again.error;
  EXPECT_NE(reset_again.data["previous"].get<std::string>().find("unchanged"), std::string::npos)
      << reset_again.data.dump();
  EXPECT_EQ(kept_after_second_reset, kept_bytes);

  ASSERT_TRUE(restored.ok) << restored.error;
  EXPECT_EQ(restored.data["restored"], true);
  EXPECT_EQ(restored.data["from"], prev);
  // The learner restarts from the kept θ and the loop applies it (a θ publication).
  EXPECT_TRUE(same_bits(theta_of(after_restore.data["theta"]), dropped));
  EXPECT_TRUE(same_bits(theta_of(after_restore.data["theta_learner"]), dropped));
  EXPECT_EQ(after_restore.data["learner"]["resets"], 3);

  ASSERT_FALSE(truncated.ok);
  EXPECT_NE(truncated.error.find(prev + " refused: "), std::string::npos) << truncated.error;
  EXPECT_NE(truncated.error.find("nothing changed"), std::string::npos) << truncated.error;
  EXPECT_EQ(after_truncated.data["learner"]["resets"], 3);
  EXPECT_EQ(read_file(prev), kept_bytes.substr(0, kept_bytes.size() / 2));
  EXPECT_EQ(s.stop_reason, "stopped");
}

// freeze-learning holds θ; resume-learning lets the learner go on from the held θ (it learns
// again: θ leaves the held value), and a resume without a freeze says so.
TEST(DaemonState, ResumeEndsAFreeze) {
  DaemonOptions o = test::three_body_lockstep();
  o.profile = test::short_profile();
  Daemon daemon(o);
  ControlOutcome not_frozen, frozen, resumed, after_resume, later;
  const auto wait_cycles = [&](std::int64_t n) {
    const std::int64_t k = daemon.loop_stats().last_cycle.load();
    const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(60);
    while (daemon.loop_stats().last_cycle.load() < k + n &&
           std::chrono::steady_clock::now() < deadline) {
      std::this_thread::sleep_for(std::chrono::milliseconds(1));
    }
  };
  run_and_stop(daemon, 4000, [&] {
    not_frozen = daemon.request("resume-learning");
    frozen = daemon.request("freeze-learning");
    wait_cycles(1000);
    resumed = daemon.request("resume-learning");
    after_resume = daemon.request("params");
    wait_cycles(8000);
    later = daemon.request("params");
  });
  ASSERT_TRUE(not_frozen.ok) << not_frozen.error;
  EXPECT_EQ(not_frozen.data["resumed"], false);
  EXPECT_NE(not_frozen.data["message"].get<std::string>().find("not frozen"), std::string::npos);
  ASSERT_TRUE(frozen.ok) << frozen.error;
  ASSERT_TRUE(resumed.ok) << resumed.error;
  EXPECT_EQ(resumed.data["resumed"], true);
  const Theta held = theta_of(frozen.data["theta"]);
  EXPECT_TRUE(same_bits(theta_of(resumed.data["theta"]), held));
  EXPECT_EQ(after_resume.data["learner"]["held"], false);
  EXPECT_EQ(after_resume.data["learner"]["frozen"], false);
  // Learning again: the learner's θ moved off the held one.
  EXPECT_FALSE(same_bits(theta_of(later.data["theta_learner"]), held));
  EXPECT_EQ(later.data["learner"]["held"], false);
}

TEST(DaemonState, ParamsYamlIsASnippetOfFeedforwardTheta) {
  DaemonOptions o = test::three_body_lockstep();
  o.profile = test::short_profile();
  Daemon daemon(o);
  ControlOutcome p;
  run_and_stop(daemon, 4000, [&] { p = daemon.request("params", {{"yaml", true}}); });
  ASSERT_TRUE(p.ok) << p.error;
  const std::string yaml = p.data["yaml"];
  EXPECT_NE(yaml.find("\nfeedforward:\n  theta: {velocity: "), std::string::npos) << yaml;
  EXPECT_EQ(yaml.front(), '#');
  EXPECT_FALSE(p.data["theta_optimal"].is_null());  // the emulator's plant model knows θ*
  // The values are the learner's θ, in the spelling that reads back to the same doubles.
  const std::string mine = theta_yaml_snippet(theta_of(p.data["theta_learner"]), "x");
  EXPECT_EQ(yaml.substr(yaml.find("feedforward:")), mine.substr(mine.find("feedforward:")));
}

}  // namespace
}  // namespace stagectl
