// `stagectl check-config FILE` (config_report.hpp): load, cross-check, construct every
// component, check run.profile against the travel, then the warnings a motion-control
// engineer wants to see before a run.

#include "stagectl/io/config_report.hpp"

#include <cmath>
#include <exception>
#include <optional>

#include "config_reader.hpp"
#include "config_yaml.hpp"
#include "stagectl/config/derived.hpp"
#include "stagectl/control/safety.hpp"
#include "stagectl/control/servo.hpp"
#include "stagectl/io/config_loader.hpp"
#include "stagectl/io/travel_check.hpp"
#include "stagectl/learning/learner.hpp"
#include "stagectl/learning/learning_schema.hpp"
#include "stagectl/plant/chain_plant.hpp"
#include "stagectl/protocol/codec.hpp"
#include "stagectl/trajectory/profile.hpp"

namespace stagectl {

bool ConfigCheckReport::has_errors() const {
  for (const auto& d : diagnostics) {
    if (d.severity == ConfigDiagnostic::Severity::kError) return true;
  }
  return false;
}

bool ConfigCheckReport::has_warnings() const {
  for (const auto& d : diagnostics) {
    if (d.severity == ConfigDiagnostic::Severity::kWarning) return true;
  }
  return false;
}

int ConfigCheckReport::exit_code() const {
  if (has_errors()) return 2;
  return has_warnings() ? 1 : 0;
}

namespace {

using config_yaml::num;

// Where the warnings point: the reading of the file under check.
struct Warner {
  ConfigCheckReport& report;
  const config_yaml::ReadContext& ctx;
};

void warn(Warner& w, const std::string& path, const std::string& message) {
  w.report.diagnostics.push_back(
      {ConfigDiagnostic::Severity::kWarning, w.ctx.where(path) + ": " + path + ": " + message});
}

// Every component the daemon and the simulator build from the configuration. Throws what
// their constructors throw.
void construct_components(const ControllerConfig& config, const std::optional<PlantParams>& plant,
                          const std::optional<ProfileSpec>& profile) {
  const double ts = config.loop.sample_time();
  check_counts_per_meter(config.encoder.counts_per_meter);
  check_newton_per_count(config.actuator.newton_per_count);
  const FeedbackController feedback(config.feedback, ts);
  const SetpointSchedule schedule(profile.value_or(ProfileSpec{}), config.trajectory);
  const ServoController servo(config.feedback, config.feedforward, schedule, ts);
  const SafetyMonitor safety(safety_limits_from_config(config));
  // A lowpass estimator without lowpass_gain derives C from the profile: run.profile, also
  // where the daemon does not play it (a --run-forever service: choose_run_profile's nominal).
  // Without run.profile the profile comes from the command line, and the daemon checks it then.
  const bool gain_from_profile =
      config.learning.estimator == EstimatorKind::kLowpass && config.learning.lowpass_gain.empty();
  if (config.learning.enabled && (profile || !gain_from_profile)) {
    const Learner learner(config.learning, config.feedback, config.feedforward, ts, &schedule);
  }
  if (plant) const ChainPlant chain(*plant, ts);
}

void add_warnings(Warner& w, const ControllerConfig& config,
                  const std::optional<PlantParams>& plant) {
  // A drive on a real bus that enables itself at every start re-energises after a restart by
  // systemd: only an operator's command should. The in-process bus and vcan are test set-ups.
  const std::string& interface = config.can.interface;
  if (config.start.enable == StartParams::Enable::kOnStart && interface != "virtual" &&
      interface.rfind("vcan", 0) != 0) {
    warn(w, "start.enable",
         "is on_start with can.interface " + interface +
             ": the drive is enabled at every start, a restart included; a service uses "
             "command (the default)");
  }
  // Refused above 100 % at loading (config_rules.cpp, check_bus_load), warned above 70 %.
  for (const BusBudget& b : bus_budgets(config)) {
    const std::string warning = bus_load_warning(b, config);
    if (!warning.empty()) warn(w, b.key, warning);
  }
  const LearningParams& l = config.learning;
  if (l.enabled && l.estimator == EstimatorKind::kLowpass && l.lowpass_gain.empty() &&
      config.run_profile.empty()) {
    warn(w, "learning.lowpass_gain",
         "is not given and run.profile names no profile: the lowpass gain C comes from the "
         "--profile given at start, which must move; a daemon that holds (--run-forever or "
         "--profile none, without a profile to play) cannot build its learner (the learner is "
         "not constructed here)");
  }
  if (l.enabled) {
    for (std::size_t i = 0; i < kBasisCount; ++i) {
      if (!l.learn[i]) continue;
      const std::string name(kBasisNames[i]);
      // A trust region much narrower than the instrument's scale clamps θ before the estimate
      // can move it by one θ^IV (van Keulen et al., eq. (29): θ^IV exceeds the mismatch).
      const double width = l.theta_max[i] - l.theta_min[i];
      if (width < std::fabs(l.instruments[i])) {
        warn(w, "learning.trust_region." + name,
             "is " + num(width) + " wide, narrower than |instruments." + name +
                 "| = " + num(std::fabs(l.instruments[i])) +
                 ": theta will sit on the clamp instead of converging");
      }
    }
    // The window must hold a move's worth of samples (learning_schema.hpp, check_horizon).
    const HorizonCheck horizon = check_horizon(l.horizon, config.loop.rate_hz);
    if (!horizon.warning.empty()) warn(w, "learning.horizon", horizon.warning);
  }
  // One encoder count is the position resolution; a following-error limit within a few counts
  // trips on quantisation alone.
  const double count = 1.0 / std::fabs(config.encoder.counts_per_meter);
  if (config.safety.following_error_limit < 10.0 * count) {
    warn(w, "safety.following_error_limit",
         "is " + num(config.safety.following_error_limit) + " m, within 10 encoder counts (" +
             num(count) + " m per count): quantisation alone may trip it");
  }
  if (plant && plant->noise_rms > 0.0 &&
      config.safety.following_error_limit < 10.0 * plant->noise_rms) {
    warn(w, "safety.following_error_limit",
         "is within 10 × the plant's noise_rms (" + num(plant->noise_rms) +
             " m): measurement noise alone may trip it");
  }
}

}  // namespace

ConfigCheckReport check_config_file(const std::string& path) {
  ConfigCheckReport report;
  try {
    config_yaml::ReadContext ctx;
    const ControllerConfig config = config_yaml::load_controller_config_into(path, ctx);
    std::optional<PlantParams> plant;
    std::optional<ProfileSpec> profile;
    if (!config.run_plant.empty()) {
      plant = load_plant_config(config.run_plant);
      check_loop_stable(config, *plant, config.run_plant);
    }
    if (!config.run_profile.empty()) profile = load_profile(config.run_profile);
    try {
      construct_components(config, plant, profile);
    } catch (const std::exception& e) {
      // A loader rule is missing if this happens: say where the configuration came from.
      report.diagnostics.push_back(
          {ConfigDiagnostic::Severity::kError, config.source + ": (construction): " + e.what()});
      return report;
    }
    // The daemon refuses a profile that leaves the travel (or whose stops do) at start.
    if (profile) {
      check_profile_travel(config, SetpointSchedule(*profile, config.trajectory),
                           config.run_profile);
    }
    Warner w{report, ctx};
    add_warnings(w, config, plant);
  } catch (const std::exception& e) {
    report.diagnostics.push_back({ConfigDiagnostic::Severity::kError, e.what()});
  }
  return report;
}

}  // namespace stagectl
