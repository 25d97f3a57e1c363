// The persisted θ (daemon_state.hpp, docs/state.md).

#include "daemon_state.hpp"

#include <spdlog/spdlog.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>
#include <ctime>
#include <filesystem>
#include <thread>

#include "stagectl/io/summary_json.hpp"
#include "stagectl/learning/listed_bases.hpp"
#include "stagectl/os/atomic_file.hpp"
#include "stagectl/session/theta_optimal.hpp"

namespace stagectl {

namespace {

// The bases the replies list (learning/listed_bases.hpp) for the running configuration.
BasisVector<bool> listed_in(const ControllerConfig& config) {
  return listed_bases(config.learning.learn, config.feedforward.theta);
}

namespace fs = std::filesystem;

// How long an operator request waits for the learning thread to take it (it looks at every
// drain, at most its idle sleep of 0.1 ms apart, so this only covers a stalled thread).
constexpr auto kRequestWait = std::chrono::seconds(2);

std::string utc_stamp(const char* format) {
  const std::time_t now = std::time(nullptr);
  std::tm tm{};
  gmtime_r(&now, &tm);
  char buf[64];
  std::strftime(buf, sizeof buf, format, &tm);
  return buf;
}

std::string theta_text(const Theta& theta) {
  std::string out = "{";
  for (std::size_t i = 0; i < kBasisCount; ++i) {
    out += (i ? ", " : "") + std::string(kBasisNames[i]) + ": " + shortest_double(theta[i]);
  }
  return out + "}";
}

bool same_bits(const Theta& a, const Theta& b) {
  return a.size() == b.size() && std::memcmp(a.data(), b.data(), a.size() * sizeof(double)) == 0;
}

}  // namespace

DaemonState::DaemonState(Daemon& daemon, Daemon::Impl& impl) : daemon_(daemon), d_(impl) {
  fingerprint_ = theta_fingerprint(d_.options.config);
  load();
  // A state command that throws (the file system's error) fails with that message, not as the
  // dispatcher's internal error.
  const auto guarded = [](auto&& command) {
    try {
      return command();
    } catch (const std::exception& e) {
      return ControlOutcome::failure(e.what());
    }
  };
  ControlHandlers& h = d_.handlers;
  h.add("save",
        [this, guarded](const ControlArgs&) { return guarded([&] { return save_now(); }); });
  h.add("params", [this, guarded](const ControlArgs& a) {
    return guarded([&] { return params(a.value("yaml", false)); });
  });
  h.add("reset-learning",
        [this, guarded](const ControlArgs&) { return guarded([&] { return reset_learning(); }); });
  h.add("restore-learning", [this, guarded](const ControlArgs&) {
    return guarded([&] { return restore_learning(); });
  });
  h.add("freeze-learning",
        [this, guarded](const ControlArgs&) { return guarded([&] { return freeze_learning(); }); });
  h.add("resume-learning",
        [this, guarded](const ControlArgs&) { return guarded([&] { return resume_learning(); }); });
}

DaemonState::~DaemonState() = default;

// From the session's plan, fixed at construction: the learner itself belongs to the learning
// thread, which replaces it on reset-learning (reading it here would race with that).
bool DaemonState::learning_on() const {
  return d_.session && d_.session->plan().learning;
}

void DaemonState::load() {
  const ControllerConfig& config = d_.options.config;
  const std::string dir = d_.options.state_dir.value_or(config.state_dir);
  if (dir.empty()) {
    report_.disabled = "state_dir is empty";
    spdlog::info("learned state: state_dir is empty: θ is not persisted");
    return;
  }
  if (!config.learning.enabled) {
    // Nothing is learned, so nothing is loaded or saved: feedforward.theta applies as written.
    report_.disabled = "learning.enabled is false";
    spdlog::info("learned state: learning is off: feedforward.theta applies, {} is not used", dir);
    return;
  }
  std::error_code ec;
  if (!fs::is_directory(dir, ec)) {
    fs::create_directories(dir, ec);
    if (ec) {
      report_.disabled = "cannot create state_dir " + dir + ": " + ec.message();
      spdlog::warn(
          "learned state: cannot create state_dir {} ({}): θ is NOT persisted in this run; set "
          "state_dir to a folder this user may write (the service unit's StateDirectory)",
          dir, ec.message());
      return;
    }
    spdlog::info("learned state: created state_dir {}", dir);
  }
  if (::access(dir.c_str(), W_OK | X_OK) != 0) {
    const int error = errno;
    report_.disabled = "state_dir " + dir + " is not writable: " + std::strerror(error);
    spdlog::warn(
        "learned state: state_dir {} is not writable ({}): θ is NOT persisted in this run; set "
        "state_dir to a folder this user may write (the service unit's StateDirectory)",
        dir, std::strerror(error));
    return;
  }
  file_ = (fs::path(dir) / std::string(kThetaFileName)).string();
  report_.file = file_;
  const ThetaLoad loaded = load_theta_file(file_, config);
  if (loaded.outcome == ThetaLoad::Outcome::kMissing) {
    spdlog::info("learned state: no learned state in {}, starting from feedforward.theta {}", file_,
                 theta_text(config.feedforward.theta));
    return;
  }
  if (loaded.outcome == ThetaLoad::Outcome::kLoaded) {
    const ThetaRecord& record = *loaded.record;
    initial_theta_ = loaded.theta;
    report_.loaded_from = file_;
    last_saved_ = initial_theta_;
    last_saved_utc_ = record.saved_utc;
    spdlog::info("learned state: loaded θ {} from {} (saved {} at cycle {} by {}, from {})",
                 theta_text(*initial_theta_), file_, record.saved_utc, record.cycle,
                 record.saved_by, record.config_source);
    return;
  }
  report_.refused = loaded.refused;
  if (loaded.moved_aside_to.empty()) {
    // It stays where it is, so the run must not write over it: no saves in this run.
    report_.disabled = "the refused file could not be moved aside: " + loaded.move_error;
    spdlog::error(
        "learned state: {} refused ({}); it could not be moved aside ({}), so θ is NOT "
        "persisted in this run; starting from feedforward.theta",
        file_, loaded.refused, loaded.move_error);
    file_.clear();
    return;
  }
  report_.moved_aside_to = loaded.moved_aside_to;
  spdlog::error(
      "learned state: {} refused: {}; moved aside to {}; starting from feedforward.theta {}", file_,
      loaded.refused, loaded.moved_aside_to, theta_text(config.feedforward.theta));
}

void DaemonState::begin() {
  if (d_.emulator_runner) {
    const ControllerConfig& c = d_.options.config;
    theta_optimal_ = basis_theta_optimal(*d_.options.plant, c.feedforward, c.loop.sample_time());
  }
  const double interval = d_.options.config.learning_state.save_interval_s;
  next_save_ = std::chrono::steady_clock::now() +
               std::chrono::duration_cast<std::chrono::steady_clock::duration>(
                   std::chrono::duration<double>(interval));
  running_.store(true, std::memory_order_release);
}

void DaemonState::tick(std::chrono::steady_clock::time_point now) {
  const double interval = d_.options.config.learning_state.save_interval_s;
  if (file_.empty() || interval <= 0.0 || !learning_on() || now < next_save_) return;
  next_save_ = now + std::chrono::duration_cast<std::chrono::steady_clock::duration>(
                         std::chrono::duration<double>(interval));
  const LearningSnapshot snap = d_.worker->snapshot();
  {
    // An unchanged θ is not written again (months of a held θ would be needless writes).
    const std::lock_guard<std::mutex> lock(save_mutex_);
    if (last_saved_ && same_bits(*last_saved_, snap.applied)) return;
    if (!last_saved_ && same_bits(d_.session->plan().theta_initial, snap.applied)) return;
  }
  // The θ the loop applied (not the learner's, which may be ahead of it by a publication or a
  // handover ramp): a restart resumes from a θ the machine has run with.
  std::string error;
  save("interval", snap.applied, snap.cycle, error);
}

void DaemonState::end(DaemonSummary& summary) {
  running_.store(false, std::memory_order_release);
  if (!file_.empty() && learning_on()) {
    // Every thread has stopped: the θ the loop applied in the last sample the learning side
    // took, read directly (also after a learning fault: it is the loop's, not the learner's).
    std::string error;
    save("stop", d_.session->learning().applied(), summary.last_cycle, error);
  }
  const std::lock_guard<std::mutex> lock(save_mutex_);
  summary.state = report_;
}

std::string DaemonState::write_record(const std::string& path, const char* by, const Theta& theta,
                                      std::int64_t cycle) {
  ThetaRecord r;
  r.theta = theta;
  r.cycle = cycle;
  r.run_time_s = static_cast<double>(cycle + 1) * d_.options.config.loop.sample_time();
  r.saved_utc = utc_stamp("%Y-%m-%dT%H:%M:%SZ");
  r.saved_by = by;
  r.config_source = d_.options.config.source;
  r.fingerprint = fingerprint_;
  write_file_atomic(path, format_theta_file(r));
  return r.saved_utc;
}

std::string DaemonState::previous_file() const {
  if (file_.empty()) return {};
  return (fs::path(file_).parent_path() / std::string(kThetaPreviousFileName)).string();
}

bool DaemonState::save(const char* by, const Theta& theta, std::int64_t cycle, std::string& error) {
  const std::lock_guard<std::mutex> lock(save_mutex_);
  if (file_.empty()) {
    error = "θ is not persisted: " + report_.disabled;
    return false;
  }
  std::string saved_utc;
  try {
    saved_utc = write_record(file_, by, theta, cycle);
  } catch (const std::exception& e) {
    error = std::string("cannot save θ to ") + file_ + ": " + e.what();
    report_.save_error = error;
    spdlog::error("learned state: {}", error);
    return false;
  }
  last_saved_ = theta;
  last_saved_utc_ = saved_utc;
  report_.saved_to = file_;
  ++report_.saves;
  spdlog::info("learned state: saved θ {} to {} ({}, cycle {})", theta_text(theta), file_, by,
               cycle);
  return true;
}

std::string DaemonState::learner_unavailable() const {
  if (!learning_on()) return "learning is off (learning.enabled: false): there is no learner";
  if (auto fault = d_.worker->fault()) {
    return "learning stopped after a fault (" + *fault + "); restart the daemon";
  }
  return {};
}

ControlOutcome DaemonState::save_now() {
  if (!learning_on()) {
    return ControlOutcome::failure(
        "learning is off (learning.enabled: false): there is no learned θ to save");
  }
  const LearningSnapshot snap = d_.worker->snapshot();
  std::string error;
  if (!save("save", snap.applied, snap.cycle, error)) return ControlOutcome::failure(error);
  ControlOutcome o;
  o.data["path"] = file_;
  o.data["cycle"] = snap.cycle;
  put_theta_json(o.data, "theta", snap.applied, listed_in(d_.options.config));
  return o;
}

ControlOutcome DaemonState::params(bool as_yaml) const {
  const ControllerConfig& config = d_.options.config;
  const LearningSnapshot snap = d_.worker->snapshot();
  ControlOutcome o;
  put_theta_json(o.data, "theta", snap.published, listed_in(d_.options.config));
  put_theta_json(o.data, "theta_learner", snap.learner, listed_in(d_.options.config));
  put_theta_json(o.data, "theta_initial", d_.session->plan().theta_initial,
                 listed_in(d_.options.config));
  put_theta_json(o.data, "theta_config", config.feedforward.theta, listed_in(d_.options.config));
  if (theta_optimal_) {
    put_theta_json(o.data, "theta_optimal", *theta_optimal_, listed_in(d_.options.config));
  } else {
    o.data["theta_optimal"] = nullptr;  // known only for the embedded emulator's plant model
  }
  o.data["learner"] = {{"learning", snap.learning},
                       {"frozen", snap.status.frozen},
                       {"held", snap.held},
                       {"safe_state_freeze", snap.frozen_external},
                       {"last_event", std::string(learner_event_name(snap.status.last_event))},
                       {"samples", snap.status.samples},
                       {"updates", snap.status.updates},
                       {"window_restarts", snap.status.window_restarts},
                       {"resets", snap.resets},
                       {"cycle", snap.cycle},
                       {"fault", d_.worker->fault() ? nlohmann::ordered_json(*d_.worker->fault())
                                                    : nlohmann::ordered_json()}};
  {
    const std::lock_guard<std::mutex> lock(save_mutex_);
    o.data["state"] = {
        {"file", file_.empty() ? nlohmann::ordered_json() : nlohmann::ordered_json(file_)},
        {"loaded_from", report_.loaded_from.empty() ? nlohmann::ordered_json()
                                                    : nlohmann::ordered_json(report_.loaded_from)},
        {"last_saved_utc", last_saved_utc_.empty() ? nlohmann::ordered_json()
                                                   : nlohmann::ordered_json(last_saved_utc_)}};
  }
  if (as_yaml) {
    const std::string comment =
        "learned θ from stagectld (the learner's at cycle " + std::to_string(snap.cycle) + ", " +
        utc_stamp("%Y-%m-%dT%H:%M:%SZ") + "; configuration " + config.source +
        ").\nReplace feedforward.theta in the configuration with it.";
    o.data["yaml"] = theta_yaml_snippet(snap.learner, comment);
  }
  return o;
}

bool DaemonState::replace_learner(std::unique_ptr<Learner> learner) {
  const std::uint64_t before = d_.worker->resets_handled();
  d_.worker->request_reset(std::move(learner));
  const auto deadline = std::chrono::steady_clock::now() + kRequestWait;
  while (running_.load(std::memory_order_acquire) && std::chrono::steady_clock::now() < deadline) {
    if (d_.worker->resets_handled() > before) return true;
    std::this_thread::sleep_for(std::chrono::milliseconds(1));
  }
  return false;
}

bool DaemonState::wait_for_hold_ticket(std::uint64_t ticket) {
  const auto deadline = std::chrono::steady_clock::now() + kRequestWait;
  while (running_.load(std::memory_order_acquire) && std::chrono::steady_clock::now() < deadline) {
    if (d_.worker->holds_handled() >= ticket) return true;
    std::this_thread::sleep_for(std::chrono::milliseconds(1));
  }
  return false;
}

ControlOutcome DaemonState::reset_learning() {
  if (std::string why = learner_unavailable(); !why.empty()) return ControlOutcome::failure(why);
  // Back to the configuration's θ, not to the loaded one: a reset is how a learned θ that went
  // wrong is dropped. The θ it drops is kept first (theta.json.prev, restore-learning), so that
  // a reset followed by the interval save never loses a good θ.
  const Theta theta = d_.options.config.feedforward.theta;
  std::unique_ptr<Learner> fresh;
  try {
    fresh = d_.session->learning().make_learner(theta);
  } catch (const std::exception& e) {
    return ControlOutcome::failure(std::string("cannot build a fresh learner: ") + e.what());
  }
  const std::lock_guard<std::mutex> lock(request_mutex_);
  const LearningSnapshot before = d_.worker->snapshot();
  const std::string previous = previous_file();
  std::string kept;
  if (previous.empty()) {
    kept = "not kept: θ is not persisted (" + report_.disabled + ")";
  } else if (same_bits(before.learner, theta)) {
    // Nothing learned since the last reset: the .prev of that reset is the θ worth keeping.
    kept = "not rewritten: θ was feedforward.theta already, " + previous + " is unchanged";
  } else {
    const std::lock_guard<std::mutex> save_lock(save_mutex_);
    try {
      write_record(previous, "reset-learning", before.learner, before.cycle);
    } catch (const std::exception& e) {
      return ControlOutcome::failure(std::string("cannot keep the previous θ: ") + e.what() +
                                     "; nothing was reset");
    }
    kept = "kept in " + previous;
  }
  const bool done = replace_learner(std::move(fresh));
  ControlOutcome o;
  o.data["reset"] = done;
  o.data["message"] = done ? "learning restarted from feedforward.theta on a fresh window; the "
                             "loop ramps to it over learning.handover_s"
                           : "requested; the learning thread takes it at its next step";
  put_theta_json(o.data, "theta", theta, listed_in(d_.options.config));
  put_theta_json(o.data, "theta_previous", before.learner, listed_in(d_.options.config));
  o.data["previous"] = kept;
  spdlog::info(
      "learned state: reset-learning: θ back to feedforward.theta {} ({}); the previous θ {} "
      "{}",
      theta_text(theta), done ? "done" : "pending", theta_text(before.learner), kept);
  return o;
}

ControlOutcome DaemonState::restore_learning() {
  if (std::string why = learner_unavailable(); !why.empty()) return ControlOutcome::failure(why);
  const std::string previous = previous_file();
  if (previous.empty()) {
    return ControlOutcome::failure("θ is not persisted (" + report_.disabled + "): there is no " +
                                   std::string(kThetaPreviousFileName));
  }
  // Checked as at start-up (checksum, fingerprint, trust region); a refused file stays where it
  // is and nothing changes.
  const ThetaLoad loaded = read_theta_file(previous, d_.options.config);
  if (loaded.outcome == ThetaLoad::Outcome::kMissing) {
    return ControlOutcome::failure("no previous θ: " + previous +
                                   " does not exist (reset-learning writes it)");
  }
  if (loaded.outcome == ThetaLoad::Outcome::kRefused) {
    return ControlOutcome::failure(previous + " refused: " + loaded.refused +
                                   "; nothing changed (the file is left as it is)");
  }
  std::unique_ptr<Learner> learner;
  try {
    learner = d_.session->learning().make_learner(loaded.theta);
  } catch (const std::exception& e) {
    return ControlOutcome::failure(std::string("cannot build a learner from ") + previous + ": " +
                                   e.what());
  }
  const std::lock_guard<std::mutex> lock(request_mutex_);
  const LearningSnapshot before = d_.worker->snapshot();
  const bool done = replace_learner(std::move(learner));
  const ThetaRecord& record = *loaded.record;
  ControlOutcome o;
  o.data["restored"] = done;
  o.data["message"] = done ? "learning restarted from the previous θ on a fresh window; the loop "
                             "ramps to it over learning.handover_s"
                           : "requested; the learning thread takes it at its next step";
  o.data["from"] = previous;
  o.data["saved_utc"] = record.saved_utc;
  put_theta_json(o.data, "theta", loaded.theta, listed_in(d_.options.config));
  put_theta_json(o.data, "theta_replaced", before.learner, listed_in(d_.options.config));
  spdlog::info(
      "learned state: restore-learning: θ {} from {} (kept {} at cycle {}) in place of {} ({})",
      theta_text(loaded.theta), previous, record.saved_utc, record.cycle,
      theta_text(before.learner), done ? "done" : "pending");
  return o;
}

ControlOutcome DaemonState::freeze_learning() {
  if (std::string why = learner_unavailable(); !why.empty()) return ControlOutcome::failure(why);
  const std::lock_guard<std::mutex> lock(request_mutex_);
  const LearningSnapshot before = d_.worker->snapshot();
  ControlOutcome o;
  if (before.held) {
    o.data["frozen"] = true;
    o.data["message"] = "learning was frozen already; resume-learning ends it";
    put_theta_json(o.data, "theta", before.published, listed_in(d_.options.config));
    return o;
  }
  d_.worker->request_hold();
  const bool done = wait_for_hold_ticket(d_.worker->holds_requested());
  const LearningSnapshot after = d_.worker->snapshot();
  o.data["frozen"] = done;
  o.data["message"] = done ? "learning frozen: θ held (resume-learning, reset-learning, "
                             "restore-learning or a restart ends it)"
                           : "requested; the learning thread takes it at its next step";
  put_theta_json(o.data, "theta", after.published, listed_in(d_.options.config));
  spdlog::info("learned state: freeze-learning: θ held at {} ({})", theta_text(after.published),
               done ? "done" : "pending");
  return o;
}

ControlOutcome DaemonState::resume_learning() {
  if (std::string why = learner_unavailable(); !why.empty()) return ControlOutcome::failure(why);
  const std::lock_guard<std::mutex> lock(request_mutex_);
  const LearningSnapshot before = d_.worker->snapshot();
  ControlOutcome o;
  if (!before.held) {
    o.data["resumed"] = false;
    o.data["message"] = "learning was not frozen (freeze-learning freezes it)";
    put_theta_json(o.data, "theta", before.published, listed_in(d_.options.config));
    return o;
  }
  d_.worker->request_release();
  const bool done = wait_for_hold_ticket(d_.worker->holds_requested());
  o.data["resumed"] = done;
  o.data["message"] = done ? "learning resumed from the held θ on a fresh window"
                           : "requested; the learning thread takes it at its next step";
  put_theta_json(o.data, "theta", before.published, listed_in(d_.options.config));
  spdlog::info("learned state: resume-learning: learning goes on from {} ({})",
               theta_text(before.published), done ? "done" : "pending");
  return o;
}

}  // namespace stagectl
