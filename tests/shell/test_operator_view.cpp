// The operator's view of an in-process daemon (docs/control.md): status's servo values and
// their windows against the run's own counters and error metrics, windows chosen by the reader
// (two watchers do not disturb each other), and the Prometheus text: every series labelled with
// the stage, build_info, histograms with monotonic buckets whose +Inf is their count, and the
// servo and θ gauges equal to what status says.

#include <gtest/gtest.h>
#include <stdlib.h>

#include <algorithm>
#include <atomic>
#include <cmath>
#include <map>
#include <nlohmann/json.hpp>
#include <optional>
#include <sstream>
#include <string>
#include <vector>

#include "stagectl/learning/listed_bases.hpp"
#include "stagectl/runtime/daemon.hpp"
#include "support/daemon_fixture.hpp"
#include "support/text_match.hpp"

namespace stagectl {
namespace {

using Json = nlohmann::ordered_json;

// A finished finite run: its publications hold still, so status and metrics can be compared.
struct FinishedRun {
  Daemon daemon;
  DaemonSummary summary;
  explicit FinishedRun(const DaemonOptions& o) : daemon(o) {
    std::atomic<bool> stop{false};
    summary = daemon.run(stop);
  }
};

DaemonOptions short_run() {
  DaemonOptions o = test::three_body_lockstep();
  o.profile = test::short_profile();
  return o;
}

TEST(OperatorView, TheServoWindowCoversEveryClosedCycleAndHoldsTheRunsPeak) {
  const DaemonOptions o = short_run();
  FinishedRun run(o);
  ASSERT_EQ(run.summary.stop_reason, "profile_done");
  const Json servo = run.daemon.request("status", {{"since", 0}}).data.at("servo");
  const Json& w = servo.at("window");
  const std::uint64_t closed = run.summary.loop.closed_cycles;
  ASSERT_GT(closed, 10000u);
  // From block 0 on: every closed cycle, the moves' peak error among them (the summary's is
  // over the moves alone, from the same measured error).
  EXPECT_EQ(w.at("since"), 0);
  EXPECT_EQ(w.at("complete"), true);
  EXPECT_EQ(w.at("cycles").get<std::uint64_t>(), closed);
  EXPECT_GE(w.at("error_peak_m").get<double>(), run.summary.metrics.all_moves.peak);
  EXPECT_GT(w.at("error_rms_m").get<double>(), 0.0);
  EXPECT_LE(w.at("error_rms_m").get<double>(), w.at("error_peak_m").get<double>());
  EXPECT_GT(w.at("force_peak_n").get<double>(), 0.0);
  EXPECT_LE(w.at("force_peak_n").get<double>(), o.config.feedback.force_limit);
  // The blocks: 10 ms of cycles each; a window from the last complete block on holds it and the
  // partial one.
  const auto block = w.at("block_cycles").get<std::uint64_t>();
  EXPECT_EQ(block, 100u) << "10 ms at 10 kHz";
  const auto next = w.at("next_since").get<std::uint64_t>();
  EXPECT_EQ(next, closed / block);
  const Json tail =
      run.daemon.request("status", {{"since", next - 1}}).data.at("servo").at("window");
  EXPECT_EQ(tail.at("cycles").get<std::uint64_t>(), closed - (next - 1) * block);
  EXPECT_LE(tail.at("error_peak_m").get<double>(), w.at("error_peak_m").get<double>());
  // The last closed cycle's values (before the stop's final, disabling cycles): e = r − y.
  EXPECT_LT(servo.at("cycle").get<std::int64_t>(), run.summary.last_cycle);
  EXPECT_GT(servo.at("cycle").get<std::int64_t>(), run.summary.last_cycle - 10);
  EXPECT_DOUBLE_EQ(servo.at("error_m").get<double>(),
                   servo.at("setpoint_m").get<double>() - servo.at("position_m").get<double>());
}

TEST(OperatorView, EachReaderChoosesItsOwnWindow) {
  FinishedRun run(short_run());
  // Without `since`: the last second (100 blocks and the partial one).
  const Json last_second = run.daemon.request("status").data.at("servo").at("window");
  EXPECT_NEAR(last_second.at("seconds").get<double>(), 1.0, 0.011);
  // Another reader's windows change nothing for the first: the same `since`, the same answer.
  const Json a = run.daemon.request("status", {{"since", 7}}).data.at("servo").at("window");
  (void)run.daemon.request("status", {{"since", 150}});
  (void)run.daemon.request("status");
  EXPECT_EQ(run.daemon.request("status", {{"since", 7}}).data.at("servo").at("window"), a);
  EXPECT_EQ(a.at("since"), 7);
  // A `since` beyond the block being filled reads that block alone.
  const Json future =
      run.daemon.request("status", {{"since", 1u << 30}}).data.at("servo").at("window");
  EXPECT_EQ(future.at("since"), future.at("next_since"));
}

// The value of the sample `name{labels}` (labels in the order written), or nullopt.
std::optional<double> sample(const std::string& text, const std::string& series) {
  std::istringstream in(text);
  std::string line;
  while (std::getline(in, line)) {
    if (line.rfind(series + " ", 0) == 0) return std::stod(line.substr(series.size() + 1));
  }
  return std::nullopt;
}

double parse_le(const std::string& le) {
  return le == "+Inf" ? INFINITY : std::stod(le);
}

TEST(OperatorView, MetricsCarryTheStageBuildInfoHistogramsAndTheServoGauges) {
  DaemonOptions o = short_run();
  o.config.source = "/etc/stagectl/xy-left.yaml";
  ::unsetenv("STAGECTL_INSTANCE");
  FinishedRun run(o);
  const std::string text = run.daemon.request("metrics").data.at("text").get<std::string>();
  const std::string stage = "stage=\"xy-left\"";

  // Every sample carries the stage label first; families and their samples parsed.
  std::istringstream in(text);
  std::string line;
  std::map<std::string, std::string> types;
  // histogram family → (le, count) in order, and its _count.
  std::map<std::string, std::vector<std::pair<double, double>>> buckets;
  std::map<std::string, double> counts;
  int samples = 0;
  while (std::getline(in, line)) {
    if (line.rfind("# TYPE ", 0) == 0) {
      std::istringstream t(line.substr(7));
      std::string name, type;
      t >> name >> type;
      types[name] = type;
      continue;
    }
    if (line.rfind("# HELP ", 0) == 0) {
      std::istringstream h(line.substr(7));
      std::string name, first_word;
      h >> name >> first_word;
      EXPECT_FALSE(first_word.empty()) << "HELP without text: " << line;
      continue;
    }
    ++samples;
    const auto brace = line.find('{');
    ASSERT_NE(brace, std::string::npos) << "no labels: " << line;
    EXPECT_EQ(line.compare(brace + 1, stage.size(), stage), 0) << line;
    const std::string name = line.substr(0, brace);
    const double value = std::stod(line.substr(line.rfind(' ') + 1));
    const std::string bucket = "_bucket";
    if (name.size() > bucket.size() && name.ends_with(bucket)) {
      const std::string family = name.substr(0, name.size() - bucket.size());
      const auto le = line.find("le=\"");
      ASSERT_NE(le, std::string::npos) << line;
      const auto end = line.find('"', le + 4);
      buckets[family].emplace_back(parse_le(line.substr(le + 4, end - le - 4)), value);
    } else if (name.ends_with("_count") && types.count(name.substr(0, name.size() - 6))) {
      counts[name.substr(0, name.size() - 6)] = value;
    }
  }
  EXPECT_GT(samples, 100);

  // build_info names the version.
  const std::string build = "stagectl_build_info{" + stage + ",version=\"";
  const auto at = text.find(build);
  ASSERT_NE(at, std::string::npos);
  const std::string version =
      text.substr(at + build.size(), text.find('"', at + build.size()) - at - build.size());
  EXPECT_TRUE(test_support::is_version_triplet(version)) << version;
  EXPECT_EQ(sample(text, build + version + "\"}"), 1.0);

  // The loop's eight histograms: buckets rising in le and count, +Inf last and equal to _count,
  // and the wake latency counted once per cycle that had a frame.
  int histograms = 0;
  for (const auto& [family, list] : buckets) {
    EXPECT_EQ(types[family], "histogram") << family;
    ++histograms;
    ASSERT_GE(list.size(), 2u) << family;
    for (std::size_t i = 1; i < list.size(); ++i) {
      EXPECT_LT(list[i - 1].first, list[i].first) << family;
      EXPECT_LE(list[i - 1].second, list[i].second) << family;
    }
    EXPECT_TRUE(std::isinf(list.back().first)) << family;
    EXPECT_EQ(list.back().second, counts.at(family)) << family;
  }
  EXPECT_EQ(histograms, 8);
  EXPECT_EQ(counts.at("stagectl_compute_seconds"),
            static_cast<double>(run.summary.histograms.at(1).summary.count));
  for (const auto& [name, type] : types) EXPECT_NE(type, "summary") << name;

  // The servo and θ gauges say what status says.
  const Json status = run.daemon.request("status").data;
  const Json& servo = status.at("servo");
  auto gauge = [&](const std::string& name, const std::string& labels = "") {
    return sample(text, "stagectl_" + name + "{" + stage + labels + "}").value_or(NAN);
  };
  EXPECT_EQ(gauge("position_meters"), status.at("motion").at("measured_position_m"));
  EXPECT_EQ(gauge("setpoint_meters"), servo.at("setpoint_m"));
  EXPECT_EQ(gauge("following_error_meters"), servo.at("error_m"));
  EXPECT_EQ(gauge("force_newtons"), servo.at("force_n"));
  EXPECT_EQ(gauge("servo_cycle"), servo.at("cycle"));
  EXPECT_EQ(gauge("following_error_rms_meters"), servo.at("window").at("error_rms_m"));
  EXPECT_EQ(gauge("following_error_peak_meters"), servo.at("window").at("error_peak_m"));
  EXPECT_EQ(gauge("force_rms_newtons"), servo.at("window").at("force_rms_n"));
  const Json& theta = status.at("theta");
  int bases = 0;
  for (const auto& [basis, value] : theta.at("applied").items()) {
    const std::string unit = theta.at("theta_units").at(basis);
    EXPECT_EQ(gauge("theta_applied", ",basis=\"" + basis + "\",unit=\"" + unit + "\""), value)
        << basis;
    ++bases;
  }
  // The bases in use (listed_bases), not every row of the basis table.
  const BasisVector<bool> listed =
      listed_bases(o.config.learning.learn, o.config.feedforward.theta);
  EXPECT_EQ(bases, static_cast<int>(std::count(listed.begin(), listed.end(), true)));
  EXPECT_NE(gauge("theta_applied", ",basis=\"acceleration\",unit=\"N s^2/m\""), 0.0)
      << "the θ the loop applies";

  // The unit's instance name (systemd/stagectld@.service: STAGECTL_INSTANCE=%i) over the stem.
  ::setenv("STAGECTL_INSTANCE", "bench 2", 1);
  const std::string named = run.daemon.request("metrics").data.at("text").get<std::string>();
  ::unsetenv("STAGECTL_INSTANCE");
  EXPECT_NE(named.find("stagectl_cycle{stage=\"bench 2\"} "), std::string::npos);
  EXPECT_EQ(named.find("xy-left"), std::string::npos);
}

}  // namespace
}  // namespace stagectl
