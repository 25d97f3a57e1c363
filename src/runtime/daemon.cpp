#include "stagectl/runtime/daemon.hpp"

#include <spdlog/spdlog.h>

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
#include "daemon_supervisor.hpp"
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

namespace {

// The process-wide real-time set-up, before any thread of the run exists: memory locked before
// the threads' stacks are, and the CPU mask that keeps every thread but the loop off loop.cpu.
void apply_process_realtime(const DaemonOptions& options, DaemonSummary& summary) {
  const ControllerConfig& config = options.config;
  const bool realtime_requested =
      options.apply_realtime && (config.loop.priority > 0 || config.loop.require_realtime);
  if (realtime_requested) summary.realtime.steps.push_back(lock_process_memory());
  if (!options.apply_realtime || config.loop.cpu < 0) return;
  // This thread first, so that the threads it starts inherit the mask (the loop's own thread
  // then takes loop.cpu). The kernel here does not preempt a task in kernel mode (PREEMPT_NONE;
  // Debian's kernel: voluntary only): any task's system call on the loop's CPU delays the
  // loop's wake-up until the call returns (a status client and a shell on that CPU: ~20
  // wake-ups a second later than a period; with the process and its clients off it, 2;
  // docs/performance.md). Not a set-up failure when loop.cpu is the only CPU allowed (nothing
  // can keep off it then): a warning.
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

}  // namespace

// The run's three threads (the loop, the learning, the embedded drive) and their hand-shakes.
// Started and joined by the supervising thread (Daemon::run); the loop thread waits for go()
// so that nothing moves before the service features have begun.
class Daemon::RunThreads {
 public:
  explicit RunThreads(Daemon::Impl& d) : d_(d), config_(d.options.config) {}
  RunThreads(const RunThreads&) = delete;
  RunThreads& operator=(const RunThreads&) = delete;
  ~RunThreads() { abandon(); }

  // The loop thread, with its real-time set-up; returns that set-up's report.
  RealtimeReport start_loop(const std::atomic<bool>& stop) {
    auto report_future = report_promise_.get_future();
    SignalBlock block;  // the threads inherit a mask without our signals
    rt_thread_ = std::thread([this, &stop] {
      RealtimeReport report;
      if (d_.options.apply_realtime) {
        report = apply_thread_realtime(ThreadRealtimeRequest{
            config_.loop.priority, config_.loop.cpu, 256 * 1024, "stagectl-rt"});
      } else {
        // Name and a 1 ns timer slack only (the deadlines of a SCHED_OTHER loop would otherwise
        // be served up to 50 µs late); nothing to report.
        apply_thread_realtime(ThreadRealtimeRequest{0, -1, 0, "stagectl-rt"});
      }
      report_promise_.set_value(report);
      while (!go_.load(std::memory_order_acquire) && !abort_.load(std::memory_order_acquire)) {
        sleep_until_ns(monotonic_ns() + 1'000'000);
      }
      if (!abort_.load(std::memory_order_acquire)) d_.loop->rt_run(stop);
      rt_done_.store(true, std::memory_order_release);
    });
    return report_future.get();
  }

  // The learning thread and, with the embedded emulator, the drive's.
  void start_learning_and_drive() {
    SignalBlock block;
    learn_thread_ = std::thread([this] {
      ThreadRealtimeRequest request;
      request.priority =
          d_.options.apply_realtime ? std::max(0, config_.learning_thread.priority) : 0;
      request.prefault_stack_bytes = 0;
      request.name = "stagectl-learn";
      apply_thread_realtime(request);
      d_.worker->run(rt_done_, learning_idle_ns());
    });
    if (!d_.emulator_runner) return;
    emu_thread_ = std::thread([this] {
      // The embedded drive stands for hardware: with a real-time loop it gets a real-time
      // priority just below the loop's (and, like every thread but the loop, keeps off
      // loop.cpu).
      ThreadRealtimeRequest request;
      request.priority =
          d_.options.apply_realtime && config_.loop.priority > 1 ? config_.loop.priority - 1 : 0;
      request.prefault_stack_bytes = 64 * 1024;
      request.name = "stagectl-emu";
      apply_thread_realtime(request);
      d_.emulator_runner->run(&emulator_stop_);
    });
  }

  void go() { go_.store(true, std::memory_order_release); }
  bool loop_done() const { return rt_done_.load(std::memory_order_acquire); }

  // After the loop's end: the loop's thread, the trip of its last cycles, then the others.
  void join(DaemonSupervisor& supervisor) {
    rt_thread_.join();
    supervisor.log_new_trip();  // one in the loop's last cycles
    if (learn_thread_.joinable()) learn_thread_.join();
    stop_drive();
  }

  // A start-up failure: nothing moved (the loop never ran); every thread stops.
  void abandon() {
    abort_.store(true, std::memory_order_release);
    if (rt_thread_.joinable()) rt_thread_.join();
    rt_done_.store(true, std::memory_order_release);  // the learning thread's end
    if (learn_thread_.joinable()) learn_thread_.join();
    stop_drive();
  }

 private:
  // Time-scale separation (van Keulen, Oomen, Heemels, Sec. 3.4): θ moves over seconds, so a
  // learning thread that wakes every millisecond and takes the ten samples queued costs the
  // learning nothing and a tenth of the wake-ups of one per sample (its CPU share at 10 kHz
  // was 4.5-5.7 % at 100 µs, docs/performance.md). At most a quarter of the ring's span (1.6 s
  // by default), so that the ring never fills while it sleeps. In unpaced lockstep the loop
  // waits for each publication (RtLoop::set_lockstep_handover): there the thread's wake-up
  // latency sets the pace of a learning run, so it sleeps 100 µs.
  std::int64_t learning_idle_ns() const {
    const double ring_span_ns =
        static_cast<double>(config_.learning_thread.ring_capacity) / config_.loop.rate_hz * 1e9;
    return config_.loop.clock == LoopParams::Clock::kEncoder && d_.session->plan().learning &&
                   handover_by_sample_count(d_.options)
               ? 100'000
               : std::min<std::int64_t>(1'000'000, std::llround(0.25 * ring_span_ns));
  }

  void stop_drive() {
    emulator_stop_.store(true, std::memory_order_relaxed);
    if (emu_thread_.joinable()) emu_thread_.join();
  }

  Daemon::Impl& d_;
  const ControllerConfig& config_;
  std::atomic<bool> go_{false};
  std::atomic<bool> abort_{false};
  std::atomic<bool> rt_done_{false};
  std::atomic<bool> emulator_stop_{false};
  // A member, not start_loop's: the loop thread may still be inside set_value when the
  // supervising thread's get() returns.
  std::promise<RealtimeReport> report_promise_;
  std::thread rt_thread_, learn_thread_, emu_thread_;
};

DaemonSummary Daemon::run(const std::atomic<bool>& stop) {
  Impl& d = *impl_;
  DaemonSummary summary;
  const auto wall_start = std::chrono::steady_clock::now();

  apply_process_realtime(d.options, summary);
  RunThreads threads(d);  // abandons the threads if start-up throws
  const RealtimeReport rt_report = threads.start_loop(stop);
  for (const auto& step : rt_report.steps) summary.realtime.steps.push_back(step);
  if (d.options.on_realtime_report) d.options.on_realtime_report(summary.realtime);
  enforce_realtime(summary.realtime, d.options.config.loop.require_realtime, "stagectld");
  threads.start_learning_and_drive();
  begin_features();
  threads.go();

  DaemonSupervisor supervisor(d);
  while (!threads.loop_done()) {
    std::this_thread::sleep_for(supervisor.poll_interval());
    supervisor.poll(std::chrono::steady_clock::now());
  }
  supervisor.stopping();
  threads.join(supervisor);

  collect_summary(summary);
  summary.wall_s =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - wall_start).count();
  end_features(summary);
  return summary;
}

// Before the loop starts, in this order; a failure leaves nothing moved.
void Daemon::begin_features() {
  Impl& d = *impl_;
  d.state->begin();
  d.reload->begin();
  d.trace->begin();
  d.motion->begin();
  d.control->begin();
}

// The control socket first (no request reaches a feature that has ended), then the rest.
void Daemon::end_features(DaemonSummary& summary) {
  Impl& d = *impl_;
  d.control->end(summary);
  d.motion->end(summary);
  d.trace->end(summary);
  d.reload->end(summary);
  d.state->end(summary);
}

// The run's summary, once every thread has stopped (plain reads).
void Daemon::collect_summary(DaemonSummary& summary) const {
  const Impl& d = *impl_;
  const ControllerConfig& config = d.options.config;
  const RtStats& s = *d.stats;
  const SessionLearning& learning = d.session->learning();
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
