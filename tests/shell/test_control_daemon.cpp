// The control socket of an in-process daemon on the virtual bus (its socket in a temp dir):
// status carries the fields docs/control.md lists; enable, disable and clear-fault change the
// machine state as the loop reports it; every command of the table reaches a handler; the
// metrics text is Prometheus text; metrics.textfile is rewritten atomically. And the cost of
// the socket to the loop: the timer-clock loop's wake-latency p99 with a client hammering
// status against the same set-up unhammered.

#include <gtest/gtest.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <map>
#include <nlohmann/json.hpp>
#include <set>
#include <sstream>
#include <string>
#include <thread>

#include "stagectl/can/linux/virtual_bus.hpp"
#include "stagectl/io/control_protocol.hpp"
#include "stagectl/learning/listed_bases.hpp"
#include "stagectl/os/atomic_file.hpp"
#include "stagectl/os/control_socket.hpp"
#include "stagectl/runtime/daemon.hpp"
#include "support/daemon_fixture.hpp"
#include "support/log_capture.hpp"
#include "support/text_match.hpp"

namespace stagectl {
namespace {

using Json = nlohmann::json;
using namespace std::chrono_literals;

using test::Running;
using test::TempDir;

// The reply's timeout is generous: a reload rebuilds the servo session from the file (the loop
// analysis, the low-pass estimator's gain from the nominal profile), 5.5 s under ASan on a
// loaded 2-core machine.
Json call(const std::string& socket, const std::string& cmd, const Json& args = Json::object()) {
  static int id = 0;
  const std::string reply = control_request(
      socket, format_control_request(++id, cmd, nlohmann::ordered_json(args)), 30000ms);
  Json j = Json::parse(reply);
  EXPECT_EQ(j.at("id"), id);
  return j;
}

template <typename F>
bool wait_until(F condition, std::chrono::milliseconds timeout = 20000ms) {
  const auto t0 = std::chrono::steady_clock::now();
  while (!condition()) {
    if (std::chrono::steady_clock::now() - t0 > timeout) return false;
    std::this_thread::sleep_for(2ms);
  }
  return true;
}

std::string state_of(const std::string& socket) {
  return call(socket, "status").at("data").at("state").get<std::string>();
}

// A service set-up: lockstep, holding, disabled until the enable command.
DaemonOptions service(const TempDir& dir) {
  DaemonOptions o = test::three_body_lockstep();
  o.profile.reset();
  o.run_forever = true;
  o.config.start.enable = StartParams::Enable::kCommand;
  o.control_socket = dir.path + "/control.sock";
  o.state_dir = dir.path + "/state";
  return o;
}

TEST(ControlDaemon, StatusAndTheMachineStateCommands) {
  TempDir dir;
  DaemonOptions o = service(dir);
  const std::string socket = *o.control_socket;
  Running run(o);
  const RtStats& s = run.daemon().loop_stats();
  ASSERT_TRUE(wait_until([&] { return s.iterations.load() > 100; }));

  Json status = call(socket, "status");
  ASSERT_EQ(status.at("ok"), true) << status.dump();
  const Json& d = status.at("data");
  EXPECT_EQ(d.at("state"), "disabled");
  EXPECT_TRUE(d.at("fault").is_null());
  EXPECT_EQ(d.at("running"), true);
  EXPECT_EQ(d.at("safety").at("state"), "operational");
  EXPECT_EQ(d.at("safety").at("trips"), 0);
  EXPECT_GT(d.at("loop").at("iterations").get<std::uint64_t>(), 100u);
  EXPECT_EQ(d.at("loop").at("closed_cycles"), 0) << "disabled: no force sent";
  for (const char* h : {"wake_latency_ns", "compute_ns", "frame_age_ns", "sequence_gap",
                        "encoder_to_actuator_ns"}) {
    ASSERT_TRUE(d.at("histograms").contains(h)) << h;
    for (const char* k : {"count", "p50", "p99", "p999", "max"}) {
      EXPECT_TRUE(d.at("histograms").at(h).contains(k)) << h << "." << k;
    }
  }
  EXPECT_GT(d.at("histograms").at("compute_ns").at("count").get<std::uint64_t>(), 0u);
  EXPECT_EQ(d.at("can").at("interface"), "virtual");
  EXPECT_EQ(d.at("can").at("link_state"), "ok");
  EXPECT_GT(d.at("can").at("transport").at("rx_frames").get<std::uint64_t>(), 100u);
  EXPECT_TRUE(d.at("can").at("encoder_frames").contains("lost_frames"));
  EXPECT_EQ(d.at("clock_sync").at("mode"), "encoder");
  // θ lists the bases in use only (listed_bases): the papers' four here, no unlearned ripple.
  const BasisVector<bool> listed =
      listed_bases(o.config.learning.learn, o.config.feedforward.theta);
  EXPECT_EQ(d.at("theta").at("initial").size(),
            static_cast<std::size_t>(std::count(listed.begin(), listed.end(), true)));
  EXPECT_FALSE(d.at("theta").at("initial").contains("ripple_sin1"));
  // At rest, disabled: the speed the enable rule reads is the noise's, far below 1 mm/s.
  ASSERT_TRUE(d.at("motion").at("measured_velocity_m_s").is_number()) << d.at("motion").dump();
  EXPECT_LT(std::abs(d.at("motion").at("measured_velocity_m_s").get<double>()),
            0.1 * o.config.start.standstill_velocity);

  // clear-fault without a fault: an error that says so.
  Json r = call(socket, "clear-fault");
  EXPECT_EQ(r.at("ok"), false);
  EXPECT_NE(r.at("error").get<std::string>().find("no fault is latched"), std::string::npos);

  // enable: the loop reports the enabled state and closes the loop.
  r = call(socket, "enable");
  ASSERT_EQ(r.at("ok"), true) << r.dump();
  EXPECT_EQ(r.at("data").at("queued"), "enable");
  EXPECT_TRUE(wait_until([&] { return state_of(socket) == "enabled"; }));
  const std::uint64_t closed = s.closed_cycles.load();
  EXPECT_TRUE(wait_until([&] { return s.closed_cycles.load() > closed + 100; }));

  // disable: a controlled stop, hold, then disabled; no more force.
  r = call(socket, "disable");
  ASSERT_EQ(r.at("ok"), true) << r.dump();
  EXPECT_TRUE(wait_until([&] { return state_of(socket) == "disabled"; }));
  const std::uint64_t closed_disabled = s.closed_cycles.load();
  std::this_thread::sleep_for(50ms);
  EXPECT_EQ(s.closed_cycles.load(), closed_disabled);

  // A fault (bus-off, category 0): status names it, enable is refused until clear-fault, and
  // clear-fault brings the loop back disabled.
  ASSERT_EQ(call(socket, "enable").at("ok"), true);
  ASSERT_TRUE(wait_until([&] { return state_of(socket) == "enabled"; }));
  VirtualBus::inject_link_state(run.daemon().loop_transport_for_test(), LinkState::kBusOff);
  ASSERT_TRUE(wait_until([&] { return state_of(socket) == "fault"; }));
  status = call(socket, "status");
  EXPECT_EQ(status.at("data").at("fault"), "bus_off") << status.dump();
  EXPECT_EQ(status.at("data").at("safety").at("state"), "safe");
  EXPECT_EQ(status.at("data").at("safety").at("trips"), 1);
  EXPECT_EQ(status.at("data").at("can").at("link_state"), "bus_off");
  r = call(socket, "enable");
  EXPECT_EQ(r.at("ok"), false);
  EXPECT_NE(r.at("error").get<std::string>().find("clear-fault first"), std::string::npos);
  VirtualBus::inject_link_state(run.daemon().loop_transport_for_test(), LinkState::kOk);
  r = call(socket, "clear-fault");
  ASSERT_EQ(r.at("ok"), true) << r.dump();
  EXPECT_TRUE(wait_until([&] { return state_of(socket) == "disabled"; }));
  EXPECT_TRUE(call(socket, "status").at("data").at("fault").is_null());

  const DaemonSummary& summary = run.finish();
  EXPECT_EQ(summary.stop_reason, "stopped");
  EXPECT_NE(::access(socket.c_str(), F_OK), 0) << "the socket is removed at the end";
}

TEST(ControlDaemon, EnableIsRefusedWhileTheStageCoastsAfterAFault) {
  TempDir dir;
  DaemonOptions o = service(dir);
  // Viscous friction to the ground (the three-body plant has none, so it would coast into its
  // end stop): τ = m/c = 4 kg / 10 N s/m = 0.4 s, from 0.2 m/s to 2 mm/s in ~1.8 s and over
  // 8 cm. And the stage's time at the wall's, so that the socket calls after the fault come
  // well within the coast, on a loaded machine too (a slower loop only makes it longer).
  o.plant->viscous_friction = 10.0;
  o.emulator_lockstep_rate_hz = o.config.loop.rate_hz;
  const std::string socket = *o.control_socket;
  Running run(o);
  const RtStats& s = run.daemon().loop_stats();
  ASSERT_TRUE(wait_until([&] { return s.iterations.load() > 100; }));
  ASSERT_EQ(call(socket, "enable").at("ok"), true);
  ASSERT_TRUE(wait_until([&] { return state_of(socket) == "enabled"; }));
  Json r = call(socket, "move", {{"to", 0.3}, {"velocity", 0.2}});
  ASSERT_EQ(r.at("ok"), true) << r.dump();
  // Cruising, then a bus-off (category 0): the drive is disabled at once and the stage coasts.
  ASSERT_TRUE(wait_until([&] { return s.measured_velocity.load() > 0.15; }));
  VirtualBus::inject_link_state(run.daemon().loop_transport_for_test(), LinkState::kBusOff);
  ASSERT_TRUE(wait_until([&] { return state_of(socket) == "fault"; }));
  VirtualBus::inject_link_state(run.daemon().loop_transport_for_test(), LinkState::kOk);
  ASSERT_EQ(call(socket, "clear-fault").at("ok"), true);
  ASSERT_TRUE(wait_until([&] { return state_of(socket) == "disabled"; }));
  // Still coasting (the speed the loop published says how fast): refused, and why.
  const double coasting = s.measured_velocity.load();
  r = call(socket, "enable");
  if (coasting > 2 * o.config.start.standstill_velocity) {
    EXPECT_EQ(r.at("ok"), false) << "enabled at " << coasting << " m/s";
    const std::string error = r.at("error").get<std::string>();
    EXPECT_NE(error.find(command_refusal_text(CommandRefusal::kMoving)), std::string::npos)
        << r.dump();
    EXPECT_NE(error.find("start.standstill_velocity"), std::string::npos);
    EXPECT_NE(error.find("the stage at 0."), std::string::npos) << "the speed, in m/s: " << error;
    std::this_thread::sleep_for(20ms);
    EXPECT_EQ(state_of(socket), "disabled") << "nothing enabled it";
  } else {
    ADD_FAILURE() << "the stage was at " << coasting << " m/s when the enable came: too late";
  }
  // At rest it is taken, holding where the stage is.
  ASSERT_TRUE(wait_until([&] {
    return std::abs(s.measured_velocity.load()) < 0.5 * o.config.start.standstill_velocity;
  }));
  r = call(socket, "enable");
  ASSERT_EQ(r.at("ok"), true) << r.dump();
  EXPECT_TRUE(wait_until([&] { return state_of(socket) == "enabled"; }));
  EXPECT_EQ(run.finish().stop_reason, "stopped");
}

TEST(ControlDaemon, EveryCommandReachesAHandler) {
  TempDir dir;
  DaemonOptions o = service(dir);
  const std::string socket = *o.control_socket;
  Running run(o);
  ASSERT_TRUE(wait_until([&] { return run.daemon().loop_stats().iterations.load() > 10; }));
  for (const ControlCommandSpec& c : control_commands()) {
    Json args = Json::object();
    const std::string name(c.name);
    if (name == "move") args = {{"to", 0.0}};
    if (name == "profile") args = {{"file", dir.path + "/none.yaml"}};
    if (name == "trace") args = {{"action", "stop"}};
    const Json r = call(socket, name, args);
    // ok, or the feature's own error; never the dispatcher's.
    const std::string error = r.value("error", std::string());
    EXPECT_EQ(error.find("no handler"), std::string::npos) << name << ": " << error;
    EXPECT_EQ(error.find("internal error"), std::string::npos) << name << ": " << error;
    EXPECT_EQ(error.find("cmd:"), std::string::npos) << name << ": " << error;
  }
  // Bad requests over the real daemon: errors, and the daemon serves on.
  const Json bad = Json::parse(control_request(socket, "{\"cmd\": \"move\", \"args\": {}}"));
  EXPECT_EQ(bad.at("ok"), false);
  EXPECT_NE(bad.at("error").get<std::string>().find("args.to: required"), std::string::npos);
  EXPECT_EQ(call(socket, "status").at("ok"), true);
}

// The commands the table marks audit are logged with the client's uid and pid (the kernel's,
// SO_PEERCRED: this process) and their outcome, and the read-only ones are not.
TEST(ControlDaemon, StateChangingCommandsAreLoggedWithTheClientsUid) {
  TempDir dir;
  DaemonOptions o = service(dir);
  const std::string socket = *o.control_socket;
  test::LogCapture log;
  Running run(o);
  ASSERT_TRUE(wait_until([&] { return run.daemon().loop_stats().iterations.load() > 10; }));
  const std::string who =
      "by uid " + std::to_string(::getuid()) + " (pid " + std::to_string(::getpid()) + ")";
  int audited = 0;
  for (const ControlCommandSpec& c : control_commands()) {
    Json args = Json::object();
    const std::string name(c.name);
    if (name == "move") args = {{"to", 0.0}};
    if (name == "profile") args = {{"file", dir.path + "/none.yaml"}};
    if (name == "trace") args = {{"action", "stop"}};
    call(socket, name, args);
    const std::string line = log.find({"control: " + name + " ", who});
    if (c.audit) {
      ++audited;
      EXPECT_FALSE(line.empty()) << name << " is not in the log with '" << who << "'";
    } else {
      EXPECT_TRUE(line.empty()) << name << " is audited: " << line;
    }
  }
  for (const char* name :
       {"enable", "disable", "clear-fault", "stop", "move", "profile", "reset-learning",
        "restore-learning", "freeze-learning", "resume-learning", "reload"}) {
    EXPECT_TRUE(find_control_command(name)->audit) << name;
  }
  EXPECT_EQ(audited, 11);
  // The outcome is in the line: enable from disabled is ok (queued), clear-fault without a
  // fault is refused with the daemon's reason, and a move's arguments are there.
  EXPECT_NE(log.find({"info control: enable " + who + ": ok"}), "");
  EXPECT_NE(log.find({"warning control: clear-fault " + who + ": refused: no fault is latched"}),
            "");
  EXPECT_NE(log.find({"control: move {\"to\":0.0} " + who}), "");
}

// Every line a comment or `name{labels} value`; each family's TYPE once, before its samples.
void expect_prometheus_text(const std::string& text) {
  ASSERT_FALSE(text.empty());
  ASSERT_EQ(text.back(), '\n');
  std::istringstream in(text);
  std::string line;
  std::map<std::string, std::string> types;
  std::set<std::string> sampled;
  int samples = 0;
  while (std::getline(in, line)) {
    std::string kind;
    if (const auto typed = test_support::prometheus_comment_name(line, "TYPE", &kind)) {
      EXPECT_TRUE(kind == "counter" || kind == "gauge" || kind == "histogram") << line;
      EXPECT_TRUE(types.emplace(*typed, kind).second) << "TYPE twice: " << line;
      EXPECT_FALSE(sampled.count(*typed)) << "TYPE after samples: " << line;
      continue;
    }
    if (test_support::prometheus_comment_name(line, "HELP")) continue;
    const auto name = test_support::prometheus_sample_name(line);
    ASSERT_TRUE(name.has_value()) << "not Prometheus text: '" << line << "'";
    std::string family = *name;
    for (const char* suffix : {"_bucket", "_sum", "_count"}) {
      const std::string sfx(suffix);
      if (!types.count(family) && family.size() > sfx.size() &&
          family.compare(family.size() - sfx.size(), sfx.size(), sfx) == 0) {
        family = family.substr(0, family.size() - sfx.size());
      }
    }
    EXPECT_TRUE(types.count(family)) << "no TYPE for " << line;
    if (types[family] == "counter") {
      EXPECT_EQ(family.rfind("stagectl_", 0), 0u) << family;
      EXPECT_EQ(family.substr(family.size() - 6), "_total") << family;
    }
    sampled.insert(family);
    ++samples;
  }
  EXPECT_GT(samples, 50);
}

// The stage label every series carries (the configuration file's stem: config/three-body.yaml).
constexpr const char* kStage = "stage=\"three-body\"";

// The value of the series `name` (its labels but the stage).
double sample_value(const std::string& text, const std::string& name) {
  std::istringstream in(text);
  std::string line;
  const std::string stage(kStage);
  while (std::getline(in, line)) {
    const auto at = line.find(stage);
    if (at != std::string::npos) {
      // {stage="…"} goes whole; {stage="…",other} keeps {other}.
      const bool alone = line.compare(at + stage.size(), 1, "}") == 0;
      line.erase(alone ? at - 1 : at, stage.size() + (alone ? 2 : 1));
    }
    if (line.rfind(name + " ", 0) == 0) return std::stod(line.substr(name.size() + 1));
  }
  ADD_FAILURE() << "no sample " << name;
  return -1.0;
}

TEST(ControlDaemon, MetricsAreTextExpositionAndTheTextfileIsReplacedAtomically) {
  TempDir dir;
  DaemonOptions o = service(dir);
  o.config.start.enable = StartParams::Enable::kOnStart;
  o.config.metrics.textfile = dir.path + "/stagectl.prom";
  o.config.metrics.interval_s = 0.05;
  const std::string socket = *o.control_socket;
  Running run(o);
  const RtStats& s = run.daemon().loop_stats();
  ASSERT_TRUE(wait_until([&] { return s.closed_cycles.load() > 1000; }));
  const Json r = call(socket, "metrics");
  ASSERT_EQ(r.at("ok"), true);
  const std::string text = r.at("data").at("text").get<std::string>();
  expect_prometheus_text(text);
  EXPECT_GT(sample_value(text, "stagectl_loop_closed_cycles_total"), 1000.0);
  EXPECT_EQ(sample_value(text, "stagectl_machine_state{state=\"enabled\"}"), 1.0);
  EXPECT_EQ(sample_value(text, "stagectl_machine_state{state=\"fault\"}"), 0.0);
  EXPECT_NE(
      text.find("stagectl_wake_latency_seconds_bucket{" + std::string(kStage) + ",le=\"+Inf\"}"),
      std::string::npos);
  EXPECT_NE(text.find("stagectl_can_rx_frames_total"), std::string::npos);
  EXPECT_EQ(run.daemon().request("metrics").data.at("text").get<std::string>().substr(0, 40),
            text.substr(0, 40));

  // The textfile: every read sees a whole exposition (never a part), and it is rewritten.
  const std::string& path = o.config.metrics.textfile;
  ASSERT_TRUE(wait_until([&] { return std::filesystem::exists(path); }));
  double first = -1.0, last = -1.0;
  int reads = 0;
  // At least 600 ms of reads, and on until the file has been rewritten (up to 20 s: a loaded
  // machine may keep the writer from its 50 ms interval for a while).
  const auto start = std::chrono::steady_clock::now();
  while (std::chrono::steady_clock::now() < start + 600ms ||
         (last <= first && std::chrono::steady_clock::now() < start + 20s)) {
    const std::string content = read_file(path);
    ASSERT_FALSE(content.empty());
    ASSERT_EQ(content.back(), '\n') << "a partial file was seen";
    ASSERT_NE(content.find("stagectl_cycle{"), std::string::npos);
    const double closed = sample_value(content, "stagectl_loop_closed_cycles_total");
    if (first < 0) first = closed;
    last = closed;
    ++reads;
  }
  expect_prometheus_text(read_file(path));
  EXPECT_GT(last, first) << "the textfile is rewritten every interval";
  std::printf("textfile read %d times; closed cycles %.0f → %.0f\n", reads, first, last);
  run.finish();
  EXPECT_FALSE(std::filesystem::exists(atomic_temp_path(path)));
  // The final write at the end: the run's last counters.
  EXPECT_EQ(sample_value(read_file(path), "stagectl_running"), 0.0);
}

TEST(ControlDaemon, StartupErrorsNameThePathAndTheFix) {
  TempDir dir;
  DaemonOptions o = service(dir);
  std::ofstream(dir.path + "/file") << "x";
  o.control_socket = dir.path + "/file/control.sock";  // its directory cannot exist
  try {
    Daemon daemon(o);
    ADD_FAILURE() << "started without its socket";
  } catch (const std::exception& e) {
    const std::string m = e.what();
    EXPECT_NE(m.find(dir.path + "/file"), std::string::npos) << m;
    EXPECT_NE(m.find("--socket PATH"), std::string::npos) << m;
  }
  o.control_socket = dir.path + "/c.sock";
  o.config.control.group = "stagectl-no-such-group-xyz";
  EXPECT_THROW(Daemon{o}, std::runtime_error);
  // "" : no socket.
  o.control_socket = "";
  EXPECT_NO_THROW(Daemon{o});
}

// The timer-clock loop, holding. As the daemon runs it, at SCHED_FIFO (loop.priority 80, the
// embedded drive just below) where the process may; then the client hammers in a tight loop,
// and a socket thread on SCHED_OTHER must cost the loop nothing the scheduler would not.
// Without the privilege the loop is on SCHED_OTHER (as in test_clock_drift) and shares the
// cores with the hammering client on equal terms: the client then paces itself (a request per
// 250 µs, still thousands a second) so that what is measured is the socket's cost, not the
// scheduler's fairness between two busy threads on two cores.
double wake_p99_us(const TempDir& dir, bool hammer, std::uint64_t* requests, bool* fifo) {
  DaemonOptions o = service(dir);
  o.apply_realtime = true;
  o.config.loop.priority = 80;
  o.config.loop.require_realtime = false;
  o.config.loop.clock = LoopParams::Clock::kTimer;
  o.config.learning.enabled = false;
  o.config.safety.encoder_timeout_cycles = 2000;
  o.config.safety.max_frame_age_periods = 0.9;
  o.config.start.enable = StartParams::Enable::kOnStart;
  const std::string socket = *o.control_socket;
  // The real-time set-up's outcome, reported before the loop starts: 1 FIFO, 0 not permitted.
  std::atomic<int> realtime{-1};
  o.on_realtime_report = [&realtime](const RealtimeReport& r) {
    realtime.store(r.all_ok() ? 1 : 0);
  };
  std::atomic<bool> done{false};
  std::atomic<std::uint64_t> count{0};
  DaemonSummary summary;
  {
    Running run(o);
    std::thread client;
    if (hammer) {
      client = std::thread([&] {
        while (!done.load()) {
          try {
            (void)control_request(socket, R"({"id": 1, "cmd": "status"})", 2000ms);
            count.fetch_add(1);
            if (realtime.load() != 1) std::this_thread::sleep_for(250us);
          } catch (const std::exception&) {
            std::this_thread::sleep_for(1ms);  // not bound yet, or ended
          }
        }
      });
    }
    std::this_thread::sleep_for(1500ms);
    done = true;
    if (client.joinable()) client.join();
    summary = run.finish();
  }
  *requests = count.load();
  *fifo = realtime.load() == 1;
  for (const auto& h : summary.histograms) {
    if (h.name == "wake_latency_ns") return h.summary.p99 * 1e-3;
  }
  ADD_FAILURE() << "no wake_latency_ns";
  return 0.0;
}

TEST(ControlDaemon, AHammeredSocketCostsTheLoopNoWakeLatency) {
#if defined(__SANITIZE_ADDRESS__) || defined(__SANITIZE_THREAD__)
  GTEST_SKIP() << "a latency under a sanitizer measures the sanitizer";
#endif
  TempDir dir;
  // Alternating runs, at least twice each: the machine is shared (other builds, other tests,
  // the soak's User-Mode Linux beside this one), so the best of each kind is compared, not one
  // run against one. A background burst during one hammered run is not the socket's cost; up
  // to five rounds are run while the best hammered run is outside the bound. A socket that
  // costs the loop its wake-ups slows every hammered run, and the best of five stays outside.
  double quiet = 1e9, hammered = 1e9;
  std::uint64_t requests = 0, n = 0;
  bool fifo = false;
  const auto bound = [&] { return 2.0 * quiet + 50.0; };
  for (int round = 0; round < 5 && (round < 2 || hammered > bound()); ++round) {
    const double q = wake_p99_us(dir, false, &n, &fifo);
    const double h = wake_p99_us(dir, true, &n, &fifo);
    requests += n;
    std::printf(
        "round %d (%s): wake_latency p99 unhammered %.1f us, hammered %.1f us (%llu status "
        "requests)\n",
        round, fifo ? "SCHED_FIFO" : "SCHED_OTHER, paced client", q, h,
        static_cast<unsigned long long>(n));
    quiet = std::min(quiet, q);
    hammered = std::min(hammered, h);
  }
  std::printf(
      "wake_latency p99: unhammered %.1f us, hammered %.1f us; bound 2x + 50 us = %.1f us\n", quiet,
      hammered, bound());
  RecordProperty("wake_p99_unhammered_us", std::to_string(quiet));
  RecordProperty("wake_p99_hammered_us", std::to_string(hammered));
  // The client must really have hammered: thousands of requests a second.
  EXPECT_GT(requests, 1000u);
  // The bound: the socket thread shares the cores with the loop (2 here), so some cost is the
  // scheduler's; twice the quiet p99 plus 50 µs (half a 10 kHz period) is what a loop on
  // SCHED_OTHER may lose without missing its frames (max_frame_age 0.9 T).
  EXPECT_LE(hammered, bound());
}

}  // namespace
}  // namespace stagectl
