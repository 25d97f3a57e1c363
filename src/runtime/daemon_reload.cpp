// Live retuning (daemon_reload.hpp, docs/reload.md).

#include "daemon_reload.hpp"

#include <spdlog/spdlog.h>

#include <stdexcept>
#include <thread>

#include "stagectl/io/config_diff.hpp"
#include "stagectl/io/config_dump.hpp"
#include "stagectl/io/config_loader.hpp"
#include "stagectl/schema/field.hpp"

namespace stagectl {

namespace {

// How long a reload waits for the loop to reach a cycle boundary. A running loop takes the set
// within a period (0.1 ms at 10 kHz); a loop waiting for its first frame, or descheduled for
// long under User-Mode Linux, may not: the set is withdrawn and nothing changes.
constexpr auto kApplyTimeout = std::chrono::seconds(2);

nlohmann::ordered_json string_list(const std::vector<std::string>& items) {
  nlohmann::ordered_json out = nlohmann::ordered_json::array();
  for (const auto& item : items) out.push_back(item);
  return out;
}

}  // namespace

DaemonReload::DaemonReload(Daemon& daemon, Daemon::Impl& impl)
    : daemon_(daemon), d_(impl), running_(impl.options.config), file_(impl.options.config) {
  // What runs: the command line's overrides in place of the file's (`stagectl config` writes a
  // file that starts this daemon again). Neither is a live key, so a reload keeps them.
  if (impl.options.control_socket) running_.control.socket = *impl.options.control_socket;
  if (impl.options.state_dir) running_.state_dir = *impl.options.state_dir;
  // The file as it is now, as the reference of the next reload, so that what the command line
  // (or a test) overrode in the running configuration does not count as a change. A file that
  // is gone or invalid by now: the running configuration is the reference.
  const std::string& source = impl.options.config.source;
  if (!source.empty()) {
    try {
      file_ = load_controller_config(source);
    } catch (const std::exception&) {
      file_ = impl.options.config;
    }
  }
  d_.handlers.add("reload", [this](const ControlArgs&) { return reload(); });
  d_.handlers.add("config", [this](const ControlArgs&) { return running_config(); });
}

DaemonReload::~DaemonReload() {
  // Every thread has stopped (or never ran): a set still with the loop is ours to free.
  if (d_.loop) {
    delete d_.loop->withdraw_retune();
    delete d_.loop->collect_retune();
  }
}

void DaemonReload::begin() {}
void DaemonReload::tick(std::chrono::steady_clock::time_point) {}
void DaemonReload::end(DaemonSummary&) {
  const std::lock_guard<std::mutex> lock(mutex_);
  if (reloads_ > 0 || failed_ > 0) {
    spdlog::info("reloads: {} applied, {} failed; running generation {}", reloads_, failed_,
                 generation_);
  }
}

void DaemonReload::on_sighup() {
  spdlog::info("SIGHUP: reloading {}", d_.options.config.source);
  reload();  // logs its outcome
}

void DaemonReload::collect() {
  delete d_.loop->collect_retune();
}

ControlOutcome DaemonReload::fail(std::string message) {
  spdlog::error("reload: {}; the running configuration is unchanged", message);
  const std::lock_guard<std::mutex> lock(mutex_);
  ++failed_;
  last_error_ = message;
  return ControlOutcome::failure(std::move(message));
}

ControlOutcome DaemonReload::reload() {
  const std::lock_guard<std::mutex> lock(reload_mutex_);
  try {
    return reload_locked();
  } catch (const std::exception& e) {
    return fail(e.what());
  }
}

ControlOutcome DaemonReload::reload_locked() {
  const std::string& source = d_.options.config.source;
  if (source.empty() || source.front() == '<') {
    return fail("the configuration was not read from a file; nothing to reload");
  }
  if (d_.stats->finished.load(std::memory_order_acquire)) {
    return fail("the loop has finished");
  }
  // Parsed and validated off the loop thread as at start-up: schema, cross-field checks
  // (stability with the rigid-body model, time scales, bus load); ConfigError names
  // file:line:col.
  ControllerConfig loaded;
  try {
    loaded = load_controller_config(source);
  } catch (const ConfigError& e) {
    return fail(e.what());
  }
  const ConfigChanges changes = diff_config(file_, loaded);
  ControllerConfig next = with_live_keys(running_, loaded);
  // With the loop's own plant when there is one (the embedded emulator's), as at start-up.
  if (d_.options.plant) {
    try {
      check_loop_stable(next, *d_.options.plant, "the embedded emulator's plant");
    } catch (const ConfigError& e) {
      return fail(e.what());
    }
  }
  for (const auto& key : changes.restart) {
    spdlog::warn("reload: {} changed but takes effect only at a restart (refused live)", key);
  }

  nlohmann::ordered_json data = nlohmann::ordered_json::object();
  data["source"] = source;
  data["changed"] = string_list(changes.live);
  data["refused"] = string_list(changes.restart);
  if (!changes.live.empty()) {
    collect();
    auto set = std::make_unique<RetuneSet>();
    set->feedback = FeedbackController(next.feedback, next.loop.sample_time());
    set->generation = generation_ + 1;
    if (!d_.loop->offer_retune(set.get())) {
      return fail("a previous retune is still waiting for the loop");
    }
    static_cast<void>(set.release());  // the loop's until it hands it back (collect_retune)
    const auto deadline = std::chrono::steady_clock::now() + kApplyTimeout;
    RetuneSet* applied = nullptr;
    while ((applied = d_.loop->collect_retune()) == nullptr) {
      if (std::chrono::steady_clock::now() > deadline ||
          d_.stats->finished.load(std::memory_order_acquire)) {
        if (RetuneSet* back = d_.loop->withdraw_retune()) {
          delete back;
          return fail("the loop did not reach a cycle boundary within 2 s (not running?)");
        }
        // Taken in the meantime: it is being applied now.
      }
      std::this_thread::sleep_for(std::chrono::microseconds(200));
    }
    const std::unique_ptr<RetuneSet> retired(applied);  // holds the old controller: freed here
    const RtStats& s = *d_.stats;
    data["generation"] = retired->generation;
    data["applied_cycle"] = retired->applied_cycle;
    data["force_step_n"] = s.retune_force_step.load(std::memory_order_relaxed);
    data["prior_force_step_n"] = s.retune_prior_force_step.load(std::memory_order_relaxed);
    data["error_step_m"] = s.retune_error_step.load(std::memory_order_relaxed);
    data["direct_gain_change_n_per_m"] = retired->direct_gain_change;
    spdlog::info(
        "reload {}: changed {} (applied at cycle {}; force step {:.4g} N, recent peak {:.4g} N)",
        retired->generation, schema::join(changes.live), retired->applied_cycle,
        s.retune_force_step.load(std::memory_order_relaxed),
        s.retune_prior_force_step.load(std::memory_order_relaxed));
  } else {
    spdlog::info("reload: no live key changed{}", changes.restart.empty() ? "" : " (see refused)");
  }
  {
    const std::lock_guard<std::mutex> lock(mutex_);
    if (!changes.live.empty()) {
      ++generation_;
      running_ = next;
    }
    file_ = with_live_keys(file_, loaded);
    ++reloads_;
    changed_ = changes.live;
    refused_ = changes.restart;
    last_error_.clear();
  }
  ControlOutcome outcome;
  outcome.data = std::move(data);
  return outcome;
}

ControlOutcome DaemonReload::running_config() const {
  const std::lock_guard<std::mutex> lock(mutex_);
  ControlOutcome outcome;
  outcome.data["source"] = running_.source;
  outcome.data["generation"] = generation_;
  outcome.data["changed"] = string_list(changed_);
  outcome.data["refused"] = string_list(refused_);
  outcome.data["last_error"] =
      last_error_.empty() ? nlohmann::ordered_json() : nlohmann::ordered_json(last_error_);
  // The text is a controller file (`stagectl config > run.yaml` loads back); what the reply's
  // other fields say is repeated in its comments.
  std::vector<std::string> header = {
      "the running configuration of stagectld: " +
      (running_.source.empty() ? std::string("(no file)") : running_.source) + ", generation " +
      std::to_string(generation_)};
  if (!changed_.empty()) header.push_back("changed by the last reload: " + schema::join(changed_));
  if (!refused_.empty()) {
    header.push_back("refused by the last reload (need a restart): " + schema::join(refused_));
  }
  outcome.data["yaml"] = config_to_yaml(running_, changed_, header);
  return outcome;
}

std::string DaemonReload::last_reload_error() const {
  const std::lock_guard<std::mutex> lock(mutex_);
  return last_error_;
}

nlohmann::ordered_json DaemonReload::status_json() const {
  const std::lock_guard<std::mutex> lock(mutex_);
  nlohmann::ordered_json j = nlohmann::ordered_json::object();
  j["reloads"] = reloads_;
  j["failed"] = failed_;
  j["generation"] = generation_;
  j["last_error"] =
      last_error_.empty() ? nlohmann::ordered_json() : nlohmann::ordered_json(last_error_);
  j["changed"] = string_list(changed_);
  j["refused"] = string_list(refused_);
  return j;
}

}  // namespace stagectl
