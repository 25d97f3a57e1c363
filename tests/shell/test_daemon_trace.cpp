// Traces of the in-process daemon (virtual bus, lockstep, whose θ handover is `stagectl sim`'s,
// so that the run is the simulator's to rounding): trace start/stop writes one row per
// cycle whose k is a multiple of the decimation, with the values the simulator computes for
// that cycle; a safety trip writes a capture file of exactly trace.pre_trigger_s before the
// trip and trace.post_trigger_s from it on. Service errors are outcomes, not exceptions.

#include <gtest/gtest.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include "stagectl/learning/listed_bases.hpp"
#include "stagectl/protocol/scaling.hpp"
#include "stagectl/runtime/daemon.hpp"
#include "stagectl/runtime/rt_loop.hpp"
#include "stagectl/sim/simulator.hpp"
#include "support/daemon_fixture.hpp"
#include "support/socket_client.hpp"

namespace stagectl {
namespace {

using test::short_profile;
using test::three_body_lockstep;

struct Csv {
  std::vector<std::string> header;
  std::vector<std::vector<std::string>> rows;
  std::size_t col(const std::string& name) const {
    for (std::size_t i = 0; i < header.size(); ++i) {
      if (header[i] == name) return i;
    }
    ADD_FAILURE() << "no column " << name;
    return 0;
  }
  double num(std::size_t row, const std::string& name) const {
    return std::stod(rows[row][col(name)]);
  }
};

Csv read_csv(const std::string& path) {
  Csv c;
  std::ifstream in(path);
  std::string line;
  if (std::getline(in, line)) c.header = test::csv_cells(line);
  while (std::getline(in, line)) c.rows.push_back(test::csv_cells(line));
  return c;
}

std::filesystem::path scratch(const std::string& name) {
  const auto dir = std::filesystem::temp_directory_path() /
                   ("stagectl-test-trace-" + name + "-" + std::to_string(::getpid()));
  std::filesystem::remove_all(dir);
  std::filesystem::create_directories(dir);
  return dir;
}

TEST(DaemonTrace, RowsAdvanceByTheDecimationAndCarryTheRunsValues) {
  constexpr int kDecimate = 7;
  const auto dir = scratch("rows");
  const std::string path = (dir / "trace.csv").string();
  DaemonOptions o = three_body_lockstep();
  o.profile = short_profile();
  o.state_dir = dir.string();
  Daemon daemon(o);

  EXPECT_FALSE(daemon.request("trace", {{"action", "stop"}}).ok) << "no trace is running";
  EXPECT_FALSE(daemon.request("trace", {{"action", "start"}, {"file", path}, {"decimate", 0}}).ok)
      << "decimation below 1";
  EXPECT_FALSE(daemon
                   .request("trace", {{"action", "start"},
                                      {"file", (dir / "no/such/dir/t.csv").string()},
                                      {"decimate", 1}})
                   .ok);
  const ControlOutcome started =
      daemon.request("trace", {{"action", "start"}, {"file", path}, {"decimate", kDecimate}});
  ASSERT_TRUE(started.ok) << started.error;
  EXPECT_EQ(started.data.at("decimate"), kDecimate);
  EXPECT_FALSE(daemon.request("trace", {{"action", "start"}, {"file", path}, {"decimate", 1}}).ok)
      << "one trace at a time";

  std::atomic<bool> stop{false};
  const DaemonSummary d = daemon.run(stop);
  const ControlOutcome stopped = daemon.request("trace", {{"action", "stop"}});
  ASSERT_TRUE(stopped.ok) << stopped.error;
  EXPECT_EQ(stopped.data.at("file"), path);
  EXPECT_EQ(stopped.data.at("dropped"), 0u);

  const Csv trace = read_csv(path);
  // One θ column per basis in use (listed_bases: the papers' four here, none of the unlearned
  // bases beyond them), in the basis table's order.
  const BasisVector<bool> in_use =
      listed_bases(o.config.learning.learn, o.config.feedforward.theta);
  std::vector<std::string> sim_columns = {"t", "r", "y", "e", "u", "u_ff"};
  for (std::size_t i = 0; i < kBasisCount; ++i)
    if (in_use[i]) sim_columns.push_back("theta_" + std::string(kBasisNames[i]));
  ASSERT_EQ(sim_columns.size(), 10u);
  ASSERT_EQ(sim_columns[6], "theta_velocity");
  ASSERT_EQ(sim_columns[9], "theta_snap");
  ASSERT_GE(trace.header.size(), sim_columns.size() + 3);
  for (std::size_t i = 0; i < sim_columns.size(); ++i) EXPECT_EQ(trace.header[i], sim_columns[i]);
  EXPECT_EQ(trace.header[sim_columns.size()], "k");
  EXPECT_EQ(trace.header[sim_columns.size() + 1], "state");
  EXPECT_EQ(trace.header[sim_columns.size() + 2], "fault");
  EXPECT_EQ(stopped.data.at("rows").get<std::size_t>(), trace.rows.size());
  // Every cycle of the run, decimated: k = 0, 7, 14, ... up to the last cycle.
  ASSERT_GT(trace.rows.size(), 1000u);
  const auto last_k = static_cast<std::size_t>(d.last_cycle);
  EXPECT_EQ(trace.rows.size(), last_k / kDecimate + 1);
  for (std::size_t i = 0; i < trace.rows.size(); ++i) {
    ASSERT_EQ(std::stoll(trace.rows[i][trace.col("k")]), static_cast<long long>(i) * kDecimate);
  }
  EXPECT_EQ(stopped.data.at("last_k").get<std::int64_t>(),
            static_cast<std::int64_t>(trace.rows.size() - 1) * kDecimate);

  // The simulator's rows for the same cycles: the set-point and θ to rounding, the measured
  // position within one encoder count of the true one (the daemon traces what it measured),
  // the force within half a force count (the frame's quantisation).
  SimOptions so;
  so.tail = o.tail_s;
  std::vector<TraceRow> sim_rows;
  so.trace = [&](const TraceRow& row) { sim_rows.push_back(row); };
  simulate(o.config, *o.plant, *o.profile, so);
  const FrameScaling scaling = rt_loop_settings(o.config).scaling;
  const BasisVector<bool> listed =
      listed_bases(o.config.learning.learn, o.config.feedforward.theta);
  const double count = 1.0 / scaling.counts_per_meter;
  std::size_t compared = 0;
  for (std::size_t i = 0; i < trace.rows.size(); ++i) {
    const std::size_t k = i * kDecimate;
    if (k >= sim_rows.size()) break;
    const TraceRow& s = sim_rows[k];
    ASSERT_EQ(trace.rows[i][trace.col("fault")], "none");
    EXPECT_NEAR(trace.num(i, "t"), s.t, 1e-12);
    EXPECT_NEAR(trace.num(i, "r"), s.r, 1e-12 + 1e-11 * std::fabs(s.r)) << "k " << k;
    EXPECT_NEAR(trace.num(i, "y"), s.y, 1.01 * count) << "k " << k;
    EXPECT_NEAR(trace.num(i, "e"), trace.num(i, "r") - trace.num(i, "y"), 1e-11);
    // The daemon traces the force it decided, the simulator the one the frame carried.
    EXPECT_NEAR(trace.num(i, "u"), s.u, 0.5 * scaling.newton_per_count + 1e-12 * std::fabs(s.u))
        << "k " << k;
    EXPECT_NEAR(trace.num(i, "u_ff"), s.u_ff, 1e-9 + 1e-9 * std::fabs(s.u_ff)) << "k " << k;
    for (std::size_t j = 0; j < kBasisCount; ++j) {
      if (!listed[j]) continue;  // a basis not in use has no column (listed_bases)
      const double theta = trace.num(i, "theta_" + std::string(kBasisNames[j]));
      EXPECT_NEAR(theta, s.theta[j], 1e-9 * std::fabs(s.theta[j]) + 1e-300) << "k " << k;
    }
    ++compared;
  }
  EXPECT_GT(compared, 1000u);
  // The moves are in it: the set-point is not constant.
  double r_min = 1e9, r_max = -1e9;
  for (std::size_t i = 0; i < compared; ++i) {
    r_min = std::min(r_min, trace.num(i, "r"));
    r_max = std::max(r_max, trace.num(i, "r"));
  }
  EXPECT_GT(r_max - r_min, 1e-3);
  // The run ends disabled: the last rows are after the profile (stop hold, disabling).
  EXPECT_NE(trace.rows.back()[trace.col("state")], "enabled");
  std::filesystem::remove_all(dir);
}

// The drive's fault bit at cycle kFaultCycle, captures into dir: 100 cycles before the trip and
// 3 from it on (a finite run ends a few cycles after a category-0 trip, once the drive confirms
// the disable).
constexpr std::int64_t kFaultCycle = 2000;
DaemonOptions fault_capture_options(const std::filesystem::path& dir) {
  DaemonOptions o = three_body_lockstep();
  o.state_dir = dir.string();
  o.emulator_fault_after_cycles = kFaultCycle;
  o.emulator_fault = EmulatorFault::kFaultBit;
  o.config.trace.pre_trigger_s = 100.0 / o.config.loop.rate_hz;
  o.config.trace.post_trigger_s = 3.0 / o.config.loop.rate_hz;
  return o;
}

// The capture files in `where`, by name, sorted (other files, the learned state among them, are
// not captures).
std::vector<std::string> capture_names(const std::filesystem::path& where) {
  std::vector<std::string> names;
  for (const auto& entry : std::filesystem::directory_iterator(where)) {
    const std::string name = entry.path().filename().string();
    if (name.starts_with("trace-capture-")) names.push_back(name);
  }
  std::sort(names.begin(), names.end());
  return names;
}

TEST(DaemonTrace, AFaultWritesACaptureOfThePreAndPostWindow) {
  const auto dir = scratch("fault");
  DaemonOptions o = fault_capture_options(dir);
  o.profile = short_profile();
  Daemon daemon(o);
  std::atomic<bool> stop{false};
  const DaemonSummary d = daemon.run(stop);
  ASSERT_EQ(d.stop_reason, "fault");
  ASSERT_EQ(d.safety_trip_cycle, kFaultCycle);

  const std::vector<std::string> captures = capture_names(dir);
  ASSERT_EQ(captures.size(), 1u);
  const std::string& name = captures[0];
  EXPECT_NE(name.find("fault-drive_fault"), std::string::npos) << name;
  EXPECT_NE(name.find("-k2000"), std::string::npos) << name;
  const Csv c = read_csv((dir / name).string());
  // 100 before the trip, then the trip's cycle and 2 after it, or as many as the run had (the
  // capture is written as far as it got when the run ends first).
  const auto post =
      static_cast<std::size_t>(std::min<std::int64_t>(3, d.last_cycle - kFaultCycle + 1));
  ASSERT_GE(post, 1u);
  ASSERT_EQ(c.rows.size(), 100u + post);
  for (std::size_t i = 0; i < c.rows.size(); ++i) {
    EXPECT_EQ(std::stoll(c.rows[i][c.col("k")]), kFaultCycle - 100 + static_cast<long long>(i))
        << "full rate";
  }
  EXPECT_EQ(c.rows[99][c.col("fault")], "none");
  EXPECT_EQ(c.rows[100][c.col("fault")], "drive_fault");
  EXPECT_EQ(c.rows[100][c.col("state")], "fault");
  EXPECT_EQ(c.num(100, "u"), 0.0) << "category 0: enable = 0, zero force, in the trip's cycle";
  EXPECT_NE(c.num(99, "u"), 0.0);
  std::filesystem::remove_all(dir);
}

// With no trace running and state_dir empty there is no directory to write a capture into: the
// fault's capture is not written anywhere (not into the file system's root, which the empty
// directory would name, nor into the working directory), and status counts none.
TEST(DaemonTrace, AFaultWithNoStateDirWritesNoCapture) {
  const auto cwd = scratch("nowhere");
  // The working directory is the process's: restored however the test ends.
  struct WorkingDirectory {
    std::filesystem::path previous = std::filesystem::current_path();
    ~WorkingDirectory() { std::filesystem::current_path(previous); }
  } restore;
  std::filesystem::current_path(cwd);
  const std::vector<std::string> root_before = capture_names("/");
  DaemonOptions o = fault_capture_options(cwd);
  o.state_dir.reset();
  o.config.state_dir.clear();
  o.profile = short_profile();
  Daemon daemon(o);
  // Where a capture would go: nowhere (the old code named "", i.e. the root).
  EXPECT_TRUE(daemon.request("trace", {{"action", "trigger"}}).data.at("directory").is_null());
  std::atomic<bool> stop{false};
  const DaemonSummary d = daemon.run(stop);
  EXPECT_EQ(d.stop_reason, "fault");
  EXPECT_EQ(d.safety_trip_cycle, kFaultCycle);
  EXPECT_EQ(daemon.request("status").data.at("trace").at("captures_written"), 0);
  EXPECT_EQ(capture_names("/"), root_before);
  EXPECT_TRUE(capture_names(cwd).empty());
  std::filesystem::current_path(restore.previous);
  std::filesystem::remove_all(cwd);
}

// `status` says what the trace side did: no trace running, the captures written since start,
// and the newest one's file, which exists and is this fault's.
TEST(DaemonTrace, StatusReportsTheCapturesWritten) {
  const auto dir = scratch("status");
  DaemonOptions o = fault_capture_options(dir);
  o.profile.reset();
  o.run_forever = true;  // a service: the fault holds, the daemon answers
  Daemon daemon(o);
  std::atomic<bool> stop{false};
  nlohmann::ordered_json before, after;
  std::thread operator_thread([&] {
    for (int i = 0; i < 2000 && daemon.loop_stats().fresh_cycles.load() < 100; ++i) {
      std::this_thread::sleep_for(std::chrono::milliseconds(1));
    }
    before = daemon.request("status").data.at("trace");
    for (int i = 0; i < 2000; ++i) {
      after = daemon.request("status").data.at("trace");
      if (after.at("captures_written").get<std::uint64_t>() > 0) break;
      std::this_thread::sleep_for(std::chrono::milliseconds(10));
    }
    stop = true;
  });
  const DaemonSummary d = daemon.run(stop);
  operator_thread.join();
  ASSERT_EQ(d.safety_trip_cycle, kFaultCycle);
  EXPECT_EQ(before.at("running"), false);
  EXPECT_TRUE(before.at("file").is_null());
  ASSERT_EQ(after.at("captures_written").get<std::uint64_t>(), 1u) << after.dump();
  const std::string last = after.at("last_capture").get<std::string>();
  EXPECT_TRUE(std::filesystem::exists(last)) << last;
  EXPECT_EQ(std::filesystem::path(last).parent_path(), dir);
  EXPECT_NE(last.find("fault-drive_fault"), std::string::npos) << last;
  EXPECT_NE(last.find("-k2000"), std::string::npos) << last;
  std::filesystem::remove_all(dir);
}

// Months of faults must not fill the disk: the fault's capture is written, and of the captures
// in the directory only the trace.keep_captures newest stay (the older files here were written
// by an earlier run; files that are not captures stay too).
TEST(DaemonTrace, ACaptureRemovesTheCapturesBeyondTheNewestKept) {
  const auto dir = scratch("retention");
  const auto old_file = [&](const std::string& name, int age_s) {
    std::ofstream(dir / name) << "k\n";
    std::filesystem::last_write_time(
        dir / name, std::filesystem::file_time_type::clock::now() - std::chrono::seconds(age_s));
  };
  old_file("trace-capture-fault-encoder_timeout-20261201T000000.000Z-k10.csv", 3000);
  old_file("trace-capture-command-20261202T000000.000Z-k20.csv", 1000);
  old_file("trace-capture-fault-drive_fault-20261203T000000.000Z-k30.csv", 2000);
  old_file("notes.txt", 5000);
  DaemonOptions o = three_body_lockstep();
  o.profile = short_profile();
  o.state_dir = dir.string();
  o.emulator_fault_after_cycles = 2000;
  o.emulator_fault = EmulatorFault::kFaultBit;
  o.config.trace.keep_captures = 2;
  Daemon daemon(o);
  std::atomic<bool> stop{false};
  const DaemonSummary d = daemon.run(stop);
  ASSERT_EQ(d.stop_reason, "fault");

  // The learned state is written there too; it is not a capture.
  const std::vector<std::string> captures = capture_names(dir);
  EXPECT_TRUE(std::filesystem::exists(dir / "notes.txt"));
  ASSERT_EQ(captures.size(), 2u);
  EXPECT_EQ(captures[0], "trace-capture-command-20261202T000000.000Z-k20.csv")
      << "the newest old one";
  EXPECT_NE(captures[1].find("trace-capture-fault-drive_fault-"), std::string::npos) << captures[1];
  EXPECT_NE(captures[1].find("-k2000.csv"), std::string::npos) << "this run's: " << captures[1];
  std::filesystem::remove_all(dir);
}

}  // namespace
}  // namespace stagectl
