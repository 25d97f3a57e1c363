// systemd readiness: the daemon sends READY=1 only once the drive has answered (fresh encoder
// samples) and the loop has kept its deadlines for DaemonOptions::ready_cycles consecutive
// cycles, with STATUS= text saying what it waits for until then; a drive that never answers
// never makes it ready. The daemon talks to a fake service manager: a Unix datagram socket
// named by NOTIFY_SOCKET (sd_notify honours it), read here.

#include <gtest/gtest.h>
#include <signal.h>
#include <sys/socket.h>
#include <sys/un.h>
#include <sys/wait.h>
#include <unistd.h>

#include <atomic>
#include <chrono>
#include <cstdlib>
#include <cstring>
#include <mutex>
#include <stdexcept>
#include <string>
#include <thread>
#include <vector>

#include "stagectl/io/config_loader.hpp"
#include "stagectl/runtime/daemon.hpp"
#include "support/daemon_fixture.hpp"

namespace stagectl {
namespace {

// The service manager's end of NOTIFY_SOCKET. For every datagram it records the text and the
// loop's fresh-cycle count read when the datagram arrived. The count only grows, so a READY=1
// sent before `ready_cycles` fresh cycles is seen with fewer (unless the loop ran on for a long
// while between the send and the read, which 20000 lockstep cycles do not allow).
class FakeServiceManager {
 public:
  FakeServiceManager() {
    path_ = "/tmp/stagectl-ready-" + std::to_string(getpid());
    fd_ = socket(AF_UNIX, SOCK_DGRAM | SOCK_CLOEXEC, 0);
    if (fd_ < 0) throw std::runtime_error("socket");
    sockaddr_un address{};
    address.sun_family = AF_UNIX;
    std::strncpy(address.sun_path, path_.c_str(), sizeof(address.sun_path) - 1);
    unlink(path_.c_str());
    if (bind(fd_, reinterpret_cast<const sockaddr*>(&address), sizeof(address)) != 0) {
      throw std::runtime_error("bind");
    }
    timeval timeout{0, 2'000};
    setsockopt(fd_, SOL_SOCKET, SO_RCVTIMEO, &timeout, sizeof(timeout));
    setenv("NOTIFY_SOCKET", path_.c_str(), 1);
  }
  ~FakeServiceManager() {
    stop();
    close(fd_);
    unlink(path_.c_str());
    unsetenv("NOTIFY_SOCKET");
  }
  // daemon: the daemon whose counters are read at each datagram (null: one in another process).
  void listen(const Daemon* daemon) {
    thread_ = std::thread([this, daemon] {
      char buffer[512];
      while (listening_.load()) {
        const ssize_t n = recv(fd_, buffer, sizeof(buffer) - 1, 0);
        if (n <= 0) continue;
        const std::uint64_t fresh = daemon ? daemon->loop_stats().counters().fresh_cycles : 0;
        buffer[n] = '\0';
        std::lock_guard<std::mutex> lock(mutex_);
        messages_.push_back({buffer, fresh});
      }
    });
  }
  void stop() {
    listening_ = false;
    if (thread_.joinable()) thread_.join();
  }
  struct Message {
    std::string text;
    std::uint64_t fresh_cycles;
  };
  std::vector<Message> messages() {
    std::lock_guard<std::mutex> lock(mutex_);
    return messages_;
  }

 private:
  std::string path_;
  int fd_ = -1;
  std::atomic<bool> listening_{true};
  std::thread thread_;
  std::mutex mutex_;
  std::vector<Message> messages_;
};

// The shared lockstep set-up (its own control socket: none, and no state_dir, since tests run
// in parallel), as a service starts: disabled until told, learning off, notifying systemd.
DaemonOptions lockstep_options() {
  DaemonOptions o = test::three_body_lockstep();
  o.config.learning.enabled = false;
  o.config.start.enable = StartParams::Enable::kCommand;  // a service configuration
  o.systemd_notify = true;
  o.run_forever = true;
  o.emulator_resend_timeout_s = 0.005;
  return o;
}

bool has(const std::string& text, const char* what) {
  return text.find(what) != std::string::npos;
}

TEST(DaemonReady, ReadyOnlyAfterTheDriveAnsweredForReadyCycles) {
  FakeServiceManager manager;
  DaemonOptions o = lockstep_options();
  // Lockstep over the in-process bus runs far faster than real time; 20000 cycles take long
  // enough (tens of milliseconds at least) that a READY=1 sent before them is seen with fewer.
  // The run goes on until READY=1 and 20000 cycles past it (a second one would be seen then),
  // 30 s at most: a sanitizer build runs lockstep at ~15 000 cycles/s, and a stall of the
  // machine that starves a readiness window restarts the count.
  o.ready_cycles = 20000;
  Daemon daemon(o);
  manager.listen(&daemon);
  std::atomic<bool> stop{false};
  const auto ready_seen = [&] {
    for (const auto& m : manager.messages()) {
      if (has(m.text, "READY=1")) return true;
    }
    return false;
  };
  std::thread operator_thread([&] {
    std::uint64_t ready_at = 0;
    for (int i = 0; i < 3000; ++i) {
      const std::uint64_t fresh = daemon.loop_stats().counters().fresh_cycles;
      if (ready_at == 0 && ready_seen()) ready_at = fresh;
      if (ready_at > 0 && fresh >= ready_at + 20000) break;
      std::this_thread::sleep_for(std::chrono::milliseconds(10));
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(100));
    stop = true;
  });
  const DaemonSummary summary = daemon.run(stop);
  operator_thread.join();
  manager.stop();
  ASSERT_GE(summary.loop.fresh_cycles, 40000u) << "the drive answered throughout";

  int ready = 0;
  bool waited_for_drive_before_ready = false;
  for (const auto& m : manager.messages()) {
    if (has(m.text, "READY=1")) {
      ++ready;
      EXPECT_GE(m.fresh_cycles, 20000u) << "READY=1 came before ready_cycles fresh cycles";
      EXPECT_TRUE(has(m.text, "STATUS=loop running")) << m.text;
    } else if (ready == 0 && has(m.text, "STATUS=starting")) {
      waited_for_drive_before_ready = true;
    }
  }
  EXPECT_EQ(ready, 1) << "READY=1 exactly once";
  EXPECT_TRUE(waited_for_drive_before_ready) << "STATUS= says what start-up waits for";
}

TEST(DaemonReady, NeverReadyWithADriveThatNeverAnswersAndStopsAtOnce) {
  FakeServiceManager manager;
  manager.listen(nullptr);
  DaemonOptions o = lockstep_options();
  // The timer clock: the loop runs on its own deadlines whether or not frames come.
  o.config.loop.clock = LoopParams::Clock::kTimer;
  o.emulator_fault = EmulatorFault::kStop;  // silent from the first sample on
  o.emulator_fault_after_cycles = 0;
  Daemon daemon(o);
  std::atomic<bool> stop{false};
  DaemonSummary summary;
  std::atomic<bool> returned{false};
  std::thread runner([&] {
    summary = daemon.run(stop);
    returned.store(true);
  });
  std::this_thread::sleep_for(std::chrono::milliseconds(1000));  // 10000 cycles at 10 kHz
  const bool ended_early = returned.load();
  // SIGTERM's path: a drive that never answered was never enabled, so the run ends at once
  // (no controlled stop to carry out) instead of waiting for samples that never come.
  const auto stop_requested = std::chrono::steady_clock::now();
  stop.store(true);
  runner.join();
  const double stop_s =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - stop_requested).count();
  manager.stop();
  EXPECT_FALSE(ended_early) << "the daemon ended on its own";
  EXPECT_LT(stop_s, 0.5) << "the stop took " << stop_s << " s";
  EXPECT_EQ(summary.stop_reason, "stopped");
  EXPECT_EQ(summary.loop.closed_cycles, 0u);
  EXPECT_EQ(summary.loop.fresh_cycles, 0u);

  bool waiting = false;
  for (const auto& m : manager.messages()) {
    EXPECT_FALSE(has(m.text, "READY=1")) << "READY=1 without a drive: " << m.text;
    EXPECT_FALSE(has(m.text, "the drive answers")) << m.text;
    if (has(m.text, "STATUS=starting: waiting for the drive")) waiting = true;
  }
  EXPECT_TRUE(waiting) << "STATUS= says the daemon waits for the drive";
}

}  // namespace
}  // namespace stagectl
