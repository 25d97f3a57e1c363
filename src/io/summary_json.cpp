#include "stagectl/io/summary_json.hpp"

#include "stagectl/io/json.hpp"

namespace stagectl {

namespace {

void write_theta(JsonWriter& json, std::string_view key, const Theta& theta) {
  json.begin_object(key);
  for (std::size_t i = 0; i < kBasisCount; ++i) json.value(kBasisNames[i], theta[i]);
  json.end_object();
}

Theta to_theta(const ThetaOptimal& t) {
  return {t.velocity, t.acceleration, t.jerk, t.snap};
}

}  // namespace

std::string sim_summary_json(const SimResult& r, const ControllerConfig& config, double wall_s) {
  JsonWriter json;
  json.begin_object()
      .value("simulated_s", r.simulated_s)
      .value("wall_s", wall_s)
      .value("realtime_factor", wall_s > 0 ? r.simulated_s / wall_s : 0.0)
      .value("moves", r.metrics.moves);
  json.begin_object("error");
  json.begin_object("first10")
      .value("rms", r.metrics.first10.rms)
      .value("peak", r.metrics.first10.peak)
      .end_object();
  json.begin_object("last10")
      .value("rms", r.metrics.last10.rms)
      .value("peak", r.metrics.last10.peak)
      .end_object();
  json.begin_object("all")
      .value("rms", r.metrics.all_moves.rms)
      .value("peak", r.metrics.all_moves.peak)
      .end_object();
  json.end_object();
  json.begin_object("settle")
      .value("p2p_last100", r.metrics.settle_p2p_last100)
      .value("ma5ms_last100", r.metrics.settle_ma5ms_last100)
      .value("windows", r.metrics.settle_windows)
      .end_object();
  write_theta(json, "theta", r.theta_final);
  write_theta(json, "theta_initial", r.theta_initial);
  write_theta(json, "theta_optimal", to_theta(r.theta_optimal));
  json.begin_object("learning")
      .value("enabled", r.learning_enabled)
      .value("estimator",
             config.learning.estimator == EstimatorKind::kWindow ? "window" : "lowpass");
  if (r.converged_s >= 0) {
    json.value("converged_s", r.converged_s);
  } else {
    json.null("converged_s");
  }
  json.value("updates", static_cast<unsigned long long>(r.learner_status.updates))
      .value("gated_samples", static_cast<unsigned long long>(r.learner_status.gated_samples));
  json.begin_array("frozen");
  for (const auto& e : r.learning_events) {
    if (e.event == LearnerEvent::kWindowRestarted) continue;
    json.begin_object().value("t", e.t).value("reason", learner_event_name(e.event)).end_object();
  }
  json.end_array();
  json.end_object();
  json.value("saturated_samples", static_cast<unsigned long long>(r.saturated_samples));
  json.end_object();

  return json.str();
}

}  // namespace stagectl
