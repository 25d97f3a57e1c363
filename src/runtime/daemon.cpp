#include "stagectl/runtime/daemon.hpp"

#include <systemd/sd-daemon.h>

#include <chrono>
#include <cmath>
#include <future>
#include <stdexcept>
#include <thread>

#include "stagectl/can/linux/socketcan.hpp"
#include "stagectl/config/derived.hpp"
#include "stagectl/can/linux/virtual_bus.hpp"
#include "stagectl/io/json.hpp"
#include "stagectl/runtime/learning_worker.hpp"
#include "stagectl/os/signals.hpp"

namespace stagectl {

struct Daemon::Impl {
  DaemonOptions options;
  SetpointSchedule schedule;
  std::unique_ptr<ServoController> servo;
  std::unique_ptr<SafetyMonitor> safety;
  std::unique_ptr<SpscRing<RtSample>> ring;
  std::unique_ptr<TripleBuffer<Theta>> theta;
  std::unique_ptr<RtStats> stats;
  std::unique_ptr<VirtualBus> bus;
  std::unique_ptr<CanTransport> transport;
  std::unique_ptr<CanTransport> emulator_transport;
  std::unique_ptr<EmulatorCore> emulator_core;
  std::unique_ptr<EmulatorRunner> emulator_runner;
  std::unique_ptr<LearningWorker> worker;
  std::unique_ptr<RtLoop> loop;
  bool virtual_bus = false;
  bool learning = false;
  Theta theta_initial{};
};

Daemon::Daemon(DaemonOptions options) : impl_(std::make_unique<Impl>()) {
  Impl& d = *impl_;
  d.options = std::move(options);
  const ControllerConfig& config = d.options.config;
  const double ts = config.loop.sample_time();
  d.virtual_bus = config.can.interface == "virtual";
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

  d.schedule = SetpointSchedule(d.options.profile.value_or(ProfileSpec{}), config.trajectory);
  d.servo = std::make_unique<ServoController>(config.feedback, config.feedforward, d.schedule, ts);
  d.safety = std::make_unique<SafetyMonitor>(safety_limits_from_config(config));
  d.ring = std::make_unique<SpscRing<RtSample>>(
      static_cast<std::size_t>(config.learning_thread.ring_capacity));
  d.theta_initial = config.feedforward.theta;
  d.theta = std::make_unique<TripleBuffer<Theta>>(d.theta_initial);
  d.stats = std::make_unique<RtStats>();

  d.learning = config.learning.enabled;
  std::unique_ptr<Learner> learner;
  if (d.learning) {
    learner = std::make_unique<Learner>(
        config.learning, config.feedback,
        FeedforwardParams{config.feedforward.mass, config.feedforward.damping, d.theta_initial,
                          config.feedforward.time_advance_samples},
        ts, &d.schedule);
  }
  // The publication period in samples, as `stagectl sim` computes it.
  const auto publish_every = static_cast<std::int64_t>(
      std::max(1.0, std::round(config.loop.rate_hz / config.learning.publish_hz)));
  d.worker = std::make_unique<LearningWorker>(std::move(learner), d.schedule, *d.ring, *d.theta,
                                              *d.stats, publish_every);
  d.worker->set_max_cycle_gap(
      static_cast<std::int64_t>(std::round(config.learning.horizon * config.loop.rate_hz)));

  if (d.virtual_bus) {
    d.bus = std::make_unique<VirtualBus>();
    d.transport = d.bus->open_endpoint({encoder_id(node)}, 1024);
    d.emulator_transport = d.bus->open_endpoint({actuator_id(node)}, 1024);
    EmulatorSettings es;
    es.node_id = config.can.node_id;
    es.fd = config.can.fd;
    es.scaling = FrameScaling{config.encoder.counts_per_meter, config.actuator.newton_per_count};
    es.sample_time = ts;
    // Lockstep when the drive is the time master; otherwise a drive on its own clock.
    es.lockstep = config.loop.clock == LoopParams::Clock::kEncoder;
    es.fault_after_cycles = d.options.emulator_fault_after_cycles;
    es.fault = d.options.emulator_fault;
    es.resend_timeout_s = d.options.emulator_resend_timeout_s;
    if (d.options.pace_emulator_by_learner) {
      es.pace_consumed = &d.worker->consumed();
      es.pace_produced = &d.stats->closed_cycles;
    }
    d.emulator_core = std::make_unique<EmulatorCore>(*d.options.plant, es);
    d.emulator_runner = std::make_unique<EmulatorRunner>(*d.emulator_core, *d.emulator_transport);
  } else {
    SocketCanOptions so;
    so.interface = config.can.interface;
    so.fd = config.can.fd;
    so.receive_ids = {encoder_id(node)};
    d.transport = std::make_unique<SocketCanTransport>(so);
  }

  RtLoopSettings ls = rt_loop_settings(config, d.schedule.duration(), d.options.tail_s,
                                       d.options.run_forever || !d.options.profile);
  ls.shutdown_frames = d.options.shutdown_frames;
  d.loop = std::make_unique<RtLoop>(ls, *d.servo, *d.safety, *d.transport, *d.ring, *d.theta,
                                    *d.stats, d.theta_initial);
}

Daemon::~Daemon() = default;

const RtStats& Daemon::rt_stats() const {
  return *impl_->stats;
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
      if (d.options.apply_realtime && config.learning_thread.priority > 0) {
        apply_thread_realtime(
            ThreadRealtimeRequest{config.learning_thread.priority, -1, 0, "stagectl-learn"});
      } else {
        apply_thread_realtime(ThreadRealtimeRequest{0, -1, 0, "stagectl-learn"});
      }
      d.worker->run(rt_done);
    });
    if (d.emulator_runner) {
      emu_thread = std::thread([&] {
        // The embedded drive stands for hardware: with a real-time loop it gets a real-time
        // priority just below the loop's (no affinity: it should not share the loop's CPU).
        const int priority =
            d.options.apply_realtime && config.loop.priority > 1 ? config.loop.priority - 1 : 0;
        apply_thread_realtime(ThreadRealtimeRequest{priority, -1, 64 * 1024, "stagectl-emu"});
        d.emulator_runner->run(&emulator_stop);
      });
    }
  }
  go.store(true, std::memory_order_release);

  // Supervision: systemd readiness and watchdog (only while the loop makes progress).
  std::uint64_t watchdog_usec = 0;
  const bool watchdog = d.options.systemd_notify && sd_watchdog_enabled(0, &watchdog_usec) > 0;
  if (d.options.systemd_notify) sd_notify(0, "READY=1\nSTATUS=loop running");
  const auto ping_every =
      std::chrono::microseconds(watchdog ? static_cast<std::int64_t>(watchdog_usec / 2) : 100'000);
  const auto poll = std::min<std::chrono::microseconds>(ping_every, std::chrono::milliseconds(20));
  std::uint64_t last_iterations = 0;
  auto last_ping = std::chrono::steady_clock::now();
  bool reported_safe = false;
  while (!rt_done.load(std::memory_order_acquire)) {
    std::this_thread::sleep_for(poll);
    const auto now = std::chrono::steady_clock::now();
    if (watchdog && now - last_ping >= ping_every) {
      const std::uint64_t iterations = d.stats->cycles.load(std::memory_order_relaxed);
      if (iterations != last_iterations) sd_notify(0, "WATCHDOG=1");
      last_iterations = iterations;
      last_ping = now;
    }
    const bool safe = d.stats->safe_state.load(std::memory_order_relaxed);
    if (d.options.systemd_notify && safe != reported_safe) {
      sd_notify(0, safe ? "STATUS=safe state" : "STATUS=loop running");
      reported_safe = safe;
    }
  }
  if (d.options.systemd_notify) sd_notify(0, "STOPPING=1");
  rt_thread.join();
  learn_thread.join();
  emulator_stop.store(true, std::memory_order_relaxed);
  if (emu_thread.joinable()) emu_thread.join();

  // Summary (every thread has stopped: plain reads).
  const RtStats& s = *d.stats;
  summary.wall_s =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - wall_start).count();
  summary.stop_reason = stop.load() ? "stopped" : "profile_done";
  summary.iterations = s.cycles.load();
  summary.closed_cycles = s.closed_cycles.load();
  summary.safe_cycles = s.safe_cycles.load();
  summary.missed_cycles = s.missed_cycles.load();
  summary.overruns = s.overruns.load();
  summary.skipped_periods = s.skipped_periods.load();
  summary.stale_frames = s.stale_frames.load();
  summary.ignored_frames = s.ignored_frames.load();
  summary.retransmits = s.retransmits.load();
  summary.tx_queue_full = s.tx_queue_full.load();
  summary.tx_errors = s.tx_errors.load();
  summary.shutdown_frames = s.shutdown_frames.load();
  summary.last_cycle = s.last_cycle.load();
  summary.simulated_s = static_cast<double>(summary.last_cycle + 1) * config.loop.sample_time();
  summary.histograms = {{"wake_latency_ns", s.wake_latency_ns.summary()},
                        {"compute_ns", s.compute_ns.summary()},
                        {"frame_age_ns", s.frame_age_ns.summary()},
                        {"sequence_gap", s.sequence_gap.summary()}};
  summary.encoder_frames = d.loop->classifier().counters();
  summary.transport = d.transport->counters();
  summary.safe_state = d.safety->safe_state();
  summary.safety_cause = d.safety->last_trip().cause;
  summary.safety_trips = d.safety->trips();
  summary.safety_trip_cycle = d.safety->last_trip().cycle;
  summary.safety_trip_value = d.safety->last_trip().value;
  summary.learning_enabled = d.learning;
  summary.theta_initial = d.theta_initial;
  summary.theta = d.learning ? d.worker->last_published() : d.theta_initial;
  summary.theta_learner = d.worker->learner() ? d.worker->learner()->theta() : d.theta_initial;
  if (d.worker->learner()) summary.learner_status = d.worker->learner()->status();
  summary.learning_samples = d.worker->stats().samples;
  summary.publications = d.worker->stats().publications;
  summary.ring_overflows = d.ring->overflows();
  summary.ring_gaps = d.worker->stats().gaps;
  summary.lost_samples = d.worker->stats().lost_samples;
  summary.cycle_gaps = d.worker->stats().cycle_gaps;
  summary.learner_max_lag_cycles = d.worker->stats().max_lag_cycles;
  summary.learner_mean_lag_cycles = d.worker->stats().mean_lag_cycles;
  summary.learning_events = d.worker->events();
  summary.metrics = d.worker->metrics();
  if (d.emulator_runner) {
    summary.emulator = d.emulator_runner->counters();
    summary.theta_optimal = theta_optimal(*d.options.plant, config.feedforward.mass,
                                          config.feedforward.damping, config.loop.sample_time());
  }
  return summary;
}

namespace {

void write_theta(JsonWriter& json, std::string_view key, const Theta& theta) {
  json.begin_object(key);
  for (std::size_t i = 0; i < kBasisCount; ++i) json.value(kBasisNames[i], theta[i]);
  json.end_object();
}

void write_stats(JsonWriter& json, std::string_view key, const ErrorStats& stats) {
  json.begin_object(key)
      .value("rms", stats.rms)
      .value("peak", stats.peak)
      .value("samples", static_cast<unsigned long long>(stats.samples))
      .end_object();
}

unsigned long long u(std::uint64_t v) {
  return static_cast<unsigned long long>(v);
}

}  // namespace

std::string daemon_summary_json(const DaemonSummary& s, const ControllerConfig& config) {
  JsonWriter json;
  json.begin_object();
  json.value("stop_reason", s.stop_reason);
  json.value("config", config.source);
  json.value("interface", config.can.interface);
  json.value("clock", config.loop.clock == LoopParams::Clock::kEncoder ? "encoder" : "timer");
  json.value("rate_hz", config.loop.rate_hz);
  json.value("wall_s", s.wall_s);
  json.value("simulated_s", s.simulated_s);
  json.value("realtime_factor", s.wall_s > 0.0 ? s.simulated_s / s.wall_s : 0.0);
  json.value("cycles", u(s.closed_cycles));
  json.value("moves", s.metrics.moves);
  json.value("last_cycle", static_cast<long long>(s.last_cycle));
  json.begin_object("loop")
      .value("iterations", u(s.iterations))
      .value("closed_cycles", u(s.closed_cycles))
      .value("safe_cycles", u(s.safe_cycles))
      .value("missed_cycles", u(s.missed_cycles))
      .value("overruns", u(s.overruns))
      .value("skipped_periods", u(s.skipped_periods))
      .end_object();
  json.value("overruns", u(s.overruns));
  json.begin_object("histograms");
  for (const auto& h : s.histograms) {
    json.begin_object(h.name)
        .value("count", u(h.summary.count))
        .value("mean", h.summary.mean)
        .value("p50", h.summary.p50)
        .value("p99", h.summary.p99)
        .value("p999", h.summary.p999)
        .value("max", h.summary.max)
        .end_object();
  }
  json.end_object();
  json.begin_object("frames");
  json.begin_object("encoder")
      .value("ok", u(s.encoder_frames.ok))
      .value("wrong_length", u(s.encoder_frames.wrong_length))
      .value("wrong_flags", u(s.encoder_frames.wrong_flags))
      .value("reserved_bits", u(s.encoder_frames.reserved_bits))
      .value("sequence_jump", u(s.encoder_frames.sequence_jump))
      .value("duplicate", u(s.encoder_frames.duplicate))
      .value("other_id", u(s.encoder_frames.other_id))
      .value("stale", u(s.stale_frames))
      .value("ignored", u(s.ignored_frames))
      .end_object();
  json.begin_object("actuator")
      .value("retransmits", u(s.retransmits))
      .value("tx_queue_full", u(s.tx_queue_full))
      .value("tx_errors", u(s.tx_errors))
      .value("shutdown_frames", u(s.shutdown_frames))
      .end_object();
  json.begin_object("transport")
      .value("tx_frames", u(s.transport.tx_frames))
      .value("tx_queue_full", u(s.transport.tx_queue_full))
      .value("tx_errors", u(s.transport.tx_errors))
      .value("rx_frames", u(s.transport.rx_frames))
      .value("rx_errors", u(s.transport.rx_errors))
      .value("rx_dropped", u(s.transport.rx_dropped))
      .value("error_frames", u(s.transport.error_frames))
      .value("bus_off", u(s.transport.bus_off))
      .value("error_passive", u(s.transport.error_passive))
      .value("controller_problems", u(s.transport.controller_problems))
      .end_object();
  json.end_object();
  json.begin_object("safety")
      .value("state", s.safe_state ? "safe" : "operational")
      .value("cause", safety_cause_name(s.safety_cause))
      .value("trips", u(s.safety_trips))
      .value("trip_cycle", static_cast<long long>(s.safety_trip_cycle))
      .value("trip_value", s.safety_trip_value)
      .end_object();
  write_theta(json, "theta", s.theta);
  write_theta(json, "theta_learner", s.theta_learner);
  write_theta(json, "theta_initial", s.theta_initial);
  if (s.theta_optimal) {
    json.begin_object("theta_optimal")
        .value("velocity", s.theta_optimal->velocity)
        .value("acceleration", s.theta_optimal->acceleration)
        .value("jerk", s.theta_optimal->jerk)
        .value("snap", s.theta_optimal->snap)
        .end_object();
  }
  json.begin_object("error");  // the daemon's measured error r − y_measured [m]
  write_stats(json, "first10", s.metrics.first10);
  write_stats(json, "last10", s.metrics.last10);
  write_stats(json, "all", s.metrics.all_moves);  // the key `stagectl sim` uses
  json.value("moves", s.metrics.moves);
  json.end_object();
  json.begin_object("settle")
      .value("p2p_last100", s.metrics.settle_p2p_last100)
      .value("ma5ms_last100", s.metrics.settle_ma5ms_last100)
      .end_object();
  json.begin_object("learning")
      .value("enabled", s.learning_enabled)
      .value("samples", u(s.learning_samples))
      .value("publications", u(s.publications))
      .value("ring_overflows", u(s.ring_overflows))
      .value("ring_gaps", u(s.ring_gaps))
      .value("lost_samples", u(s.lost_samples))
      .value("cycle_gaps", u(s.cycle_gaps))
      .value("max_lag_cycles", static_cast<long long>(s.learner_max_lag_cycles))
      .value("mean_lag_cycles", s.learner_mean_lag_cycles)
      .value("frozen", s.learner_status.frozen)
      .value("updates", u(s.learner_status.updates))
      .value("window_restarts", u(s.learner_status.window_restarts));
  json.begin_array("events");
  for (const auto& e : s.learning_events) {
    json.begin_object().value("t", e.t).value("event", learner_event_name(e.event)).end_object();
  }
  json.end_array();
  json.end_object();
  if (s.emulator) {
    const EmulatorCounters& e = *s.emulator;
    json.begin_object("emulator")
        .value("cycles", u(e.cycles))
        .value("encoder_frames", u(e.encoder_frames))
        .value("actuator_frames", u(e.actuator_frames))
        .value("actuator_stale", u(e.actuator_stale))
        .value("actuator_rejected", u(e.actuator_rejected))
        .value("resends", u(e.resends))
        .value("disabled_cycles", u(e.disabled_cycles))
        .value("faults_injected", u(e.faults_injected))
        .value("last_force_counts", static_cast<long long>(e.last_force_counts))
        .value("last_enable", e.last_enable)
        .end_object();
  }
  json.begin_object("realtime").value("ok", s.realtime.all_ok());
  json.begin_array("failures");
  for (const auto& f : s.realtime.failures()) json.begin_object().value("step", f).end_object();
  json.end_array();
  json.end_object();
  json.end_object();
  return json.str();
}

}  // namespace stagectl
