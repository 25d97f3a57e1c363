#pragma once
// The daemon's learned θ persisted in state_dir (docs/state.md).
// Thread contract: constructed in Daemon's constructor before the session is built (start-up:
// it loads the file, so that the loop and the learner start from the loaded θ); begin() and
// tick() on the supervising thread (run()), end() after every thread stopped. The service
// operations (save_state, params, reset/restore_learning, freeze/resume_learning) run on any
// non-RT thread:
// saves are serialised by save_mutex_, requests to the learning thread by request_mutex_;
// neither is ever taken by the loop or the learning thread. Nothing here runs on the loop.

#include <atomic>
#include <chrono>
#include <mutex>
#include <optional>
#include <string>

#include "daemon_impl.hpp"
#include "stagectl/io/theta_store.hpp"

namespace stagectl {

class DaemonState {
 public:
  // Loads <state_dir>/theta.json when it fits the configuration (the file refused otherwise:
  // logged and moved aside). Never throws for a file or directory problem: those are logged
  // and the run starts from feedforward.theta.
  DaemonState(Daemon& daemon, Daemon::Impl& impl);
  ~DaemonState();
  DaemonState(const DaemonState&) = delete;
  DaemonState& operator=(const DaemonState&) = delete;

  // The θ the run starts from (the loaded one); nullopt: the configuration's.
  const std::optional<Theta>& initial_theta() const { return initial_theta_; }

  void begin();                                          // before the loop starts
  void tick(std::chrono::steady_clock::time_point now);  // every supervisor poll
  void end(DaemonSummary& summary);                      // after the threads stopped

  ControlOutcome save_now();
  ControlOutcome params(bool as_yaml) const;
  ControlOutcome reset_learning();
  ControlOutcome restore_learning();
  ControlOutcome freeze_learning();
  ControlOutcome resume_learning();

 private:
  // Writes θ; false (and error set) on failure. Serialised by save_mutex_.
  bool save(const char* by, const Theta& theta, std::int64_t cycle, std::string& error);
  // Writes a θ record to `path` (the caller holds save_mutex_); its saved_utc. Throws what
  // write_file_atomic throws.
  std::string write_record(const std::string& path, const char* by, const Theta& theta,
                           std::int64_t cycle);
  // Hands `learner` to the learning thread and waits (kRequestWait) until it took it.
  bool replace_learner(std::unique_ptr<Learner> learner);
  // Waits (kRequestWait) until the learning thread handled hold/release request `ticket`.
  bool wait_for_hold_ticket(std::uint64_t ticket);
  std::string previous_file() const;  // <state_dir>/theta.json.prev ("" : no persistence)
  void load();
  bool learning_on() const;
  // Why the service operations cannot act on the learner (empty: they can).
  std::string learner_unavailable() const;

  Daemon& daemon_;
  Daemon::Impl& d_;
  ThetaFingerprint fingerprint_;
  std::string file_;  // empty: no persistence
  DaemonSummary::StateReport report_;
  std::optional<Theta> initial_theta_;
  std::optional<Theta> theta_optimal_;

  mutable std::mutex save_mutex_;  // saves and report_ (non-RT threads only)
  std::optional<Theta> last_saved_;
  std::string last_saved_utc_;
  std::chrono::steady_clock::time_point next_save_{};
  std::atomic<bool> running_{false};  // the learning thread runs (begin .. end)

  std::mutex request_mutex_;  // one operator request at a time
};

}  // namespace stagectl
