#pragma once
// Real-time set-up of a thread (SCHED_FIFO priority, CPU affinity, a prefaulted stack), of the
// process (mlockall), the monotonic clock, and a periodic timer on absolute deadlines.
// Set-up runs from_non_rt, before the loop starts (it allocates, formats messages, may throw);
// monotonic_ns and PeriodicTimer::wait_next are the only calls made from_rt.

#include <cstdint>
#include <stdexcept>
#include <string>
#include <vector>

namespace stagectl {

class RealtimeError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

// One set-up step and its outcome. `fix` says how to make it succeed next time.
struct RealtimeStep {
  std::string what;  // "SCHED_FIFO priority 80", "mlockall", "CPU affinity 1", ...
  bool ok = false;
  int error = 0;  // errno
  std::string message;
  std::string fix;
};

struct RealtimeReport {
  std::vector<RealtimeStep> steps;
  bool all_ok() const;
  // One line per step: "ok: ..." or "FAILED: ... (errno text); fix: ...".
  std::string describe() const;
  std::vector<std::string> failures() const;
};

// Process-wide: mlockall(MCL_CURRENT | MCL_FUTURE). Call once, before the threads start.
RealtimeStep lock_process_memory();

struct ThreadRealtimeRequest {
  int priority = 0;  // SCHED_FIFO priority 1..99; 0: SCHED_OTHER (nothing to do)
  int cpu = -1;      // -1: no affinity
  std::size_t prefault_stack_bytes = 256 * 1024;
  std::string name;  // thread name (pthread_setname_np, ≤ 15 chars)
  // prctl(PR_SET_TIMERSLACK) for a SCHED_OTHER thread [ns]; 0: leave it. The kernel's default
  // slack of 50 µs lets a SCHED_OTHER clock_nanosleep wake up to 50 µs late, half a 10 kHz
  // period (SCHED_FIFO threads have no slack, so it is not set for them).
  unsigned long timer_slack_ns = 1;
  // With cpu = -1: every CPU the thread may use but this one (-1: none kept out). The loop's
  // helpers keep off the loop's CPU, so that their system calls do not delay its wake-up (a
  // kernel without full preemption finishes a call before it switches) nor evict its cache.
  // A failed step (reported) when that CPU is the only one allowed; the mask is then kept.
  int avoid_cpu = -1;
};

// For the calling thread: name, affinity, scheduling policy, stack prefault. Never throws; each
// requested step appears in the report.
RealtimeReport apply_thread_realtime(const ThreadRealtimeRequest& request);

// Throws RealtimeError listing every failure when `require` is set and something failed.
void enforce_realtime(const RealtimeReport& report, bool require, const std::string& context);

// CLOCK_MONOTONIC in nanoseconds. Real-time safe (vDSO, no system call on x86-64).
std::int64_t monotonic_ns() noexcept;
// Sleeps until the absolute CLOCK_MONOTONIC time (retries on EINTR). Real-time safe; any thread
// (the loop through PeriodicTimer, the emulator, the learning worker's idle wait).
void sleep_until_ns(std::int64_t deadline_ns) noexcept;

struct TimerTick {
  std::int64_t index = 0;        // deadline index since start (skipped periods included)
  std::int64_t deadline_ns = 0;  // the absolute deadline this wake-up was for
  std::int64_t wake_ns = 0;      // when the thread actually ran
  std::int64_t skipped = 0;      // periods skipped before this tick (overrun)
};

// Absolute-deadline periodic timer: clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME). If the
// previous cycle ran past one or more later deadlines, those periods are skipped (counted in
// overruns) and the next deadline is the first one still in the future: an overrun is never
// caught up in a burst of back-to-back cycles.
// Thread contract: one thread owns a timer (the loop's, from_rt, or a real-time emulator's);
// overruns() may be read from any thread afterwards.
class PeriodicTimer {
 public:
  explicit PeriodicTimer(std::int64_t period_ns);
  void start(std::int64_t first_deadline_ns) noexcept;
  TimerTick wait_next() noexcept;
  // The next deadline, absolute, instead of the last one plus the period (a phase-locked
  // loop's deadlines, control/clock_pll.hpp). Called between wait_next calls; the overrun and
  // skip accounting of the next wait_next applies to it (skips in whole periods).
  void set_next_deadline(std::int64_t deadline_ns) noexcept { next_deadline_ns_ = deadline_ns; }
  std::int64_t next_deadline_ns() const noexcept { return next_deadline_ns_; }
  std::int64_t period_ns() const noexcept { return period_ns_; }
  // Cycles that ended after the next deadline; the periods skipped because of them.
  std::uint64_t overruns() const noexcept { return overruns_; }
  std::uint64_t skipped_periods() const noexcept { return skipped_; }  // periods dropped

 private:
  std::int64_t period_ns_;
  std::int64_t next_deadline_ns_ = 0;
  std::int64_t index_ = 0;
  std::uint64_t overruns_ = 0;
  std::uint64_t skipped_ = 0;
};

// The first deadline after now_ns on the grid n·period + offset of CLOCK_MONOTONIC. Processes
// and threads that start their timers on the same grid keep a fixed phase to each other (the
// daemon's ticks at offset 0, a real-time emulator's a quarter period earlier).
std::int64_t next_grid_deadline(std::int64_t now_ns, std::int64_t period_ns,
                                std::int64_t offset_ns) noexcept;

// The deadline arithmetic of PeriodicTimer::wait_next, pure (for tests): given the deadline
// just served and the time the cycle finished, the number of deadlines to skip so that the
// next one is in the future.
std::int64_t periods_to_skip(std::int64_t next_deadline_ns, std::int64_t now_ns,
                             std::int64_t period_ns) noexcept;

}  // namespace stagectl
