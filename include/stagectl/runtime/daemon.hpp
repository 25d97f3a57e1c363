#pragma once
// stagectld's runtime: builds everything from the configuration once (allocation and
// validation happen here, exceptions here mean exit 2), then runs the RT loop thread, the
// learning thread, and for `can.interface: virtual` the embedded emulator thread, supervised
// from the calling thread (systemd notify and watchdog, stop flag). See docs/daemon.md.
//
// Threads: run() is called from_non_rt (main). It starts
//   - "stagectl-rt": SCHED_FIFO loop.priority on loop.cpu, RtLoop::rt_run;
//   - "stagectl-learn": learning_thread.priority, LearningWorker::run;
// The loop and learning threads drive the two halves of one ServoSession (stagectl/session/
// servo_session.hpp), the session `stagectl sim` drives from one thread.
// The calling thread supervises: it logs a safety trip once (spdlog), when it sees it.
//   - "stagectl-emu" (virtual only): EmulatorRunner::run, lockstep when loop.clock is encoder.
// All three are started with SIGTERM/SIGINT/SIGUSR1 blocked; the caller's stop flag (the
// signal handlers' flag in stagectld) is polled by the RT loop once per cycle.

#include <atomic>
#include <cstdint>
#include <functional>
#include <memory>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "stagectl/can/linux/link_info.hpp"
#include "stagectl/config/config.hpp"
#include "stagectl/emulator/emulator.hpp"
#include "stagectl/os/realtime.hpp"
#include "stagectl/plant/chain_plant.hpp"
#include "stagectl/runtime/learning_worker.hpp"
#include "stagectl/runtime/rt_loop.hpp"
#include "stagectl/session/metrics.hpp"
#include "stagectl/session/servo_session.hpp"
#include "stagectl/trajectory/profile.hpp"

namespace stagectl {

// What a service operation did: ok with its data (a JSON object), or an error with a message
// that says what was wrong and what is allowed. The control socket sends it as the reply.
struct ControlOutcome {
  bool ok = true;
  std::string error;
  nlohmann::ordered_json data = nlohmann::ordered_json::object();
  static ControlOutcome failure(std::string message) {
    ControlOutcome o;
    o.ok = false;
    o.error = std::move(message);
    return o;
  }
};

struct DaemonOptions {
  ControllerConfig config;
  std::optional<ProfileSpec> profile;  // none: hold where the stage is once enabled
  std::string profile_source;          // the profile's file (for travel-limit errors)
  // Without a profile: the one the learner derives its default lowpass gain C from, not played
  // (choose_run_profile's nominal: run.profile of a --run-forever run).
  std::optional<ProfileSpec> nominal_profile;
  std::optional<PlantParams> plant;  // required for can.interface: virtual
  // Cycles after the profile's end before the daemon exits (the tail `stagectl sim` runs).
  double tail_s = 0.05;
  bool run_forever = false;  // ignore the profile's end; run until stopped
  // Embedded emulator (virtual): fault injection.
  std::int64_t emulator_fault_after_cycles = -1;
  EmulatorFault emulator_fault = EmulatorFault::kNone;
  double emulator_resend_timeout_s = 0.02;
  // Embedded emulator in real time (loop.clock timer): its clock error (EmulatorSettings::
  // clock_ppm; 0: on the host's grid).
  double emulator_clock_ppm = 0.0;
  // Embedded emulator in lockstep: the drive sends its samples on a grid of this rate
  // (EmulatorSettings::lockstep_max_rate_hz; 0: as fast as the bus allows). loop.rate_hz is
  // the paced interactive mode (stagectld --pace realtime): the stage's time is the wall's,
  // the threads sleep between cycles, and a late cycle is only late. Paced, the loop does not
  // wait for θ publications (it takes them as they come, as with the timer clock): the run is
  // interactive, not reproducible.
  double emulator_lockstep_rate_hz = 0.0;
  // Test hook: how the start-up check reads an interface's link (default query_link_info,
  // rtnetlink). Not used for can.interface: virtual.
  std::function<LinkInfo(const std::string&)> link_query;
  // Real-time set-up (tests may switch it off to stay polite on shared machines).
  bool apply_realtime = true;
  bool systemd_notify = true;
  // READY=1 once the drive answers and the loop has kept its deadlines for this many
  // consecutive cycles (docs/service.md, "Readiness"). 1000 = 0.1 s at 10 kHz: five of the
  // supervisor's 20 ms poll windows, short against WatchdogSec=2s and TimeoutStartSec=30s.
  std::int64_t ready_cycles = 1000;
  int shutdown_frames = 3;
  // Called from run() once the real-time set-up is known, before the loop starts (the daemon
  // prints it: exactly what failed and how to fix it).
  std::function<void(const RealtimeReport&)> on_realtime_report;

  // Overrides of the configuration (the command line's, and tests'):
  std::optional<std::string> control_socket;  // control.socket ("" : no socket)

  std::optional<std::string> state_dir;  // state_dir
};

struct DaemonSummary {
  // "profile_done", "stopped" (a signal or the stop command, then a controlled stop), "fault"
  // (a finite run ended at a fault), "device_lost" (the CAN device went away).
  std::string stop_reason;
  MachineState machine_state = MachineState::kDisabled;  // when the loop ended
  double wall_s = 0.0;
  double simulated_s = 0.0;
  RtCounters loop{};  // the RT loop's counters (STAGECTL_RT_COUNTERS)
  // Timer clock with loop.clock_sync pll: the PLL at the end (locks and losses: loop counters).
  PllState pll_state = PllState::kAcquiring;
  std::int64_t pll_phase_error_ns = 0;
  double pll_period_ppm = 0.0;
  std::int64_t last_cycle = -1;
  std::vector<HistogramReport> histograms;
  FrameCounters encoder_frames{};
  TransportCounters transport{};          // both directions (summed over the two buses when split)
  LinkState link_state = LinkState::kOk;  // the worse of the two when split
  // Two buses (can.tx_interface ≠ can.rx_interface): each side alone.
  struct BusSide {
    std::string interface;
    TransportCounters counters{};
    LinkState link_state = LinkState::kOk;
  };
  std::optional<BusSide> transport_tx;
  std::optional<BusSide> transport_rx;
  bool safe_state = false;
  SafetyCause safety_cause = SafetyCause::kNone;  // the last trip's cause
  // Where the last controlled stop began and where its set-point came to rest [m], and where
  // the stage was measured at the end (NaN: no stop, no frame).
  double stop_begin_position = 0.0;
  double stop_rest_position = 0.0;
  double stop_begin_velocity = 0.0;
  bool stopped_controlled = false;
  double final_position = 0.0;
  std::uint64_t hup_signals = 0;  // SIGHUPs seen (each one a reload of the configuration)
  std::string learning_fault;     // the learning thread's failure, if any
  std::uint64_t safety_trips = 0;
  std::int64_t safety_trip_cycle = -1;
  double safety_trip_value = 0.0;
  bool learning_enabled = false;
  Theta theta{};          // the last θ published (what the loop applied last)
  Theta theta_learner{};  // the learner's current θ
  Theta theta_applied{};  // the θ the loop applied in the last sample learned from (persisted)
  Theta theta_initial{};
  std::optional<Theta> theta_optimal;  // virtual: from the plant model
  LearnerStatus learner_status{};
  SessionLearningStats learning{};  // the session's learning side
  std::uint64_t ring_overflows = 0;
  LearningLag learner_lag{};
  std::vector<LearningEventRecord> learning_events;
  MetricsSummary metrics{};  // from the measured error
  std::optional<EmulatorCounters> emulator;
  RealtimeReport realtime;
  // The persisted θ (docs/state.md): the JSON summary's "state" object.
  struct StateReport {
    std::string file;            // <state_dir>/theta.json; empty: nothing persisted
    std::string disabled;        // why nothing is persisted (empty: persisted)
    std::string loaded_from;     // the file the run's θ came from (empty: feedforward.theta)
    std::string refused;         // why the file found was not used
    std::string moved_aside_to;  // where the refused file went
    std::string saved_to;        // the last save's file (empty: none)
    std::uint64_t saves = 0;
    std::string save_error;  // the last failed save
  };
  StateReport state;
};

class Daemon {
 public:
  // Builds and preallocates everything. Throws std::invalid_argument / std::runtime_error
  // (bad config, no plant for virtual, CAN interface unusable, the interface's bit timing not
  // the configured one: verify_can_links, docs/service.md "Bit rates") with a clear message.
  explicit Daemon(DaemonOptions options);
  ~Daemon();
  Daemon(const Daemon&) = delete;
  Daemon& operator=(const Daemon&) = delete;

  // Runs to the profile's end or until `stop`; returns the summary. Throws RealtimeError when
  // loop.require_realtime is set and the set-up failed (nothing ran then).
  DaemonSummary run(const std::atomic<bool>& stop);

  // Any non-RT thread (serialised inside): queue a command for the loop, which takes one per
  // cycle. False when the queue is full.
  bool command(LoopCommand command);

  // A control command (docs/control.md) as the socket runs it, without the socket: the command
  // table's argument checks, then the handler of the feature that owns the command (each in its
  // src/runtime/daemon_<feature>.cpp). Any non-RT thread, thread-safe; the handlers reach the
  // loop only through the command queue and publications, and never throw (an error is an
  // outcome). Not audited (the socket audits, with its peer).
  ControlOutcome request(std::string_view cmd,
                         const nlohmann::ordered_json& args = nlohmann::ordered_json::object());

  // Live views for tests and the supervisor (any thread).
  const RtStats& loop_stats() const;
  // Virtual: the embedded emulator runner (request_fault, request_stop); null otherwise.
  EmulatorRunner* emulator();
  // Test hook: the loop's transport (a VirtualBus endpoint for can.interface: virtual, whose
  // inject_* hooks a test may call from any thread).
  CanTransport& loop_transport_for_test();
  const DaemonOptions& options() const;

  // Defined in src/runtime/daemon_impl.hpp, for the daemon's feature modules only.
  struct Impl;

 private:
  class RunThreads;  // the loop, learning and drive threads of one run (daemon.cpp)
  // The named steps of run() (daemon.cpp).
  void begin_features();
  void collect_summary(DaemonSummary& summary) const;
  void end_features(DaemonSummary& summary);

  std::unique_ptr<Impl> impl_;
};

// Which profile a stagectld run plays (docs/daemon.md, "Which profile plays"). A profile plays
// only when told: an explicit --profile FILE, or the configuration's run.profile on a finite
// run (no --run-forever). --profile none (or "") holds, and so does a --run-forever run that
// names no profile: its enable only enables. `nominal` is the profile the learner's default
// lowpass gain C comes from when none plays (run.profile; "" : none), so that a service
// learns with the same C as its finite runs.
struct RunProfileChoice {
  std::string play;     // "" : none, hold once enabled
  std::string nominal;  // used only when play is ""
};
RunProfileChoice choose_run_profile(const std::optional<std::string>& profile_option,
                                    const std::string& run_profile, bool run_forever);
// True for the --profile values that mean "no profile, hold": "none" and "".
bool is_hold_profile(const std::string& profile_option);

// The JSON summary stagectld prints at exit (docs/daemon.md lists the keys).
std::string daemon_summary_json(const DaemonSummary& summary, const ControllerConfig& config);

}  // namespace stagectl
