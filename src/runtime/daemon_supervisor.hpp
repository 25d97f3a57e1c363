#pragma once
// The supervising thread's work while the loop runs (private to src/runtime): the service
// features' ticks, SIGHUP, the learning thread's health, systemd's readiness, status and
// watchdog, and the log records of what the loop's counters show (trips, the PLL's lock and
// loss). One poll is a list of named steps (DaemonSupervisor::poll), as LinuxCNC's
// emcmotController() is. Supervising thread only; never on the loop thread.

#include <chrono>
#include <cstdint>

#include "daemon_impl.hpp"

namespace stagectl {

// systemd readiness: READY=1 once the drive answers and the loop keeps its deadlines for
// `required` consecutive cycles. Judged on the supervising thread from the loop's counters, one
// poll window at a time: a window counts when it had fresh encoder samples, no overrun and, in
// the timer clock, a fresh sample in at least half its cycles (the watchdog's rule); any other
// window starts the count again. Once ready, always ready (the watchdog judges from then on).
class ReadinessGate {
 public:
  enum class Stage { kWaitingForDrive, kCheckingDeadlines, kReady };
  ReadinessGate(std::uint64_t required, bool timer_clock, const RtCounters& start)
      : required_(required), timer_(timer_clock), last_(start) {}
  Stage judge(const RtCounters& c);

 private:
  std::uint64_t required_;
  bool timer_;
  RtCounters last_;
  std::uint64_t good_ = 0;
  Stage stage_ = Stage::kWaitingForDrive;
};

class DaemonSupervisor {
 public:
  using Clock = std::chrono::steady_clock;

  // Reads systemd's watchdog interval and says "starting" (when notifying).
  explicit DaemonSupervisor(Daemon::Impl& d);

  // How long to sleep between polls: at most 20 ms, at most half the watchdog interval.
  std::chrono::microseconds poll_interval() const { return poll_; }

  // One poll while the loop runs.
  void poll(Clock::time_point now);

  // The loop has ended: systemd hears STOPPING=1.
  void stopping();

  // A trip is one log record, written when it is first seen (also after the loop's end, for
  // one in its last cycles).
  void log_new_trip();

 private:
  void tick_features(Clock::time_point now);
  void take_sighup();
  void escalate_learning_divergence();
  void watch_learning_stall(Clock::time_point now);
  void report_readiness();
  void feed_watchdog(Clock::time_point now);
  void log_pll_edges();
  void report_safe_state();

  Daemon::Impl& d_;
  const ControllerConfig& config_;
  std::uint64_t watchdog_usec_ = 0;
  bool watchdog_ = false;
  ReadinessGate readiness_;
  ReadinessGate::Stage reported_stage_ = ReadinessGate::Stage::kWaitingForDrive;
  std::chrono::microseconds ping_every_{};
  std::chrono::microseconds poll_{};
  double periods_per_ping_ = 0.0;
  RtCounters last_judged_{};
  Clock::time_point last_ping_;
  bool reported_safe_ = false;
  std::uint64_t logged_trips_ = 0;
  bool pll_ = false;
  std::uint64_t logged_locks_ = 0;
  std::uint64_t logged_losses_ = 0;
  std::uint32_t seen_hups_ = 0;
  bool escalated_divergence_ = false;
  std::uint64_t last_consumed_ = 0;
  Clock::time_point consumed_since_;
  bool stall_reported_ = false;
};

}  // namespace stagectl
