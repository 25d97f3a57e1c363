#pragma once
// The daemon's live retuning (docs/reload.md): the configuration file reloaded, validated as at
// start-up, its live keys applied by the loop at a cycle boundary without a force step, the
// restart-only ones refused by name; and the running configuration (`stagectl config`).
// Thread contract: constructed at the end of Daemon's constructor (start-up: may throw, exit 2);
// begin() and tick() on the supervising thread (run()), end() after every thread stopped.
// reload() (the socket's reload, the SIGHUP line) and the queries: any non-RT thread, serialised
// inside; the loop is reached only through RtLoop::offer_retune (a pointer handover).

#include <chrono>
#include <cstdint>
#include <memory>
#include <mutex>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "daemon_impl.hpp"

namespace stagectl {

class DaemonReload {
 public:
  DaemonReload(Daemon& daemon, Daemon::Impl& impl);
  ~DaemonReload();
  DaemonReload(const DaemonReload&) = delete;
  DaemonReload& operator=(const DaemonReload&) = delete;

  void begin();                                          // before the loop starts
  void tick(std::chrono::steady_clock::time_point now);  // every supervisor poll
  void end(DaemonSummary& summary);                      // after the threads stopped

  // The socket's reload and config (registered by the constructor).
  ControlOutcome reload();
  ControlOutcome running_config() const;
  // The supervisor saw a SIGHUP: a reload, its outcome logged.
  void on_sighup();

  // For the status view (any thread): the last reload's error ("file:line:col: key: ..."),
  // empty when the last reload succeeded or there was none; and a JSON object {reloads,
  // failed, generation, last_error, changed, refused}.
  std::string last_reload_error() const;
  nlohmann::ordered_json status_json() const;

 private:
  ControlOutcome reload_locked();
  ControlOutcome fail(std::string message);
  // Frees a retune set the loop handed back (off the loop thread).
  void collect();

  Daemon& daemon_;
  Daemon::Impl& d_;
  std::mutex reload_mutex_;   // one reload at a time (SIGHUP and the socket)
  mutable std::mutex mutex_;  // what the queries read
  // The running configuration, and the file's keys as last loaded with the live ones applied:
  // changes are what the file changes against that (command-line overrides of the running
  // configuration are not changes), and a refused key stays refused until a restart.
  ControllerConfig running_;
  ControllerConfig file_;
  std::uint64_t reloads_ = 0;
  std::uint64_t failed_ = 0;
  std::uint64_t generation_ = 0;
  std::vector<std::string> changed_;
  std::vector<std::string> refused_;
  std::string last_error_;
};

}  // namespace stagectl
