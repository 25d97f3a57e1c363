#include "stagectl/io/summary_json.hpp"

#include <nlohmann/json.hpp>

#include "stagectl/learning/listed_bases.hpp"
#include "stagectl/sim/simulator.hpp"

namespace stagectl {

namespace {

nlohmann::ordered_json error_stats_json(const ErrorStats& stats) {
  return {{"rms_m", stats.rms}, {"peak_m", stats.peak}, {"samples", stats.samples}};
}

}  // namespace

nlohmann::ordered_json summary_header_json(const ControllerConfig& config, double simulated_s,
                                           double wall_s) {
  return {{"schema_version", kSummarySchemaVersion},
          {"config", config.source},
          {"rate_hz", config.loop.rate_hz},
          {"simulated_s", simulated_s},
          {"wall_s", wall_s},
          {"realtime_factor", wall_s > 0.0 ? simulated_s / wall_s : 0.0}};
}

void put_metrics_json(nlohmann::ordered_json& doc, const MetricsSummary& m) {
  doc["moves"] = m.moves;
  doc["error"] = {{"first10", error_stats_json(m.first10)},
                  {"last10", error_stats_json(m.last10)},
                  {"all", error_stats_json(m.all_moves)}};
  doc["settle"] = {{"p2p_last100_m", m.settle_p2p_last100},
                   {"ma5ms_last100_m", m.settle_ma5ms_last100},
                   {"windows", m.settle_windows}};
}

std::string_view theta_unit(std::size_t basis) {
  return basis < kBasisCount ? kBasisTable[basis].unit : std::string_view("?");
}

void put_theta_json(nlohmann::ordered_json& doc, std::string_view key, const Theta& theta,
                    const BasisVector<bool>& listed) {
  nlohmann::ordered_json values = nlohmann::ordered_json::object();
  nlohmann::ordered_json units = nlohmann::ordered_json::object();
  for (std::size_t i = 0; i < kBasisCount; ++i) {
    if (!listed[i]) continue;
    values[std::string(kBasisNames[i])] = theta[i];
    units[std::string(kBasisNames[i])] = std::string(kBasisTable[i].unit);
  }
  doc[std::string(key)] = std::move(values);
  doc["theta_units"] = std::move(units);
}

nlohmann::ordered_json learning_json(bool enabled, EstimatorKind estimator,
                                     const LearnerStatus& status, const SessionLearningStats& stats,
                                     const std::vector<LearningEventRecord>& events) {
  nlohmann::ordered_json j = {
      {"enabled", enabled},
      {"estimator", estimator == EstimatorKind::kWindow ? "window" : "lowpass"},
      {"frozen", status.frozen},
      {"updates", status.updates},
      {"gated_samples", status.gated_samples},
      {"window_restarts", status.window_restarts}};
  stats.visit([&](const char* key, std::uint64_t value) { j[key] = value; });
  nlohmann::ordered_json list = nlohmann::ordered_json::array();
  for (const auto& e : events)
    list.push_back({{"t_s", e.t}, {"event", learner_event_name(e.event)}});
  j["events"] = std::move(list);
  return j;
}

nlohmann::ordered_json excitation_json(const LearnerStatus& status,
                                       const BasisVector<bool>& learn) {
  nlohmann::ordered_json share = nlohmann::ordered_json::object();
  nlohmann::ordered_json now = nlohmann::ordered_json::array();
  for (std::size_t i = 0; i < learn.size(); ++i) {
    if (!learn[i]) continue;
    const std::string name(kBasisNames[i]);
    share[name] = status.excited_samples > 0 ? static_cast<double>(status.held_samples[i]) /
                                                   static_cast<double>(status.excited_samples)
                                             : 0.0;
    if (status.held_now[i]) now.push_back(name);
  }
  nlohmann::ordered_json throughout = nlohmann::ordered_json::array();
  for (std::size_t i : held_throughout(status, learn))
    throughout.push_back(std::string(kBasisNames[i]));
  return {{"excited_samples", status.excited_samples},
          {"held_share", std::move(share)},
          {"held_now", std::move(now)},
          {"held", std::move(throughout)}};
}

std::string sim_summary_json(const SimResult& r, const ControllerConfig& config, double wall_s) {
  nlohmann::ordered_json j = summary_header_json(config, r.simulated_s, wall_s);
  put_metrics_json(j, r.metrics);
  const BasisVector<bool> listed = listed_bases(config.learning.learn, r.theta_initial);
  put_theta_json(j, "theta", r.theta_final, listed);
  put_theta_json(j, "theta_initial", r.theta_initial, listed);
  put_theta_json(j, "theta_optimal", r.theta_optimal, listed);
  nlohmann::ordered_json& learning = j["learning"] =
      learning_json(r.learning_enabled, config.learning.estimator, r.learner_status,
                    r.learning_stats, r.learning_events);
  learning["excitation"] = excitation_json(r.learner_status, config.learning.learn);
  learning["converged_s"] = r.converged_s >= 0 ? nlohmann::ordered_json(r.converged_s) : nullptr;
  j["saturated_samples"] = r.saturated_samples;
  // As the daemon's: the run ends at the profile's end or at a fault, which stops it.
  j["stop_reason"] = run_end_name(r.run_end);
  j["safety"] = {{"state", r.fault.cause == SafetyCause::kNone ? "operational" : "safe"},
                 {"cause", safety_cause_name(r.fault.cause)},
                 {"trip_cycle", r.fault.cycle},
                 {"trip_value", r.fault.value},
                 {"trip_value_unit", safety_cause_unit(r.fault.cause)},
                 {"category", static_cast<int>(stop_category(r.fault.cause))}};
  j["approach_cycles"] = r.approach_cycles;
  j["plant"] = {{"end_stop_hits", r.end_stop_hits}, {"transport_delay_s", r.transport_delay_s}};
  return j.dump(2);
}

}  // namespace stagectl
