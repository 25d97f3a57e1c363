// The systemd watchdog is judged, not fed blindly: the daemon sends WATCHDOG=1 only while the
// loop runs and the drive answers. Here the daemon talks to a fake service manager (a Unix
// datagram socket named by NOTIFY_SOCKET, with WATCHDOG_USEC and WATCHDOG_PID set as systemd
// sets them): while the embedded drive answers, pings arrive every half interval; once the drive
// falls silent (the loop keeps running, in the safe state) they stop.

#include <gtest/gtest.h>
#include <sys/socket.h>
#include <sys/un.h>
#include <unistd.h>

#include <atomic>
#include <chrono>
#include <cstdlib>
#include <cstring>
#include <string>
#include <thread>
#include <vector>

#include "stagectl/io/config_loader.hpp"
#include "stagectl/runtime/daemon.hpp"
#include "support/daemon_fixture.hpp"

namespace stagectl {
namespace {

TEST(RuntimeWatchdog, PingsOnlyWhileTheDriveAnswers) {
  const std::string path = "/tmp/stagectl-notify-" + std::to_string(getpid());
  const int fd = socket(AF_UNIX, SOCK_DGRAM | SOCK_CLOEXEC, 0);
  ASSERT_GE(fd, 0);
  sockaddr_un address{};
  address.sun_family = AF_UNIX;
  std::strncpy(address.sun_path, path.c_str(), sizeof(address.sun_path) - 1);
  unlink(path.c_str());
  ASSERT_EQ(bind(fd, reinterpret_cast<const sockaddr*>(&address), sizeof(address)), 0);
  timeval timeout{0, 20'000};
  setsockopt(fd, SOL_SOCKET, SO_RCVTIMEO, &timeout, sizeof(timeout));
  setenv("NOTIFY_SOCKET", path.c_str(), 1);
  setenv("WATCHDOG_USEC", "200000", 1);  // pings judged every 0.1 s
  setenv("WATCHDOG_PID", std::to_string(getpid()).c_str(), 1);

  DaemonOptions o = test::three_body_lockstep();
  o.config.learning.enabled = false;
  o.config.safety.peer_timeout_s = 0.3;
  o.systemd_notify = true;
  o.run_forever = true;  // no profile: hold where the stage is
  o.emulator_resend_timeout_s = 0.005;
  Daemon daemon(o);
  std::atomic<bool> stop{false};
  std::vector<std::chrono::steady_clock::time_point> pings;  // when each WATCHDOG=1 came
  std::atomic<int> ping_count{0};
  std::atomic<bool> listening{true};
  std::thread listener([&] {
    char buffer[512];
    while (listening.load()) {
      const ssize_t n = recv(fd, buffer, sizeof(buffer) - 1, 0);
      if (n <= 0) continue;
      buffer[n] = '\0';
      if (std::strstr(buffer, "WATCHDOG=1")) {
        pings.push_back(std::chrono::steady_clock::now());
        ping_count.fetch_add(1);
      }
    }
  });
  // Healthy until five pings came (0.5 s; counted from the pings, not from the start, which a
  // sanitizer build or a busy machine makes slow), then the drive falls silent for 1.2 s.
  std::chrono::steady_clock::time_point fault_at;
  std::thread operator_thread([&] {
    for (int i = 0; i < 1000 && ping_count.load() < 5; ++i) {
      std::this_thread::sleep_for(std::chrono::milliseconds(10));
    }
    fault_at = std::chrono::steady_clock::now();
    daemon.emulator()->request_fault();
    std::this_thread::sleep_for(std::chrono::milliseconds(1200));
    stop = true;
  });
  const DaemonSummary d = daemon.run(stop);
  operator_thread.join();
  listening = false;
  listener.join();
  close(fd);
  unlink(path.c_str());
  unsetenv("NOTIFY_SOCKET");
  unsetenv("WATCHDOG_USEC");
  unsetenv("WATCHDOG_PID");

  EXPECT_EQ(d.safety_cause, SafetyCause::kPeerLost);
  int before = 0, after = 0;
  for (const auto& when : pings) {
    const double t = std::chrono::duration<double>(when - fault_at).count();
    if (t < 0.0) ++before;
    // The judgement looks back one half interval (0.1 s) and runs every 20 ms: a ping up to
    // ~0.15 s after the fault may still have judged healthy cycles. 0.4 s leaves a busy
    // machine's scheduling delays room, and the 0.8 s after it eight intervals without a ping.
    if (t > 0.4) ++after;
  }
  EXPECT_GE(before, 5) << "a healthy loop with an answering drive is pinged every 0.1 s";
  EXPECT_EQ(after, 0) << "a loop whose drive is silent must not feed the watchdog";
}

}  // namespace
}  // namespace stagectl
