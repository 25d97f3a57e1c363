#pragma once
// Closed-loop simulation in simulated time: the daemon's servo session (stagectl/session/
// servo_session.hpp: servo controller, learner, θ publication, metrics, learning events)
// against the ChainPlant, with the frames' quantisation of position and force, both halves of
// the session driven from one thread. Pure and deterministic.

#include <cstddef>
#include <functional>
#include <optional>
#include <string>
#include <vector>

#include "stagectl/config/config.hpp"
#include "stagectl/config/machine.hpp"
#include "stagectl/plant/chain_plant.hpp"
#include "stagectl/session/machine_session.hpp"
#include "stagectl/session/metrics.hpp"
#include "stagectl/session/servo_session.hpp"

namespace stagectl {

struct TraceRow {
  double t = 0.0;
  double r = 0.0;
  double y = 0.0;  // true position of the measured body
  double e = 0.0;  // true error r − y
  double u = 0.0;
  double u_ff = 0.0;
  Theta theta{};
};

struct ThetaEvent {
  double t = 0.0;
  Theta theta{};
};

struct SimOptions {
  // Simulated time [s]; 0: the profile's duration plus a settling tail.
  double duration = 0.0;
  double tail = 0.05;
  // Quantise position and force exactly as the frames do (encoder/actuator config).
  bool frame_quantization = true;
  // Add the bus's transport delay (transport_delay_s, stagectl/config/derived.hpp: the encoder
  // frame, the receive phase, the actuator frame; 0 on vcan and the in-process bus) to the
  // plant's actuator delay, as the emulator does, so that a run for a real bus sees the delay
  // the bus will add. The regressors ignore it, as the papers' do (docs/bus.md).
  bool transport_delay = true;
  // Override of the learning's enable flag (e.g. fixed-feedforward baselines).
  std::optional<bool> learning_enabled;
  // Fixed θ for the loop (overrides feedforward.theta and disables learning when set).
  std::optional<Theta> fixed_theta;
  // Called for each sample when set (decimated by trace_decimation).
  std::function<void(const TraceRow&)> trace;
  int trace_decimation = 1;
};

struct SimResult {
  double simulated_s = 0.0;
  double samples = 0.0;
  MetricsSummary metrics;
  std::vector<MoveRecord> moves;
  Theta theta_initial{};
  Theta theta_final{};
  Theta theta_optimal{};           // of the plant the run used (its transport delay included)
  double transport_delay_s = 0.0;  // added to the plant's actuator delay
  std::vector<ThetaEvent> theta_history;  // sampled every 10 ms of simulated time
  std::vector<LearningEventRecord> learning_events;
  LearnerStatus learner_status{};
  SessionLearningStats learning_stats{};
  bool learning_enabled = false;
  BasisVector<bool> learned{};
  double converged_s = -1.0;  // learning.converged_s, see docs/learning.md
  std::uint64_t saturated_samples = 0;
  // The session's machine, as in the daemon: the run is enabled at k = 0 (a commanded start)
  // and ends at the profile's end ("profile_done") or at a fault ("fault", which stops it).
  RunEnd run_end = RunEnd::kNone;
  SafetyLatch fault{};               // the first fault (cause kNone: none)
  std::int64_t approach_cycles = 0;  // cycles of the approach move before the profile began
  std::uint64_t end_stop_hits = 0;   // the plant's end stops (plant travel) were hit
};

// Runs one closed-loop simulation: the machine of one axis (simulate_machine of
// machine_of_one(config)). Throws std::invalid_argument on inconsistent inputs.
SimResult simulate(const ControllerConfig& config, const PlantParams& plant,
                   const ProfileSpec& profile, const SimOptions& options = {});

// A machine run's options beyond SimOptions (whose fixed_theta and trace are the single axis's).
struct MachineSimOptions {
  SimOptions common;  // duration, tail, quantisation, transport delay, learning override
  // Per axis: a fixed θ for its loop (empty, or one entry per axis).
  std::vector<std::optional<Theta>> fixed_theta;
  // Called for each axis's sample when set (decimated by common.trace_decimation).
  std::function<void(std::size_t axis, const TraceRow&)> trace;
};

struct MachineSimResult {
  std::vector<std::string> axis_names;
  std::vector<SimResult> axes;  // per axis, as simulate reports one
  double simulated_s = 0.0;
  double samples = 0.0;
  RunEnd run_end = RunEnd::kNone;  // kFault when any axis ended in a fault
  MachineFault fault{};            // the machine's first fault (axis and cause)
};

// The machine session (stagectl/session/machine_session.hpp) against one ChainPlant per axis.
// The simulated drives see p = T q of the plants' measured positions (each quantised with its
// drive's encoder) and apply F = Tᵀ f of the drive forces (each quantised with its actuator).
// schedules[i] is axis i's; the run lasts the longest schedule plus the tail (or
// common.duration). Throws std::invalid_argument on inconsistent inputs.
MachineSimResult simulate_machine(const MachineConfig& machine,
                                  const std::vector<PlantParams>& plants,
                                  std::vector<SetpointSchedule> schedules,
                                  const MachineSimOptions& options = {});

// Time after which every learned parameter stays near its final level: within the larger of
// `fraction` of its total travel and 4σ of its fluctuation over the last quarter of the run,
// around that quarter's mean (−1 when nothing learned).
double convergence_time(const std::vector<ThetaEvent>& history, const Theta& initial,
                        const Theta& final_theta, const BasisVector<bool>& learned,
                        double fraction = 0.05);

}  // namespace stagectl
