#pragma once
// Private to src/io: the loader's rules between keys, one named function each, run after the
// schema reading. Each blames the key path it concerns (file:line:col: key.path: …). check_*
// only checks; resolve_* and complete_* also write into what they check: resolve_ a choice the
// keys given imply (the PID form), complete_ the defaults derived from other keys (default
// adaptation systems, instruments, trust region, publish rate, plant links, max_dwell).
// `stagectl check-config`'s report, which adds warnings, is config_report.cpp.

#include "config_reader.hpp"
#include "stagectl/config/config.hpp"

namespace stagectl::config_rules {

using config_yaml::ReadContext;

// The PID form follows from the keys given: {kp, ki, kd} or {kp, wd_hz, wi_hz}.
void resolve_pid_form(PidParams& pid, const std::string& path, const ReadContext& ctx);
void check_can_interface(const CanParams& can, const ReadContext& ctx);
void check_data_bitrate(const CanParams& can, const ReadContext& ctx);
// No bus above 100 % of the loop period in the worst case (config/derived.hpp, bus_budgets).
void check_bus_load(const ControllerConfig& config, const ReadContext& ctx);
void check_rx_window(const LoopParams& loop, const ReadContext& ctx);
void check_filters_below_nyquist(const ControllerConfig& config, const ReadContext& ctx);
void check_force_fits_actuator_field(const ControllerConfig& config, const ReadContext& ctx);
void check_travel_fits_position_field(const ControllerConfig& config, const ReadContext& ctx);
void check_following_error_warning(const SafetyParams& safety, const ReadContext& ctx);
void check_learning_names_parameters(const LearningParams& p, const ReadContext& ctx);
void check_horizon_samples(const ControllerConfig& config, const ReadContext& ctx);
void complete_publish_rate(ControllerConfig& config, const ReadContext& ctx);
void check_adaptation_given(const LearningParams& p, const ReadContext& ctx);
void check_time_scale_separation(const LearningParams& p, const ReadContext& ctx);
void complete_adaptation_systems(LearningParams& p, const ReadContext& ctx);
void complete_instruments(LearningParams& p, const ReadContext& ctx);
void check_basis_constants(const ControllerConfig& config, const ReadContext& ctx);
void complete_trust_region(LearningParams& p, const Theta& theta0, const ReadContext& ctx);
void check_lowpass_gain(const LearningParams& p, const ReadContext& ctx);
void check_rigid_body_stable(const ControllerConfig& config, const ReadContext& ctx);

void complete_plant_chain(PlantParams& p, const ReadContext& ctx);
void complete_profile_shape(ProfileSpec& p, const ReadContext& ctx);

// All of the above in order (derived defaults filled on the way), then the core validators.
void run_controller_checks(ControllerConfig& config, const ReadContext& ctx);
void run_plant_checks(PlantParams& p, const ReadContext& ctx);
void run_profile_checks(ProfileSpec& p, const ReadContext& ctx);

}  // namespace stagectl::config_rules
