#pragma once
// The JSON summaries the programs print: `stagectl sim --json` (sim_summary_json) and
// stagectld's (daemon_summary_json in stagectl/runtime/daemon.hpp), and the parts they share,
// written once here so that both documents spell every shared key the same way, with the same
// type. Conventions (docs/simulation.md, docs/daemon.md): "schema_version" first; a physical
// quantity carries its unit in its key (rms_m, wall_s, rate_hz, *_ns); θ objects are keyed by
// basis and their units are in "theta_units"; counters are plain integers. Doubles are written
// so that they read back exactly. Not real-time code.

#include <nlohmann/json_fwd.hpp>
#include <string>
#include <string_view>
#include <vector>

#include "stagectl/config/config.hpp"
#include "stagectl/session/metrics.hpp"
#include "stagectl/session/servo_session.hpp"

namespace stagectl {

struct SimResult;  // stagectl/sim/simulator.hpp: not included, so that the daemon sees no sim/

// Raised when a key or type of either document changes.
inline constexpr int kSummarySchemaVersion = 1;

// schema_version, config, rate_hz, simulated_s, wall_s, realtime_factor.
nlohmann::ordered_json summary_header_json(const ControllerConfig& config, double simulated_s,
                                           double wall_s);
// moves; error {first10, last10, all: rms_m, peak_m, samples}; settle {p2p_last100_m,
// ma5ms_last100_m, windows}.
void put_metrics_json(nlohmann::ordered_json& doc, const MetricsSummary& metrics);
// The unit of θ's basis i (the basis table's row i).
std::string_view theta_unit(std::size_t basis);
// doc[key] = {name: θᵢ} over the listed bases (listed_bases: the learned ones, the papers'
// four and any with θ ≠ 0), and doc["theta_units"] = {name: unit} over the same.
void put_theta_json(nlohmann::ordered_json& doc, std::string_view key, const Theta& theta,
                    const BasisVector<bool>& listed);
// enabled, estimator, frozen, the learner's counters, the session's learning-side counters
// (STAGECTL_LEARNING_COUNTERS) and events [{t_s, event}].
nlohmann::ordered_json learning_json(bool enabled, EstimatorKind estimator,
                                     const LearnerStatus& status, const SessionLearningStats& stats,
                                     const std::vector<LearningEventRecord>& events);
// The excitation rule's report (docs/learning.md, 4.2 "Excitation") over the learned
// parameters `learn`: {excited_samples, held_share {name: share of the solved windows in which
// it was held}, held_now [names held in the last solved window], held [names held in every
// solved window: they never learned]}.
nlohmann::ordered_json excitation_json(const LearnerStatus& status, const BasisVector<bool>& learn);

// `stagectl sim --json`: the shared parts plus learning.converged_s and saturated_samples;
// wall_s is the wall-clock time the simulation took.
std::string sim_summary_json(const SimResult& r, const ControllerConfig& config, double wall_s);

}  // namespace stagectl
