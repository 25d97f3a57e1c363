#pragma once
// The daemon's moves and profiles on command, planned by the daemon (docs/stops.md, "Commanded
// motion"). Each request is checked here, off the loop thread (the travel check plans hundreds
// of stops), then queued as a LoopRequest; the loop re-checks what is cheap (state, rest
// position, target inside the travel), plans the move itself and answers through RtStats.
// Thread contract: constructed at the end of Daemon's constructor (start-up: may throw, exit 2);
// begin() and tick() on the supervising thread (run()), end() after every thread stopped;
// move_to, play_profile and stop_motion from any non-RT thread (serialised inside).

#include <chrono>
#include <cstdint>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <vector>

#include "daemon_impl.hpp"

namespace stagectl {

class DaemonMotion {
 public:
  DaemonMotion(Daemon& daemon, Daemon::Impl& impl);
  ~DaemonMotion();
  DaemonMotion(const DaemonMotion&) = delete;
  DaemonMotion& operator=(const DaemonMotion&) = delete;

  void begin();                                          // before the loop starts
  void tick(std::chrono::steady_clock::time_point now);  // every supervisor poll
  void end(DaemonSummary& summary);                      // after the threads stopped

  ControlOutcome move_to(double target, std::optional<double> velocity);
  ControlOutcome play_profile(const std::string& path);
  ControlOutcome stop_motion();

  // How long a request waits for the loop's answer (the loop takes one command per cycle and
  // runs a cycle at least every 20 ms, even without frames).
  static constexpr std::chrono::milliseconds kAnswerTimeout{2000};

 private:
  // Why the loop cannot take a move or a profile now (from RtStats), or nothing.
  std::optional<std::string> not_ready() const;
  // Queues `request` (with a fresh tag unless it has one) and waits for the loop's answer: nothing
  // when it was accepted, else the reason. Call with mutex_ held.
  std::optional<std::string> submit(LoopRequest& request);
  std::uint32_t take_tag();  // call with mutex_ held
  std::string refusal_text(CommandRefusal refusal) const;
  std::string outside_travel() const;
  // Frees the commanded schedules the loop answered and no longer uses. Call with mutex_ held.
  void release_schedules();

  Daemon& daemon_;
  Daemon::Impl& d_;
  // The loop's machine settings (fixed at construction): the trajectory bounds the loop plans
  // with, the travel, the start tolerance, whether the run is finite.
  MachineSettings machine_;
  std::string limits_where_;  // where limits.position is set (config file:line)

  std::mutex mutex_;  // one request at a time; schedules_
  std::uint32_t next_tag_ = 1;
  struct HeldSchedule {
    std::uint32_t tag = 0;
    std::unique_ptr<SetpointSchedule> schedule;
  };
  std::vector<HeldSchedule> schedules_;  // handed to the loop, not yet released
};

}  // namespace stagectl
