#include "stagectl/runtime/daemon.hpp"

#include <spdlog/spdlog.h>
#include <systemd/sd-daemon.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <future>
#include <mutex>
#include <nlohmann/json.hpp>
#include <stdexcept>
#include <thread>

#include "daemon_control.hpp"
#include "daemon_impl.hpp"
#include "daemon_motion.hpp"
#include "daemon_reload.hpp"
#include "daemon_state.hpp"
#include "daemon_trace.hpp"
#include "stagectl/can/linux/link_info.hpp"
#include "stagectl/can/linux/socketcan.hpp"
#include "stagectl/can/linux/split_transport.hpp"
#include "stagectl/can/linux/virtual_bus.hpp"
#include "stagectl/config/derived.hpp"
#include "stagectl/io/summary_json.hpp"
#include "stagectl/io/travel_check.hpp"
#include "stagectl/os/signals.hpp"
#include "stagectl/session/theta_optimal.hpp"

namespace stagectl {

namespace {

// The interface each direction uses and the config key that chose it.
CanLinkUse tx_link(const CanParams& can) {
  if (can.tx_interface.empty()) return {"can.interface", can.interface};
  return {"can.tx_interface", can.tx_interface};
}
CanLinkUse rx_link(const CanParams& can) {
  if (can.rx_interface.empty()) return {"can.interface", can.interface};
  return {"can.rx_interface", can.rx_interface};
}

// Lockstep with the embedded drive, unpaced: the loop waits for each θ publication at its
// sample count (RtLoop::set_lockstep_handover), so runs reproduce bit for bit. Paced, the run is
// interactive and cannot be reproduced anyway. A drive in another process (stagectl-emu over
// vcan) takes θ as it comes too: under User-Mode Linux every wait for the learning thread costs
// a timer tick or more, and whole 20 ms readiness windows passed without a sample.
bool handover_by_sample_count(const DaemonOptions& o) {
  return o.config.loop.clock == LoopParams::Clock::kEncoder &&
         in_process_interface(o.config.can.interface) && o.emulator_lockstep_rate_hz <= 0.0;
}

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
  Stage judge(const RtCounters& c) {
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

 private:
  std::uint64_t required_;
  bool timer_;
  RtCounters last_;
  std::uint64_t good_ = 0;
  Stage stage_ = Stage::kWaitingForDrive;
};

}  // namespace

Daemon::Daemon(DaemonOptions options) : impl_(std::make_unique<Impl>()) {
  Impl& d = *impl_;
  d.options = std::move(options);
  const ControllerConfig& config = d.options.config;
  const double ts = config.loop.sample_time();
  d.virtual_bus = config.can.interface == "virtual";
  const CanLinkUse tx = tx_link(config.can);
  const CanLinkUse rx = rx_link(config.can);
  d.tx_interface = tx.interface;
  d.rx_interface = rx.interface;
  // The in-process buses carry both directions or neither: a real interface cannot reach the
  // embedded emulator.
  for (const CanLinkUse& use : {tx, rx}) {
    if (in_process_interface(use.interface) != d.virtual_bus) {
      const std::string fix =
          "the in-process bus (virtual) carries both directions or neither; "
          "leave " +
          use.key + " empty or name real interfaces only";
      throw std::invalid_argument(use.key + " is '" + use.interface + "' but can.interface is '" +
                                  config.can.interface + "': " + fix);
    }
  }
  if (d.options.emulator_lockstep_rate_hz > 0.0 &&
      !(d.virtual_bus && config.loop.clock == LoopParams::Clock::kEncoder)) {
    throw std::invalid_argument(
        "pacing (--pace realtime) is for the embedded emulator in lockstep: it needs "
        "can.interface: virtual and loop.clock: encoder (with loop.clock: timer the emulator "
        "already runs in real time on its own clock)");
  }
  if (d.virtual_bus && !d.options.plant) {
    throw std::invalid_argument(
        "can.interface is 'virtual': the embedded emulator needs a plant (--plant P.yaml)");
  }
  const std::uint32_t node = checked_node_id(config.can.node_id);
  check_counts_per_meter(config.encoder.counts_per_meter);
  check_newton_per_count(config.actuator.newton_per_count);
  if (config.learning_thread.ring_capacity < 16) {
    throw std::invalid_argument("learning_thread.ring_capacity must be ≥ 16");
  }

  // The persisted θ first: the loop and the learner start from it (docs/state.md).
  d.state = std::make_unique<DaemonState>(*this, d);
  const bool run_forever = d.options.run_forever || !d.options.profile;
  {
    // The schedule's duration is known only once it is built: build it twice (cheap, start-up).
    const SetpointSchedule schedule(d.options.profile.value_or(ProfileSpec{}), config.trajectory);
    SessionOptions so;
    so.end_cycle = run_end_cycle(config, schedule.duration(), d.options.tail_s, run_forever);
    so.has_profile = d.options.profile.has_value();
    if (d.options.nominal_profile) so.nominal_profile = &*d.options.nominal_profile;
    // The loaded θ in place of feedforward.theta, for the session only (the session keeps no
    // reference to the configuration; the running configuration stays as the file says).
    ControllerConfig session_config = config;
    if (d.state->initial_theta()) session_config.feedforward.theta = *d.state->initial_theta();
    d.session = std::make_unique<ServoSession>(session_config,
                                               d.options.profile.value_or(ProfileSpec{}), so);
  }
  // Every target and every controlled stop begun during a move inside limits.position.
  if (d.options.profile) {
    check_profile_travel(config, d.session->schedule(), d.options.profile_source);
  }
  d.commands = std::make_unique<SpscRing<LoopRequest>>(64);
  d.ring = std::make_unique<SpscRing<RtSample>>(
      static_cast<std::size_t>(config.learning_thread.ring_capacity));
  d.theta =
      std::make_unique<TripleBuffer<ThetaTarget>>(ThetaTarget{d.session->plan().theta_initial, 0});
  d.stats = std::make_unique<RtStats>();
  d.worker = std::make_unique<LearningWorker>(d.session->learning(), *d.ring, *d.theta, *d.stats);

  if (d.virtual_bus) {
    d.bus = std::make_unique<VirtualBus>();
    if (tx.interface != rx.interface) {
      // A bus per direction (can.tx_interface: virtual1): actuator frames on `bus`, encoder
      // frames on `bus_rx`. Each side's tx endpoint filters on its own identifier, which it
      // never receives back: only error frames reach it.
      d.bus_rx = std::make_unique<VirtualBus>();
      auto split = std::make_unique<SplitTransport>(d.bus->open_endpoint({actuator_id(node)}),
                                                    d.bus_rx->open_endpoint({encoder_id(node)}));
      d.split = split.get();
      d.transport = std::move(split);
      d.emulator_transport = std::make_unique<SplitTransport>(
          d.bus_rx->open_endpoint({encoder_id(node)}), d.bus->open_endpoint({actuator_id(node)}));
    } else {
      d.transport = d.bus->open_endpoint({encoder_id(node)}, 1024);
      d.emulator_transport = d.bus->open_endpoint({actuator_id(node)}, 1024);
    }
    EmulatorSettings es;
    es.node_id = config.can.node_id;
    es.fd = config.can.fd;
    es.scaling = frame_scaling(config);
    es.sample_time = ts;
    // Lockstep when the drive is the time master; otherwise a drive on its own clock.
    es.lockstep = config.loop.clock == LoopParams::Clock::kEncoder;
    es.fault_after_cycles = d.options.emulator_fault_after_cycles;
    es.fault = d.options.emulator_fault;
    es.resend_timeout_s = d.options.emulator_resend_timeout_s;
    es.command_timeout_cycles = config.drive.command_timeout_cycles;
    es.clock_ppm = d.options.emulator_clock_ppm;
    es.lockstep_max_rate_hz = d.options.emulator_lockstep_rate_hz;
    // The in-process bus carries frames in zero time, so this adds nothing; it is the rule
    // `stagectl sim` and stagectl-emu apply, kept in one place (config/derived.hpp).
    d.emulator_core = std::make_unique<EmulatorCore>(
        with_transport_delay(*d.options.plant, d.options.config), es);
    d.emulator_runner = std::make_unique<EmulatorRunner>(*d.emulator_core, *d.emulator_transport);
  } else {
    // The bit timing first: a socket on a bus at the wrong rate opens fine and then sees only
    // error frames. The daemon checks, it never sets (docs/service.md, "Bit rates").
    CanTimingConfig timing;
    timing.bitrate = config.can.bitrate;
    timing.data_bitrate = config.can.data_bitrate;
    timing.fd = config.can.fd;
    timing.brs = config.can.brs;
    verify_can_links(
        timing, {tx, rx}, [](const std::string& line) { spdlog::info("CAN link: {}", line); },
        d.options.link_query);
    SocketCanOptions so;
    so.interface = rx.interface;
    so.fd = config.can.fd;
    so.receive_ids = {encoder_id(node)};
    if (tx.interface == rx.interface) {
      d.transport = std::make_unique<SocketCanTransport>(so);
    } else {
      SocketCanOptions tx_options = so;
      tx_options.interface = tx.interface;
      // The tx socket is read only for the tx bus's error frames (SplitTransport::rt_send);
      // filtering on our own actuator identifier, which a raw socket never receives back,
      // keeps the encoder frames (and anything else) away from it.
      tx_options.receive_ids = {actuator_id(node)};
      auto split =
          std::make_unique<SplitTransport>(std::make_unique<SocketCanTransport>(tx_options),
                                           std::make_unique<SocketCanTransport>(so));
      d.split = split.get();
      d.transport = std::move(split);
      spdlog::info("two buses: actuator frames on {} ({}), encoder frames on {} ({})", tx.interface,
                   tx.key, rx.interface, rx.key);
    }
  }

  RtLoopSettings ls = rt_loop_settings(config);
  ls.shutdown_frames = d.options.shutdown_frames;
  d.loop = std::make_unique<RtLoop>(ls, d.session->loop(), *d.transport, *d.ring, *d.theta,
                                    *d.commands, *d.stats);
  if (config.loop.clock == LoopParams::Clock::kEncoder) {
    // Lockstep: θ and the metrics a function of the sample count alone, as in `stagectl sim`
    // (docs/daemon.md, "The cycle contract"). Paced, the run is interactive (an operator's
    // commands come at moments of the wall clock, so it cannot be reproduced anyway): the loop
    // takes θ as with the timer clock, as it comes, and only the ring's guard stays, so that
    // a learning thread descheduled on a loaded machine delays no cycle.
    d.loop->set_lockstep_handover(&d.worker->consumed(),
                                  d.session->plan().learning && handover_by_sample_count(d.options)
                                      ? d.session->plan().publish_every
                                      : 0);
  }

  d.reload = std::make_unique<DaemonReload>(*this, d);

  d.trace = std::make_unique<DaemonTrace>(d);

  d.motion = std::make_unique<DaemonMotion>(*this, d);

  d.control = std::make_unique<DaemonControl>(*this, d);  // last: it serves the others
}

Daemon::Impl::~Impl() = default;
Daemon::~Daemon() = default;

bool Daemon::command(LoopCommand command) {
  const std::lock_guard<std::mutex> lock(impl_->command_mutex);
  return impl_->commands->rt_push(command);
}

const RtStats& Daemon::loop_stats() const {
  return *impl_->stats;
}
CanTransport& Daemon::loop_transport_for_test() {
  return *impl_->transport;
}
EmulatorRunner* Daemon::emulator() {
  return impl_->emulator_runner.get();
}
const DaemonOptions& Daemon::options() const {
  return impl_->options;
}

DaemonSummary Daemon::run(const std::atomic<bool>& stop) {
  Impl& d = *impl_;
  const ControllerConfig& config = d.options.config;
  DaemonSummary summary;
  const auto wall_start = std::chrono::steady_clock::now();

  // Process-wide first: lock memory before the threads' stacks exist.
  const bool realtime_requested =
      d.options.apply_realtime && (config.loop.priority > 0 || config.loop.require_realtime);
  if (realtime_requested) summary.realtime.steps.push_back(lock_process_memory());
  if (d.options.apply_realtime && config.loop.cpu >= 0) {
    // Every thread but the loop keeps off loop.cpu: this one first, so that the threads it
    // starts inherit the mask (the loop's own thread then takes loop.cpu). The kernel here
    // does not preempt a task in kernel mode (PREEMPT_NONE; Debian's kernel: voluntary only):
    // any task's system call on the loop's CPU delays the loop's wake-up until the call
    // returns (a status client and a shell on that CPU: ~20 wake-ups a second later than a
    // period; with the process and its clients off it, 2; docs/performance.md). Not a set-up
    // failure when loop.cpu is the only CPU allowed (nothing can keep off it then): a warning.
    ThreadRealtimeRequest helpers;
    helpers.prefault_stack_bytes = 0;
    helpers.timer_slack_ns = 0;
    helpers.avoid_cpu = config.loop.cpu;
    for (const RealtimeStep& step : apply_thread_realtime(helpers).steps) {
      if (step.ok) {
        summary.realtime.steps.push_back(step);
      } else {
        spdlog::warn("real-time set-up: {}: {}: the loop shares its CPU with the other threads",
                     step.what, step.message);
      }
    }
  }

  std::atomic<bool> go{false};
  std::atomic<bool> abort{false};
  std::atomic<bool> rt_done{false};
  std::atomic<bool> emulator_stop{false};
  std::promise<RealtimeReport> rt_report_promise;
  auto rt_report_future = rt_report_promise.get_future();

  std::thread rt_thread, learn_thread, emu_thread;
  {
    SignalBlock block;  // the threads inherit a mask without our signals
    rt_thread = std::thread([&] {
      RealtimeReport report;
      if (d.options.apply_realtime) {
        report = apply_thread_realtime(ThreadRealtimeRequest{config.loop.priority, config.loop.cpu,
                                                             256 * 1024, "stagectl-rt"});
      } else {
        // Name and a 1 ns timer slack only (the deadlines of a SCHED_OTHER loop would otherwise
        // be served up to 50 µs late); nothing to report.
        apply_thread_realtime(ThreadRealtimeRequest{0, -1, 0, "stagectl-rt"});
      }
      rt_report_promise.set_value(report);
      while (!go.load(std::memory_order_acquire) && !abort.load(std::memory_order_acquire)) {
        sleep_until_ns(monotonic_ns() + 1'000'000);
      }
      if (!abort.load(std::memory_order_acquire)) d.loop->rt_run(stop);
      rt_done.store(true, std::memory_order_release);
    });
  }
  RealtimeReport rt_report = rt_report_future.get();
  for (auto& step : rt_report.steps) summary.realtime.steps.push_back(step);
  if (d.options.on_realtime_report) d.options.on_realtime_report(summary.realtime);
  try {
    enforce_realtime(summary.realtime, config.loop.require_realtime, "stagectld");
  } catch (...) {
    abort.store(true, std::memory_order_release);
    rt_thread.join();
    throw;
  }
  {
    SignalBlock block;
    learn_thread = std::thread([&] {
      ThreadRealtimeRequest request;
      request.priority =
          d.options.apply_realtime ? std::max(0, config.learning_thread.priority) : 0;
      request.prefault_stack_bytes = 0;
      request.name = "stagectl-learn";
      apply_thread_realtime(request);
      // Time-scale separation (van Keulen, Oomen, Heemels, Sec. 3.4): θ moves over seconds, so a
      // learning thread that wakes every millisecond and takes the ten samples queued costs
      // the learning nothing and a tenth of the wake-ups of one per sample (its CPU share at
      // 10 kHz was 4.5-5.7 % at 100 µs, docs/performance.md). At most a quarter of the ring's
      // span (1.6 s by default), so that the ring never fills while it sleeps. In unpaced
      // lockstep the loop waits for each publication (RtLoop::set_lockstep_handover): there the
      // thread's wake-up latency sets the pace of a learning run, so it sleeps 100 µs.
      const double ring_span_ns =
          static_cast<double>(config.learning_thread.ring_capacity) / config.loop.rate_hz * 1e9;
      const std::int64_t idle_ns =
          config.loop.clock == LoopParams::Clock::kEncoder && d.session->plan().learning &&
                  handover_by_sample_count(d.options)
              ? 100'000
              : std::min<std::int64_t>(1'000'000, std::llround(0.25 * ring_span_ns));
      d.worker->run(rt_done, idle_ns);
    });
    if (d.emulator_runner) {
      emu_thread = std::thread([&] {
        // The embedded drive stands for hardware: with a real-time loop it gets a real-time
        // priority just below the loop's (and, like every thread but the loop, keeps off
        // loop.cpu).
        ThreadRealtimeRequest request;
        request.priority =
            d.options.apply_realtime && config.loop.priority > 1 ? config.loop.priority - 1 : 0;
        request.prefault_stack_bytes = 64 * 1024;
        request.name = "stagectl-emu";
        apply_thread_realtime(request);
        d.emulator_runner->run(&emulator_stop);
      });
    }
  }
  try {
    d.state->begin();
    d.reload->begin();
    d.trace->begin();
    d.motion->begin();
    d.control->begin();
  } catch (...) {
    // Nothing moved yet: the loop never ran. Stop the threads and report the start-up failure.
    abort.store(true, std::memory_order_release);
    rt_thread.join();
    learn_thread.join();
    emulator_stop.store(true, std::memory_order_relaxed);
    if (emu_thread.joinable()) emu_thread.join();
    throw;
  }
  go.store(true, std::memory_order_release);

  // Supervision: systemd readiness and watchdog. The watchdog is fed only when, over the last
  // interval, the loop ran, the drive answered (fresh samples) and, in the timer clock, the
  // loop closed at least half of its periods without a run of overruns: a loop that runs but
  // has lost its drive or its deadlines is not healthy, and systemd should see it.
  std::uint64_t watchdog_usec = 0;
  const bool watchdog = d.options.systemd_notify && sd_watchdog_enabled(0, &watchdog_usec) > 0;
  // READY=1 waits for the drive and for the loop's deadlines (ReadinessGate); STATUS= says
  // which of the two it waits for meanwhile.
  ReadinessGate readiness(
      static_cast<std::uint64_t>(std::max<std::int64_t>(d.options.ready_cycles, 1)),
      config.loop.clock == LoopParams::Clock::kTimer, d.stats->counters());
  ReadinessGate::Stage reported_stage = ReadinessGate::Stage::kWaitingForDrive;
  if (d.options.systemd_notify) {
    sd_notify(0, "STATUS=starting: waiting for the drive's encoder frames");
  }
  const auto ping_every =
      std::chrono::microseconds(watchdog ? static_cast<std::int64_t>(watchdog_usec / 2) : 100'000);
  const auto poll = std::min<std::chrono::microseconds>(ping_every, std::chrono::milliseconds(20));
  RtCounters last_judged = d.stats->counters();
  auto last_ping = std::chrono::steady_clock::now();
  bool reported_safe = false;
  std::uint64_t logged_trips = 0;
  // The PLL's lock and loss edges, logged here from the loop's counters (never on the loop).
  const bool pll = config.loop.clock == LoopParams::Clock::kTimer &&
                   config.loop.clock_sync == LoopParams::ClockSync::kPll;
  std::uint64_t logged_locks = 0;
  std::uint64_t logged_losses = 0;
  auto log_pll_edges = [&] {
    if (!pll) return;
    const std::uint64_t locks = d.stats->pll_locks.load(std::memory_order_relaxed);
    const std::uint64_t losses = d.stats->pll_losses.load(std::memory_order_relaxed);
    const auto error = d.stats->pll_phase_error_ns.load(std::memory_order_relaxed);
    const double ppm = d.stats->pll_period_ppm.load(std::memory_order_relaxed);
    // systemd's STATUS= shows the clock sync too (the safe state's STATUS= replaces it).
    const bool edge = losses != logged_losses || locks != logged_locks;
    if (losses != logged_losses) {
      logged_losses = losses;
      spdlog::warn(
          "clock sync: lost the drive's clock (loss {}); holding over at period {:+.1f} ppm",
          losses, ppm);
    }
    if (locks != logged_locks) {
      logged_locks = locks;
      spdlog::info("clock sync: {} to the drive (lock {}): phase error {} ns, period {:+.1f} ppm",
                   locks == 1 ? "locked" : "re-locked", locks, error, ppm);
    }
    if (edge && d.options.systemd_notify && reported_stage == ReadinessGate::Stage::kReady &&
        !d.stats->safe_state.load(std::memory_order_relaxed)) {
      const auto state = static_cast<PllState>(d.stats->pll_state.load(std::memory_order_relaxed));
      sd_notify(0, state == PllState::kLocked ? "STATUS=loop running, clock sync locked"
                                              : "STATUS=loop running, clock sync lost");
    }
  };
  // A trip is one log record, written here (never on the loop thread) when it is first seen.
  auto log_new_trip = [&] {
    const std::uint64_t trips = d.stats->safety_trips.load(std::memory_order_acquire);
    if (trips == logged_trips) return;
    logged_trips = trips;
    const auto cause =
        static_cast<SafetyCause>(d.stats->safety_cause.load(std::memory_order_relaxed));
    spdlog::error("safety trip: cause={} (category {}) cycle={} value={} {}",
                  safety_cause_name(cause), static_cast<int>(stop_category(cause)),
                  d.stats->safety_trip_cycle.load(std::memory_order_relaxed),
                  d.stats->safety_trip_value.load(std::memory_order_relaxed),
                  safety_cause_unit(cause));
  };
  const double periods_per_ping =
      std::chrono::duration<double>(ping_every).count() * config.loop.rate_hz;
  std::uint32_t seen_hups = hup_count();
  bool escalated_divergence = false;
  // The learning thread stalls when it consumes nothing for this long while the loop produces:
  // learning then stops with that cause and the loop runs on the last θ.
  constexpr auto kLearningStall = std::chrono::seconds(2);
  std::uint64_t last_consumed = 0;
  auto consumed_since = std::chrono::steady_clock::now();
  bool stall_reported = false;
  while (!rt_done.load(std::memory_order_acquire)) {
    std::this_thread::sleep_for(poll);
    const auto now = std::chrono::steady_clock::now();
    d.control->tick(now);
    d.state->tick(now);
    d.reload->tick(now);
    d.trace->tick(now);
    d.motion->tick(now);
    if (const std::uint32_t hups = hup_count(); hups != seen_hups) {
      seen_hups = hups;
      d.reload->on_sighup();  // a reload of the configuration file (docs/reload.md)
    }
    if (!escalated_divergence && d.worker->diverged() &&
        config.safety.on_learning_divergence == SafetyParams::LearningDivergence::kStop) {
      escalated_divergence = true;
      d.loop->request_fault(SafetyCause::kLearningDiverged);  // category 1: a controlled stop
    }
    const std::uint64_t consumed = d.worker->consumed().load(std::memory_order_acquire);
    const std::uint64_t produced = d.stats->learning_samples.load(std::memory_order_acquire);
    if (consumed != last_consumed || produced == consumed) {
      last_consumed = consumed;
      consumed_since = now;
    } else if (!stall_reported && now - consumed_since > kLearningStall) {
      stall_reported = true;
      d.worker->request_freeze("the learning thread stalled (nothing consumed for 2 s)");
      spdlog::error("learning thread stalled: {} samples waiting; learning stops, the loop runs on",
                    produced - consumed);
    }
    if (const ReadinessGate::Stage stage = readiness.judge(d.stats->counters());
        stage != reported_stage) {
      reported_stage = stage;
      if (stage == ReadinessGate::Stage::kReady) {
        spdlog::info("ready: the drive answers and the loop kept its deadlines for {} cycles",
                     d.options.ready_cycles);
      }
      if (d.options.systemd_notify) {
        const bool safe_now = d.stats->safe_state.load(std::memory_order_relaxed);
        sd_notify(0, stage == ReadinessGate::Stage::kWaitingForDrive
                         ? "STATUS=starting: waiting for the drive's encoder frames"
                     : stage == ReadinessGate::Stage::kCheckingDeadlines
                         ? "STATUS=starting: the drive answers; checking the loop's deadlines"
                     : safe_now ? "READY=1\nSTATUS=safe state: waiting for the clear command"
                                : "READY=1\nSTATUS=loop running");
        reported_safe = safe_now;
      }
    }
    if (watchdog && now - last_ping >= ping_every) {
      const RtCounters c = d.stats->counters();
      const std::uint64_t fresh = c.fresh_cycles - last_judged.fresh_cycles;
      bool healthy = c.iterations != last_judged.iterations && fresh > 0;
      if (config.loop.clock == LoopParams::Clock::kTimer) {
        healthy = healthy && static_cast<double>(fresh) >= 0.5 * periods_per_ping &&
                  c.overruns - last_judged.overruns <
                      static_cast<std::uint64_t>(config.safety.max_consecutive_overruns);
      }
      if (healthy) sd_notify(0, "WATCHDOG=1");
      last_judged = c;
      last_ping = now;
    }
    log_new_trip();
    log_pll_edges();
    const bool safe = d.stats->safe_state.load(std::memory_order_relaxed);
    if (d.options.systemd_notify && safe != reported_safe &&
        reported_stage == ReadinessGate::Stage::kReady) {
      sd_notify(0,
                safe ? "STATUS=safe state: waiting for the clear command" : "STATUS=loop running");
      reported_safe = safe;
    }
  }
  if (d.options.systemd_notify) sd_notify(0, "STOPPING=1");
  rt_thread.join();
  log_new_trip();  // one in the loop's last cycles
  learn_thread.join();
  emulator_stop.store(true, std::memory_order_relaxed);
  if (emu_thread.joinable()) emu_thread.join();

  // Summary (every thread has stopped: plain reads).
  const RtStats& s = *d.stats;
  const SessionLearning& learning = d.session->learning();
  summary.wall_s =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - wall_start).count();
  const SessionLoop& loop_side = d.session->loop();
  summary.machine_state = loop_side.state();
  summary.stop_reason = std::string(run_end_name(loop_side.run_end()));
  if (loop_side.run_end() == RunEnd::kNone) summary.stop_reason = "stopped";
  if (loop_side.safety().last_trip().cause == SafetyCause::kNoDevice) {
    summary.stop_reason = "device_lost";
  }
  if (loop_side.stop_begin_cycle() >= 0) {
    const StopProfile& stop_profile = loop_side.stop_profile();
    summary.stopped_controlled = true;
    summary.stop_begin_position = stop_profile.sample(0.0).position;
    summary.stop_begin_velocity = stop_profile.sample(0.0).velocity;
    summary.stop_rest_position = stop_profile.rest_position();
  }
  summary.loop = s.counters();
  summary.pll_state = static_cast<PllState>(s.pll_state.load());
  summary.pll_phase_error_ns = s.pll_phase_error_ns.load();
  summary.pll_period_ppm = s.pll_period_ppm.load();
  summary.last_cycle = s.last_cycle.load();
  summary.simulated_s = static_cast<double>(summary.last_cycle + 1) * config.loop.sample_time();
  summary.histograms = s.histograms();
  summary.encoder_frames = d.loop->classifier().counters();
  summary.transport = d.transport->counters();
  summary.link_state = d.transport->rt_link_state();
  if (d.split != nullptr) {
    summary.transport_tx =
        DaemonSummary::BusSide{d.tx_interface, d.split->tx_counters(), d.split->tx_link_state()};
    summary.transport_rx =
        DaemonSummary::BusSide{d.rx_interface, d.split->rx_counters(), d.split->rx_link_state()};
  }
  summary.final_position = d.loop->last_measured_position();
  summary.safe_state = loop_side.safety().latched();
  summary.safety_cause = loop_side.safety().last_trip().cause;
  summary.safety_trips = loop_side.safety().trips();
  summary.safety_trip_cycle = loop_side.safety().last_trip().cycle;
  summary.safety_trip_value = loop_side.safety().last_trip().value;
  summary.learning_enabled = learning.learning();
  summary.theta_initial = d.session->plan().theta_initial;
  summary.theta = learning.published();
  summary.theta_learner = learning.learner_theta();
  summary.theta_applied = learning.applied();
  summary.learner_status = learning.learner_status();
  summary.learning = learning.stats();
  summary.ring_overflows = d.ring->overflows();
  summary.learner_lag = d.worker->lag();
  summary.learning_events = learning.events();
  summary.hup_signals = hup_count();
  if (auto fault = d.worker->fault()) summary.learning_fault = *fault;
  summary.metrics = learning.metrics();
  if (d.emulator_runner) {
    summary.emulator = d.emulator_runner->counters();
    summary.theta_optimal =
        basis_theta_optimal(*d.options.plant, config.feedforward, config.loop.sample_time());
  }
  // The control socket first (no request reaches a feature that has ended), then the rest.
  d.control->end(summary);
  d.motion->end(summary);
  d.trace->end(summary);
  d.reload->end(summary);
  d.state->end(summary);
  return summary;
}

std::string daemon_summary_json(const DaemonSummary& s, const ControllerConfig& config) {
  nlohmann::ordered_json j = summary_header_json(config, s.simulated_s, s.wall_s);
  j["stop_reason"] = s.stop_reason;
  j["machine_state"] = machine_state_name(s.machine_state);
  j["interface"] = config.can.interface;
  j["tx_interface"] =
      config.can.tx_interface.empty() ? config.can.interface : config.can.tx_interface;
  j["rx_interface"] =
      config.can.rx_interface.empty() ? config.can.interface : config.can.rx_interface;
  j["clock"] = config.loop.clock == LoopParams::Clock::kEncoder ? "encoder" : "timer";
  j["last_cycle"] = s.last_cycle;
  put_metrics_json(j, s.metrics);  // from the measured error r − y_measured
  put_theta_json(j, "theta", s.theta);
  put_theta_json(j, "theta_learner", s.theta_learner);
  put_theta_json(j, "theta_applied", s.theta_applied);  // the one persisted
  put_theta_json(j, "theta_initial", s.theta_initial);
  if (s.theta_optimal) put_theta_json(j, "theta_optimal", *s.theta_optimal);
  nlohmann::ordered_json& learning = j["learning"] =
      learning_json(s.learning_enabled, config.learning.estimator, s.learner_status, s.learning,
                    s.learning_events);
  learning["excitation"] = excitation_json(s.learner_status, config.learning.learn);
  learning["ring_overflows"] = s.ring_overflows;
  learning["max_lag_cycles"] = s.learner_lag.max_cycles;
  learning["mean_lag_cycles"] = s.learner_lag.mean_cycles;
  learning["fault"] = s.learning_fault.empty() ? nlohmann::ordered_json()
                                               : nlohmann::ordered_json(s.learning_fault);
  j["sighups"] = s.hup_signals;  // each one a reload

  nlohmann::ordered_json& loop = j["loop"] = nlohmann::ordered_json::object();
  s.loop.visit([&](const char* key, std::uint64_t value) { loop[key] = value; });
  {
    const bool timer = config.loop.clock == LoopParams::Clock::kTimer;
    const bool pll = timer && config.loop.clock_sync == LoopParams::ClockSync::kPll;
    j["clock_sync"] = {{"mode", !timer ? "encoder"
                                : pll  ? "pll"
                                       : "free"},
                       {"state", pll ? pll_state_name(s.pll_state) : std::string_view("off")},
                       {"locks", s.loop.pll_locks},
                       {"losses", s.loop.pll_losses},
                       {"phase_error_ns", s.pll_phase_error_ns},
                       {"period_ppm", s.pll_period_ppm},
                       {"sample_slips", s.loop.sample_slips}};
  }
  nlohmann::ordered_json& histograms = j["histograms"] = nlohmann::ordered_json::object();
  for (const auto& h : s.histograms) {
    histograms[h.name] = {{"count", h.summary.count}, {"mean", h.summary.mean},
                          {"p50", h.summary.p50},     {"p99", h.summary.p99},
                          {"p999", h.summary.p999},   {"max", h.summary.max}};
  }
  nlohmann::ordered_json& frames = j["frames"] = nlohmann::ordered_json::object();
  nlohmann::ordered_json& encoder = frames["encoder"] = nlohmann::ordered_json::object();
  s.encoder_frames.visit([&](const char* key, std::uint64_t value) { encoder[key] = value; });
  nlohmann::ordered_json& transport = frames["transport"] = nlohmann::ordered_json::object();
  s.transport.visit([&](const char* key, const auto& value) { transport[key] = value; });
  transport["link_state"] = link_state_name(s.link_state);
  // Two buses: each side alone (the transport object above is their sum).
  auto put_side = [&](const char* key, const std::optional<DaemonSummary::BusSide>& side) {
    if (!side) return;
    nlohmann::ordered_json& o = frames[key] = nlohmann::ordered_json::object();
    o["interface"] = side->interface;
    side->counters.visit([&](const char* name, const auto& value) { o[name] = value; });
    o["link_state"] = link_state_name(side->link_state);
  };
  put_side("transport_tx", s.transport_tx);
  put_side("transport_rx", s.transport_rx);
  j["safety"] = {{"state", s.safe_state ? "safe" : "operational"},
                 {"cause", safety_cause_name(s.safety_cause)},
                 {"trips", s.safety_trips},
                 {"trip_cycle", s.safety_trip_cycle},
                 {"trip_value", s.safety_trip_value},
                 {"trip_value_unit", safety_cause_unit(s.safety_cause)},
                 {"category", static_cast<int>(stop_category(s.safety_cause))}};
  if (s.stopped_controlled) {
    j["stop"] = {{"begin_position_m", s.stop_begin_position},
                 {"begin_velocity_m_per_s", s.stop_begin_velocity},
                 {"rest_position_m", s.stop_rest_position},
                 {"distance_m", s.stop_rest_position - s.stop_begin_position},
                 {"final_measured_position_m", s.final_position}};
  }
  if (s.emulator) {
    nlohmann::ordered_json& emulator = j["emulator"] = nlohmann::ordered_json::object();
    s.emulator->visit([&](const char* key, const auto& value) { emulator[key] = value; });
  }
  j["realtime"] = {{"ok", s.realtime.all_ok()}, {"failures", s.realtime.failures()}};
  {
    auto text_or_null = [](const std::string& t) {
      return t.empty() ? nlohmann::ordered_json() : nlohmann::ordered_json(t);
    };
    const DaemonSummary::StateReport& st = s.state;
    j["state"] = {{"file", text_or_null(st.file)},
                  {"disabled", text_or_null(st.disabled)},
                  {"loaded_from", text_or_null(st.loaded_from)},
                  {"refused", text_or_null(st.refused)},
                  {"moved_aside_to", text_or_null(st.moved_aside_to)},
                  {"saved_to", text_or_null(st.saved_to)},
                  {"saves", st.saves},
                  {"save_error", text_or_null(st.save_error)}};
  }
  return j.dump(2);
}

bool is_hold_profile(const std::string& profile_option) {
  return profile_option.empty() || profile_option == "none";
}

RunProfileChoice choose_run_profile(const std::optional<std::string>& profile_option,
                                    const std::string& run_profile, bool run_forever) {
  RunProfileChoice c;
  if (profile_option && !is_hold_profile(*profile_option)) {
    c.play = *profile_option;
  } else if (!profile_option && !run_forever) {
    c.play = run_profile;
  } else {
    c.nominal = run_profile;
  }
  return c;
}

}  // namespace stagectl
