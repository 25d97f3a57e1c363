#include "daemon_trace.hpp"

#include <spdlog/spdlog.h>

#include <cstdio>
#include <ctime>
#include <filesystem>

#include "stagectl/learning/listed_bases.hpp"
#include "stagectl/os/atomic_file.hpp"
#include "stagectl/os/file_retention.hpp"

namespace stagectl {

namespace {

// The writer's period: at 10 kHz and decimation 1 a 5 ms drain takes 50 samples, far from the
// ring's 2^15 (3 s at full rate), so the ring overflows only when the file system stalls.
constexpr auto kWriterPeriod = std::chrono::milliseconds(5);
// A capture row's longest text: ten numbers in %.12g of at most 19 characters each
// ("-1.23456789012e-100") with their commas, k of at most 19 digits and its comma, the state's
// and the cause's names (under 32 characters each) with a comma and the newline.
constexpr std::size_t kMaxCaptureRowBytes = 10 * 20 + 20 + 2 * 33;
constexpr const char kCapturePrefix[] = "trace-capture-";
constexpr const char kCaptureSuffix[] = ".csv";

void append_number(std::string& out, double value) {
  char buf[32];
  // %.12g: what std::ostream with precision(12) writes (`stagectl sim --trace`); "nan" alike.
  const int n = std::snprintf(buf, sizeof buf, "%.12g", value);
  out.append(buf, static_cast<std::size_t>(n > 0 ? n : 0));
}

std::string utc_stamp() {
  const auto now = std::chrono::system_clock::now();
  const std::time_t secs = std::chrono::system_clock::to_time_t(now);
  const auto ms =
      std::chrono::duration_cast<std::chrono::milliseconds>(now.time_since_epoch()).count() % 1000;
  std::tm tm{};
  gmtime_r(&secs, &tm);
  char buf[40];
  std::snprintf(buf, sizeof buf, "%04d%02d%02dT%02d%02d%02d.%03dZ", tm.tm_year + 1900,
                tm.tm_mon + 1, tm.tm_mday, tm.tm_hour, tm.tm_min, tm.tm_sec, static_cast<int>(ms));
  return buf;
}

std::string trigger_label(const TraceCaptureInfo& info) {
  if (info.trigger == TraceTrigger::kFault) {
    return "fault-" + std::string(safety_cause_name(info.cause));
  }
  return "command";
}

}  // namespace

std::string trace_csv_header(const BasisVector<bool>& listed) {
  std::string h = "t,r,y,e,u,u_ff";
  for (std::size_t i = 0; i < kBasisCount; ++i)
    if (listed[i]) h += ",theta_" + std::string(kBasisNames[i]);
  return h + ",k,state,fault\n";
}

void append_trace_row(std::string& out, const TraceSample& s, const BasisVector<bool>& listed) {
  for (const double v : {s.t, s.r, s.y, s.e, s.u, s.u_ff}) {
    append_number(out, v);
    out += ',';
  }
  for (std::size_t i = 0; i < kBasisCount; ++i) {
    if (!listed[i]) continue;
    append_number(out, s.theta[i]);
    out += ',';
  }
  out += std::to_string(s.k);
  out += ',';
  out += machine_state_name(s.state);
  out += ',';
  out += safety_cause_name(s.fault);
  out += '\n';
}

DaemonTrace::DaemonTrace(Daemon::Impl& impl)
    : d_(impl),
      tap_(std::make_unique<TraceTap>(trace_tap_settings(impl.options.config))),
      listed_(
          listed_bases(impl.options.config.learning.learn, impl.options.config.feedforward.theta)) {
  d_.loop->set_trace_tap(tap_.get());
  // Sized for a whole capture and written once here, so that the first trip's capture neither
  // grows the heap nor faults in pages while the machine is stopping, and the daemon's memory
  // at start-up already holds what a fault will use.
  const TraceTapSettings& settings = tap_->settings();
  const auto rows = static_cast<std::size_t>(settings.pre_samples + settings.post_samples);
  capture_scratch_.resize(rows);
  capture_scratch_.clear();
  capture_text_.assign(trace_csv_header(listed_).size() + rows * kMaxCaptureRowBytes, ' ');
  capture_text_.clear();
  d_.handlers.add("trace", [this](const ControlArgs& a) {
    if (a.at("action") == "stop") return stop();
    if (a.at("action") == "trigger") return trigger();
    const double decimate = a.value("decimate", 1.0);
    if (decimate > 1e9) return ControlOutcome::failure("args.decimate: at most 1e9");
    return start(a.at("file").get<std::string>(), static_cast<int>(decimate));
  });
}

DaemonTrace::~DaemonTrace() {
  writer_stop_.store(true, std::memory_order_relaxed);
  if (writer_.joinable()) writer_.join();
}

void DaemonTrace::begin() {
  writer_ = std::thread([this] { writer_loop(); });
}

void DaemonTrace::tick(std::chrono::steady_clock::time_point) {}

void DaemonTrace::writer_loop() {
  while (!writer_stop_.load(std::memory_order_relaxed)) {
    std::this_thread::sleep_for(kWriterPeriod);
    const std::lock_guard<std::mutex> lock(mutex_);
    drain_locked();
    if (tap_->capture_ready()) write_capture_locked();
  }
}

void DaemonTrace::end(DaemonSummary&) {
  writer_stop_.store(true, std::memory_order_relaxed);
  if (writer_.joinable()) writer_.join();
  const std::lock_guard<std::mutex> lock(mutex_);
  loop_ended_ = true;
  drain_locked();
  if (active_) {
    // The run is over: everything the loop recorded is in the file; trace stop still closes
    // it and reports.
    file_.flush();
    spdlog::info("trace: the loop ended; {} rows in {}", rows_, path_);
  }
  // A capture the loop could not complete (the run ended first) is written as far as it got.
  write_capture_locked();
}

void DaemonTrace::drain_locked() {
  TraceSample s;
  buffer_.clear();
  while (tap_->pop(s)) {
    if (!active_ || s.epoch != epoch_) continue;  // a stopped stream's last sample
    append_trace_row(buffer_, s, listed_);
    ++rows_;
    if (first_k_ < 0) first_k_ = s.k;
    last_k_ = s.k;
  }
  if (active_ && !buffer_.empty())
    file_.write(buffer_.data(), static_cast<std::streamsize>(buffer_.size()));
}

std::string DaemonTrace::capture_directory_locked() const {
  if (active_) {
    const std::filesystem::path parent = std::filesystem::path(path_).parent_path();
    return parent.empty() ? std::string(".") : parent.string();
  }
  return d_.options.state_dir.value_or(d_.options.config.state_dir);
}

void DaemonTrace::write_capture_locked() {
  const TraceCaptureInfo info = tap_->read_capture(capture_scratch_);
  if (info.trigger == TraceTrigger::kNone) return;
  const std::string dir = capture_directory_locked();
  if (dir.empty()) {
    // No trace running and no state_dir: there is no directory the operator chose, and the
    // process's working directory (/ under systemd) is not one.
    spdlog::info(
        "trace capture ({}) at cycle {}: not written: no trace is running and "
        "state_dir is empty",
        trigger_label(info), info.trigger_k);
    tap_->rearm();
    return;
  }
  const std::string path = dir + "/" + kCapturePrefix + trigger_label(info) + "-" + utc_stamp() +
                           "-k" + std::to_string(info.trigger_k) + kCaptureSuffix;
  // Appended, never assigned a new string: that would replace the buffer sized at start-up.
  std::string& text = capture_text_;
  text.clear();
  text.append(trace_csv_header(listed_));
  for (const TraceSample& s : capture_scratch_) append_trace_row(text, s, listed_);
  try {
    std::error_code ec;
    std::filesystem::create_directories(dir, ec);
    write_file_atomic(path, text);
    if (active_) captures_.push_back(path);  // reported by `trace stop`
    ++captures_written_;
    last_capture_ = path;
    const std::vector<std::string> removed =
        remove_all_but_newest(dir, kCapturePrefix, kCaptureSuffix,
                              static_cast<std::size_t>(d_.options.config.trace.keep_captures));
    if (!removed.empty()) {
      spdlog::info("trace captures: removed {} older than the newest {} (trace.keep_captures)",
                   removed.size(), d_.options.config.trace.keep_captures);
    }
    spdlog::info("trace capture ({}): {} cycles before and {} from cycle {}{} written to {}",
                 trigger_label(info), info.pre, info.post, info.trigger_k,
                 info.complete ? "" : " (the loop ended first)", path);
  } catch (const std::exception& e) {
    spdlog::error("trace capture ({}) at cycle {}: {}", trigger_label(info), info.trigger_k,
                  e.what());
  }
  tap_->rearm();
}

ControlOutcome DaemonTrace::start(const std::string& path, int decimate) {
  if (path.empty()) return ControlOutcome::failure("trace start: a file is required");
  if (decimate < 1) {
    return ControlOutcome::failure("trace start: --decimate must be a whole number ≥ 1, got " +
                                   std::to_string(decimate));
  }
  const std::lock_guard<std::mutex> lock(mutex_);
  if (active_) {
    return ControlOutcome::failure("trace start: a trace is already running into '" + path_ +
                                   "'; stop it first (trace stop)");
  }
  if (loop_ended_) return ControlOutcome::failure("trace start: the loop has ended");
  drain_locked();  // nothing of an earlier stream stays in the ring
  file_ = std::ofstream(path, std::ios::out | std::ios::trunc);
  if (!file_) {
    return ControlOutcome::failure("trace start: cannot write '" + path + "'");
  }
  file_ << trace_csv_header(listed_);
  path_ = path;
  decimate_ = decimate;
  rows_ = 0;
  first_k_ = last_k_ = -1;
  captures_.clear();
  overflow_base_ = tap_->overflows();
  epoch_ = tap_->start_stream(decimate);
  active_ = true;
  const double rate = d_.options.config.loop.rate_hz / decimate;
  ControlOutcome o;
  o.data = {{"file", path}, {"decimate", decimate}, {"rate_hz", rate}};
  return o;
}

ControlOutcome DaemonTrace::stop() {
  const std::lock_guard<std::mutex> lock(mutex_);
  if (!active_) return ControlOutcome::failure("trace stop: no trace is running");
  tap_->stop_stream();
  drain_locked();
  file_.flush();
  const bool good = static_cast<bool>(file_);
  file_.close();
  active_ = false;
  ControlOutcome o;
  if (!good) return ControlOutcome::failure("trace stop: writing '" + path_ + "' failed");
  o.data = {{"file", path_},
            {"rows", rows_},
            {"dropped", tap_->overflows() - overflow_base_},
            {"decimate", decimate_},
            {"first_k", first_k_},
            {"last_k", last_k_},
            {"captures", captures_}};
  return o;
}

nlohmann::ordered_json DaemonTrace::status_json() const {
  using Json = nlohmann::ordered_json;
  const std::lock_guard<std::mutex> lock(mutex_);
  return {{"running", active_},
          {"file", active_ ? Json(path_) : Json(nullptr)},
          {"rows", active_ ? rows_ : 0},
          {"captures_written", captures_written_},
          {"last_capture", last_capture_.empty() ? Json(nullptr) : Json(last_capture_)}};
}

ControlOutcome DaemonTrace::trigger() {
  tap_->request_trigger();
  ControlOutcome o;
  const TraceTapSettings& s = tap_->settings();
  std::string dir;
  {
    const std::lock_guard<std::mutex> lock(mutex_);
    dir = capture_directory_locked();
  }
  o.data = {
      {"pre_trigger_s", static_cast<double>(s.pre_samples) * s.sample_time},
      {"post_trigger_s", static_cast<double>(s.post_samples) * s.sample_time},
      {"directory", dir.empty() ? nlohmann::ordered_json(nullptr) : nlohmann::ordered_json(dir)}};
  return o;
}

}  // namespace stagectl
