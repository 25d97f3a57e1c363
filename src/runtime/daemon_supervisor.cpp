// The supervising thread's poll while the loop runs (daemon_supervisor.hpp).

#include "daemon_supervisor.hpp"

#include <spdlog/spdlog.h>
#include <systemd/sd-daemon.h>

#include <algorithm>

#include "daemon_control.hpp"
#include "daemon_motion.hpp"
#include "daemon_reload.hpp"
#include "daemon_state.hpp"
#include "daemon_trace.hpp"
#include "stagectl/os/signals.hpp"

namespace stagectl {

namespace {

// The learning thread stalls when it consumes nothing for this long while the loop produces:
// learning then stops with that cause and the loop runs on the last θ.
constexpr auto kLearningStall = std::chrono::seconds(2);

}  // namespace

ReadinessGate::Stage ReadinessGate::judge(const RtCounters& c) {
  const std::uint64_t fresh = c.fresh_cycles - last_.fresh_cycles;
  const std::uint64_t cycles = c.iterations - last_.iterations;
  const std::uint64_t overruns = c.overruns - last_.overruns;
  const std::uint64_t missed = c.missed_cycles - last_.missed_cycles;
  last_ = c;
  if (stage_ == Stage::kReady) return stage_;
  if (fresh == 0) {
    good_ = 0;
    stage_ = Stage::kWaitingForDrive;
  } else if (overruns > 0 || (timer_ && 2 * missed > cycles)) {
    good_ = 0;
    stage_ = Stage::kCheckingDeadlines;
  } else {
    good_ += fresh;
    stage_ = good_ >= required_ ? Stage::kReady : Stage::kCheckingDeadlines;
  }
  return stage_;
}

DaemonSupervisor::DaemonSupervisor(Daemon::Impl& d)
    : d_(d),
      config_(d.options.config),
      readiness_(static_cast<std::uint64_t>(std::max<std::int64_t>(d.options.ready_cycles, 1)),
                 d.options.config.loop.clock == LoopParams::Clock::kTimer, d.stats->counters()) {
  // The watchdog is fed only when, over the last interval, the loop ran, the drive answered
  // (fresh samples) and, in the timer clock, the loop closed at least half of its periods
  // without a run of overruns: a loop that runs but has lost its drive or its deadlines is not
  // healthy, and systemd should see it.
  watchdog_ = d.options.systemd_notify && sd_watchdog_enabled(0, &watchdog_usec_) > 0;
  // READY=1 waits for the drive and for the loop's deadlines (ReadinessGate); STATUS= says
  // which of the two it waits for meanwhile.
  if (d.options.systemd_notify) {
    sd_notify(0, "STATUS=starting: waiting for the drive's encoder frames");
  }
  ping_every_ = std::chrono::microseconds(watchdog_ ? static_cast<std::int64_t>(watchdog_usec_ / 2)
                                                    : 100'000);
  poll_ = std::min<std::chrono::microseconds>(ping_every_, std::chrono::milliseconds(20));
  periods_per_ping_ = std::chrono::duration<double>(ping_every_).count() * config_.loop.rate_hz;
  last_judged_ = d.stats->counters();
  last_ping_ = Clock::now();
  // The PLL's lock and loss edges, logged here from the loop's counters (never on the loop).
  pll_ = config_.loop.clock == LoopParams::Clock::kTimer &&
         config_.loop.clock_sync == LoopParams::ClockSync::kPll;
  seen_hups_ = hup_count();
  consumed_since_ = Clock::now();
}

void DaemonSupervisor::poll(Clock::time_point now) {
  tick_features(now);
  take_sighup();
  escalate_learning_divergence();
  watch_learning_stall(now);
  report_readiness();
  feed_watchdog(now);
  log_new_trip();
  log_pll_edges();
  report_safe_state();
}

void DaemonSupervisor::stopping() {
  if (d_.options.systemd_notify) sd_notify(0, "STOPPING=1");
}

void DaemonSupervisor::tick_features(Clock::time_point now) {
  d_.control->tick(now);
  d_.state->tick(now);
  d_.reload->tick(now);
  d_.trace->tick(now);
  d_.motion->tick(now);
}

void DaemonSupervisor::take_sighup() {
  if (const std::uint32_t hups = hup_count(); hups != seen_hups_) {
    seen_hups_ = hups;
    d_.reload->on_sighup();  // a reload of the configuration file (docs/reload.md)
  }
}

void DaemonSupervisor::escalate_learning_divergence() {
  if (!escalated_divergence_ && d_.worker->diverged() &&
      config_.safety.on_learning_divergence == SafetyParams::LearningDivergence::kStop) {
    escalated_divergence_ = true;
    d_.loop->request_fault(SafetyCause::kLearningDiverged);  // category 1: a controlled stop
  }
}

void DaemonSupervisor::watch_learning_stall(Clock::time_point now) {
  const std::uint64_t consumed = d_.worker->consumed().load(std::memory_order_acquire);
  const std::uint64_t produced = d_.stats->learning_samples.load(std::memory_order_acquire);
  if (consumed != last_consumed_ || produced == consumed) {
    last_consumed_ = consumed;
    consumed_since_ = now;
  } else if (!stall_reported_ && now - consumed_since_ > kLearningStall) {
    stall_reported_ = true;
    d_.worker->request_freeze("the learning thread stalled (nothing consumed for 2 s)");
    spdlog::error("learning thread stalled: {} samples waiting; learning stops, the loop runs on",
                  produced - consumed);
  }
}

void DaemonSupervisor::report_readiness() {
  const ReadinessGate::Stage stage = readiness_.judge(d_.stats->counters());
  if (stage == reported_stage_) return;
  reported_stage_ = stage;
  if (stage == ReadinessGate::Stage::kReady) {
    spdlog::info("ready: the drive answers and the loop kept its deadlines for {} cycles",
                 d_.options.ready_cycles);
  }
  if (d_.options.systemd_notify) {
    const bool safe_now = d_.stats->safe_state.load(std::memory_order_relaxed);
    sd_notify(0, stage == ReadinessGate::Stage::kWaitingForDrive
                     ? "STATUS=starting: waiting for the drive's encoder frames"
                 : stage == ReadinessGate::Stage::kCheckingDeadlines
                     ? "STATUS=starting: the drive answers; checking the loop's deadlines"
                 : safe_now ? "READY=1\nSTATUS=safe state: waiting for the clear command"
                            : "READY=1\nSTATUS=loop running");
    reported_safe_ = safe_now;
  }
}

void DaemonSupervisor::feed_watchdog(Clock::time_point now) {
  if (!watchdog_ || now - last_ping_ < ping_every_) return;
  const RtCounters c = d_.stats->counters();
  const std::uint64_t fresh = c.fresh_cycles - last_judged_.fresh_cycles;
  bool healthy = c.iterations != last_judged_.iterations && fresh > 0;
  if (config_.loop.clock == LoopParams::Clock::kTimer) {
    healthy = healthy && static_cast<double>(fresh) >= 0.5 * periods_per_ping_ &&
              c.overruns - last_judged_.overruns <
                  static_cast<std::uint64_t>(config_.safety.max_consecutive_overruns);
  }
  if (healthy) sd_notify(0, "WATCHDOG=1");
  last_judged_ = c;
  last_ping_ = now;
}

void DaemonSupervisor::log_new_trip() {
  const std::uint64_t trips = d_.stats->safety_trips.load(std::memory_order_acquire);
  if (trips == logged_trips_) return;
  logged_trips_ = trips;
  const auto cause =
      static_cast<SafetyCause>(d_.stats->safety_cause.load(std::memory_order_relaxed));
  spdlog::error("safety trip: cause={} (category {}) cycle={} value={} {}",
                safety_cause_name(cause), static_cast<int>(stop_category(cause)),
                d_.stats->safety_trip_cycle.load(std::memory_order_relaxed),
                d_.stats->safety_trip_value.load(std::memory_order_relaxed),
                safety_cause_unit(cause));
}

void DaemonSupervisor::log_pll_edges() {
  if (!pll_) return;
  const std::uint64_t locks = d_.stats->pll_locks.load(std::memory_order_relaxed);
  const std::uint64_t losses = d_.stats->pll_losses.load(std::memory_order_relaxed);
  const auto error = d_.stats->pll_phase_error_ns.load(std::memory_order_relaxed);
  const double ppm = d_.stats->pll_period_ppm.load(std::memory_order_relaxed);
  // systemd's STATUS= shows the clock sync too (the safe state's STATUS= replaces it).
  const bool edge = losses != logged_losses_ || locks != logged_locks_;
  if (losses != logged_losses_) {
    logged_losses_ = losses;
    spdlog::warn("clock sync: lost the drive's clock (loss {}); holding over at period {:+.1f} ppm",
                 losses, ppm);
  }
  if (locks != logged_locks_) {
    logged_locks_ = locks;
    spdlog::info("clock sync: {} to the drive (lock {}): phase error {} ns, period {:+.1f} ppm",
                 locks == 1 ? "locked" : "re-locked", locks, error, ppm);
  }
  if (edge && d_.options.systemd_notify && reported_stage_ == ReadinessGate::Stage::kReady &&
      !d_.stats->safe_state.load(std::memory_order_relaxed)) {
    const auto state = static_cast<PllState>(d_.stats->pll_state.load(std::memory_order_relaxed));
    sd_notify(0, state == PllState::kLocked ? "STATUS=loop running, clock sync locked"
                                            : "STATUS=loop running, clock sync lost");
  }
}

void DaemonSupervisor::report_safe_state() {
  const bool safe = d_.stats->safe_state.load(std::memory_order_relaxed);
  if (d_.options.systemd_notify && safe != reported_safe_ &&
      reported_stage_ == ReadinessGate::Stage::kReady) {
    sd_notify(0, safe ? "STATUS=safe state: waiting for the clear command" : "STATUS=loop running");
    reported_safe_ = safe;
  }
}

}  // namespace stagectl
