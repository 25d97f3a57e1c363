#pragma once
// The in-process daemon set-ups the runtime tests share: the repository's three-body case on
// the virtual bus with the embedded emulator in lockstep, and a short version of its profile.

#include <stdlib.h>

#include <atomic>
#include <filesystem>
#include <string>
#include <thread>

#include "stagectl/io/config_loader.hpp"
#include "stagectl/runtime/daemon.hpp"

namespace stagectl::test {

inline std::string source(const std::string& relative) {
  return std::string(STAGECTL_SOURCE_DIR) + "/" + relative;
}

// The three-body case in lockstep (loop.clock: encoder), enabled at start, no SCHED_FIFO and
// no systemd notification (a shared CI machine).
inline DaemonOptions three_body_lockstep() {
  DaemonOptions o;
  o.config = load_controller_config(source("config/three-body.yaml"));
  // One in-process bus, whatever buses the file names (the split is test_split_transport's).
  o.config.can.interface = "virtual";
  o.config.can.tx_interface.clear();
  o.config.can.rx_interface.clear();
  o.config.loop.clock = LoopParams::Clock::kEncoder;
  o.config.loop.priority = 0;
  o.config.loop.cpu = -1;
  // Lockstep counts missed cycles in the drive's samples; the generous timeout only guards the
  // tests against a lost frame on a loaded machine (the timeout itself is tested elsewhere).
  o.config.safety.encoder_timeout_cycles = 2000;
  o.config.start.enable = StartParams::Enable::kOnStart;
  o.plant = load_plant_config(source("config/plant/three-body.yaml"));
  o.apply_realtime = false;
  o.systemd_notify = false;
  o.control_socket =
      "";  // no control socket: tests run in parallel (test_control_daemon binds one)
  // No persisted θ: a test starts from feedforward.theta and leaves nothing behind (the
  // default state_dir is writable for root). tests/shell/test_daemon_state.cpp sets its own.
  o.state_dir = std::string();
  return o;
}

// A short version of the three-body profile: 12 random moves, ~2 s.
inline ProfileSpec short_profile() {
  ProfileSpec p = load_profile(source("config/profiles/three-body.yaml"));
  if (p.random) p.random->count = 12;
  return p;
}

// A fresh directory under /tmp, removed with everything in it at the end of the scope.
struct TempDir {
  std::string path;
  TempDir() {
    char tmpl[] = "/tmp/stagectl-test-XXXXXX";
    path = ::mkdtemp(tmpl);
  }
  ~TempDir() { std::filesystem::remove_all(path); }
  TempDir(const TempDir&) = delete;
  TempDir& operator=(const TempDir&) = delete;
};

// A daemon running on its own thread until finish() (or the end of the scope) stops it.
class Running {
 public:
  explicit Running(const DaemonOptions& o) : daemon_(o) {
    thread_ = std::thread([this] { summary_ = daemon_.run(stop_); });
  }
  ~Running() { finish(); }
  Running(const Running&) = delete;
  Running& operator=(const Running&) = delete;
  const DaemonSummary& finish() {
    stop_ = true;
    if (thread_.joinable()) thread_.join();
    return summary_;
  }
  Daemon& daemon() { return daemon_; }

 private:
  Daemon daemon_;
  std::atomic<bool> stop_{false};
  std::thread thread_;
  DaemonSummary summary_;
};

}  // namespace stagectl::test
