#include "daemon_control.hpp"

#include <spdlog/spdlog.h>

#include <cmath>
#include <cstdlib>
#include <exception>
#include <filesystem>
#include <limits>

#include "daemon_reload.hpp"
#include "daemon_trace.hpp"
#include "stagectl/io/prometheus.hpp"
#include "stagectl/io/summary_json.hpp"
#include "stagectl/learning/listed_bases.hpp"
#include "stagectl/os/atomic_file.hpp"

namespace stagectl {

namespace {

using Json = nlohmann::ordered_json;

// The socket path: the command line's (DaemonOptions::control_socket) over control.socket.
std::string resolve_socket(const DaemonOptions& o) {
  return o.control_socket ? *o.control_socket : o.config.control.socket;
}

// Acquire: the trip that latched a fault state is visible with it (RtLoop::rt_cycle).
MachineState machine_state(const RtStats& s) {
  return static_cast<MachineState>(s.machine_state.load(std::memory_order_acquire));
}

// A histogram in ns is exported in s, the Prometheus base unit; others as they are.
std::pair<std::string, double> exported_name(const std::string& name) {
  const std::string_view ns = "_ns";
  if (name.size() > ns.size() && name.compare(name.size() - ns.size(), ns.size(), ns) == 0) {
    return {name.substr(0, name.size() - ns.size()) + "_seconds", 1e-9};
  }
  return {name, 1.0};
}

// Without `since`, a status window covers the last second of closed cycles.
constexpr double kDefaultWindowSeconds = 1.0;

// The first block of the window: `since`, or the blocks of the last kDefaultWindowSeconds.
std::uint64_t window_start(const RtStats& s, std::optional<std::uint64_t> since,
                           double sample_time) {
  if (since) return *since;
  const auto block_cycles =
      static_cast<double>(s.servo.block_cycles.load(std::memory_order_relaxed));
  const auto blocks =
      static_cast<std::uint64_t>(std::ceil(kDefaultWindowSeconds / (block_cycles * sample_time)));
  const std::uint64_t current = s.servo.current.load().index;
  return current > blocks ? current - blocks : 0;
}

// A number, or null where there is none (no closed cycle yet; an infinite peak).
Json number_or_null(double v, bool valid = true) {
  return valid && std::isfinite(v) ? Json(v) : Json();
}

// The servo of the last closed cycle and a window of blocks (RtStats::servo).
Json servo_json(const RtStats& s, std::optional<std::uint64_t> since, double sample_time) {
  const ServoValues last = s.servo.last.load();
  const ServoWindowRead read = read_servo_window(s.servo, window_start(s, since, sample_time));
  const ServoWindowStats w = window_stats(read.window);
  const bool closed = last.cycle >= 0;
  const std::uint64_t block_cycles = s.servo.block_cycles.load(std::memory_order_relaxed);
  return {{"cycle", last.cycle},
          {"setpoint_m", number_or_null(last.setpoint, closed)},
          {"position_m", number_or_null(last.position, closed)},
          {"error_m", number_or_null(last.error, closed)},
          {"force_n", number_or_null(last.force, closed)},
          {"window",
           {{"since", read.first},
            {"next_since", read.next_since},
            {"complete", read.complete},
            {"block_cycles", block_cycles},
            {"cycles", w.cycles},
            {"seconds", static_cast<double>(w.cycles) * sample_time},
            {"error_rms_m", w.error_rms},
            {"error_peak_m", number_or_null(w.error_peak)},
            {"force_rms_n", w.force_rms},
            {"force_peak_n", number_or_null(w.force_peak)}}}};
}

// The metrics' stage label: STAGECTL_INSTANCE (the unit's instance name, %i, which
// systemd/stagectld@.service sets), else the configuration file's stem.
std::string stage_label(const ControllerConfig& config) {
  const char* instance = std::getenv("STAGECTL_INSTANCE");
  if (instance != nullptr && *instance != '\0') return instance;
  const std::string stem = std::filesystem::path(config.source).stem().string();
  return stem.empty() ? std::string("stagectl") : stem;
}

}  // namespace

DaemonControl::DaemonControl(Daemon& daemon, Daemon::Impl& impl) : daemon_(daemon), d_(impl) {
  ControlHandlers& h = d_.handlers;
  h.add("status", [this](const ControlArgs& a) {
    std::optional<std::uint64_t> since;
    if (a.contains("since")) {
      const double block = a.at("since").get<double>();  // an integer ≥ 0 (the table's check)
      if (block > 1e18) return ControlOutcome::failure("args.since: at most 1e18");
      since = static_cast<std::uint64_t>(block);
    }
    return status(since);
  });
  h.add("enable", [this](const ControlArgs&) { return enable(); });
  h.add("disable", [this](const ControlArgs&) { return disable(); });
  h.add("clear-fault", [this](const ControlArgs&) { return clear_fault(); });
  h.add("metrics", [this](const ControlArgs&) {
    ControlOutcome o;
    o.data["text"] = metrics_text();
    return o;
  });
  socket_path_ = resolve_socket(d_.options);
  if (socket_path_.empty()) return;
  ControlServerOptions so;
  so.path = socket_path_;
  so.group = d_.options.config.control.group;
  so.max_line_bytes = kControlMaxLineBytes;
  so.overlong_reply = format_control_error(nullptr, "request line longer than " +
                                                        std::to_string(kControlMaxLineBytes) +
                                                        " bytes: refused, connection closed");
  so.busy_reply = format_control_error(
      nullptr, "too many clients (" + std::to_string(so.max_clients) + "): try again later");
  so.failed_reply = format_control_error(nullptr, "the request failed inside the daemon");
  try {
    server_ = std::make_unique<ControlServer>(
        std::move(so),
        [this](std::string_view line, const ControlPeer& peer) { return handle(line, peer); });
  } catch (const ControlSocketError& e) {
    throw std::runtime_error(
        std::string(e.what()) +
        "; fix: run where that directory is writable (systemd's RuntimeDirectory=stagectl), "
        "set control.socket to a writable path, pass --socket PATH, or set control.socket: "
        "\"\" for no socket" +
        (d_.options.config.control.group.empty() ? "" : ", or name an existing control.group"));
  }
}

DaemonControl::~DaemonControl() = default;

void DaemonControl::begin() {
  if (server_) {
    server_->start();
    spdlog::info("control socket: {}", socket_path_);
  }
  next_textfile_ = std::chrono::steady_clock::now();
}

void DaemonControl::tick(std::chrono::steady_clock::time_point now) {
  if (d_.options.config.metrics.textfile.empty() || now < next_textfile_) return;
  next_textfile_ = now + std::chrono::duration_cast<std::chrono::steady_clock::duration>(
                             std::chrono::duration<double>(d_.options.config.metrics.interval_s));
  write_textfile();
}

void DaemonControl::end(DaemonSummary&) {
  if (server_) server_->stop();
  // The final counters, so that the last scrape sees the end of the run.
  if (!d_.options.config.metrics.textfile.empty()) write_textfile();
}

void DaemonControl::write_textfile() {
  const std::string& path = d_.options.config.metrics.textfile;
  try {
    write_file_atomic(path, metrics_text());
    if (textfile_failed_) spdlog::info("metrics.textfile: '{}' written again", path);
    textfile_failed_ = false;
  } catch (const std::exception& e) {
    if (!textfile_failed_) spdlog::warn("metrics.textfile: {} (retried every interval)", e.what());
    textfile_failed_ = true;
  }
}

std::string DaemonControl::handle(std::string_view line, const ControlPeer& peer) {
  const ControlParseResult parsed = parse_control_request(line);
  if (!parsed.request) return format_control_error(parsed.id, parsed.error);
  const ControlOutcome outcome = run(*parsed.request);
  const ControlCommandSpec* spec = find_control_command(parsed.request->cmd);
  if (spec != nullptr && spec->audit) audit(*parsed.request, peer, outcome);
  if (!outcome.ok) return format_control_error(parsed.id, outcome.error);
  return format_control_ok(parsed.id, outcome.data);
}

// The audit line of a command that changes something (ControlCommandSpec::audit): who asked
// (the kernel's word for the peer, not the client's), what, and what came of it.
void DaemonControl::audit(const ControlRequest& r, const ControlPeer& peer,
                          const ControlOutcome& outcome) {
  const std::string who = peer.uid
                              ? fmt::format("uid {} (pid {})", *peer.uid, peer.pid ? *peer.pid : -1)
                              : std::string("an unknown peer");
  // fmt, not " " + dump(): GCC 12 at -O3 reports a bogus -Wrestrict for a literal prepended to a
  // temporary string (GCC bug 105329).
  const std::string args =
      r.args.empty()
          ? std::string()
          : fmt::format(" {}", r.args.dump(-1, ' ', false, Json::error_handler_t::replace));
  if (outcome.ok) {
    spdlog::info("control: {}{} by {}: ok", r.cmd, args, who);
  } else {
    spdlog::warn("control: {}{} by {}: refused: {}", r.cmd, args, who, outcome.error);
  }
}

ControlOutcome DaemonControl::run(const ControlRequest& request) {
  try {
    return d_.handlers.dispatch(request);
  } catch (const std::exception& e) {
    return ControlOutcome::failure(std::string("internal error: ") + e.what());
  }
}

ControlOutcome Daemon::request(std::string_view cmd, const nlohmann::ordered_json& args) {
  // The socket's path from the parsed line on: the same validation, handler and errors.
  const ControlParseResult parsed = parse_control_request(format_control_request({}, cmd, args));
  if (!parsed.request) return ControlOutcome::failure(parsed.error);
  return impl_->control->run(*parsed.request);
}

ControlOutcome DaemonControl::status(std::optional<std::uint64_t> since) const {
  const Daemon::Impl& d = d_;
  const RtStats& s = *d.stats;
  const ControllerConfig& config = d.options.config;
  ControlOutcome o;
  Json& j = o.data;
  j["state"] = machine_state_name(machine_state(s));
  j["running"] = s.running.load(std::memory_order_relaxed);
  j["finished"] = s.finished.load(std::memory_order_relaxed);
  j["cycle"] = s.last_cycle.load(std::memory_order_relaxed);
  // Acquire on the trip count: the cause read after it is the trip it counts.
  const std::uint64_t trips = s.safety_trips.load(std::memory_order_acquire);
  const auto cause = static_cast<SafetyCause>(s.safety_cause.load(std::memory_order_relaxed));
  const bool safe = s.safe_state.load(std::memory_order_relaxed);
  j["fault"] = safe ? Json(std::string(safety_cause_name(cause))) : Json();
  j["safety"] = {{"state", safe ? "safe" : "operational"},
                 {"cause", safety_cause_name(cause)},
                 {"trips", trips},
                 {"trip_cycle", s.safety_trip_cycle.load(std::memory_order_relaxed)},
                 {"trip_value", s.safety_trip_value.load(std::memory_order_relaxed)},
                 {"trip_value_unit", safety_cause_unit(cause)}};
  // θ: the loop applies the last θ the learning thread published (from its next cycle on);
  // the learning thread's wait-free snapshot carries that value and the learner's own.
  const LearningSnapshot learned = d.worker->snapshot();
  Json theta = Json::object();
  theta["publications"] = d.theta->publications();
  const BasisVector<bool> listed = listed_bases(config.learning.learn, config.feedforward.theta);
  put_theta_json(theta, "applied", learned.published, listed);
  put_theta_json(theta, "learner", learned.learner, listed);
  put_theta_json(theta, "initial", d.session->plan().theta_initial, listed);
  theta["learning"] = learned.learning;
  theta["held"] = learned.held;
  // Which learned parameters the excitation rule holds (docs/learning.md, 4.2 "Excitation").
  theta["excitation"] = excitation_json(learned.status, d.options.config.learning.learn);
  theta["learning_diverged"] = d.worker->diverged();
  theta["samples_consumed"] = d.worker->consumed().load(std::memory_order_relaxed);
  theta["ring_overflows"] = d.ring->overflows();
  j["theta"] = std::move(theta);
  Json& loop = j["loop"] = Json::object();
  s.counters().visit([&](const char* key, std::uint64_t value) { loop[key] = value; });
  Json& latency = j["histograms"] = Json::object();
  for (const HistogramReport& h : s.histograms()) {
    latency[h.name] = {{"count", h.summary.count},
                       {"p50", h.summary.p50},
                       {"p99", h.summary.p99},
                       {"p999", h.summary.p999},
                       {"max", h.summary.max}};
  }
  Json& can = j["can"] = Json::object();
  can["interface"] = config.can.interface;
  can["link_state"] =
      link_state_name(static_cast<LinkState>(s.link_state.load(std::memory_order_relaxed)));
  Json& transport = can["transport"] = Json::object();
  d.transport->counters().visit([&](const char* key, std::uint64_t v) { transport[key] = v; });
  Json& encoder = can["encoder_frames"] = Json::object();
  d.loop->classifier().counters().visit(
      [&](const char* key, std::uint64_t v) { encoder[key] = v; });
  j["motion"] = {{"state", motion_state_name(static_cast<MotionState>(s.motion_state.load()))},
                 {"measured_position_m", s.measured_position.load(std::memory_order_relaxed)},
                 {"measured_velocity_m_s", s.measured_velocity.load(std::memory_order_relaxed)},
                 {"rest_position_m", s.motion_rest_position.load(std::memory_order_relaxed)}};
  j["servo"] = servo_json(s, since, config.loop.sample_time());
  j["reload"] = d.reload->status_json();
  j["trace"] = d.trace->status_json();
  const bool timer = config.loop.clock == LoopParams::Clock::kTimer;
  const bool pll = timer && config.loop.clock_sync == LoopParams::ClockSync::kPll;
  j["clock_sync"] = {{"mode", !timer ? "encoder"
                              : pll  ? "pll"
                                     : "free"},
                     {"state", pll ? pll_state_name(static_cast<PllState>(s.pll_state.load()))
                                   : std::string_view("off")},
                     {"phase_error_ns", s.pll_phase_error_ns.load(std::memory_order_relaxed)},
                     {"period_ppm", s.pll_period_ppm.load(std::memory_order_relaxed)},
                     {"locks", s.pll_locks.load(std::memory_order_relaxed)},
                     {"losses", s.pll_losses.load(std::memory_order_relaxed)}};
  return o;
}

namespace {

ControlOutcome queue(Daemon& daemon, LoopCommand command, const RtStats& stats) {
  if (!daemon.command(command)) {
    return ControlOutcome::failure(
        "command queue full (the loop takes one command per cycle; is it running?): try again");
  }
  ControlOutcome o;
  o.data["queued"] = loop_command_name(command);
  o.data["state"] = machine_state_name(machine_state(stats));
  return o;
}

}  // namespace

ControlOutcome DaemonControl::enable() {
  const RtStats& s = *d_.stats;
  const MachineState state = machine_state(s);
  if (state == MachineState::kFault) {
    const auto cause = static_cast<SafetyCause>(s.safety_cause.load(std::memory_order_relaxed));
    return ControlOutcome::failure("a fault is latched (cause " +
                                   std::string(safety_cause_name(cause)) +
                                   "): clear-fault first, then enable");
  }
  if (state == MachineState::kFinished) return ControlOutcome::failure("the run has finished");
  // The loop refuses the enable too (it decides on its own newest samples); asking first says
  // why, where the queued command would only be counted as refused.
  const double velocity = s.measured_velocity.load(std::memory_order_relaxed);
  const double standstill = d_.options.config.start.standstill_velocity;
  if (moving_too_fast_to_enable(velocity, standstill)) {
    return ControlOutcome::failure(fmt::format("{} (the stage at {:.4g} m/s, the limit {:g} m/s)",
                                               command_refusal_text(CommandRefusal::kMoving),
                                               velocity, standstill));
  }
  return queue(daemon_, LoopCommand::kEnable, s);
}

ControlOutcome DaemonControl::disable() {
  return queue(daemon_, LoopCommand::kStop, *d_.stats);
}

ControlOutcome DaemonControl::clear_fault() {
  const RtStats& s = *d_.stats;
  if (!s.safe_state.load(std::memory_order_relaxed)) {
    return ControlOutcome::failure("no fault is latched (state " +
                                   std::string(machine_state_name(machine_state(s))) + ")");
  }
  return queue(daemon_, LoopCommand::kClear, s);
}

std::string DaemonControl::metrics_text() const {
  const Daemon::Impl& d = d_;
  const RtStats& s = *d.stats;
  const ControllerConfig& config = d.options.config;
  PrometheusWriter w("stagectl_", {{"stage", stage_label(config)}});
  w.gauge("build_info", "always 1; the version of stagectld in the label", 1.0,
          {{"version", STAGECTL_VERSION}});
  s.counters().visit_documented([&](const char* name, const char* doc, std::uint64_t v) {
    w.counter(std::string("loop_") + name, std::string("real-time loop: ") + doc,
              static_cast<double>(v));
  });
  d.transport->counters().visit_documented([&](const char* name, const char* doc, std::uint64_t v) {
    w.counter(std::string("can_") + name, std::string("CAN transport: ") + doc,
              static_cast<double>(v));
  });
  d.loop->classifier().counters().visit([&](const char* name, std::uint64_t v) {
    w.counter(std::string("encoder_frames_") + name,
              std::string("encoder frames the loop classified as ") + name +
                  " (docs/protocol.md, \"Decoding and the receive path\")",
              static_cast<double>(v));
  });
  w.counter("learning_samples_consumed", "loop samples the learning thread has consumed",
            static_cast<double>(d.worker->consumed().load(std::memory_order_relaxed)));
  w.counter("learning_ring_overflows",
            "loop samples lost to a full learning ring (the learning thread fell behind)",
            static_cast<double>(d.ring->overflows()));
  w.counter("theta_publications", "θ publications of the learning thread to the loop",
            static_cast<double>(d.theta->publications()));
  w.gauge("learning_diverged", "1 once the learner diverged (learning stopped, θ held)",
          d.worker->diverged() ? 1.0 : 0.0);
  w.counter("safety_trips", "safety trips: faults latched since the start",
            static_cast<double>(s.safety_trips.load(std::memory_order_acquire)));
  w.gauge("safe_state", "1 while a fault is latched (zero force, drive disabled)",
          s.safe_state.load(std::memory_order_relaxed) ? 1.0 : 0.0);
  const auto cause = static_cast<SafetyCause>(s.safety_cause.load(std::memory_order_relaxed));
  w.gauge("safety_last_cause", "always 1; the cause of the last trip in the label (none: none yet)",
          1.0, {{"cause", std::string(safety_cause_name(cause))}});
  const MachineState state = machine_state(s);
#define STAGECTL_X(name, json)                                                         \
  w.gauge("machine_state", "1 for the loop's current machine state, 0 for the others", \
          state == MachineState::name ? 1.0 : 0.0, {{"state", std::string(json)}});
  STAGECTL_MACHINE_STATES(STAGECTL_X)
#undef STAGECTL_X
  const auto link = static_cast<LinkState>(s.link_state.load(std::memory_order_relaxed));
  w.gauge("can_link_state", "always 1; the CAN link's state in the label", 1.0,
          {{"state", std::string(link_state_name(link))}});
  w.gauge("running", "1 while the real-time loop runs", s.running.load() ? 1.0 : 0.0);
  w.gauge("cycle", "the last servo cycle k (loop periods since the drive's first sample)",
          static_cast<double>(s.last_cycle.load(std::memory_order_relaxed)));

  // The servo: the last closed cycle (NaN before the first), the last second's window.
  const ServoValues last = s.servo.last.load();
  const bool closed = last.cycle >= 0;
  const double nan = std::numeric_limits<double>::quiet_NaN();
  w.gauge("position_meters", "the stage's measured position y of the last encoder sample [m]",
          s.measured_position.load(std::memory_order_relaxed));
  w.gauge("servo_cycle", "the last closed servo cycle k, whose values the servo gauges show",
          static_cast<double>(last.cycle));
  w.gauge("setpoint_meters", "the set-point r of the last closed cycle [m]",
          closed ? last.setpoint : nan);
  w.gauge("following_error_meters", "the following error e = r − y of the last closed cycle [m]",
          closed ? last.error : nan);
  w.gauge("force_newtons", "the force u sent in the last closed cycle [N]",
          closed ? last.force : nan);
  const ServoWindowStats second = window_stats(
      read_servo_window(s.servo, window_start(s, std::nullopt, config.loop.sample_time())).window);
  w.gauge("following_error_rms_meters",
          "RMS of the following error over the closed cycles of the last second [m]",
          second.error_rms);
  w.gauge("following_error_peak_meters", "peak |e| over the closed cycles of the last second [m]",
          second.error_peak);
  w.gauge("force_rms_newtons", "RMS of the force over the closed cycles of the last second [N]",
          second.force_rms);
  w.gauge("force_peak_newtons", "peak |u| over the closed cycles of the last second [N]",
          second.force_peak);
  const Theta applied = d.worker->snapshot().published;
  const BasisVector<bool> listed = listed_bases(config.learning.learn, config.feedforward.theta);
  for (std::size_t i = 0; i < kBasisCount; ++i) {
    if (!listed[i]) continue;
    w.gauge("theta_applied",
            "θ the loop applies: the feedforward gain of each set-point derivative (basis), in "
            "the label's unit",
            applied[i],
            {{"basis", std::string(kBasisNames[i])}, {"unit", std::string(theta_unit(i))}});
  }

  if (config.loop.clock == LoopParams::Clock::kTimer &&
      config.loop.clock_sync == LoopParams::ClockSync::kPll) {
    const auto pll = static_cast<PllState>(s.pll_state.load(std::memory_order_relaxed));
    w.gauge("pll_locked", "1 while the clock PLL is locked to the drive's frames",
            pll == PllState::kLocked ? 1.0 : 0.0);
    w.gauge("pll_phase_error_seconds",
            "the clock PLL's last phase error: frame RX time against its expected time [s]",
            1e-9 * static_cast<double>(s.pll_phase_error_ns.load(std::memory_order_relaxed)));
    w.gauge("pll_period_ppm",
            "the drive's period against the host's clock, as the PLL estimates it [ppm]",
            s.pll_period_ppm.load(std::memory_order_relaxed));
  }
  // Histograms in buckets of 4 bins: 5 per decade (58 % apart), 37 buckets for 100 ns .. 1 s.
  constexpr std::size_t kBinsPerBucket = 4;
  s.visit_histograms([&](const char* raw, const char* doc, const LogHistogram& h) {
    const auto [name, scale] = exported_name(raw);
    w.histogram(name, std::string("real-time loop: ") + doc + (scale != 1.0 ? " [s]" : ""), h,
                scale, kBinsPerBucket);
    w.gauge(name + "_max", std::string("the largest ") + raw + " since the start (never decays)",
            h.max() * scale);
  });
  return w.text();
}

}  // namespace stagectl
