#include "stagectl/os/realtime.hpp"

#include <pthread.h>
#include <sched.h>
#include <sys/mman.h>
#include <sys/prctl.h>
#include <sys/resource.h>
#include <time.h>

#include <cerrno>
#include <cstring>
#include <sstream>

namespace stagectl {

namespace {

std::string errno_text(int error) {
  return std::string(std::strerror(error));
}

std::string memlock_limit_text() {
  rlimit limit{};
  if (getrlimit(RLIMIT_MEMLOCK, &limit) != 0) return "unknown";
  if (limit.rlim_cur == RLIM_INFINITY) return "unlimited";
  return std::to_string(limit.rlim_cur / 1024) + " KiB";
}

std::string rtprio_limit_text() {
  rlimit limit{};
  if (getrlimit(RLIMIT_RTPRIO, &limit) != 0) return "unknown";
  if (limit.rlim_cur == RLIM_INFINITY) return "unlimited";
  return std::to_string(limit.rlim_cur);
}

// Touches the stack the loop will use so that its pages are resident (and, after mlockall,
// locked) before the first cycle: a page fault in the cycle costs tens of microseconds.
__attribute__((noinline)) void prefault_stack(std::size_t bytes) {
  constexpr std::size_t kChunk = 4096;
  unsigned char buffer[kChunk];
  for (std::size_t i = 0; i < kChunk; i += 64) buffer[i] = 0;
  asm volatile("" : : "r"(&buffer[0]) : "memory");  // keep the writes
  if (bytes > kChunk) prefault_stack(bytes - kChunk);
}

}  // namespace

bool RealtimeReport::all_ok() const {
  for (const auto& step : steps)
    if (!step.ok) return false;
  return true;
}

std::vector<std::string> RealtimeReport::failures() const {
  std::vector<std::string> out;
  for (const auto& step : steps) {
    if (!step.ok) out.push_back(step.what + ": " + step.message + "; fix: " + step.fix);
  }
  return out;
}

std::string RealtimeReport::describe() const {
  std::ostringstream out;
  for (const auto& step : steps) {
    if (step.ok) {
      out << "ok: " << step.what << "\n";
    } else {
      out << "FAILED: " << step.what << " (" << step.message << "); fix: " << step.fix << "\n";
    }
  }
  return out.str();
}

RealtimeStep lock_process_memory() {
  RealtimeStep step;
  step.what = "mlockall(MCL_CURRENT | MCL_FUTURE)";
  if (mlockall(MCL_CURRENT | MCL_FUTURE) == 0) {
    step.ok = true;
    return step;
  }
  step.error = errno;
  step.message = errno_text(step.error) + ", RLIMIT_MEMLOCK " + memlock_limit_text();
  step.fix =
      "raise the locked-memory limit: LimitMEMLOCK=infinity in the systemd unit, or "
      "'ulimit -l unlimited' / a memlock line in /etc/security/limits.conf, or run with "
      "CAP_IPC_LOCK";
  return step;
}

RealtimeReport apply_thread_realtime(const ThreadRealtimeRequest& request) {
  RealtimeReport report;
  if (!request.name.empty()) {
    const std::string name = request.name.substr(0, 15);
    pthread_setname_np(pthread_self(), name.c_str());
  }
  if (request.cpu >= 0) {
    RealtimeStep step;
    step.what = "CPU affinity " + std::to_string(request.cpu);
    cpu_set_t set;
    CPU_ZERO(&set);
    if (request.cpu >= CPU_SETSIZE) {
      step.error = EINVAL;
      step.message = "CPU index beyond CPU_SETSIZE";
    } else {
      CPU_SET(static_cast<std::size_t>(request.cpu), &set);
      const int rc = pthread_setaffinity_np(pthread_self(), sizeof(set), &set);
      step.ok = rc == 0;
      step.error = rc;
      if (rc != 0) step.message = errno_text(rc);
    }
    if (!step.ok) {
      step.fix =
          "set loop.cpu to a CPU this process may use (see 'taskset -p $$' and the unit's "
          "CPUAffinity=), or -1 for no affinity";
    }
    report.steps.push_back(step);
  }
  if (request.cpu < 0 && request.avoid_cpu >= 0 && request.avoid_cpu < CPU_SETSIZE) {
    RealtimeStep step;
    step.what = "CPU affinity: all but " + std::to_string(request.avoid_cpu);
    cpu_set_t set;
    CPU_ZERO(&set);
    int rc = pthread_getaffinity_np(pthread_self(), sizeof(set), &set);
    if (rc == 0) {
      CPU_CLR(static_cast<std::size_t>(request.avoid_cpu), &set);
      if (CPU_COUNT(&set) == 0) {
        rc = EINVAL;
        step.message = "it is the only CPU this thread may use";
      } else {
        rc = pthread_setaffinity_np(pthread_self(), sizeof(set), &set);
      }
    }
    step.ok = rc == 0;
    step.error = rc;
    if (rc != 0) {
      if (step.message.empty()) step.message = errno_text(rc);
      step.fix = "allow this process a CPU besides loop.cpu (the unit's CPUAffinity=)";
    }
    report.steps.push_back(step);
  }
  if (request.priority > 0) {
    RealtimeStep step;
    step.what = "SCHED_FIFO priority " + std::to_string(request.priority);
    sched_param param{};
    param.sched_priority = request.priority;
    const int rc = pthread_setschedparam(pthread_self(), SCHED_FIFO, &param);
    step.ok = rc == 0;
    step.error = rc;
    if (rc != 0) {
      step.message = errno_text(rc) + ", RLIMIT_RTPRIO " + rtprio_limit_text();
      step.fix = rc == EINVAL
                     ? "use a priority in 1.." + std::to_string(sched_get_priority_max(SCHED_FIFO))
                     : "allow real-time priority: LimitRTPRIO=" + std::to_string(request.priority) +
                           " in the systemd unit, an rtprio line in /etc/security/limits.conf, "
                           "or CAP_SYS_NICE; or set loop.priority: 0 for SCHED_OTHER";
    }
    report.steps.push_back(step);
  }
  if (request.priority <= 0 && request.timer_slack_ns > 0) {
    RealtimeStep step;
    step.what = "timer slack " + std::to_string(request.timer_slack_ns) + " ns";
    step.ok = prctl(PR_SET_TIMERSLACK, request.timer_slack_ns, 0, 0, 0) == 0;
    if (!step.ok) {
      step.error = errno;
      step.message = errno_text(step.error);
      step.fix = "none needed: the thread wakes with the default slack (up to 50 us late)";
    }
    report.steps.push_back(step);
  }
  if (request.prefault_stack_bytes > 0) {
    prefault_stack(request.prefault_stack_bytes);
    RealtimeStep step;
    step.what = "stack prefault " + std::to_string(request.prefault_stack_bytes / 1024) + " KiB";
    step.ok = true;
    report.steps.push_back(step);
  }
  return report;
}

void enforce_realtime(const RealtimeReport& report, bool require, const std::string& context) {
  if (!require || report.all_ok()) return;
  std::string message = context + ": real-time set-up failed and loop.require_realtime is true:";
  for (const auto& failure : report.failures()) message += "\n  " + failure;
  throw RealtimeError(message);
}

std::int64_t monotonic_ns() noexcept {
  timespec ts{};
  clock_gettime(CLOCK_MONOTONIC, &ts);
  return static_cast<std::int64_t>(ts.tv_sec) * 1'000'000'000 + ts.tv_nsec;
}

void sleep_until_ns(std::int64_t deadline_ns) noexcept {
  timespec ts{};
  ts.tv_sec = static_cast<time_t>(deadline_ns / 1'000'000'000);
  ts.tv_nsec = static_cast<long>(deadline_ns % 1'000'000'000);
  while (clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &ts, nullptr) == EINTR) {
  }
}

std::int64_t periods_to_skip(std::int64_t next_deadline_ns, std::int64_t now_ns,
                             std::int64_t period_ns) noexcept {
  if (now_ns < next_deadline_ns) return 0;
  // Deadlines next, next + T, ... up to now have all passed: skip them, keep the first future
  // one. A cycle that ends exactly on a deadline also skips it (it cannot be served on time).
  return (now_ns - next_deadline_ns) / period_ns + 1;
}

std::int64_t next_grid_deadline(std::int64_t now_ns, std::int64_t period_ns,
                                std::int64_t offset_ns) noexcept {
  std::int64_t offset = offset_ns % period_ns;
  if (offset < 0) offset += period_ns;
  const std::int64_t base = now_ns - offset;
  return (base / period_ns + 1) * period_ns + offset;
}

PeriodicTimer::PeriodicTimer(std::int64_t period_ns) : period_ns_(period_ns) {
  if (period_ns <= 0) throw std::invalid_argument("PeriodicTimer: period must be > 0");
}

void PeriodicTimer::start(std::int64_t first_deadline_ns) noexcept {
  next_deadline_ns_ = first_deadline_ns;
  index_ = 0;
  overruns_ = 0;
  skipped_ = 0;
}

TimerTick PeriodicTimer::wait_next() noexcept {
  TimerTick tick;
  const std::int64_t now = monotonic_ns();
  // Tolerate a wake-up slightly behind: only deadlines more than half a period gone are
  // skipped, so that a cycle that ended a few µs late still serves its next deadline (late).
  const std::int64_t skip = periods_to_skip(next_deadline_ns_ + period_ns_ / 2, now, period_ns_);
  if (now > next_deadline_ns_) ++overruns_;  // the previous cycle ran past this deadline
  if (skip > 0) {
    skipped_ += static_cast<std::uint64_t>(skip);
    next_deadline_ns_ += skip * period_ns_;
    index_ += skip;
  }
  tick.skipped = skip;
  sleep_until_ns(next_deadline_ns_);
  tick.index = index_;
  tick.deadline_ns = next_deadline_ns_;
  tick.wake_ns = monotonic_ns();
  next_deadline_ns_ += period_ns_;
  ++index_;
  return tick;
}

}  // namespace stagectl
